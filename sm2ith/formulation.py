"""One STMPC level of SM2ITH (paper eq. (5)) — or the single weighted-sum NLP — built with NlpBuilder.

Decision variables: robot states x_1..x_N (x_0 is the parameter ``x0``: (5d)), inputs u_0..u_{N-1},
the human block's variables (ORCA-KKT for ``sm2ith``/``weighted``; none for ``cvmm``/``react``), and
a nonnegative slack per (human/obstacle, stage) on the DT-CBF constraints (penalized l1 + l2).

Constraints, in this order (so that the multipliers of one level warm-start the next):
dynamics (5b), self-collision (5e), the human block (5g)-(5k), DT-CBF (5f) ``cbf``, the
constant-velocity guard ``cbf_reaction`` (interactive methods: the DT-CBF also against humans who
have not reacted yet, for the robot's stopping time), and last the lexicographic constraints (2c)
of the higher-priority tasks. State/input limits (5c) are variable bounds.

With ``config.human_kkt_stages = K < N`` the ORCA-KKT block covers stages 0..K-1 only; the humans then
carry on at their last ORCA velocity (constant-velocity continuation), positions being expressions, not
variables, after stage K.

The humans see the whole robot (:func:`orca_footprint`, :mod:`sm2ith.footprint`): its base disc and a disc per
arm sphere of the DT-CBF that can leave it (``config.orca_arm_discs``: K merged discs, or 0: the base disc alone,
SICNav's robot), placed where the measured configuration puts them and moving with the planned base; each human
avoids the disc nearest to it (the ``hum_robot_on`` mask). The DT-CBF takes every robot sphere against every human cylinder (radius +
``human_margin``, optional height) and every static obstacle; ``h`` uses a smooth lower bound of the
distance.

Parameters: ``x0``, the human block's (including ``obst``, 3 x O: cx, cy, r, and the human radii),
``cbf_active`` (one flag per human then obstacle; 0 switches its CBF rows off), per task i ``ref{i}``
and ``w{i}``, and per higher-priority task ``lexb{i}`` (s_i x N: |e*_ikp| + tol_i).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import casadi as ca
import numpy as np

from sm2ith.config import ControllerConfig
from sm2ith.footprint import RobotFootprint, base_disc, robot_footprint_discs
from sm2ith.nlp import Nlp, NlpBuilder
from sm2ith.safety import barrier_function
from sm2ith.tasks import Task, effort_cost, task_cost

HUMAN_PREFIX = "hum"
OBSTACLES_PARAM = "obst"
"""Name of the 3 x O obstacle parameter (declared by the human block, or here without humans)."""


@dataclass(frozen=True)
class StageFunctions:
    """Explicit stage maps of a level: the robot rollout and the base motion the humans see."""

    rollout: ca.Function
    """(x0, u nu x N) -> X nx x (N+1): the dynamics (5b) rolled out (column 0 = x0)."""
    base_motion: ca.Function
    """X -> (xy 2R x (N+1), vel 2R x N): the centres and planar velocities of the robot's R footprint discs
    (:mod:`sm2ith.footprint`) per stage, as the humans' ORCA model sees them."""


@dataclass
class LevelFormulation:
    """A built level: the NLP plus numeric evaluators of its plan and task errors."""

    nlp: Nlp
    level: int | None
    """Priority level (0 = highest) or None for the weighted-sum NLP."""
    tasks: tuple[Task, ...]
    """All tasks of the hierarchy (only their structure matters here)."""
    humans: Any
    """The human block (InteractiveHumans / FixedHumans) or None without humans."""
    plan_fn: ca.Function
    """(w, p) -> (x 2D nx x (N+1), u nu x N, human xy 2H x (N+1), human vel 2H x N, h npairs x (N+1), slack)."""
    errors_fn: ca.Function
    """(w, p) -> one s_i x (N+1) error matrix per task."""
    n_shared_constraints: int
    """Constraints before the lexicographic block (identical across levels)."""
    n_humans: int
    n_obstacles: int
    n_spheres: int
    cost_residuals: ca.Function | None = None
    """(w, p) -> r with ``f = 1/2 ||r||^2 + (a term linear in w)``: the least-squares form of the cost, for
    Gauss-Newton backends (the linear remainder is the slacks' l1 penalty)."""
    stages: StageFunctions | None = None
    """The explicit stage maps (rollout, base motion), for backends that restore the equalities stage-wise."""

    @property
    def cost_tasks(self) -> tuple[int, ...]:
        return tuple(range(len(self.tasks))) if self.level is None else (self.level,)


