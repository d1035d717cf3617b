"""Core data types exchanged with the controller core (the services convert wire schemas to these)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class RobotStateInput:
    """Measured robot state: configuration ``q`` (nq,) and pseudo-velocity ``nu`` (nv,)."""

    q: np.ndarray
    nu: np.ndarray

    @property
    def x(self) -> np.ndarray:
        """The stacked state ``x = (q, nu)``."""
        return np.concatenate([np.asarray(self.q, dtype=float).ravel(), np.asarray(self.nu, dtype=float).ravel()])


@dataclass(frozen=True)
class Obstacle:
    """A static circular obstacle (a vertical cylinder of infinite height) in the world frame."""

    cx: float
    cy: float
    radius: float

    def as_tuple(self) -> tuple[float, float, float]:
        return (float(self.cx), float(self.cy), float(self.radius))


@dataclass
class Command:
    """What to execute: ``nu[k]`` is the pseudo-velocity to reach at the end of step k, ``u[k]`` the
    constant acceleration during step k (k = 0..N-1, each ``dt`` long)."""

    dt: float
    nu: np.ndarray  # (N, nv)
    u: np.ndarray  # (N, nu)


@dataclass
class Plan:
    """The robot's planned trajectory coupled with the humans' predicted trajectories."""

    dt: float
    q: np.ndarray  # (N+1, nq)
    nu: np.ndarray  # (N+1, nv)
    u: np.ndarray  # (N, nu)
    base: np.ndarray  # (N+1, 3): x, y, yaw
    ee: np.ndarray  # (N+1, 3): world frame
    humans: np.ndarray  # (n_humans, N+1, 2): predicted positions of the humans given to the step
    human_velocities: np.ndarray  # (n_humans, N, 2)
    cbf_values: np.ndarray | None = None  # (n_constraints, N+1): h of every sphere/entity pair per stage
    cbf_active: np.ndarray | None = None  # (n_constraints,) bool: pair belongs to a present human/obstacle
    cbf_slack: np.ndarray | None = None  # (n_entities, N): slack used by the DT-CBF rows of each entity
    entity_active: np.ndarray | None = None  # (n_entities,) bool: humans (max_humans slots) then obstacles


@dataclass
class LevelStats:
    """Outcome of one STMPC level (or of the single weighted NLP)."""

    level: int
    task: str
    status: str
    success: bool
    """The level's solution was used (converged, or stopped on a budget at a feasible iterate)."""
    iterations: int
    solve_ms: float
    cost: float
    converged: bool = True
    violation: float = 0.0
    """Largest constraint/bound violation of the returned iterate."""


@dataclass
class StepStats:
    """Solver statistics of one control step."""

    levels: list[LevelStats] = field(default_factory=list)
    total_ms: float = 0.0
    fallback: str = "none"
    """'none' (all levels solved), 'partial' (a lower level failed; the last good level's plan is used),
    'shifted' (previous plan shifted by one step), 'rescue' (the top task re-planned with fixed predictions),
    'unconverged' (an iterate the SQP's slack rule refused, executed because braking would violate the
    barrier), 'braking' (decelerate to rest)."""
    source_level: int = -1
    """Index of the level whose solution is executed (-1: a fallback trajectory)."""
    slack_max: float = 0.0
    """Largest CBF slack in the executed plan (m); > 0 means a softened safety constraint."""
    min_cbf: float = float("inf")
    """Smallest h over the executed plan and present humans/obstacles (m)."""
    humans_used: int = 0
    humans_dropped: int = 0
    detour: str = ""
    """'' (the base tasks as given), or the detour around a still blocker that this step's base tasks took."""
    message: str = ""


@dataclass
class ControllerOutput:
    command: Command
    plan: Plan
    stats: StepStats
