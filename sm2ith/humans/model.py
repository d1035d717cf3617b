"""The ORCA human model (paper eq. 4): parameters, human state, and the symbolic KKT block of one problem.

One *ORCA problem* is that of one human j at one prediction stage k:

    min_{z, ζa, ζv}  ||z - v_des||² + M_a ζa² + M_v ζv²
    s.t.  c_vmax = (||z||² - v_max²) / (2 v_max)                     <= 0      (4b)
          c_acc  = (||z - v_prev||² - r_a² - ζa) / (2 r_a)           <= 0      (4c), r_a = dt·a_max
          c_i    = rho_i - ζv - n_i·z    for each agent i (humans, robot) <= 0  (4d)
          c_o    = rho_o - n_o·z         for each static obstacle o    <= 0     (4e)
          ζa, ζv >= 0                                                           (4f)

The two ball constraints are divided by twice their radius so that every constraint is measured in
m/s near its boundary; this makes the Fischer–Burmeister smoothing below equally tight for all of
them. The constraint rows are always stacked ``[vmax, acc, agents..., obstacles...]`` and the
multipliers ``λ`` follow the same order.

KKT conditions as embedded in the NLP (paper 5h–5k):

* stationarity in ``z`` (2 rows), ``ζa`` and ``ζv`` (1 row each):
  ``2(z - v_des) + Σ λ_r ∇z c_r = 0``, ``2 M_a ζa - λ_acc/(2 r_a) = 0``, ``2 M_v ζv - Σ_agents λ_i = 0``;
* complementarity, primal and dual feasibility of every row through the smoothed Fischer–Burmeister
  function ``φ(λ, -c) = λ - c - sqrt(λ² + c² + μ) = 0``, whose roots are exactly ``λ > 0, -c > 0,
  λ·(-c) = μ/2``; hence ``c <= 0`` and ``λ >= 0`` hold by construction (``λ >= 0`` is also kept as
  a variable bound).

The bounds ``ζ >= 0`` need no multipliers of their own: with a quadratic slack penalty the
ζ-stationarity rows already give ``ζ = λ/(2M·…) >= 0``, so (4f) never binds; embedding its
complementarity would only add a degenerate pair that the smoothing would blur to ``ζ ≈ sqrt(μ/2)``.

Masking: every row carries an on/off flag (``on = 1`` for a present neighbour). An absent row is
replaced by the constant ``c = -1`` and dropped from stationarity, so it has exactly no effect (its
λ is a dummy that settles at μ/2). A human that is absent itself has all rows off: its problem
reduces to ``z = v_des``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from sm2ith.orca import obstacle_halfplane_sym, orca_halfplane_sym

N_STAT = 4  # stationarity rows: z (2), ζa, ζv
ROW_VMAX, ROW_ACC, N_FIXED_ROWS = 0, 1, 2


@dataclass(frozen=True)
class HumanModelParams:
    """Parameters of the ORCA human model; defaults follow SICNav/RVO2 practice.

    radius: human radius [m], used where a :class:`HumanState` gives none.
    tau: ORCA time horizon [s] against other agents (humans and the robot base).
    tau_obstacle: ORCA time horizon [s] against static obstacles.
    v_max: maximum human speed [m/s], constraint (4b).
    a_max: acceleration limit [m/s²]; (4c) is read as ``||z - v_prev||² <= (dt·a_max)² + ζa``.
    M_a: weight of ``ζa²`` (ζa is in (m/s)²). Heavy, so the acceleration limit is nearly hard:
        when it binds it is exceeded only by ``ζa = λ/(4 M_a r_a)``, ~1e-3 (m/s)².
    M_v: weight of ``ζv²`` (ζv in m/s) softening the agent half-planes; heavier than ``M_a``
        so a human gives up smoothness before collision avoidance.
    responsibility_human: share of the avoidance a human takes against another human (RVO2: 0.5).
    responsibility_robot: share a human takes against the robot base (the robot takes the rest).
    fb_mu: smoothing μ of the Fischer–Burmeister complementarity, ``λ·(-c) = μ/2`` at a root.
        The velocity error against the exact ORCA solution grows like sqrt(μ) near degenerate
        rows; measured worst case over 60 hard scenes: 4e-3 m/s at μ = 1e-4, 1e-3 at 1e-5,
        2–5e-4 at 1e-6 (similar median IPOPT iterations), hence 1e-6 rather than the probe's 1e-4.
    dt: prediction step [s]; also the collision-case horizon ``1/dt`` of ORCA. Must equal the MPC's.
    """

    radius: float = 0.3
    tau: float = 2.0
    tau_obstacle: float = 1.0
    v_max: float = 1.5
    a_max: float = 2.0
    M_a: float = 1e3
    M_v: float = 1e4
    responsibility_human: float = 0.5
    responsibility_robot: float = 0.5
    fb_mu: float = 1e-6
    dt: float = 0.1

    def __post_init__(self):
        for name in ("radius", "tau", "tau_obstacle", "v_max", "a_max", "M_a", "M_v", "fb_mu", "dt"):
            val = getattr(self, name)
            if not (np.isfinite(val) and val > 0):
                raise ValueError(f"HumanModelParams.{name} must be positive and finite, got {val!r}")
        for name in ("responsibility_human", "responsibility_robot"):
            val = getattr(self, name)
            if not (np.isfinite(val) and 0 < val <= 1):
                raise ValueError(f"HumanModelParams.{name} must lie in (0, 1], got {val!r}")

    @property
    def accel_radius(self) -> float:
        """``r_a = dt·a_max``: the radius of the velocity change allowed in one step [m/s]."""
        return self.dt * self.a_max


@dataclass(frozen=True)
class HumanState:
    """One tracked human: position and velocity [world frame], desired velocity, radius.

    ``desired_velocity`` defaults to the measured velocity (the paper's choice), ``radius`` to
    :attr:`HumanModelParams.radius`.
    """

    position: tuple[float, float] | np.ndarray
    velocity: tuple[float, float] | np.ndarray
    desired_velocity: tuple[float, float] | np.ndarray | None = None
    radius: float | None = None

    def arrays(self, params: HumanModelParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Validated ``(position, velocity, desired_velocity, radius)``; clear error on bad input."""
        out = []
        for name in ("position", "velocity", "desired_velocity"):
            raw = getattr(self, name)
            if raw is None:
                raw = self.velocity
            arr = np.asarray(raw, dtype=float).reshape(-1)
            if arr.shape != (2,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"HumanState.{name} must be a finite 2-vector, got {raw!r}")
            out.append(arr)
        radius = params.radius if self.radius is None else float(self.radius)
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"HumanState.radius must be positive, got {self.radius!r}")
        return out[0], out[1], out[2], radius