def robot_footprint(robot) -> tuple[np.ndarray, float]:
    """Disc (centre in the base frame, radius) holding every base sphere (:func:`sm2ith.footprint.base_disc`)."""
    return base_disc(robot)


def orca_footprint(robot, config: ControllerConfig) -> RobotFootprint:
    """The robot as the humans' ORCA model sees it: the base disc and the arm discs (``config.orca_arm_discs``)
    for the interactive methods; the base disc alone for the fixed predictions (no ORCA model to see the arm:
    building the unused discs made a react controller's solvers 1.4x slower to build)."""
    interactive = config.method in ("sm2ith", "weighted")
    return robot_footprint_discs(robot, config.orca_arm_discs if interactive else 0)


def exact_first_reaction(robot, config: ControllerConfig, q, nu, humans, obstacles=()) -> np.ndarray:
    """H×2: each human's first-stage velocity as the exact ORCA QP gives it (Clarabel, no smoothing) against the
    others' current states and the robot's footprint discs at ``(q, ν)``, each human avoiding the disc nearest
    to it, as the ORCA-KKT block models them (humans in the given order)."""
    from sm2ith.humans import orca_rollout

    discs = orca_footprint(robot, config)
    pos, vel = discs.at(robot, np.asarray(q, dtype=float), np.asarray(nu, dtype=float))
    points = np.array([np.asarray(h.position, dtype=float) for h in humans]).reshape(-1, 2)
    on = np.zeros((discs.n_discs, len(points)))
    on[discs.nearest(pos, points), np.arange(len(points))] = 1.0
    roll = orca_rollout(list(humans), list(obstacles), default_human_params(config), 1, pos.reshape(-1, 1),
                        vel.reshape(-1, 1), discs.radii, on)
    return roll.velocities[:, :, 0]


def reaction_steps(robot, configured: int | None, N: int, dt: float) -> int:
    """Stages of the constant-velocity guard: as configured, or the base's stopping time / dt + 1 (<= N)."""
    if configured is not None:
        return min(int(configured), N)
    translational = [0, 1] if robot.base_kind == "holonomic" else [0]
    stop = max(float(robot.v_max[i]) / max(float(robot.u_max[i]), 1e-9) for i in translational)
    return int(min(N, np.ceil(stop / dt - 1e-9) + 1))


def default_human_params(config: ControllerConfig):
    """The configured human-model parameters, or the defaults with the configured cylinder radius and dt."""
    from sm2ith.humans import HumanModelParams

    if config.human_model is not None:
        return config.human_model
    import dataclasses

    params = HumanModelParams()
    changes = {}
    names = {f.name for f in dataclasses.fields(params)} if dataclasses.is_dataclass(params) else set()
    if "radius" in names:
        changes["radius"] = config.safety.human_radius
    if "dt" in names:
        changes["dt"] = config.dt
    return dataclasses.replace(params, **changes) if changes else params


