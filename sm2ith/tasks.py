"""Tasks of the hierarchy: each a small dataclass with its error e(x_k, ref_k) and its references.

A task contributes ``J = 1/2 sum_{k<N} ||e_k||^2_W + ||e_N||^2_{W_N}`` (paper, Section IV-A). Its
*structure* (kind, frame, dimension) is what a built solver depends on; its targets and weights are
solver parameters, so changing them never rebuilds anything:

- references: ``ref_dim x (N+1)`` values per step (targets per stage, e.g. a moving line point),
- weights: ``s x 2`` (stage weights, terminal weights), diagonal ``W`` and ``W_N``.

Errors are evaluated per stage as a CasADi function ``(q, nu, ref) -> e`` of size ``s``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from typing import ClassVar, Literal, Sequence

import casadi as ca
import numpy as np

from sm2ith.state import RobotStateInput

ArrayLike = Sequence[float] | np.ndarray | float


def _vec(value: ArrayLike, size: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.size == 1:
        arr = np.full(size, float(arr[0]))
    if arr.size != size:
        raise ValueError(f"{name}: expected {size} values, got {arr.size}")
    return arr


@dataclass(frozen=True)
class Task(ABC):
    """Base class: per-component stage weight ``weight`` and terminal weight (default: the same)."""

    weight: ArrayLike = 1.0
    terminal_weight: ArrayLike | None = None
    lex_tolerance: float | None = None
    """Relaxation of this task's lexicographic constraint per axis (None: the controller's default)."""

    kind: ClassVar[str] = "task"

    # -- structure ---------------------------------------------------------------------------
    @abstractmethod
    def dim(self, robot) -> int:
        """Number s of error components per stage."""

    @abstractmethod
    def ref_dim(self, robot) -> int:
        """Rows of the per-stage reference parameter."""

    def structure(self) -> tuple:
        """What a built solver depends on (hashable)."""
        return (self.kind,)

    @abstractmethod
    def error_expr(self, robot, q: ca.SX, nu: ca.SX, ref: ca.SX) -> ca.SX:
        """Symbolic error of one stage."""

    def error_function(self, robot) -> ca.Function:
        q = ca.SX.sym("q", robot.nq)
        nu = ca.SX.sym("nu", robot.nv)
        ref = ca.SX.sym("ref", self.ref_dim(robot))
        return ca.Function(f"e_{self.kind}", [q, nu, ref], [self.error_expr(robot, q, nu, ref)])

    # -- values -------------------------------------------------------------------------------
    @abstractmethod
    def references(self, robot, state: RobotStateInput, N: int, dt: float) -> np.ndarray:
        """Numeric references ``ref_dim x (N+1)`` for the step that starts at ``state``."""

    def weights(self, robot) -> np.ndarray:
        """Numeric weights ``s x 2`` (stage, terminal)."""
        s = self.dim(robot)
        w = _vec(self.weight, s, f"{type(self).__name__}.weight")
        wn = w if self.terminal_weight is None else _vec(self.terminal_weight, s,
                                                         f"{type(self).__name__}.terminal_weight")
        if np.any(w < 0) or np.any(wn < 0) or not (np.all(np.isfinite(w)) and np.all(np.isfinite(wn))):
            raise ValueError(f"{type(self).__name__}: weights must be finite and >= 0")
        return np.stack([w, wn], axis=1)

    def error(self, robot, state: RobotStateInput, N: int = 1, dt: float = 0.1) -> np.ndarray:
        """Numeric error at ``state`` against the stage-0 reference."""
        ref = self.references(robot, state, N, dt)[:, 0]
        return np.asarray(self.error_function(robot)(state.q, state.nu, ref)).ravel()

    def is_satisfied(self, robot, state: RobotStateInput, tolerance: float) -> bool:
        """The error's Euclidean norm at ``state`` is within ``tolerance``."""
        return bool(np.linalg.norm(self.goal_error(robot, state)) <= tolerance)

    def goal_error(self, robot, state: RobotStateInput) -> np.ndarray:
        """Error against the task's final goal (for most tasks, the stage error)."""
        return self.error(robot, state)

    def describe(self) -> str:
        return self.kind


def _stage_refs(target: np.ndarray, N: int) -> np.ndarray:
    return np.repeat(target.reshape(-1, 1), N + 1, axis=1)


@dataclass(frozen=True)
class EEPositionTask(Task):
    """End-effector position ``target`` (3,) in the world frame or in the base frame."""

    target: ArrayLike = (0.0, 0.0, 0.0)
    frame: Literal["world", "base"] = "world"

    kind: ClassVar[str] = "ee_position"

    def __post_init__(self) -> None:
        if self.frame not in ("world", "base"):
            raise ValueError(f"EEPositionTask.frame = {self.frame!r}: must be 'world' or 'base'")

    def dim(self, robot) -> int:
        return 3

    def ref_dim(self, robot) -> int:
        return 3

    def structure(self) -> tuple:
        return (self.kind, self.frame)

    def error_expr(self, robot, q, nu, ref):
        fk = robot.ee_position if self.frame == "world" else robot.ee_position_base
        return fk(q) - ref

    def references(self, robot, state, N, dt):
        return _stage_refs(_vec(self.target, 3, "EEPositionTask.target"), N)

    def describe(self) -> str:
        return f"ee_{self.frame}"


