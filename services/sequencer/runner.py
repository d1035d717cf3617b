"""Running a mission: the phase logic, without any I/O (the service feeds it states and objects).

:class:`MissionRunner` starts once it has a robot state and every object the first phase refers to,
then on each :meth:`~MissionRunner.update` (a new robot state or new object positions, with the time
on the node's clock):

1. resolves the phase's levels into the wire :class:`~schemas.TaskHierarchy` levels (object
   positions, ``start``, ``here``, ``home``) and reports the hierarchy when it changed;
2. measures the error of every level in ``complete_when``; while all are within their tolerance a
   hold timer runs (any excursion resets it); held for ``hold_s`` -> the phase's event (``picked``,
   ``placed``), then ``task_switched`` with the next phase's levels (so every new leg of the mission
   is marked the same way), or ``done`` after the last phase;
3. fails the mission when the phase has run longer than ``timeout_s``, saying which levels were
   still out of tolerance (or which object never appeared).

A base line re-anchors when its base is stuck at the line's end beside the goal: projected onto
the line, the base has reached the goal, but it is still farther from it than the phase's tolerance,
for :data:`REANCHOR_S`. The line then starts where the base is (it points at the goal). Why: the
controller's reference point stops at the goal and its heading term holds the line's direction, so a
differential-drive base pushed sideways off the line (dodging people) ends parallel to it, 0.1-0.2 m
beside the goal, where no motion within its 1 s horizon lowers the cost (it would have to turn away
first): it stays there until the phase times out. A line from the base to the goal turns it to face
the goal and drive the rest.

Errors: EE position (world or base frame) and base position are Euclidean distances to the target,
a base line's is the distance to its goal, an arm posture's the largest joint error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

import robots
from schemas import RobotState, TaskSpec
from schemas.tasks import ArmPostureTask, BaseLineTask, BasePositionTask, EEPositionTask
from services.runtime.clock import NS_PER_S
from services.sequencer.mission import (
    ArmPostureLevel, BaseLineLevel, BasePositionLevel, EELevel, Mission, ObjectRef, Phase,
)  # fmt: skip

#: Two resolved targets closer than this (m or rad) count as the same hierarchy (no re-publish).
TARGET_EPS = 1e-3
#: A base line whose base has sat at its end beside the goal (out of tolerance) this long re-anchors, s.
REANCHOR_S = 1.5


class MissingObject(LookupError):
    """A level refers to an object that ``world/objects`` has not (yet) reported."""


@dataclass(frozen=True)
class Event:
    """A mission event to publish."""

    kind: str  # started | task_switched | picked | placed | done | failed
    detail: str
    levels: list[str]
    reason: str | None = None


@dataclass
class Output:
    """What one update produced: events to publish (in order) and the hierarchy, if it changed."""

    events: list[Event] = field(default_factory=list)
    hierarchy: list[TaskSpec] | None = None


@dataclass
class _Context:
    start_xy: tuple[float, float]
    phase_start_xy: tuple[float, float]
    objects: dict[str, list[float]]
    home_arm: list[float]
    phase_start_ns: int = 0
    line_starts: dict[str, list[float]] = field(default_factory=dict)  # re-anchored base lines, by level label


def _point(ref, ctx: _Context, dims: int) -> list[float]:
    if isinstance(ref, ObjectRef):
        if ref.object not in ctx.objects:
            known = ", ".join(sorted(ctx.objects)) or "none yet"
            raise MissingObject(f"object {ref.object!r} is not on world/objects (known: {known})")
        return [p + o for p, o in zip(ctx.objects[ref.object], ref.offset)][:dims]
    if ref == "start":
        return list(ctx.start_xy)
    if ref == "here":
        return list(ctx.phase_start_xy)
    return [float(v) for v in ref]


def resolve_level(level, ctx: _Context) -> TaskSpec:
    """The wire task spec of a mission level, its references replaced by values."""
    common = level.model_dump(include={"name", "weight", "tolerance"})
    if isinstance(level, EELevel):
        return EEPositionTask(**common, frame=level.frame, target=_point(level.target, ctx, 3))
    if isinstance(level, BasePositionLevel):
        return BasePositionTask(**common, target=_point(level.target, ctx, 2))
    if isinstance(level, BaseLineLevel):
        start = ctx.line_starts.get(level.label) or _point(level.start, ctx, 2)
        goal = _point(level.goal, ctx, 2)
        try:
            return BaseLineTask(**common, start=start, goal=goal, cruise_speed=level.cruise_speed,
                                timed_from_ns=ctx.phase_start_ns if level.time_indexed else None)
        except ValueError:  # already at the goal: the line has no direction, hold the position instead
            return BasePositionTask(**common, target=goal)
    if isinstance(level, ArmPostureLevel):
        target = ctx.home_arm if level.target == "home" else [float(v) for v in level.target]
        return ArmPostureTask(**common, target=target)
    raise TypeError(f"unknown level type {type(level).__name__}")


def level_error(spec: TaskSpec, state: RobotState, robot) -> float:
    """How far ``state`` is from satisfying ``spec`` (see the module docstring)."""
    base_xy = np.asarray(state.base_pose[:2])
    if isinstance(spec, EEPositionTask):
        if spec.frame == "world":
            ee = np.asarray(state.ee_position)
        else:
            ee = np.asarray(robot.ee_position_base(np.asarray(state.q))).ravel()
        return float(np.linalg.norm(ee - np.asarray(spec.target)))
    if isinstance(spec, BasePositionTask):
        return float(np.linalg.norm(base_xy - np.asarray(spec.target)))
    if isinstance(spec, BaseLineTask):
        return float(np.linalg.norm(base_xy - np.asarray(spec.goal)))
    if isinstance(spec, ArmPostureTask):
        return float(np.max(np.abs(np.asarray(state.q[3:]) - np.asarray(spec.target))))
    raise TypeError(f"unknown task spec {type(spec).__name__}")


def _same(a: list[TaskSpec] | None, b: list[TaskSpec]) -> bool:
    if a is None or len(a) != len(b):
        return False
    for x, y in zip(a, b):
        dx, dy = x.model_dump(), y.model_dump()
        if dx.keys() != dy.keys():
            return False
        for key, vx in dx.items():
            vy = dy[key]
            if isinstance(vx, list):
                if len(vx) != len(vy) or any(abs(p - q) > TARGET_EPS for p, q in zip(vx, vy)):
                    return False
            elif vx != vy:
                return False
    return True


class MissionRunner:
    """The state machine of one mission (see the module docstring)."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.robot = robots.get_robot(mission.robot)
        self.index = -1  # phase index; -1: not started
        self.finished: str | None = None  # "done" | "failed"
        self.phase_start_ns = 0
        self.hold_since_ns: int | None = None
        self.state: RobotState | None = None
        self.objects: dict[str, list[float]] = {}
        self.hierarchy: list[TaskSpec] | None = None
        self.errors: dict[str, float] = {}
        self._start_xy: tuple[float, float] | None = None
        self._phase_start_xy: tuple[float, float] = (0.0, 0.0)
        self._missing: str | None = None
        self._waiting_since: int | None = None
        self._line_starts: dict[str, list[float]] = {}  # re-anchored base lines of this phase
        self._stuck_since: dict[str, int] = {}  # base lines whose base sits at their end beside the goal
        self.reanchored: list[str] = []  # what re-anchored, for the service's log (it clears the list)

    @property
    def phase(self) -> Phase | None:
        return self.mission.phases[self.index] if 0 <= self.index < len(self.mission.phases) else None

    @property
    def level_names(self) -> list[str]:
        phase = self.phase
        return [level.label for level in phase.levels] if phase else []

    def _context(self) -> _Context:
        return _Context(self._start_xy or (0.0, 0.0), self._phase_start_xy, self.objects,
                        [float(v) for v in self.robot.home_q[3:]], self.phase_start_ns,
                        dict(self._line_starts))  # fmt: skip

    def _enter(self, index: int, t_ns: int) -> None:
        self.index = index
        self.phase_start_ns = t_ns
        self.hold_since_ns = None
        self.errors = {}
        self._phase_start_xy = (float(self.state.base_pose[0]), float(self.state.base_pose[1]))
        self._line_starts, self._stuck_since = {}, {}

    # ------------------------------------------------------------------ inputs
    def update(self, t_ns: int, state: RobotState | None = None, objects: dict[str, list[float]] | None = None) -> Output:
        """Take a new state and/or object positions at time ``t_ns``; what to publish."""
        out = Output()
        if self.finished:
            return out
        if state is not None:
            if state.robot_name != self.robot.name:
                return out  # not our robot: the service logs it
            self.state = state
        if objects is not None:
            self.objects = dict(objects)
        if self.state is None:
            return out
        if self.index < 0:
            self._start_xy = (float(self.state.base_pose[0]), float(self.state.base_pose[1]))
            self._phase_start_xy = self._start_xy
            if not self._can_start(t_ns, out):
                return out
            self._enter(0, t_ns)
            drawn = f"; drawn targets: {'; '.join(self.mission.drawn)}" if self.mission.drawn else ""
            out.events.append(Event("started", f"mission {self.mission.id} for {self.mission.robot}: "
                                    f"{len(self.mission.phases)} phase(s), first {self.phase.name!r}{drawn}",
                                    self.level_names))  # fmt: skip
        self._step(t_ns, out)
        return out

    def _can_start(self, t_ns: int, out: Output) -> bool:
        """Whether the first phase's references resolve; fail once it waited longer than its timeout."""
        first = self.mission.phases[0]
        try:
            for level in first.levels:
                resolve_level(level, self._context())
        except MissingObject as exc:
            self._missing = str(exc)
            self._waiting_since = t_ns if self._waiting_since is None else self._waiting_since
            if (t_ns - self._waiting_since) / NS_PER_S > first.timeout_s:
                out.events += self.fail(f"mission did not start within {first.timeout_s:g} s: {exc}").events
            return False
        return True

    def check_timeout(self, t_ns: int) -> Output:
        """Fail the mission if the current phase timed out (call it periodically: states may stop coming)."""
        out = Output()
        if not self.finished and self.phase is not None:
            self._timeout(t_ns, out)
        return out

    # ------------------------------------------------------------------ logic
    def _step(self, t_ns: int, out: Output) -> None:
        phase = self.phase
        try:
            specs = [resolve_level(level, self._context()) for level in phase.levels]
        except MissingObject as exc:
            self._missing = str(exc)
            self._timeout(t_ns, out)
            return
        self._missing = None
        by_name = {spec.label: spec for spec in specs}
        self.errors = {name: level_error(by_name[name], self.state, self.robot) for name in phase.complete_when}
        if self._reanchor(t_ns, by_name, phase):
            specs = [resolve_level(level, self._context()) for level in phase.levels]
        if not _same(self.hierarchy, specs):
            self.hierarchy = specs
            out.hierarchy = specs
        within = all(self.errors[name] <= tol for name, tol in phase.complete_when.items())
        if not within:
            self.hold_since_ns = None
        elif self.hold_since_ns is None:
            self.hold_since_ns = t_ns
        if within and (t_ns - self.hold_since_ns) >= phase.hold_s * NS_PER_S - 1:
            self._complete(t_ns, out)
            return
        self._timeout(t_ns, out)

    def _reanchor(self, t_ns: int, by_name: dict[str, TaskSpec], phase: Phase) -> bool:
        """Re-anchor the base lines stuck at their end beside the goal (module docstring); whether any did."""
        base = np.asarray(self.state.base_pose[:2], dtype=float)
        changed = False
        for name, tol in phase.complete_when.items():
            spec = by_name[name]
            if not isinstance(spec, BaseLineTask) or self.errors[name] <= tol:
                self._stuck_since.pop(name, None)
                continue
            start, goal = np.asarray(spec.start, dtype=float), np.asarray(spec.goal, dtype=float)
            line = goal - start
            length = float(np.linalg.norm(line))
            at_end = length < 1e-9 or float(np.dot(base - start, line)) / length >= length - tol
            if not at_end:
                self._stuck_since.pop(name, None)
                continue
            since = self._stuck_since.setdefault(name, t_ns)
            if t_ns - since >= REANCHOR_S * NS_PER_S:
                self._line_starts[name] = [float(base[0]), float(base[1])]
                self._stuck_since.pop(name, None)
                self.reanchored.append(f"{name}: {self.errors[name]:.3f} m beside its goal at its end for "
                                       f"{REANCHOR_S:g} s; the line now starts at the base {np.round(base, 3).tolist()}")
                changed = True
        return changed

    def _describe_errors(self) -> str:
        phase = self.phase
        return ", ".join(f"{name} {self.errors[name]:.3f} (needs <= {tol:g})" for name, tol in phase.complete_when.items()
                         if name in self.errors)  # fmt: skip

    def _complete(self, t_ns: int, out: Output) -> None:
        phase = self.phase
        took = (t_ns - self.phase_start_ns) / NS_PER_S
        detail = f"phase {phase.name!r} complete after {took:.1f} s: {self._describe_errors()}"
        if self.index + 1 < len(self.mission.phases):
            self._enter(self.index + 1, t_ns)
            detail = f"{detail}; next phase {self.phase.name!r}"
            if phase.event != "task_switched":  # picked / placed, then the switch itself
                objects = [level.target.object for level in phase.levels
                           if isinstance(getattr(level, "target", None), ObjectRef)]  # fmt: skip
                what = f"object {objects[0]} {phase.event}" if objects else f"{phase.event} (a point, no object)"
                out.events.append(Event(phase.event, f"{what}; {detail}", self.level_names))
            out.events.append(Event("task_switched", detail, self.level_names))
            self._step(t_ns, out)  # publish the next hierarchy now
        else:
            self.finished = "done"
            out.events.append(Event("done", f"{detail}; mission {self.mission.id} done", []))

    def _timeout(self, t_ns: int, out: Output) -> None:
        phase = self.phase
        elapsed = (t_ns - self.phase_start_ns) / NS_PER_S
        if elapsed <= phase.timeout_s:
            return
        why = self._missing or self._describe_errors() or "no robot state"
        reason = f"phase {phase.name!r} timed out after {phase.timeout_s:g} s: {why}"
        self.finished = "failed"
        out.events.append(Event("failed", f"mission {self.mission.id} failed", self.level_names, reason))

    def fail(self, reason: str) -> Output:
        """End the mission as failed for a reason found outside the phase logic."""
        out = Output()
        if not self.finished:
            self.finished = "failed"
            out.events.append(Event("failed", f"mission {self.mission.id} failed", self.level_names, reason))
        return out


