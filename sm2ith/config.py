"""Typed configuration of the SM2ITH controller core (plain frozen dataclasses, sensible defaults).

Everything that changes the *structure* of the optimization problems (robot, method, horizon,
maximum numbers of humans/obstacles, safety geometry, backend) lives here and is fixed for the
lifetime of a :class:`~sm2ith.controller.Controller`; targets, weights and measurements are
parameters of the built solvers and change every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

Method = Literal["sm2ith", "cvmm", "react", "weighted"]
METHODS: tuple[str, ...] = ("sm2ith", "cvmm", "react", "weighted")


@dataclass(frozen=True)
class SafetyConfig:
    """Geometry and softening of the collision constraints (self-collision, DT-CBF (5f))."""

    gamma: float = 0.2
    """DT-CBF decay rate: h(x_{k+1}) >= (1 - gamma) h(x_k); 0 < gamma <= 1 (1: plain distance constraint)."""
    human_radius: float = 0.3
    """Radius of the cylinder that stands for a human, m."""
    human_margin: float = 0.1
    """Clearance kept beyond each human's cylinder by the DT-CBF, m: what the method needs to absorb the error
    of the measured position it plans from — the tracker's 99 % position bound, k σ = 3.03 x 0.03 m = 0.09 m
    (its gate and measurement noise), rounded up. (The driver's separation monitor keeps its own distances; the
    plan is not inflated to them, so that the plan is the paper's and the monitor's share of the run shows.)"""
    human_height: float | None = None
    """Height of the human cylinder, m (None: infinitely tall, only the planar distance counts)."""
    reaction_steps: int | None = 0
    """The constant-velocity guard (not in the paper; a named option, off by default: ``--cv-guard``). Interactive
    methods only: for the first ``reaction_steps`` stages the plan must also satisfy the DT-CBF against every
    human carrying on at its measured velocity (as if the human did not react), so executed steps stay safe
    even when a human does not yield as the interactive (ORCA) model predicts. It makes SM2ITH's feasible set a
    subset of CVMM's over those stages. 0 (default): off, the paper's formulation; None: the robot's stopping
    time in stages plus one (base speed limit / base acceleration limit: 6 of 10 stages on the Ridgeback, 10
    on the Stretch 3); >= N: the whole horizon (then never bolder than CVMM)."""
    obstacle_margin: float = 0.0
    """Extra clearance added to static obstacles' radii, m."""
    self_collision_margin: float = 0.0
    """d_sc in (1e): minimum signed distance between robot links, m."""
    distance_epsilon: float = 1e-6
    """Smoothing of the Euclidean distance: sqrt(d^2 + eps) - sqrt(eps) (never over-estimates d)."""
    slack: bool = True
    """Soften the CBF constraints with a heavily penalized nonnegative slack (feasibility, as SICNav)."""
    slack_penalty_l1: float = 1.0e3
    slack_penalty_l2: float = 1.0e4

    def __post_init__(self) -> None:
        _check(0.0 < self.gamma <= 1.0, "safety.gamma", self.gamma, "must be in (0, 1]")
        _check(self.human_radius > 0.0, "safety.human_radius", self.human_radius, "must be > 0")
        _check(self.human_height is None or self.human_height > 0.0, "safety.human_height", self.human_height,
               "must be None or > 0")
        _check(self.reaction_steps is None or (isinstance(self.reaction_steps, int) and self.reaction_steps >= 0),
               "safety.reaction_steps", self.reaction_steps, "must be None or an integer >= 0")
        _check(self.human_margin >= 0.0, "safety.human_margin", self.human_margin, "must be >= 0")
        _check(self.obstacle_margin >= 0.0, "safety.obstacle_margin", self.obstacle_margin, "must be >= 0")
        _check(self.distance_epsilon > 0.0, "safety.distance_epsilon", self.distance_epsilon, "must be > 0")
        _check(self.slack_penalty_l1 >= 0 and self.slack_penalty_l2 >= 0, "safety.slack_penalty",
               (self.slack_penalty_l1, self.slack_penalty_l2), "must be >= 0")