def _stack_rows(rows: Sequence[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    return np.broadcast_to(np.concatenate(rows).reshape(-1, 1), shape)


def build_level(robot, config: ControllerConfig, tasks: Sequence[Task], level: int | None) -> LevelFormulation:
    """Build level ``level`` (None: the weighted NLP over all tasks) of the hierarchy ``tasks``."""
    tasks = tuple(tasks)
    if not tasks:
        raise ValueError("build_level: at least one task is needed")
    if level is not None and not 0 <= level < len(tasks):
        raise ValueError(f"build_level: level {level} outside 0..{len(tasks) - 1}")
    N, dt, safety = config.N, config.dt, config.safety
    nq, nx = robot.nq, robot.nx
    b = NlpBuilder()
    residuals: list[ca.SX] = []  # the cost as 1/2 ||r||^2 (+ linear terms), for Gauss-Newton backends

    # --- robot trajectory: (5b)-(5d) ---------------------------------------------------------
    x0 = b.parameter("x0", nx)
    x_lb = np.concatenate([robot.q_min, robot.v_min])
    x_ub = np.concatenate([robot.q_max, robot.v_max])
    finite = np.isfinite(x_lb) & np.isfinite(x_ub)
    x_init = np.zeros(nx)
    x_init[finite] = 0.5 * (x_lb[finite] + x_ub[finite])
    xs = b.variable("x", (nx, N), lb=x_lb.reshape(-1, 1), ub=x_ub.reshape(-1, 1), init=x_init.reshape(-1, 1))
    us = b.variable("u", (robot.nu, N), lb=np.reshape(robot.u_min, (-1, 1)), ub=np.reshape(robot.u_max, (-1, 1)))
    X = ca.horzcat(x0, xs)
    Q, V = X[:nq, :], X[nq:, :]
    step = robot.dynamics(dt)
    b.equal("dynamics", xs - step.map(N)(X[:, :-1], us))

    # --- self-collision (5e) ------------------------------------------------------------------
    n_sc = int(robot.self_collision.size1_out(0))
    if n_sc > 0:
        b.constrain("self_collision", robot.self_collision.map(N)(Q[:, 1:]), lb=safety.self_collision_margin)

    # --- humans: ORCA-KKT block (sm2ith, weighted) or fixed predictions (cvmm, react) ---------
    H, O = config.max_humans, config.max_obstacles
    footprint = orca_footprint(robot, config)
    motion = [footprint.motion(robot, Q[:, k], V[:, k], Q[:, 0]) for k in range(N + 1)]
    base_xy = ca.horzcat(*[m[0] for m in motion])
    base_vel = ca.horzcat(*[m[1] for m in motion[:N]])
    humans = None
    human_pos: list[ca.SX] = []
    human_vel: list[ca.SX] = []
    if H > 0:
        from sm2ith import humans as hm

        params = default_human_params(config)
        if config.method in ("sm2ith", "weighted"):
            K = config.kkt_stages()
            humans = hm.InteractiveHumans(b, K, H, O, footprint.radii, params, base_xy[:, :K + 1], base_vel[:, :K],
                                          prefix=HUMAN_PREFIX, obstacles_name=OBSTACLES_PARAM)
        else:
            humans = hm.FixedHumans(b, N, H, O, footprint.radii, params, prefix=HUMAN_PREFIX,
                                    obstacles_name=OBSTACLES_PARAM)
        human_pos = [ca.SX(p) for p in humans.positions]
        velocities = getattr(humans, "velocities", None)
        human_vel = ([ca.SX(v) for v in velocities] if velocities is not None
                     else [(p[:, 1:] - p[:, :-1]) / dt for p in human_pos])
        human_pos, human_vel = _constant_velocity_continuation(human_pos, human_vel, N, dt)

    # --- DT-CBF (5f): every robot sphere against every human cylinder and static obstacle ------
    if humans is not None:
        obst, hum_r = humans.obstacles, humans.radii
    else:
        obst, hum_r = b.parameter(OBSTACLES_PARAM, (3, O)), ca.SX(0, 1)
    n_ent = H + O
    ns = len(np.asarray(robot.sphere_radii))
    if n_ent > 0:
        active = b.parameter("cbf_active", n_ent)
        hfun = barrier_function(robot, H, O, safety.human_margin, safety.obstacle_margin, safety.distance_epsilon,
                                safety.human_height)
        hvals = ca.horzcat(*[
            hfun(Q[:, k], ca.horzcat(*[p[:, k] for p in human_pos]) if H else ca.SX(2, 0), hum_r, obst)
            for k in range(N + 1)
        ])
        pair_active = ca.vertcat(*[ca.repmat(active[e], ns, 1) for e in range(n_ent)])
        decrease = hvals[:, 1:] - (1.0 - safety.gamma) * hvals[:, :-1]
        cbf = decrease * ca.repmat(pair_active, 1, N)
        slack = None
        if safety.slack:
            slack = b.variable("cbf_slack", (n_ent, N), lb=0.0, ub=np.inf, init=0.0)
            cbf = cbf + ca.vertcat(*[ca.repmat(slack[e, :], ns, 1) for e in range(n_ent)])
            b.add_cost(safety.slack_penalty_l1 * ca.sum1(ca.sum2(slack))
                       + 0.5 * safety.slack_penalty_l2 * ca.sumsqr(slack))
            residuals.append(np.sqrt(safety.slack_penalty_l2) * ca.vec(slack))
        b.constrain("cbf", cbf, lb=0.0)
        K = reaction_steps(robot, safety.reaction_steps, N, dt)
        if K and H and hasattr(humans, "v0"):
            # humans carrying on at their measured velocity for K stages (no reaction yet)
            hcv = ca.horzcat(*[hfun(Q[:, k], humans.p0 + (k * dt) * humans.v0, hum_r, obst)[: H * ns]
                               for k in range(K + 1)])
            guard = (hcv[:, 1:] - (1.0 - safety.gamma) * hcv[:, :-1]) * ca.repmat(pair_active[: H * ns], 1, K)
            if slack is not None:
                guard = guard + ca.vertcat(*[ca.repmat(slack[e, :K], ns, 1) for e in range(H)])
            b.constrain("cbf_reaction", guard, lb=0.0)
    else:
        hvals = ca.SX(0, N + 1)
        slack = None

    # --- task costs, effort, and lexicographic constraints (2c) -------------------------------
    errors = []
    for i, task in enumerate(tasks):
        ref = b.parameter(f"ref{i}", (task.ref_dim(robot), N + 1))
        weights = b.parameter(f"w{i}", (task.dim(robot), 2))
        E = task.error_function(robot).map(N + 1)(Q, V, ref)
        errors.append(E)
        if level is None:
            b.add_cost(config.level_weight(i) * task_cost(E, weights))
            residuals.append(np.sqrt(config.level_weight(i)) * _task_residuals(E, weights))
        elif i == level:
            b.add_cost(task_cost(E, weights))
            residuals.append(_task_residuals(E, weights))
    b.add_cost(effort_cost(V[:, 1:], us, config.effort.w_nu, config.effort.w_u))
    residuals += [np.sqrt(config.effort.w_nu) * ca.vec(V[:, 1:]), np.sqrt(config.effort.w_u) * ca.vec(us)]
    n_shared = sum(blk.size for blk in b.constraints.values())  # the same in every level
    if level is not None:
        for i in range(level):
            s = tasks[i].dim(robot)
            bound = b.parameter(f"lexb{i}", (s, N))
            E = errors[i][:, 1:]
            b.constrain(f"lex{i}", ca.vertcat(E - bound, E + bound),
                        lb=_stack_rows([np.full(s, -np.inf), np.zeros(s)], (2 * s, N)),
                        ub=_stack_rows([np.zeros(s), np.full(s, np.inf)], (2 * s, N)))

    nlp = b.build()
    hum_xy = ca.vertcat(*human_pos) if human_pos else ca.SX(0, N + 1)
    hum_v = ca.vertcat(*human_vel) if human_vel else ca.SX(0, N)
    slack_out = slack if slack is not None else ca.SX(max(n_ent, 0), N)
    plan_fn = ca.Function("plan", [nlp.w, nlp.p], [X, us, hum_xy, hum_v, hvals, slack_out],
                          ["w", "p"], ["x", "u", "human_xy", "human_vel", "h", "slack"])
    errors_fn = ca.Function("errors", [nlp.w, nlp.p], errors)
    residual_fn = ca.Function("cost_residuals", [nlp.w, nlp.p], [ca.vertcat(*residuals)], ["w", "p"], ["r"])
    return LevelFormulation(nlp=nlp, level=level, tasks=tasks, humans=humans, plan_fn=plan_fn,
                            errors_fn=errors_fn, n_shared_constraints=n_shared, n_humans=H, n_obstacles=O,
                            n_spheres=ns, cost_residuals=residual_fn, stages=_stage_functions(robot, N, dt, footprint))


def _constant_velocity_continuation(positions: list, velocities: list, N: int, dt: float) -> tuple[list, list]:
    """Extend predictions of K < N stages to the horizon: each human keeps its last velocity."""
    out_p, out_v = [], []
    for pos, vel in zip(positions, velocities):
        K = vel.shape[1]
        if K < N:
            last = vel[:, K - 1]
            pos = ca.horzcat(pos, *[pos[:, K] + (i * dt) * last for i in range(1, N - K + 1)])
            vel = ca.horzcat(vel, ca.repmat(last, 1, N - K))
        out_p.append(pos)
        out_v.append(vel)
    return out_p, out_v


def _stage_functions(robot, N: int, dt: float, footprint: RobotFootprint) -> StageFunctions:
    """The explicit parts of the equalities, for backends that restore them stage by stage."""
    x0, us = ca.SX.sym("x0", robot.nx), ca.SX.sym("u", robot.nu, N)
    rollout = robot.dynamics(dt).mapaccum(N)(x0, us)
    X = ca.SX.sym("X", robot.nx, N + 1)
    motion = [footprint.motion(robot, X[: robot.nq, k], X[robot.nq:, k], X[: robot.nq, 0]) for k in range(N + 1)]
    return StageFunctions(
        rollout=ca.Function("rollout", [x0, us], [ca.horzcat(x0, rollout)], ["x0", "u"], ["X"]),
        base_motion=ca.Function("base_motion", [X], [ca.horzcat(*[m[0] for m in motion]),
                                                     ca.horzcat(*[m[1] for m in motion[:N]])],
                                ["X"], ["xy", "vel"]))


def _task_residuals(errors: ca.SX, weights: ca.SX) -> ca.SX:
    """r with 1/2 ||r||^2 = task_cost(errors, weights): sqrt(W) e_k for k < N, sqrt(2 W_N) e_N."""
    stage = errors[:, :-1] * ca.repmat(ca.sqrt(weights[:, 0]), 1, errors.shape[1] - 1)
    return ca.vertcat(ca.vec(stage), errors[:, -1] * ca.sqrt(2 * weights[:, 1]))