def n_rows(n_agents: int, n_obstacles: int) -> int:
    """Constraint (and multiplier) rows of one ORCA problem."""
    return N_FIXED_ROWS + n_agents + n_obstacles


def fischer_burmeister(a, b, mu):
    """Smoothed Fischer–Burmeister function; zero iff ``a > 0, b > 0, a·b = mu/2`` (mu > 0)."""
    return a + b - ca.sqrt(a * a + b * b + mu)


@functools.lru_cache(maxsize=64)
def kkt_block(n_agents: int, n_obstacles: int, params: HumanModelParams) -> ca.Function:
    """The KKT system of one ORCA problem as a CasADi SX function.

    Inputs: ``x = [z (2); ζa; ζv; λ (m)]``, ``p_self (2)``, ``v_prev (2)``, ``v_des (2)``,
    ``on_self (1)``, ``agent_p (2×A)``, ``agent_v (2×A)``, ``agent_R (1×A)`` (combined radii),
    ``agent_resp (1×A)`` (self's responsibility), ``agent_on (1×A)``, ``obst_c (2×O)``,
    ``obst_R (1×O)`` (combined radii), ``obst_on (1×O)``.
    Outputs: ``stat (4)``, ``c (m)`` (masked constraint values), ``fb (m)``, ``n (2×(A+O))``,
    ``rho (1×(A+O))`` (the half-planes, agents first).
    Called on SX arguments it inlines into the caller's graph.
    """
    A, O = n_agents, n_obstacles
    m = n_rows(A, O)
    x = ca.SX.sym("x", N_STAT + m)
    p_self, v_prev, v_des = ca.SX.sym("p_self", 2), ca.SX.sym("v_prev", 2), ca.SX.sym("v_des", 2)
    on_self = ca.SX.sym("on_self")
    agent_p, agent_v = ca.SX.sym("agent_p", 2, A), ca.SX.sym("agent_v", 2, A)
    agent_R, agent_resp, agent_on = (ca.SX.sym(nm, 1, A) for nm in ("agent_R", "agent_resp", "agent_on"))
    obst_c = ca.SX.sym("obst_c", 2, O)
    obst_R, obst_on = ca.SX.sym("obst_R", 1, O), ca.SX.sym("obst_on", 1, O)

    z, zeta_a, zeta_v, lam = x[0:2], x[2], x[3], x[N_STAT:]
    P = params
    r_a = P.accel_radius

    normals, rhos, cons, ons = [], [], [], []
    cons.append((ca.dot(z, z) - P.v_max**2) / (2 * P.v_max))
    ons.append(on_self)
    cons.append((ca.dot(z - v_prev, z - v_prev) - r_a**2 - zeta_a) / (2 * r_a))
    ons.append(on_self)
    for i in range(A):
        n_i, rho_i = orca_halfplane_sym(p_self, v_prev, agent_p[:, i], agent_v[:, i], agent_R[i],
                                        P.tau, P.dt, agent_resp[i])
        normals.append(n_i)
        rhos.append(rho_i)
        cons.append(rho_i - zeta_v - ca.dot(n_i, z))
        ons.append(on_self * agent_on[i])
    for o in range(O):
        n_o, rho_o = obstacle_halfplane_sym(p_self, v_prev, obst_c[:, o], obst_R[o], P.tau_obstacle, P.dt)
        normals.append(n_o)
        rhos.append(rho_o)
        cons.append(rho_o - ca.dot(n_o, z))
        ons.append(on_self * obst_on[o])

    on = ca.vertcat(*ons)
    c = on * ca.vertcat(*cons) - (1 - on)  # absent rows: constant -1
    lam_on = on * lam
    stat_z = 2 * (z - v_des) + lam_on[ROW_VMAX] * z / P.v_max + lam_on[ROW_ACC] * (z - v_prev) / r_a
    for r, n_r in enumerate(normals):
        stat_z -= lam_on[N_FIXED_ROWS + r] * n_r
    stat_za = 2 * P.M_a * zeta_a - lam_on[ROW_ACC] / (2 * r_a)
    stat_zv = 2 * P.M_v * zeta_v - ca.sum1(lam_on[N_FIXED_ROWS:N_FIXED_ROWS + A]) if A else 2 * P.M_v * zeta_v
    stat = ca.vertcat(stat_z, stat_za, stat_zv)
    fb = fischer_burmeister(lam, -c, P.fb_mu)
    n_all = ca.horzcat(*normals) if normals else ca.SX(2, 0)
    rho_all = ca.horzcat(*rhos) if rhos else ca.SX(1, 0)
    inputs = [x, p_self, v_prev, v_des, on_self, agent_p, agent_v, agent_R, agent_resp, agent_on,
              obst_c, obst_R, obst_on]
    names = ["x", "p_self", "v_prev", "v_des", "on_self", "agent_p", "agent_v", "agent_R", "agent_resp",
             "agent_on", "obst_c", "obst_R", "obst_on"]
    return ca.Function(f"orca_kkt_A{A}_O{O}", inputs, [stat, c, fb, n_all, rho_all], names,
                       ["stat", "c", "fb", "n", "rho"])


