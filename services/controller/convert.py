"""Wire messages → the controller core's inputs, and the core's output → wire messages. No I/O.

Every input is checked here, before the core sees it: against the robot model (names, sizes) and
with the core's own validators (:mod:`sm2ith.validation`: limits, workspace, reach, plausible
speeds). A bad input raises :class:`InputRejected` naming the field, so it never reaches a solve.

Rows of a :class:`~schemas.RobotCommand`: the driver executes ``ν_ref(t) = ν_k + u_k (t - t_k)``
in step ``k``, so row ``k`` holds the plan's velocity at the *start* of step ``k`` (``plan.nu[k]``,
row 0 being the measured velocity) and its acceleration during the step (``plan.u[k]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from schemas import HumanPredictions, HumanTracks, RobotCommand, RobotState, StaticObstacles, TaskHierarchy
from schemas import Plan as PlanMessage
from schemas.plan import STATUS_OF_STEP_KIND, HumanTrajectory, LevelStats, SolverStats
from schemas.tasks import ArmPostureTask as ArmPostureSpec
from schemas.tasks import BaseLineTask as BaseLineSpec
from schemas.tasks import BasePositionTask as BasePositionSpec
from schemas.tasks import EEPositionTask as EEPositionSpec
from sm2ith.config import ValidationConfig
from sm2ith.humans import HumanState
from sm2ith.state import ControllerOutput, RobotStateInput
from sm2ith.tasks import ArmPostureTask, BasePathTask, BasePositionTask, EEPositionTask, Task, time_indexed
from sm2ith.validation import InvalidInput, validate_humans, validate_obstacles, validate_robot_state, validate_tasks

#: Track statuses the controller avoids (a lost track is a person the mocap missed: still there).
AVOIDED_STATUSES = ("confirmed", "lost")
#: Heading weight of a base line task for a differential-drive base (keeps it along the line).
DIFF_DRIVE_HEADING_WEIGHT = 0.3
#: What the core executed (``StepStats.fallback``, every value ``Controller.step`` sets) -> the wire's
#: ``SolverStats.step_kind``; the wire's ``status`` follows from the kind (``STATUS_OF_STEP_KIND``).
#: The wire's ``hold`` (a stop without a solve) is the planner's, never the core's.
STEP_KIND = {"none": "solved", "partial": "partial", "unconverged": "unconverged", "rescue": "rescue",
             "shifted": "shifted", "braking": "brake"}  # fmt: skip
MAX_NAME = 256


class InputRejected(ValueError):
    """An input the controller will not plan with; ``field`` names the part at fault."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


def _from_core(what: str, exc: InvalidInput) -> InputRejected:
    return InputRejected(f"{what}.{exc.field}", exc.why)


# ------------------------------------------------------------------------------------------- inputs
def robot_state_input(msg: RobotState, robot, validation: ValidationConfig | None = None) -> RobotStateInput:
    """The core's state from a ``RobotState`` of ``robot``."""
    if msg.robot_name != robot.name:
        raise InputRejected("robot_state.robot_name",
                            f"{msg.robot_name!r} is not this controller's robot {robot.name!r}")  # fmt: skip
    if list(msg.joint_names) != list(robot.joint_names):
        raise InputRejected("robot_state.joint_names",
                            f"{msg.joint_names} differ from {robot.name}'s {robot.joint_names}")  # fmt: skip
    if len(msg.nu) != robot.nv:
        raise InputRejected("robot_state.nu", f"has {len(msg.nu)} entries, {robot.name} has {robot.nv}")
    state = RobotStateInput(q=np.asarray(msg.q, dtype=float), nu=np.asarray(msg.nu, dtype=float))
    try:
        return validate_robot_state(robot, state, validation or ValidationConfig())
    except InvalidInput as exc:
        raise _from_core("robot_state", exc) from None


@dataclass(frozen=True)
class HumansInput:
    """The humans given to one step, nearest first, and where their desired velocities came from.

    ``source``: the prediction model whose desired velocities were used (``cvmm``, ``orca``,
    ``none``), or ``tracks`` (constant velocity from the tracks: no predictions).
    """

    states: list[HumanState]
    track_ids: list[int]
    source: str
    dropped: int = 0