def within_reach_errors(mission: Mission) -> list[str]:
    """Reasons why the literal targets of ``mission`` cannot be reached by its robot (empty: all can)."""
    from services.sequencer.reach import reach_model

    reach = reach_model(mission.robot)
    robot = reach.model
    problems = []
    v_base = float(robot.v_max[0])
    for phase in mission.phases:
        for i, level in enumerate(phase.levels):
            where = f"phase {phase.name!r} level {level.label!r}"
            if isinstance(level, EELevel) and not isinstance(level.target, ObjectRef):
                why = (reach.check_base_target(level.target) if level.frame == "base"
                       else reach.check_world_height(level.target[2]))  # fmt: skip
                if why:
                    problems.append(f"{where}: {why}")
            if isinstance(level, BaseLineLevel) and level.cruise_speed > v_base + 1e-9:
                problems.append(f"{where}: cruise_speed {level.cruise_speed:g} m/s exceeds {robot.name}'s base "
                                f"speed limit {v_base:g} m/s")  # fmt: skip
            if isinstance(level, ArmPostureLevel) and level.target != "home":
                names = robot.joint_names[3:]
                if len(level.target) != len(names):
                    problems.append(f"{where}: target has {len(level.target)} values, {robot.name}'s arm has "
                                    f"{len(names)} joints {names}")  # fmt: skip
                else:
                    for name, v, a, b in zip(names, level.target, robot.q_min[3:], robot.q_max[3:]):
                        if not a <= v <= b:
                            problems.append(f"{where}: {name} = {v} is outside its limits [{a:.4g}, {b:.4g}]")
    return problems


def check_object_heights(mission: Mission, objects: dict[str, list[float]]) -> list[str]:
    """Reasons why objects the mission picks (at ``objects`` positions) cannot be reached."""
    from services.sequencer.reach import reach_model

    reach = reach_model(mission.robot)
    problems = []
    for phase in mission.phases:
        for level in phase.levels:
            if isinstance(level, EELevel) and isinstance(level.target, ObjectRef) and level.target.object in objects:
                z = objects[level.target.object][2] + level.target.offset[2]
                why = reach.check_world_height(z)
                if why:
                    problems.append(f"phase {phase.name!r}: object {level.target.object!r}: {why}")
    return problems


__all__ = [
    "Event", "MissingObject", "MissionRunner", "Output", "check_object_heights",
    "level_error", "resolve_level", "within_reach_errors",
]  # fmt: skip