@functools.lru_cache(maxsize=64)
def kkt_newton(n_agents: int, n_obstacles: int, params: HumanModelParams) -> ca.Function:
    """``(x, context...) -> (F, dF/dx)`` with ``F = [stat; fb]``: the square smoothed KKT system."""
    blk = kkt_block(n_agents, n_obstacles, params)
    args = [ca.SX.sym(blk.name_in(i), blk.sparsity_in(i)) for i in range(blk.n_in())]
    stat, _c, fb, _n, _rho = blk(*args)
    F = ca.vertcat(stat, fb)
    return ca.Function(f"orca_newton_A{n_agents}_O{n_obstacles}", args, [F, ca.jacobian(F, args[0])])


def robot_discs(robot_position, robot_velocity, robot_radius) -> list[tuple]:
    """The robot's discs as ``[(position 2, velocity 2, radius)]``: ``robot_position``/``robot_velocity``
    stack R discs (2R entries, disc i at rows 2i, 2i+1; SX or DM), ``robot_radius`` is one radius or R."""
    if robot_position is None:
        return []
    radii = list(np.atleast_1d(np.asarray(robot_radius, dtype=float)))
    R = len(radii)
    if robot_position.shape[0] * robot_position.shape[1] != 2 * R:
        raise ValueError(f"robot_position has {robot_position.shape[0] * robot_position.shape[1]} entries for "
                         f"{R} robot disc(s): expected {2 * R}")
    pos, vel = ca.vec(robot_position), ca.vec(robot_velocity)
    return [(pos[2 * i:2 * i + 2], vel[2 * i:2 * i + 2], radii[i]) for i in range(R)]