def humans_input(tracks: HumanTracks | None, predictions: HumanPredictions | None, base_xy: Sequence[float],
                 max_humans: int, validation: ValidationConfig | None = None) -> HumansInput:  # fmt: skip
    """The core's humans from tracks (and predictions of the same stamp, if given).

    Only confirmed and lost tracks count; the ``max_humans`` nearest to ``base_xy`` are kept, in
    order of distance (the order of the plan's human trajectories). A track without a prediction
    keeps its tracked velocity as desired velocity. Predictions of another stamp are refused.
    """
    if tracks is None:
        return HumansInput([], [], "tracks")
    if predictions is not None and predictions.stamp_ns != tracks.stamp_ns:
        raise InputRejected("predictions.stamp_ns",
                            f"{predictions.stamp_ns} is not the tracks' stamp {tracks.stamp_ns}")  # fmt: skip
    desired = {p.track_id: p.desired_velocity for p in predictions.predictions} if predictions is not None else {}
    base = np.asarray(base_xy, dtype=float)[:2]
    avoided = [t for t in tracks.tracks if t.status in AVOIDED_STATUSES]
    avoided.sort(key=lambda t: float(np.hypot(t.position[0] - base[0], t.position[1] - base[1])))
    kept = avoided[:max_humans]
    states = [HumanState(position=np.asarray(t.position, float), velocity=np.asarray(t.velocity, float),
                         desired_velocity=np.asarray(desired.get(t.track_id, t.velocity), float), radius=t.radius)
              for t in kept]  # fmt: skip
    try:
        validate_humans(states, validation or ValidationConfig())
    except InvalidInput as exc:
        index = int(exc.field.split("[")[1].split("]")[0]) if "[" in exc.field else None
        which = f" (track {kept[index].track_id})" if index is not None and index < len(kept) else ""
        raise InputRejected(f"tracks{which}.{exc.field}", exc.why) from None
    source = predictions.model if predictions is not None and desired else "tracks"
    return HumansInput(states, [t.track_id for t in kept], source, len(avoided) - len(kept))


def obstacles_input(msg: StaticObstacles | None,
                    validation: ValidationConfig | None = None) -> list[tuple[float, float, float]]:  # fmt: skip
    """Static obstacles as ``(cx, cy, r)`` rows."""
    if msg is None:
        return []
    rows = [(float(o.center[0]), float(o.center[1]), float(o.radius)) for o in msg.obstacles]
    try:
        validate_obstacles(rows, validation or ValidationConfig())
    except InvalidInput as exc:
        raise _from_core("obstacles", exc) from None
    return rows


def task_from_spec(spec, robot) -> Task:
    """One wire task spec as a core task (the spec's ``tolerance`` is the level's lexicographic slack)."""
    common = {"weight": float(spec.weight), "lex_tolerance": float(spec.tolerance)}
    if isinstance(spec, EEPositionSpec):
        return EEPositionTask(target=tuple(spec.target), frame=spec.frame, **common)
    if isinstance(spec, BasePositionSpec):
        return BasePositionTask(target=tuple(spec.target), **common)
    if isinstance(spec, BaseLineSpec):
        heading = DIFF_DRIVE_HEADING_WEIGHT if robot.base_kind == "diff_drive" else 0.0
        return BasePathTask(start=tuple(spec.start), goal=tuple(spec.goal), cruise_speed=float(spec.cruise_speed),
                            heading_weight=heading, **common)  # fmt: skip
    if isinstance(spec, ArmPostureSpec):
        if len(spec.target) != robot.nq - 3:
            raise InputRejected("target", f"has {len(spec.target)} values, {robot.name}'s arm has {robot.nq - 3} "
                                          f"joints {robot.joint_names[3:]}")  # fmt: skip
        return ArmPostureTask(posture=tuple(spec.target), **common)
    raise InputRejected("kind", f"task kind {getattr(spec, 'kind', type(spec).__name__)!r} is not supported")


def tasks_input(msg: TaskHierarchy, robot, validation: ValidationConfig | None = None) -> list[Task]:
    """The hierarchy's levels as core tasks, highest priority first."""
    tasks = []
    for i, spec in enumerate(msg.levels):
        try:
            tasks.append(task_from_spec(spec, robot))
        except InputRejected as exc:
            raise InputRejected(f"tasks.levels.{i}.{exc.field}", exc.reason) from None
    try:
        return validate_tasks(robot, tasks, validation or ValidationConfig())
    except InvalidInput as exc:
        raise _from_core("tasks", exc) from None


def at_time(tasks: Sequence[Task], msg: TaskHierarchy, stamp_ns: int) -> list[Task]:
    """``tasks`` (from ``msg``) for a step at ``stamp_ns``: time-indexed base lines (``timed_from_ns``) get their
    reference point where the clock puts it."""
    return [time_indexed(task, (stamp_ns - spec.timed_from_ns) * 1e-9)
            if isinstance(spec, BaseLineSpec) and spec.timed_from_ns is not None and isinstance(task, BasePathTask)
            else task for task, spec in zip(tasks, msg.levels)]  # fmt: skip


def task_structure(tasks: Sequence[Task]) -> tuple:
    """What a built solver depends on (equal structures reuse one solver)."""
    return tuple(t.structure() for t in tasks)


# ------------------------------------------------------------------------------------------ outputs
def _finite(value: float, default: float = 0.0) -> float:
    value = float(value)
    return value if np.isfinite(value) else default


def _rows(array: np.ndarray) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(array, dtype=float)]