def _heading_error(yaw, ref_cos, ref_sin):
    """(cos yaw - cos th, sin yaw - sin th): smooth, zero only at yaw = th (mod 2 pi)."""
    return ca.vertcat(ca.cos(yaw) - ref_cos, ca.sin(yaw) - ref_sin)


def _with_heading_weights(task: Task, heading_weight: float) -> np.ndarray:
    name = type(task).__name__
    pos = _vec(task.weight, 2, f"{name}.weight")
    term = pos if task.terminal_weight is None else _vec(task.terminal_weight, 2, f"{name}.terminal_weight")
    if np.any(pos < 0) or np.any(term < 0) or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(term))):
        raise ValueError(f"{name}: weights must be finite and >= 0")
    hw = np.full(2, heading_weight)
    return np.stack([np.concatenate([pos, hw]), np.concatenate([term, hw])], axis=1)


@dataclass(frozen=True)
class BasePositionTask(Task):
    """Planar base position ``target`` (x, y), world frame; with ``heading`` (rad) also the base yaw,
    as two components ``(cos yaw - cos heading, sin yaw - sin heading)`` weighted by ``heading_weight``."""

    target: ArrayLike = (0.0, 0.0)
    heading: float | None = None
    heading_weight: float = 1.0

    kind: ClassVar[str] = "base_position"

    def __post_init__(self) -> None:
        if self.heading is not None and not np.isfinite(self.heading):
            raise ValueError(f"BasePositionTask.heading = {self.heading!r}: must be finite or None")
        if not (np.isfinite(self.heading_weight) and self.heading_weight >= 0):
            raise ValueError(f"BasePositionTask.heading_weight = {self.heading_weight!r}: must be >= 0")

    def structure(self) -> tuple:
        return (self.kind, self.heading is not None)

    def dim(self, robot) -> int:
        return 2 if self.heading is None else 4

    def ref_dim(self, robot) -> int:
        return self.dim(robot)

    def error_expr(self, robot, q, nu, ref):
        pose = robot.base_pose(q)
        e = pose[:2] - ref[:2]
        return e if self.heading is None else ca.vertcat(e, _heading_error(pose[2], ref[2], ref[3]))

    def references(self, robot, state, N, dt):
        target = _vec(self.target, 2, "BasePositionTask.target")
        if self.heading is not None:
            target = np.concatenate([target, [np.cos(self.heading), np.sin(self.heading)]])
        return _stage_refs(target, N)

    def weights(self, robot) -> np.ndarray:
        return super().weights(robot) if self.heading is None else _with_heading_weights(self, self.heading_weight)

    def goal_error(self, robot, state):
        return np.asarray(state.q, dtype=float)[:2] - _vec(self.target, 2, "BasePositionTask.target")

    def describe(self) -> str:
        return "base" if self.heading is None else "base_pose"


