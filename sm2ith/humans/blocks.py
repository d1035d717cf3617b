"""Human-prediction blocks that add themselves to an :class:`~sm2ith.nlp.NlpBuilder`.

* :class:`InteractiveHumans` (method ``"sm2ith"``): every human's velocity at every stage is a
  decision variable constrained to solve that stage's ORCA problem (paper eq. 4) through its KKT
  conditions (5h–5k), against the other humans' predicted states and the robot base's *planned*
  (symbolic) position and velocity — the bilevel coupling of SM2ITH.
* :class:`FixedHumans` (methods ``"cvmm"`` and ``"react"``): predictions fixed before the solve
  (constant velocity, or positions held), passed in as parameters; no decision variables.

Both expose the same read side for the rest of the formulation (CBFs, costs, plan output):
``positions`` (list over human slots of SX 2×(N+1), stage 0 = the measured position),
``velocities`` (list of SX 2×N), ``active`` (SX H×1, 1 = present; CBF rows of absent humans must be
multiplied by it), ``radii`` (SX H×1), ``obstacles`` (SX 3×O: cx, cy, r; r = 0 absent),
``names`` (role → NLP parameter/variable name), ``parameter_values(...)`` and ``warm_start(...)``.

Absent human slots are parked 1 km away at rest (:data:`~sm2ith.humans.reference.PARK_HUMANS`)
and masked out of every ORCA constraint exactly (see :mod:`sm2ith.humans.model`), so they have no
effect on the present humans; their parked positions are only a second line of defence for a
consumer that forgets to mask with ``active``.
"""

from __future__ import annotations

from typing import Sequence

import casadi as ca
import numpy as np

from sm2ith.humans.model import N_STAT, HumanModelParams, HumanState, block_context, kkt_block, n_rows
from sm2ith.humans.reference import Scene, make_scene, rollout_scene
from sm2ith.nlp import NlpBuilder


def _check_sizes(N, max_humans, max_obstacles, robot_radius, params) -> None:
    if not isinstance(N, (int, np.integer)) or N < 1:
        raise ValueError(f"N must be a positive integer, got {N!r}")
    if not isinstance(max_humans, (int, np.integer)) or max_humans < 0:
        raise ValueError(f"max_humans must be a non-negative integer, got {max_humans!r}")
    if not isinstance(max_obstacles, (int, np.integer)) or max_obstacles < 0:
        raise ValueError(f"max_obstacles must be a non-negative integer, got {max_obstacles!r}")
    radii = np.atleast_1d(np.asarray(robot_radius, dtype=float))
    if radii.ndim != 1 or radii.size < 1 or not np.all(np.isfinite(radii) & (radii >= 0)):
        raise ValueError(f"robot_radius must be a non-negative number or one per robot disc, got {robot_radius!r}")
    if not isinstance(params, HumanModelParams):
        raise ValueError(f"params must be a HumanModelParams, got {type(params).__name__}")


class _HumanBlock:
    """Parameters shared by both blocks: activity flags, radii and obstacles."""

    def __init__(self, builder: NlpBuilder, N: int, max_humans: int, max_obstacles: int, robot_radius: float,
                 params: HumanModelParams, prefix: str, obstacles_name: str):
        _check_sizes(N, max_humans, max_obstacles, robot_radius, params)
        self.N, self.n_humans, self.n_obstacles = int(N), int(max_humans), int(max_obstacles)
        self.robot_radii = tuple(float(r) for r in np.atleast_1d(np.asarray(robot_radius, dtype=float)))
        """Radii of the robot's discs as the humans see them (:mod:`sm2ith.footprint`: base first)."""
        self.robot_radius = self.robot_radii[0]
        """The base disc's radius."""
        self.params, self.prefix = params, prefix
        self.names = {"active": f"{prefix}_active", "radii": f"{prefix}_r", "obstacles": obstacles_name}
        self.active = builder.parameter(self.names["active"], self.n_humans)
        self.radii = builder.parameter(self.names["radii"], self.n_humans)
        self.obstacles = builder.parameter(obstacles_name, (3, self.n_obstacles))

    def _scene(self, humans: Sequence[HumanState], obstacles) -> Scene:
        return make_scene(list(humans), obstacles, self.params, self.n_humans, self.n_obstacles)

    def _common_values(self, scene: Scene) -> dict[str, np.ndarray]:
        return {self.names["active"]: scene.active, self.names["radii"]: scene.radii,
                self.names["obstacles"]: scene.obstacles}