def command_message(out: ControllerOutput, stamp_ns: int, robot_name: str, source: str, plan_seq: int) -> RobotCommand:
    """The command of a core step: rows ``(plan.nu[k], plan.u[k])``, k = 0..N-1, valid for the horizon."""
    plan = out.plan
    n = plan.u.shape[0]
    return RobotCommand(stamp_ns=stamp_ns, robot_name=robot_name, dt=float(plan.dt), nu=_rows(plan.nu[:n]),
                        u=_rows(plan.u), valid_for_s=float(plan.dt) * n, source=source[:MAX_NAME],
                        plan_seq=plan_seq)  # fmt: skip


def step_kind(fallback: str) -> str:
    """The wire's ``step_kind`` of what the core executed (``StepStats.fallback``); ``ValueError`` for a
    kind this module does not know: a step that cannot say what it executed is not published (the
    planner then holds)."""
    try:
        return STEP_KIND[fallback]
    except KeyError:
        raise ValueError(f"the core executed a {fallback!r} plan, which has no wire step_kind "
                         f"(known: {sorted(STEP_KIND)})") from None  # fmt: skip


def solver_stats(out: ControllerOutput, backend: str, step: int) -> SolverStats:
    """The wire form of a step's statistics: ``step_kind`` what it executed, ``status`` its verdict."""
    stats = out.stats
    levels = [LevelStats(level=lv.level, task=lv.task[:MAX_NAME], status=str(lv.status)[:MAX_NAME],
                         iterations=max(0, int(lv.iterations)), solve_ms=max(0.0, _finite(lv.solve_ms)),
                         cost=_finite(lv.cost)) for lv in stats.levels]  # fmt: skip
    kind = step_kind(stats.fallback)
    return SolverStats(backend=backend, status=STATUS_OF_STEP_KIND[kind], step_kind=kind, levels=levels,
                       total_ms=max(0.0, _finite(stats.total_ms)), step=step)  # fmt: skip


def plan_message(out: ControllerOutput, stamp_ns: int, robot_name: str, method: str, track_ids: Sequence[int],
                 backend: str, step: int, options: Sequence[str] = ()) -> PlanMessage:  # fmt: skip
    """The wire plan of a core step: robot base/EE/q per stage, the humans as the plan predicts them."""
    plan = out.plan
    horizon = plan.u.shape[0]
    humans = np.asarray(plan.humans, dtype=float).reshape(-1, horizon + 1, 2)
    return PlanMessage(
        stamp_ns=stamp_ns, robot_name=robot_name, method=method, dt=float(plan.dt), horizon=horizon,
        times=[float(plan.dt) * k for k in range(horizon + 1)], base_trajectory=_rows(plan.base),
        ee_trajectory=_rows(plan.ee), q_trajectory=_rows(plan.q),
        human_trajectories=[HumanTrajectory(track_id=int(tid), trajectory=_rows(humans[j]))
                            for j, tid in enumerate(track_ids[: humans.shape[0]])],
        stats=solver_stats(out, backend, step), options=list(options),
    )  # fmt: skip


def braking_rows(robot, nu: Sequence[float], dt: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(ν_k, u_k)`` of a synchronized stop from ``nu`` within the deceleration limits.

    Every axis decelerates linearly to zero at the same instant ``T = max_i |ν_i| / a_i`` (``a_i``
    the axis' deceleration limit), so a diff-drive base keeps its arc; ``u_k`` is the mean
    acceleration of step ``k``, never above the limit. Rows after the stop are zero.
    """
    nu0 = np.clip(np.asarray(nu, dtype=float), robot.v_min, robot.v_max)
    decel = np.where(nu0 > 0, -np.asarray(robot.u_min, float), np.asarray(robot.u_max, float))
    time_to_rest = float(np.max(np.abs(nu0) / decel)) if nu0.size else 0.0
    times = dt * np.arange(steps + 1)
    if time_to_rest <= 0:
        scale = np.zeros(steps + 1)
    else:
        scale = np.clip(1.0 - times / time_to_rest, 0.0, 1.0)
    velocities = scale[:, None] * nu0[None, :]
    return velocities[:-1], np.diff(velocities, axis=0) / dt


def braking_command(robot, nu: Sequence[float], stamp_ns: int, dt: float, steps: int, source: str,
                    plan_seq: int = 0) -> RobotCommand:  # fmt: skip
    """A command that brings the robot to rest from ``nu`` (see :func:`braking_rows`)."""
    rows_nu, rows_u = braking_rows(robot, nu, dt, steps)
    return RobotCommand(stamp_ns=stamp_ns, robot_name=robot.name, dt=dt, nu=_rows(rows_nu), u=_rows(rows_u),
                        valid_for_s=dt * steps, source=source[:MAX_NAME], plan_seq=plan_seq)  # fmt: skip