def block_context(j: int, positions, velocities, v_des, active, radii, obstacles, params: HumanModelParams,
                  robot_position=None, robot_velocity=None, robot_radius=0.0, robot_on=None) -> list:
    """The non-``x`` arguments of :func:`kkt_block` for human ``j`` at one stage, in slot layout.

    ``positions``/``velocities``/``v_des`` are 2×H (SX or DM), ``active`` and ``radii`` H-vectors,
    ``obstacles`` 3×O (cx, cy, r; r = 0 absent). Agent slots: every other human in index order,
    then the robot's discs if ``robot_position`` is given (see :func:`robot_discs`: the base disc, then the
    arm's, :mod:`sm2ith.footprint`); ``robot_on`` (R, optional, default all 1) switches each disc's row for this
    human on or off (off rows are masked exactly, as absent humans are). Works on SX (NLP) and DM (numerics) alike.
    """
    H = positions.shape[1]
    others = [l for l in range(H) if l != j]
    cols_p = [positions[:, l] for l in others]
    cols_v = [velocities[:, l] for l in others]
    comb_r = [radii[j] + radii[l] for l in others]
    resp = [params.responsibility_human] * len(others)
    on = [active[l] for l in others]
    for i, (p_r, v_r, r_r) in enumerate(robot_discs(robot_position, robot_velocity, robot_radius)):
        cols_p.append(p_r)
        cols_v.append(v_r)
        comb_r.append(radii[j] + r_r)
        resp.append(params.responsibility_robot)
        on.append(1 if robot_on is None else robot_on[i])
    O = obstacles.shape[1]
    row = lambda xs: ca.horzcat(*xs) if xs else ca.DM(1, 0)  # noqa: E731
    col2 = lambda xs: ca.horzcat(*xs) if xs else ca.DM(2, 0)  # noqa: E731
    obst_r = [obstacles[2, o] for o in range(O)]
    return [
        positions[:, j], velocities[:, j], v_des[:, j], active[j],
        col2(cols_p), col2(cols_v), row(comb_r), row(resp), row(on),
        obstacles[0:2, :] if O else ca.DM(2, 0),
        row([radii[j] + r for r in obst_r]),
        row([ca.if_else(r > 0, 1, 0) for r in obst_r]),
    ]