class InteractiveHumans(_HumanBlock):
    """ORCA-KKT human prediction (method ``"sm2ith"``).

    NLP names (``prefix`` = ``"hum"`` by default):

    * parameters ``hum_p0``, ``hum_v0``, ``hum_vdes`` (2×H: measured positions, velocities, desired
      velocities), ``hum_active`` (H), ``hum_r`` (H radii), ``obst`` (3×O, name ``obstacles_name``);
    * variables ``hum_z`` (2×(H·N), human velocities; column ``j·N + k`` is human j at stage k),
      ``hum_zeta`` (2×(H·N): rows ζa, ζv), ``hum_lam`` (m×(H·N), m = 2 + H - 1 + R + O: rows vmax, acc,
      the H-1 other humans in index order, the robot's R discs, the O obstacles);
    * constraints ``hum_kkt_stat`` (4×(H·N)) and ``hum_kkt_fb`` (m×(H·N)), equalities to 0.

    Every root of ``hum_kkt_fb`` has ``λ > 0`` and ``c < 0`` and then ``ζ > 0`` by stationarity, so
    (4f), (5j) and (5k) hold without being stated. Stating them anyway (``multiplier_bounds``: bounds
    ``λ, ζ >= 0``; ``explicit_primal_feasibility``: rows ``hum_kkt_primal`` = c <= 0) is offered but
    measured harmful with IPOPT: re-solves from a nearby warm start failed 2–4× more often.

    ``robot_positions`` (SX (2R)×(N+1)) and ``robot_velocities`` (SX (2R)×N) are the planned planar
    positions and velocities of the robot's R discs (``robot_radius``: R radii; :mod:`sm2ith.footprint`:
    the base disc, then the arm's), disc i in rows 2i, 2i+1; the humans' problem at stage k sees column k
    of each (the velocity each disc has at stage k), one agent row per disc. The humans' own velocity at stage k is their action of
    stage k-1 (stage 0: ``hum_v0``); positions follow ``p_{k+1} = p_k + dt·z_k`` (5g). With
    ``position_variables`` (default) the positions of stages 1..N are variables ``hum_p`` (2×(H·N),
    column ``j·N + k - 1``) tied by the equalities ``hum_dyn``; otherwise they are expressions of
    ``hum_z``. Measured on re-solves from a nearby warm start (3 humans, 2 obstacles, N = 10, IPOPT):
    equally robust, about twice as fast (sparser Jacobian).

    Solving: the human block is a square system (as many equalities as variables), piecewise smooth
    because the ORCA branch changes with the states. IPOPT re-solves it robustly from a nearby warm
    start with ``accept_every_trial_step = yes`` (plain Newton steps; with the default filter line
    search 2–5 % of hard re-solves stalled at a branch switch). Use :meth:`warm_start` (a roll-out
    against the current robot plan) whenever the robot plan changed a lot.
    """

    method = "sm2ith"

    def __init__(self, builder: NlpBuilder, N: int, max_humans: int, max_obstacles: int, robot_radius: float,
                 params: HumanModelParams, robot_positions: ca.SX, robot_velocities: ca.SX, prefix: str = "hum",
                 obstacles_name: str = "obst", explicit_primal_feasibility: bool = False,
                 multiplier_bounds: bool = False, position_variables: bool = True):
        super().__init__(builder, N, max_humans, max_obstacles, robot_radius, params, prefix, obstacles_name)
        N, H, O, P = self.N, self.n_humans, self.n_obstacles, params
        R = len(self.robot_radii)
        if robot_positions.shape != (2 * R, N + 1):
            raise ValueError(f"robot_positions must be {2 * R}×(N+1) = {2 * R}×{N + 1}, got {robot_positions.shape}")
        if robot_velocities.shape != (2 * R, N):
            raise ValueError(f"robot_velocities must be {2 * R}×N = {2 * R}×{N}, got {robot_velocities.shape}")
        self.n_agents = H - 1 + R
        """Agent rows of each human's ORCA problem: the other humans, then the robot's discs."""
        self.names["robot_on"] = f"{prefix}_robot_on"
        self.robot_on = builder.parameter(self.names["robot_on"], (R, H))
        """R×H flags: which robot discs each human's problem avoids (default all; see :func:`nearest_disc_mask`)."""
        self.n_rows = n_rows(self.n_agents, O)
        nm = self.names
        nm.update(p0=f"{prefix}_p0", v0=f"{prefix}_v0", v_des=f"{prefix}_vdes", z=f"{prefix}_z",
                  zeta=f"{prefix}_zeta", lam=f"{prefix}_lam", stat=f"{prefix}_kkt_stat", fb=f"{prefix}_kkt_fb",
                  primal=f"{prefix}_kkt_primal")
        self.p0 = builder.parameter(nm["p0"], (2, H))
        self.v0 = builder.parameter(nm["v0"], (2, H))
        self.v_des = builder.parameter(nm["v_des"], (2, H))
        self.z = builder.variable(nm["z"], (2, H * N))
        lb = 0.0 if multiplier_bounds else -np.inf
        self.zeta = builder.variable(nm["zeta"], (2, H * N), lb=lb)
        self.lam = builder.variable(nm["lam"], (self.n_rows, H * N), lb=lb)

        self.velocities = [self.z[:, j * N:(j + 1) * N] for j in range(H)]
        self.positions = []
        if position_variables:
            nm["p"], nm["dyn"] = f"{prefix}_p", f"{prefix}_dyn"
            self.p = builder.variable(nm["p"], (2, H * N))
            dyn = []
            for j in range(H):
                p_next = self.p[:, j * N:(j + 1) * N]
                self.positions.append(ca.horzcat(self.p0[:, j], p_next))
                dyn.append(p_next - self.positions[j][:, :-1] - P.dt * self.velocities[j])
            if H:
                builder.equal(nm["dyn"], ca.horzcat(*dyn))
        else:
            for j in range(H):
                cols = [self.p0[:, j]]
                for k in range(N):
                    cols.append(cols[-1] + P.dt * self.velocities[j][:, k])
                self.positions.append(ca.horzcat(*cols))

        blk = kkt_block(self.n_agents, O, P)
        stats, cons, fbs = [None] * (H * N), [None] * (H * N), [None] * (H * N)
        for k in range(N):
            Pk = ca.horzcat(*[self.positions[j][:, k] for j in range(H)]) if H else ca.SX(2, 0)
            Vk = self.v0 if k == 0 else ca.horzcat(*[self.velocities[j][:, k - 1] for j in range(H)])
            for j in range(H):
                col = j * N + k
                x = ca.vertcat(self.z[:, col], self.zeta[:, col], self.lam[:, col])
                ctx = block_context(j, Pk, Vk, self.v_des, self.active, self.radii, self.obstacles, P,
                                    robot_positions[:, k], robot_velocities[:, k], self.robot_radii,
                                    self.robot_on[:, j])
                stats[col], cons[col], fbs[col], _n, _rho = blk(x, *ctx)
        if H:
            builder.equal(nm["stat"], ca.horzcat(*stats))
            builder.equal(nm["fb"], ca.horzcat(*fbs))
            if explicit_primal_feasibility:
                builder.constrain(nm["primal"], ca.horzcat(*cons), ub=0.0)

    def parameter_values(self, humans: Sequence[HumanState], obstacles=()) -> dict[str, np.ndarray]:
        """NLP parameter values for ``humans`` (at most ``max_humans``) and ``obstacles``
        (rows ``(cx, cy, r)``, r > 0, at most ``max_obstacles``), padded with absent slots."""
        scene = self._scene(humans, obstacles)
        vals = self._common_values(scene)
        vals.update({self.names["p0"]: scene.p0, self.names["v0"]: scene.v0, self.names["v_des"]: scene.v_des,
                     self.names["robot_on"]: np.ones((len(self.robot_radii), self.n_humans))})
        return vals

    def scene_from_values(self, param_values: dict[str, np.ndarray]) -> Scene:
        """The padded numeric scene encoded in a parameter dict (inverse of :meth:`parameter_values`)."""
        nm, H, O = self.names, self.n_humans, self.n_obstacles
        get = lambda key, shape: np.asarray(param_values[nm[key]], dtype=float).reshape(shape)  # noqa: E731
        robot_on = param_values.get(nm["robot_on"])
        return Scene(get("p0", (2, H)), get("v0", (2, H)), get("v_des", (2, H)), get("active", H),
                     get("radii", H), get("obstacles", (3, O)),
                     None if robot_on is None else np.asarray(robot_on, dtype=float).reshape(len(self.robot_radii), H))

    def warm_start(self, param_values: dict[str, np.ndarray], robot_positions_num, robot_velocities_num
                   ) -> dict[str, np.ndarray]:
        """A feasible initial point: ORCA rolled out numerically against the given robot trajectory.

        Each problem is solved exactly (Clarabel), then refined by Newton onto the smoothed KKT
        root the NLP embeds, so ``hum_kkt_stat``/``hum_kkt_fb`` hold to round-off at this point.
        Returns ``{hum_z, hum_zeta, hum_lam}`` values shaped like the variables.
        """
        N, H = self.N, self.n_humans
        robot_p = np.asarray(robot_positions_num, dtype=float)
        robot_v = np.asarray(robot_velocities_num, dtype=float)
        roll = rollout_scene(self.scene_from_values(param_values), self.params, N, robot_p, robot_v,
                             self.robot_radii, smoothing=True)
        X = np.zeros((N_STAT + self.n_rows, H * N))
        for k in range(N):
            for j in range(H):
                X[:, j * N + k] = roll.blocks[k][j]
        nm = self.names
        out = {nm["z"]: X[0:2], nm["zeta"]: X[2:4], nm["lam"]: X[N_STAT:]}
        if "p" in nm:
            later = [roll.positions[j][:, 1:] for j in range(H)]
            out[nm["p"]] = np.concatenate(later, axis=1) if H else np.zeros((2, 0))
        return out


