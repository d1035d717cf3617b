"""Numeric reference of the ORCA human model: exact solves of problem (4) and roll-outs.

:func:`solve_orca_qp` solves one ORCA problem exactly. It is a convex QCQP (a strictly convex
quadratic cost, two Euclidean-ball constraints, half-planes); it is written as a second-order cone
program and solved by Clarabel (an interior-point conic solver), then the multipliers of the
smooth formulation in :mod:`sm2ith.humans.model` are read off Clarabel's cone duals.

:func:`orca_rollout` rolls every human forward ``N`` steps, each step an exact ORCA solve against
the others' current states and a given robot trajectory (the predictor service's open-loop ORCA
model). With ``smoothing=True`` (used for NLP warm starts) each exact solution is then refined by
Newton's method onto the root of the Fischer–Burmeister-smoothed KKT system the NLP embeds, so the
roll-out satisfies the NLP's constraints to round-off.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import clarabel
import numpy as np
import scipy.sparse as sp
from scipy.optimize import nnls

from sm2ith.humans.model import (
    N_STAT,
    ROW_ACC,
    ROW_VMAX,
    HumanModelParams,
    HumanState,
    block_context,
    kkt_newton,
)
from sm2ith.orca import obstacle_halfplane, orca_halfplane

_ACCEPTED = {"Solved", "AlmostSolved"}


@dataclass(frozen=True)
class OrcaSolution:
    """Exact solution of one ORCA problem.

    ``multipliers`` follow the row order ``[vmax, acc, others..., obstacles...]`` (``others`` and
    ``obstacles`` in the order given to :func:`solve_orca_qp`), in the scaled convention of
    :mod:`sm2ith.humans.model`. ``normals`` (K×2) and ``rhos`` (K) are the half-planes, agents first.
    """

    z: np.ndarray
    zeta_a: float
    zeta_v: float
    multipliers: np.ndarray
    normals: np.ndarray
    rhos: np.ndarray


def _vec2(x, what: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: expected a finite 2-vector, got {x!r}")
    return arr


def _settings() -> clarabel.DefaultSettings:
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-10
    s.tol_ktratio = 1e-8
    s.presolve_enable = False  # keep every row, so the duals map one-to-one
    return s


def solve_orca_qp(p_self, v_prev, v_des, others: Sequence[tuple], obstacles: Sequence[tuple],
                  params: HumanModelParams) -> OrcaSolution:
    """Solve the ORCA problem (paper eq. 4) of one agent exactly.

    ``others``: ``(position, velocity, combined_radius, responsibility)`` per neighbouring agent
    (humans and the robot base); their half-planes are softened by ``ζv``.
    ``obstacles``: ``(center, combined_radius)`` per static circular obstacle (hard half-planes,
    ``tau_obstacle``, responsibility 1).
    ``v_prev`` is the agent's current velocity (ORCA's own velocity and the acceleration ball's
    centre), ``v_des`` its desired velocity.
    """
    P = params
    p_self, v_prev, v_des = _vec2(p_self, "p_self"), _vec2(v_prev, "v_prev"), _vec2(v_des, "v_des")
    planes = []
    for i, other in enumerate(others):
        try:
            p, v, rad, resp = other
        except (TypeError, ValueError):
            raise ValueError(f"others[{i}] must be (position, velocity, combined_radius, responsibility)") from None
        planes.append(orca_halfplane(p_self, v_prev, p, v, float(rad), P.tau, P.dt, float(resp)))
    for o, obst in enumerate(obstacles):
        try:
            center, rad = obst
        except (TypeError, ValueError):
            raise ValueError(f"obstacles[{o}] must be (center, combined_radius)") from None
        planes.append(obstacle_halfplane(p_self, v_prev, center, float(rad), P.tau_obstacle, P.dt))
    n_agents = len(others)
    K = len(planes)
    normals = np.array([n for n, _ in planes]).reshape(K, 2)
    rhos = np.array([r for _, r in planes], dtype=float)
    r_a = P.accel_radius

    # x = (z0, z1, ζa, ζv);  cost ½ xᵀPx + qᵀx
    Pm = sp.csc_matrix(np.diag([2.0, 2.0, 2 * P.M_a, 2 * P.M_v]))
    q = np.array([-2 * v_des[0], -2 * v_des[1], 0.0, 0.0])
    rows_A, b = [], []
    for r in range(K):  # n·z (+ ζv) - rho = s >= 0   <=>   b - A x = s
        rows_A.append([-normals[r, 0], -normals[r, 1], 0.0, -1.0 if r < n_agents else 0.0])
        b.append(-rhos[r])
    rows_A += [[0, 0, -1.0, 0], [0, 0, 0, -1.0]]  # ζ >= 0
    b += [0.0, 0.0]
    rows_A += [[0, 0, 0, 0], [-1.0, 0, 0, 0], [0, -1.0, 0, 0]]  # (v_max, z) in SOC
    b += [P.v_max, 0.0, 0.0]
    # ||z - v_prev||² <= t = r_a² + ζa   <=>   (t + 1, 2(z - v_prev), t - 1) in SOC
    rows_A += [[0, 0, -1.0, 0], [-2.0, 0, 0, 0], [0, -2.0, 0, 0], [0, 0, -1.0, 0]]
    b += [r_a**2 + 1, -2 * v_prev[0], -2 * v_prev[1], r_a**2 - 1]
    A = sp.csc_matrix(np.array(rows_A, dtype=float))
    cones = [clarabel.NonnegativeConeT(K + 2), clarabel.SecondOrderConeT(3), clarabel.SecondOrderConeT(4)]
    sol = clarabel.DefaultSolver(Pm, q, A, np.array(b), cones, _settings()).solve()
    status = str(sol.status)
    if status not in _ACCEPTED:
        raise RuntimeError(f"ORCA QP not solved (Clarabel status {status}) at p_self={p_self}, v_prev={v_prev}")
    x, y = np.asarray(sol.x), np.asarray(sol.z)
    x[2:] = np.maximum(x[2:], 0.0)
    lam = np.zeros(2 + K)
    lam[2:] = np.maximum(y[:K], 0.0)
    y_v, y_a = y[K + 2:K + 5], y[K + 5:K + 9]
    lam[ROW_VMAX] = max(y_v[0], 0.0)
    lam[ROW_ACC] = max(2 * r_a * (y_a[0] + y_a[3]), 0.0)
    lam = _refine_multipliers(x, lam, v_prev, v_des, normals, rhos, n_agents, P)
    # A slack whose multipliers vanish is exactly 0 (its stationarity row says ζ = Σλ/(2M·…));
    # snapping removes the interior-point residue (~1e-8) that 2M would magnify in the KKT rows.
    if lam[ROW_ACC] < 1e-6:
        x[2] = 0.0
    if lam[2:2 + n_agents].sum() < 1e-6:
        x[3] = 0.0
    return OrcaSolution(z=x[:2].copy(), zeta_a=x[2], zeta_v=x[3], multipliers=lam, normals=normals, rhos=rhos)


def _refine_multipliers(x, lam, v_prev, v_des, normals, rhos, n_agents, P: HumanModelParams) -> np.ndarray:
    """Multipliers from stationarity on the active set (non-negative least squares) when that fits
    the KKT conditions better than the interior-point duals (which carry the solver's tolerance)."""
    z, zeta_a, zeta_v = x[:2], x[2], x[3]
    r_a = P.accel_radius
    K = len(rhos)
    grads = np.zeros((4, 2 + K))  # columns: ∇c_r over (z, ζa, ζv)
    grads[0:2, ROW_VMAX] = z / P.v_max
    grads[0:2, ROW_ACC] = (z - v_prev) / r_a
    grads[2, ROW_ACC] = -1.0 / (2 * r_a)
    grads[0:2, 2:] = -normals.T
    grads[3, 2:2 + n_agents] = -1.0
    c = np.r_[(z @ z - P.v_max**2) / (2 * P.v_max),
              ((z - v_prev) @ (z - v_prev) - r_a**2 - zeta_a) / (2 * r_a),
              rhos - normals @ z - np.r_[np.full(n_agents, zeta_v), np.zeros(K - n_agents)]]
    rhs = -np.r_[2 * (z - v_des), 2 * P.M_a * zeta_a, 2 * P.M_v * zeta_v]
    residual = lambda lm: np.max(np.abs(grads @ lm - rhs))  # noqa: E731
    active = np.flatnonzero((c > -1e-7) | (lam > 1e-9 * (1 + lam.max())))
    if active.size == 0:
        return lam
    refined = np.zeros_like(lam)
    refined[active] = nnls(grads[:, active], rhs)[0]
    return refined if residual(refined) < residual(lam) else lam


# ----------------------------------------------------------------------------- scenes and roll-outs


PARK_HUMANS = np.array([1000.0, 1000.0])  # where absent human slots are parked [m]
PARK_OBSTACLES = np.array([-1000.0, -1000.0])  # where absent obstacle slots are parked [m]


@dataclass
class Scene:
    """Padded numeric arrays of a scene with ``H`` human slots and ``O`` obstacle slots.

    ``p0, v0, v_des``: 2×H; ``active``: H (1 present, 0 absent); ``radii``: H; ``obstacles``: 3×O
    (cx, cy, r; r = 0 absent).
    """

    p0: np.ndarray
    v0: np.ndarray
    v_des: np.ndarray
    active: np.ndarray
    radii: np.ndarray
    obstacles: np.ndarray
    robot_on: np.ndarray | None = None
    """R×H: which of the robot's R discs each human's ORCA problem avoids (None: all of them)."""

    @property
    def n_humans(self) -> int:
        return self.p0.shape[1]

    def robot_disc_on(self, i: int, j: int) -> bool:
        """Whether human ``j`` avoids the robot's disc ``i``."""
        return True if self.robot_on is None else bool(self.robot_on[i, j] > 0.5)


def _obstacle_array(obstacles) -> np.ndarray:
    """``(cx, cy, r)`` rows → 3×O array; every radius must be positive."""
    arr = np.asarray(obstacles if obstacles is not None else np.zeros((0, 3)), dtype=float)
    if arr.size == 0:
        return np.zeros((3, 0))
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"obstacles must be rows (cx, cy, r), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("obstacles contain a non-finite value")
    if np.any(arr[:, 2] <= 0):
        raise ValueError(f"obstacle radii must be positive, got {arr[:, 2].tolist()}")
    return arr.T.copy()


def make_scene(humans: Sequence[HumanState], obstacles, params: HumanModelParams,
               n_slots: int | None = None, n_obstacle_slots: int | None = None) -> Scene:
    """Validate humans and obstacles and pad them to ``n_slots``/``n_obstacle_slots``.

    Absent humans are parked at ``PARK_HUMANS`` (1 km away, 10 m apart) at rest; absent obstacles
    at ``PARK_OBSTACLES`` with radius 0. Parked entries are masked out of every constraint anyway.
    """
    H = len(humans) if n_slots is None else n_slots
    obst = _obstacle_array(obstacles)
    O = obst.shape[1] if n_obstacle_slots is None else n_obstacle_slots
    if len(humans) > H:
        raise ValueError(f"{len(humans)} humans given, but only {H} slots (max_humans)")
    if obst.shape[1] > O:
        raise ValueError(f"{obst.shape[1]} obstacles given, but only {O} slots (max_obstacles)")
    p0, v0, vd = np.zeros((2, H)), np.zeros((2, H)), np.zeros((2, H))
    active, radii = np.zeros(H), np.full(H, params.radius)
    for j in range(H):
        if j < len(humans):
            if not isinstance(humans[j], HumanState):
                raise ValueError(f"humans[{j}] must be a HumanState, got {type(humans[j]).__name__}")
            p0[:, j], v0[:, j], vd[:, j], radii[j] = humans[j].arrays(params)
            active[j] = 1.0
        else:
            p0[:, j] = PARK_HUMANS + np.array([10.0 * j, 0.0])
    obstacles_padded = np.zeros((3, O))
    obstacles_padded[:, :obst.shape[1]] = obst
    for o in range(obst.shape[1], O):
        obstacles_padded[0:2, o] = PARK_OBSTACLES + np.array([-10.0 * o, 0.0])
    return Scene(p0, v0, vd, active, radii, obstacles_padded)


@dataclass
class OrcaRollout:
    """Roll-out result: ``positions`` H×2×(N+1), ``velocities`` H×2×N, ``blocks[k][j]`` the KKT
    vector ``x = [z; ζa; ζv; λ]`` (slot layout) of every problem, ``solutions[k][j]`` the exact
    :class:`OrcaSolution` (``None`` for absent humans)."""

    positions: np.ndarray
    velocities: np.ndarray
    blocks: list = field(default_factory=list)
    solutions: list = field(default_factory=list)


def _newton(fn: ca.Function, x0: np.ndarray, ctx: list, tol: float = 1e-11, max_iter: int = 40) -> np.ndarray:
    """Damped Newton on ``F(x) = 0``; returns the best iterate found."""
    x = np.array(x0, dtype=float)
    F, J = (np.array(a) for a in fn(x, *ctx))
    F = F.ravel()
    res = np.max(np.abs(F))
    for _ in range(max_iter):
        if res < tol:
            break
        try:
            dx = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            dx = np.linalg.lstsq(J, -F, rcond=None)[0]
        t = 1.0
        while True:
            xn = x + t * dx
            Fn, Jn = (np.array(a) for a in fn(xn, *ctx))
            Fn = Fn.ravel()
            res_n = np.max(np.abs(Fn))
            if res_n < (1 - 1e-4 * t) * res or t < 1e-6:
                break
            t *= 0.5
        if not res_n < res:
            break
        x, F, J, res = xn, Fn, Jn, res_n
    return x


def rollout_scene(scene: Scene, params: HumanModelParams, N: int, robot_positions=None, robot_velocities=None,
                  robot_radius=0.0, smoothing: bool = False) -> OrcaRollout:
    """Roll the padded scene forward ``N`` steps (see module doc); robot optional (both or neither).

    The robot is R discs (:mod:`sm2ith.footprint`): ``robot_positions`` (2R)×(N+1) and ``robot_velocities``
    (2R)×N stack them (disc i: rows 2i, 2i+1), ``robot_radius`` is one radius or R of them."""
    P = params
    H, O = scene.n_humans, scene.obstacles.shape[1]
    with_robot = robot_positions is not None
    R = 0
    if with_robot:
        robot_positions = np.asarray(robot_positions, dtype=float)
        robot_velocities = np.asarray(robot_velocities, dtype=float)
        disc_radii = np.atleast_1d(np.asarray(robot_radius, dtype=float))
        R = len(disc_radii)
        if robot_positions.shape[0] != 2 * R or robot_positions.shape[1] < N:
            raise ValueError(f"robot_positions must be {2 * R}×(N+1) (N = {N}, {R} disc(s)), got {robot_positions.shape}")
        if robot_velocities.shape[0] != 2 * R or robot_velocities.shape[1] < N:
            raise ValueError(f"robot_velocities must be {2 * R}×N (N = {N}, {R} disc(s)), got {robot_velocities.shape}")
        if not (np.all(np.isfinite(robot_positions[:, :N])) and np.all(np.isfinite(robot_velocities[:, :N]))):
            raise ValueError("robot trajectory contains a non-finite value")
    n_agents = H - 1 + R
    newton = kkt_newton(n_agents, O, P) if smoothing else None
    pos = np.zeros((H, 2, N + 1))
    vel = np.zeros((H, 2, N))
    pos[:, :, 0] = scene.p0.T
    blocks, solutions = [], []
    obst_dm = ca.DM(scene.obstacles)
    for k in range(N):
        Pk = pos[:, :, k].T
        Vk = scene.v0 if k == 0 else vel[:, :, k - 1].T
        blocks_k, sols_k = [], []
        for j in range(H):
            sol = None
            if scene.active[j]:
                others = [(Pk[:, l], Vk[:, l], scene.radii[j] + scene.radii[l], P.responsibility_human)
                          for l in range(H) if l != j and scene.active[l]]
                for i in (i for i in range(R) if scene.robot_disc_on(i, j)):
                    others.append((robot_positions[2 * i:2 * i + 2, k], robot_velocities[2 * i:2 * i + 2, k],
                                   scene.radii[j] + disc_radii[i], P.responsibility_robot))
                obstacles = [(scene.obstacles[0:2, o], scene.radii[j] + scene.obstacles[2, o])
                             for o in range(O) if scene.obstacles[2, o] > 0]
                sol = solve_orca_qp(Pk[:, j], Vk[:, j], scene.v_des[:, j], others, obstacles, P)
            x = kkt_slot_vector(sol, j, scene, n_agents, R)
            if smoothing:
                ctx = block_context(j, ca.DM(Pk), ca.DM(Vk), ca.DM(scene.v_des), ca.DM(scene.active),
                                    ca.DM(scene.radii), obst_dm, P,
                                    ca.DM(robot_positions[:, k]) if with_robot else None,
                                    ca.DM(robot_velocities[:, k]) if with_robot else None, robot_radius,
                                    None if scene.robot_on is None else ca.DM(scene.robot_on[:, j]))
                x = _newton(newton, x, ctx)
            vel[j, :, k] = x[0:2]
            blocks_k.append(x)
            sols_k.append(sol)
        pos[:, :, k + 1] = pos[:, :, k] + P.dt * vel[:, :, k]
        blocks.append(blocks_k)
        solutions.append(sols_k)
    return OrcaRollout(pos, vel, blocks, solutions)


def kkt_slot_vector(sol: OrcaSolution | None, j: int, scene: Scene, n_agents: int, robot_discs: int) -> np.ndarray:
    """``x = [z; ζa; ζv; λ]`` in slot layout from an exact solution (absent human: ``z = v_des``); the robot's
    ``robot_discs`` agent rows follow the other humans' (``True``/``False`` count as 1/0)."""
    H, O = scene.n_humans, scene.obstacles.shape[1]
    x = np.zeros(N_STAT + 2 + n_agents + O)
    if sol is None:
        x[0:2] = scene.v_des[:, j]
        return x
    x[0:2], x[2], x[3] = sol.z, sol.zeta_a, sol.zeta_v
    lam = x[N_STAT:]
    lam[ROW_VMAX], lam[ROW_ACC] = sol.multipliers[ROW_VMAX], sol.multipliers[ROW_ACC]
    src = 2
    for slot, l in enumerate(l for l in range(H) if l != j):
        if scene.active[l]:
            lam[2 + slot] = sol.multipliers[src]
            src += 1
    for i in range(int(robot_discs)):
        if scene.robot_disc_on(i, j):
            lam[2 + H - 1 + i] = sol.multipliers[src]
            src += 1
    for o in range(O):
        if scene.obstacles[2, o] > 0:
            lam[2 + n_agents + o] = sol.multipliers[src]
            src += 1
    return x


def orca_rollout(humans: Sequence[HumanState], obstacles, params: HumanModelParams, N: int,
                 robot_positions=None, robot_velocities=None, robot_radius=0.0, robot_on=None) -> OrcaRollout:
    """Exact ORCA roll-out of ``humans`` for ``N`` steps among ``obstacles`` (rows ``(cx, cy, r)``).

    The robot (optional) follows ``robot_positions`` (2×(N+1), or (2R)×(N+1) for R discs) with
    ``robot_velocities`` (2×N, or (2R)×N) and has radius ``robot_radius`` (one, or R); ``robot_on`` (R×H,
    optional) says which discs each human avoids (default: all). Returns positions H×2×(N+1) and velocities H×2×N.
    """
    if not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N must be a positive integer, got {N!r}")
    if (robot_positions is None) != (robot_velocities is None):
        raise ValueError("give both robot_positions and robot_velocities, or neither")
    if not np.all(np.isfinite(np.asarray(robot_radius, dtype=float)) & (np.asarray(robot_radius, dtype=float) >= 0)):
        raise ValueError(f"robot_radius must be >= 0, got {robot_radius!r}")
    scene = make_scene(humans, obstacles, params)
    if robot_on is not None:
        scene = dataclasses.replace(scene, robot_on=np.asarray(robot_on, dtype=float).reshape(-1, scene.n_humans))
    return rollout_scene(scene, params, int(N), robot_positions, robot_velocities, robot_radius)