@dataclass(frozen=True)
class EffortConfig:
    """J_eff = 1/2 sum_k (w_nu ||nu_k||^2 + w_u ||u_k||^2): a small regularization of every level."""

    w_nu: float = 1.0e-3
    w_u: float = 1.0e-2

    def __post_init__(self) -> None:
        _check(self.w_nu >= 0 and self.w_u >= 0, "effort", (self.w_nu, self.w_u), "weights must be >= 0")


@dataclass(frozen=True)
class IpoptConfig:
    """The tuned IPOPT settings (see STACK-NOTES: adaptive mu, warm start, tol 1e-4, 100 iterations)."""

    tol: float = 1.0e-4
    acceptable_tol: float = 1.0e-2
    acceptable_iter: int = 5
    constr_viol_tol: float = 1.0e-4
    max_iter: int = 100
    mu_strategy: str = "adaptive"
    warm_start: bool = True
    linear_solver: str = "mumps"
    extra: tuple[tuple[str, Any], ...] = ()
    """Further raw IPOPT options as (name, value) pairs."""


@dataclass(frozen=True)
class WorkspaceBounds:
    """Where robot and human positions may plausibly be (world frame, m); outside means bad input."""

    x_min: float = -50.0
    x_max: float = 50.0
    y_min: float = -50.0
    y_max: float = 50.0

    def contains(self, x: float, y: float) -> bool:
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max


@dataclass(frozen=True)
class ValidationConfig:
    """Tolerances of input validation."""

    workspace: WorkspaceBounds = field(default_factory=WorkspaceBounds)
    joint_limit_margin: float = 0.05
    """How far (rad or m) a measured joint may be beyond its limit before the state is rejected."""
    velocity_limit_factor: float = 1.5
    """A measured pseudo-velocity beyond factor x its limit is rejected."""
    reach_margin: float = 0.05
    """Slack on the sampled reach envelope when judging an EE target reachable, m."""
    max_human_speed: float = 5.0
    """Human velocities above this (m/s) are rejected as implausible."""