@dataclass(frozen=True)
class BasePathTask(Task):
    """Track a reference point moving along the straight line ``start -> goal`` at ``cruise_speed``.

    The point starts, each step, at the projection of the base onto the segment and advances by
    ``cruise_speed * dt`` per stage, stopping at ``goal`` (as in HTMPC's base path task): a robot held
    back by humans is never pulled towards a reference that ran away. With ``reference_progress`` (the
    arc length of the stage-0 point, set each step by the caller: a time-indexed path, see
    :func:`time_indexed`) it starts there instead, so a robot held back falls behind its reference and
    its error grows, as a path-following task's does.

    ``heading_weight > 0`` adds two components ``(cos yaw - cos th, sin yaw - sin th)`` towards the line's
    direction ``th`` (weighted by it): a differential-drive base otherwise may end up across the line,
    where no motion within a short horizon reduces the position error.
    """

    start: ArrayLike = (0.0, 0.0)
    goal: ArrayLike = (1.0, 0.0)
    cruise_speed: float = 0.5
    heading_weight: float = 0.0
    reference_progress: float | None = None
    """Arc length of the stage-0 reference point (None: the base's projection onto the segment)."""

    kind: ClassVar[str] = "base_path"

    def __post_init__(self) -> None:
        if not (np.isfinite(self.cruise_speed) and self.cruise_speed > 0):
            raise ValueError(f"BasePathTask.cruise_speed = {self.cruise_speed!r}: must be > 0")
        if self.reference_progress is not None and not (np.isfinite(self.reference_progress)
                                                        and self.reference_progress >= 0):
            raise ValueError(f"BasePathTask.reference_progress = {self.reference_progress!r}: must be >= 0")
        if not (np.isfinite(self.heading_weight) and self.heading_weight >= 0):
            raise ValueError(f"BasePathTask.heading_weight = {self.heading_weight!r}: must be >= 0")

    @property
    def with_heading(self) -> bool:
        return self.heading_weight > 0

    def structure(self) -> tuple:
        return (self.kind, self.with_heading)

    def dim(self, robot) -> int:
        return 4 if self.with_heading else 2

    def ref_dim(self, robot) -> int:
        return 4 if self.with_heading else 2

    def error_expr(self, robot, q, nu, ref):
        pose = robot.base_pose(q)
        e = pose[:2] - ref[:2]
        return ca.vertcat(e, _heading_error(pose[2], ref[2], ref[3])) if self.with_heading else e

    def _segment(self) -> tuple[np.ndarray, np.ndarray, float]:
        a = _vec(self.start, 2, "BasePathTask.start")
        b = _vec(self.goal, 2, "BasePathTask.goal")
        length = float(np.linalg.norm(b - a))
        direction = (b - a) / length if length > 1e-9 else np.zeros(2)
        return a, direction, length

    def progress(self, position: np.ndarray) -> float:
        """Arc length of the projection of ``position`` onto the segment."""
        a, d, length = self._segment()
        return float(np.clip(np.dot(np.asarray(position)[:2] - a, d), 0.0, length))

    def references(self, robot, state, N, dt):
        a, d, length = self._segment()
        if self.reference_progress is None:
            s0 = self.progress(np.asarray(state.q)[:2])
        else:
            s0 = min(float(self.reference_progress), length)
        s = np.minimum(s0 + self.cruise_speed * dt * np.arange(N + 1), length)
        refs = a.reshape(2, 1) + d.reshape(2, 1) * s.reshape(1, -1)
        if self.with_heading:
            heading = d if length > 1e-9 else np.array([np.cos(state.q[2]), np.sin(state.q[2])])
            refs = np.vstack([refs, np.repeat(heading.reshape(2, 1), N + 1, axis=1)])
        return refs

    def weights(self, robot) -> np.ndarray:
        return _with_heading_weights(self, self.heading_weight) if self.with_heading else super().weights(robot)

    def goal_error(self, robot, state):
        return np.asarray(state.q, dtype=float)[:2] - _vec(self.goal, 2, "BasePathTask.goal")

    def describe(self) -> str:
        return "base_path"


@dataclass(frozen=True)
class ArmPostureTask(Task):
    """Arm joints (q without the 3 base coordinates) towards ``posture``."""

    posture: ArrayLike = ()

    kind: ClassVar[str] = "arm_posture"

    def dim(self, robot) -> int:
        return robot.nq - 3

    def ref_dim(self, robot) -> int:
        return robot.nq - 3

    def error_expr(self, robot, q, nu, ref):
        return q[3:] - ref

    def references(self, robot, state, N, dt):
        return _stage_refs(_vec(self.posture, robot.nq - 3, "ArmPostureTask.posture"), N)

    def is_satisfied(self, robot, state, tolerance):
        return bool(np.max(np.abs(self.goal_error(robot, state))) <= tolerance)

    def describe(self) -> str:
        return "posture"


def time_indexed(task: BasePathTask, elapsed_s: float) -> BasePathTask:
    """``task`` with its reference ``cruise_speed * elapsed_s`` along the line (at least 0: a line that
    starts later waits at its start)."""
    return replace(task, reference_progress=max(0.0, float(task.cruise_speed) * float(elapsed_s)))


TASK_TYPES: dict[str, type[Task]] = {
    cls.kind: cls for cls in (EEPositionTask, BasePositionTask, BasePathTask, ArmPostureTask)
}


def task_cost(errors: ca.SX, weights: ca.SX) -> ca.SX:
    """J = 1/2 sum_{k<N} e_k' W e_k + e_N' W_N e_N for errors ``s x (N+1)`` and weights ``s x 2``."""
    stage = errors[:, :-1]
    terminal = errors[:, -1]
    return 0.5 * ca.sum1(ca.sum2(stage**2) * weights[:, 0]) + ca.sum1(terminal**2 * weights[:, 1])


def task_cost_numeric(errors: np.ndarray, weights: np.ndarray) -> float:
    errors = np.asarray(errors)
    return float(0.5 * np.sum(errors[:, :-1] ** 2 * weights[:, :1]) + np.sum(errors[:, -1] ** 2 * weights[:, 1]))


def effort_cost(nu: ca.SX, u: ca.SX, w_nu: float, w_u: float) -> ca.SX:
    """J_eff = 1/2 sum (w_nu ||nu_k||^2 + w_u ||u_k||^2) over the decision stages."""
    return 0.5 * w_nu * ca.sumsqr(nu) + 0.5 * w_u * ca.sumsqr(u)