class FixedHumans(_HumanBlock):
    """Human predictions fixed before the solve (methods ``"cvmm"`` and ``"react"``).

    NLP parameters: ``hum_traj`` (2×(H·(N+1)); column ``j·(N+1) + k`` is human j's position at
    stage k), ``hum_active`` (H), ``hum_r`` (H), ``obst`` (3×O). No decision variables.
    ``velocities`` are the finite differences of the trajectory.
    """

    MODES = ("cvmm", "react")

    def __init__(self, builder: NlpBuilder, N: int, max_humans: int, max_obstacles: int, robot_radius: float,
                 params: HumanModelParams, prefix: str = "hum", obstacles_name: str = "obst"):
        super().__init__(builder, N, max_humans, max_obstacles, robot_radius, params, prefix, obstacles_name)
        N, H = self.N, self.n_humans
        self.names["traj"] = f"{prefix}_traj"
        self.traj = builder.parameter(self.names["traj"], (2, H * (N + 1)))
        self.positions = [self.traj[:, j * (N + 1):(j + 1) * (N + 1)] for j in range(H)]
        self.velocities = [(p[:, 1:] - p[:, :-1]) / params.dt for p in self.positions]

    def trajectories(self, humans: Sequence[HumanState], mode: str = "cvmm") -> np.ndarray:
        """Predicted positions H×2×(N+1): constant velocity (``cvmm``) or held (``react``)."""
        if mode not in self.MODES:
            raise ValueError(f"mode must be one of {self.MODES}, got {mode!r}")
        scene = self._scene(humans, ())
        steps = np.arange(self.N + 1) * self.params.dt
        vel = scene.v0 if mode == "cvmm" else np.zeros_like(scene.v0)
        return scene.p0.T[:, :, None] + vel.T[:, :, None] * steps[None, None, :]

    def parameter_values(self, humans: Sequence[HumanState], obstacles=(), mode: str = "cvmm"
                         ) -> dict[str, np.ndarray]:
        """NLP parameter values; see :meth:`trajectories` for ``mode``."""
        traj = self.trajectories(humans, mode)
        vals = self._common_values(self._scene(humans, obstacles))
        vals[self.names["traj"]] = np.concatenate(list(traj), axis=1) if self.n_humans else np.zeros((2, 0))
        return vals

    def warm_start(self, *_args, **_kwargs) -> dict[str, np.ndarray]:
        """No decision variables: nothing to warm-start."""
        return {}


HUMAN_MODELS = {"sm2ith": InteractiveHumans, "cvmm": FixedHumans, "react": FixedHumans}