@dataclass(frozen=True)
class DetourConfig:
    """When and how widely the base goes around still blockers."""

    enabled: bool = True
    still_speed: float = 0.2
    """A person slower than this (m/s) counts as standing still (a blocker)."""
    lookahead: float = 2.5
    """Only blockers at most this far ahead along the way count, m (farther ones may yet move)."""
    extra_clearance: float = 0.3
    """Clearance beyond the DT-CBF's distance (human radius + margin + the base's footprint) at which the
    waypoint passes, m; the way counts as blocked within half of it."""
    waypoint_factor: float = 1.2
    """The waypoint sits ``waypoint_factor`` x (that distance + ``extra_clearance``) from the blocker (> 1: the
    way from the waypoint on to the goal is clear)."""

    def __post_init__(self) -> None:
        for name in ("still_speed", "lookahead", "extra_clearance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"DetourConfig.{name} = {value!r}: must be finite and >= 0")
        if not (math.isfinite(self.waypoint_factor) and self.waypoint_factor >= 1.0):
            raise ValueError(f"DetourConfig.waypoint_factor = {self.waypoint_factor!r}: must be >= 1")


@dataclass(frozen=True)
class ControllerConfig:
    """The controller: robot, method, horizon, safety, costs, solver backend."""

    robot: str = "ridgeback_ur10"
    method: Method = "sm2ith"
    N: int = 10
    dt: float = 0.1
    max_humans: int = 3
    max_obstacles: int = 2
    lex_tolerance: float = 0.0
    """Per-axis, per-stage relaxation of the lexicographic constraint (2c), m, for tasks that give none (the wire's
    tasks always give one: ``schemas.tasks.DEFAULT_TOLERANCE``). 0: the hard constraint |e| <= |e*| of HTMPC's SQP
    version, held to the solver's feasibility tolerance."""
    weighted_weights: tuple[float, ...] = (1.0, 0.1)
    """Level weights of the `weighted` method (highest priority first; the last one repeats). The top one is 1, as
    every level of the lexicographic methods is, so that the top task is traded against the same effort
    regularization ``J_eff`` in both; only the lower tasks' treatment differs. Scaling the top weight up instead
    tightens the top task against ``J_eff`` alone: at (100, 1) the cup's base path deviation fell to a fifth of
    the lexicographic one's, with no conflict involved (docs/results/studies-2026-12-20/A)."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    effort: EffortConfig = field(default_factory=EffortConfig)
    backend: str = "ipopt"
    ipopt: IpoptConfig = field(default_factory=IpoptConfig)
    time_limit: float = 0.5
    """Wall-time budget per level solve, s (the backend's max wall time; a stopped solve whose iterate is
    feasible may still be used, see ``accept_unconverged``)."""
    step_budget: float | None = None
    """Wall-time budget of one whole control step (all levels), s, for backends that keep one (``sqp``:
    an unconverged but feasible iterate is returned at the budget). None: none — the default, so that
    lockstep runs and tests do not depend on the machine's load; real-time control sets it
    (the controller service: :data:`REALTIME_STEP_BUDGET_S`)."""
    human_model: Any = None
    """`sm2ith.humans.HumanModelParams` (None: its defaults)."""
    human_kkt_stages: int | None = None
    """Interactive methods: embed the humans' ORCA-KKT block (their reaction to the robot's plan) on the first
    ``human_kkt_stages`` stages only; after that every human carries on at its last ORCA velocity (constant-velocity
    continuation). None (default) or >= N: the whole horizon, as in the paper. Fewer stages make the problem
    smaller (the human block is most of its variables); the cost in prediction quality is measured by
    ``python -m bench.solver --kkt-stages`` (human positions against the full block's over the horizon)."""
    orca_arm_discs: int | None = None
    """Interactive methods: the humans' ORCA model (eq. 4) sees the robot as its base disc plus discs covering the
    arm (:mod:`sm2ith.footprint`, from the DT-CBF's spheres), so that no plan relies on a person avoiding a part of
    the robot the model does not contain; each person's problem avoids the disc nearest to that person at the
    step's start (overlapping discs all at once made the smoothed KKT system ill-conditioned: IPOPT diverged).
    None (default): one disc per arm sphere that can leave the base disc (exact: Ridgeback 10, Stretch 3 9);
    K: at most K merged discs (larger than the spheres: with 3, people the model saw inside a merged disc were
    predicted to escape it, and the Fig. 5 walker was let walk into the arm); 0: the base disc only (SICNav's
    robot; the paper does not say)."""
    validation: ValidationConfig = field(default_factory=ValidationConfig)
    detour: DetourConfig = field(default_factory=DetourConfig)
    """Going around people who stand still (and static obstacles) in the base task's way (``sm2ith.detour``)."""
    max_constraint_violation: float = 1.0e-3
    """A solution violating any constraint by more than this is treated as failed."""
    accept_unconverged: bool = True
    """Execute a level's last iterate when the solver stopped on its iteration or time limit but the
    iterate satisfies every constraint (to ``max_constraint_violation``): feasible, just not optimal."""
    rescue_method: Literal["cvmm", "react"] | None = "cvmm"
    """Interactive methods: when the first level fails and the shifted plan is not admissible, re-plan the
    top-priority task with these fixed predictions (far easier to solve) before braking. None: brake."""
    max_plan_reuse: int = 3
    """Consecutive failed steps that may reuse (shift) the last plan before the robot brakes."""
    human_warm_start: Literal["rollout", "shift"] = "rollout"
    """Human variables' warm start on regular steps: ORCA rollout along the robot's warm start, or the
    shifted previous solution (the rollout is always used on the first step and after a fallback, except with
    a backend that restores the human block itself, ``handles_human_warm_start``: the ``sqp`` backend)."""

    def __post_init__(self) -> None:
        _check(self.method in METHODS, "method", self.method, f"must be one of {METHODS}")
        _check(isinstance(self.N, int) and self.N >= 1, "N", self.N, "must be an integer >= 1")
        _check(self.dt > 0 and math.isfinite(self.dt), "dt", self.dt, "must be > 0")
        _check(self.max_humans >= 0, "max_humans", self.max_humans, "must be >= 0")
        _check(self.max_obstacles >= 0, "max_obstacles", self.max_obstacles, "must be >= 0")
        _check(self.lex_tolerance >= 0, "lex_tolerance", self.lex_tolerance, "must be >= 0")
        _check(len(self.weighted_weights) >= 1 and all(w > 0 for w in self.weighted_weights),
               "weighted_weights", self.weighted_weights, "must be a non-empty tuple of positive weights")
        _check(self.time_limit > 0, "time_limit", self.time_limit, "must be > 0")
        _check(self.step_budget is None or self.step_budget > 0, "step_budget", self.step_budget,
               "must be None or > 0 (seconds)")
        _check(self.rescue_method in (None, "cvmm", "react"), "rescue_method", self.rescue_method,
               "must be None, 'cvmm' or 'react'")
        _check(self.max_plan_reuse >= 0, "max_plan_reuse", self.max_plan_reuse, "must be >= 0")
        _check(self.human_kkt_stages is None or (isinstance(self.human_kkt_stages, int) and self.human_kkt_stages >= 1),
               "human_kkt_stages", self.human_kkt_stages, "must be None or an integer >= 1")
        _check(self.orca_arm_discs is None or (isinstance(self.orca_arm_discs, int) and self.orca_arm_discs >= 0),
               "orca_arm_discs", self.orca_arm_discs, "must be None or an integer >= 0")
        _check(self.human_warm_start in ("rollout", "shift"), "human_warm_start", self.human_warm_start,
               "must be 'rollout' or 'shift'")

    def replace(self, **changes: Any) -> ControllerConfig:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def method_options(self) -> tuple[str, ...]:
        """What this configuration adds to or changes in the paper's method, by name (reported in every plan and
        in the run summary): empty for the paper's formulation."""
        out = []
        if self.method in ("sm2ith", "weighted") and self.safety.reaction_steps != 0:
            out.append(f"cv_guard={'auto' if self.safety.reaction_steps is None else self.safety.reaction_steps}")
        if self.method in ("sm2ith", "weighted") and self.orca_arm_discs == 0:
            out.append("orca_robot=base")
        elif self.method in ("sm2ith", "weighted") and self.orca_arm_discs is not None:
            out.append(f"orca_arm_discs={self.orca_arm_discs}")
        if self.method in ("sm2ith", "weighted") and self.kkt_stages() < self.N:
            out.append(f"kkt_stages={self.kkt_stages()}")
        if self.detour.enabled:
            out.append("detour")
        return tuple(out)

    def kkt_stages(self) -> int:
        """Stages carrying the humans' ORCA-KKT block (``human_kkt_stages`` clipped to the horizon)."""
        return self.N if self.human_kkt_stages is None else min(int(self.human_kkt_stages), self.N)

    def level_weight(self, level: int) -> float:
        """Weight of priority level ``level`` (0 = highest) in the `weighted` method."""
        return self.weighted_weights[min(level, len(self.weighted_weights) - 1)]

    def structure_key(self) -> tuple:
        """Everything in the config that changes the built solvers (for caching)."""
        return tuple((f.name, getattr(self, f.name)) for f in fields(self)
                     if f.name not in _NON_STRUCTURAL)


_NON_STRUCTURAL = frozenset({"validation", "detour", "max_constraint_violation", "max_plan_reuse",
                             "time_limit", "human_warm_start", "rescue_method", "accept_unconverged"})


#: The step budget of real-time control at 10 Hz: 75 ms of the 100 ms period (the rest: I/O, fallbacks).
REALTIME_STEP_BUDGET_S = 0.075


def _check(ok: bool, name: str, value: Any, why: str) -> None:
    if not ok:
        raise ValueError(f"ControllerConfig.{name} = {value!r}: {why}")
