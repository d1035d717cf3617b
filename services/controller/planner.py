"""One control step from wire messages to wire messages, around the core ``sm2ith.controller.Controller``.

:meth:`Planner.step` converts the inputs (:mod:`services.controller.convert`), runs the core and
returns the ``RobotCommand`` (and the ``Plan``) to publish. It never returns an unsafe command:

- no task hierarchy yet, a rejected input (tracks, obstacles, hierarchy) or a failing core step:
  a **hold** — a synchronized stop from the measured velocity, within the deceleration limits
  (the core then starts cold on the next solve);
- human tracks stamped more than ``tracks_max_age_s`` before the robot state (the tracker is down or
  frozen): a hold too — the robot does not drive on where people were;
- a robot state that cannot be used: nothing (no command can be planned from it; the driver's
  watchdog stops the robot).

No I/O: the service feeds it and publishes what it returns.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import robots
from schemas import HumanPredictions, HumanTracks, RobotCommand, RobotState, StaticObstacles, TaskHierarchy
from schemas import Plan as PlanMessage
from services.controller.convert import (
    InputRejected, at_time, braking_command, command_message, humans_input, obstacles_input, plan_message,
    robot_state_input, tasks_input,
)  # fmt: skip
from sm2ith.config import ControllerConfig
from sm2ith.controller import Controller
from sm2ith.tasks import ArmPostureTask, BasePathTask, BasePositionTask, EEPositionTask, Task
from sm2ith.validation import InvalidInput

log = logging.getLogger("sm2ith.controller")

#: Tracks older than this (vs the robot state) are not planned with: the robot holds. The tracker runs at
#: the mocap rate (50 Hz real time, every tick in lockstep), so 0.5 s is many missed frames.
DEFAULT_TRACKS_MAX_AGE_S = 0.5


@dataclass(frozen=True)
class StepInputs:
    """What one step plans with (``predictions`` only if stamped like ``tracks``)."""

    state: RobotState
    tracks: HumanTracks | None = None
    predictions: HumanPredictions | None = None
    obstacles: StaticObstacles | None = None
    hierarchy: TaskHierarchy | None = None


@dataclass
class StepResult:
    """What to publish after a step: the command (None: nothing can be commanded) and the plan."""

    command: RobotCommand | None
    plan: PlanMessage | None = None
    held: str = ""  # why the robot was held still ("": it was not)
    prediction_source: str = "tracks"
    solve_ms: float = 0.0
    fallback: str = "none"


@dataclass
class PlannerCounters:
    steps: int = 0
    solved: int = 0
    holds: int = 0
    rejected: int = 0
    fallbacks: dict[str, int] = field(default_factory=dict)


class Planner:
    """The core controller for one robot and method, fed with wire messages (see the module docstring)."""

    def __init__(self, config: ControllerConfig, tracks_max_age_s: float = DEFAULT_TRACKS_MAX_AGE_S) -> None:
        if not tracks_max_age_s > 0:
            raise ValueError(f"tracks_max_age_s must be > 0, got {tracks_max_age_s!r}")
        self.config = config
        self.tracks_max_age_ns = round(tracks_max_age_s * 1e9)
        self.robot = robots.get_robot(config.robot)
        self.core = Controller(config, robot=self.robot)
        self.counters = PlannerCounters()
        self._tasks_key: tuple | None = None
        self._tasks: list[Task] | None = None
        self._held = True
        self._detour = ""

    @property
    def source_prefix(self) -> str:
        return f"{self.config.method}/{self.config.backend}"

    def reset(self) -> None:
        """Forget the previous plan (e.g. the world restarted)."""
        self.core.reset()
        self._held = True

    # ------------------------------------------------------------------ solvers ahead of time
    def standard_hierarchies(self) -> list[list[Task]]:
        """Task structures the missions use (pick/place, return, banner, cup), to build ahead of time."""
        r = self.robot
        home = tuple(float(v) for v in r.home_q[3:])
        ee_world = EEPositionTask(target=(0.0, 0.0, float(r.ee_position(r.home_q)[2])))
        ee_base = EEPositionTask(target=tuple(float(v) for v in r.ee_position_base(r.home_q).full().ravel()),
                                 frame="base")  # fmt: skip
        line = BasePathTask(start=(0.0, 0.0), goal=(1.0, 0.0), cruise_speed=0.2,
                            heading_weight=0.3 if r.base_kind == "diff_drive" else 0.0)  # fmt: skip
        return [[ee_world], [BasePositionTask(target=(0.0, 0.0)), ArmPostureTask(posture=home)],
                [ee_base, line], [line, ee_base]]

    def prebuild(self) -> list[str]:
        """Build the solvers of :meth:`standard_hierarchies` now; one line per structure (or failure)."""
        lines = []
        for tasks in self.standard_hierarchies():
            name = " > ".join(t.describe() for t in tasks)
            try:
                self.core.hierarchy(tasks)
                lines.append(f"built {name}")
            except Exception as exc:  # noqa: BLE001 - a structure that cannot be built is built (and reported) later
                lines.append(f"could not build {name}: {exc!r}")
        return lines

    # ------------------------------------------------------------------ one step
    def _tasks_for(self, hierarchy: TaskHierarchy) -> list[Task]:
        key = (hierarchy.mission_id, tuple(spec.model_dump_json() for spec in hierarchy.levels))
        if key != self._tasks_key:
            self._tasks = tasks_input(hierarchy, self.robot, self.config.validation)
            self._tasks_key = key
            log.info("task hierarchy %s: %s", hierarchy.mission_id, " > ".join(t.describe() for t in self._tasks))
        return self._tasks  # type: ignore[return-value]

    def hold(self, state: RobotState, stamp_ns: int, why: str, source: str = "tracks") -> StepResult:
        """A synchronized stop from the measured velocity (the next solve starts cold)."""
        self.counters.holds += 1
        if not self._held:
            self.core.reset()
        self._held = True
        command = braking_command(self.robot, state.nu, stamp_ns, self.config.dt, self.config.N, source="hold")
        return StepResult(command, None, held=why, prediction_source=source, fallback="hold")

    def step(self, inputs: StepInputs, stamp_ns: int, plan_seq: int = 0) -> StepResult:
        """Plan from ``inputs``; the command is stamped ``stamp_ns`` (the time the state was measured)."""
        c = self.config
        self.counters.steps += 1
        try:
            state = robot_state_input(inputs.state, self.robot, c.validation)
        except InputRejected as exc:
            self.counters.rejected += 1
            return StepResult(None, held=f"robot state rejected: {exc}")
        source = "tracks"
        if inputs.tracks is not None and inputs.state.stamp_ns - inputs.tracks.stamp_ns > self.tracks_max_age_ns:
            age_s = (inputs.state.stamp_ns - inputs.tracks.stamp_ns) * 1e-9
            return self.hold(inputs.state, stamp_ns, f"human tracks are {age_s:.2f} s older than the robot state "
                             f"(limit {self.tracks_max_age_ns * 1e-9:g} s): tracker down?", source)  # fmt: skip
        try:
            humans = humans_input(inputs.tracks, inputs.predictions, state.q[:2], c.max_humans, c.validation)
            source = humans.source
            obstacles = obstacles_input(inputs.obstacles, c.validation)
            if inputs.hierarchy is None:
                return self.hold(inputs.state, stamp_ns, "no task hierarchy yet", source)
            tasks = at_time(self._tasks_for(inputs.hierarchy), inputs.hierarchy, inputs.state.stamp_ns)
        except InputRejected as exc:
            self.counters.rejected += 1
            return self.hold(inputs.state, stamp_ns, f"input rejected: {exc}", source)
        try:
            out = self.core.step(state, humans.states, obstacles, tasks)
        except InvalidInput as exc:
            self.counters.rejected += 1
            return self.hold(inputs.state, stamp_ns, f"the core rejected an input: {exc}", source)
        except Exception as exc:  # noqa: BLE001 - a core failure holds the robot, never crashes the service
            log.debug("core step failed", exc_info=True)
            return self.hold(inputs.state, stamp_ns, f"core step failed: {exc!r}", source)
        self._held = False
        self.counters.solved += 1
        if out.stats.detour != self._detour:
            self._detour = out.stats.detour
            log.info("%s", self._detour or "detour over: the base tasks' way is clear")
        fallback = out.stats.fallback
        self.counters.fallbacks[fallback] = self.counters.fallbacks.get(fallback, 0) + 1
        try:
            plan = plan_message(out, stamp_ns, self.robot.name, c.method, humans.track_ids, c.backend,
                                self.counters.solved, c.method_options())  # fmt: skip
            command = command_message(out, stamp_ns, self.robot.name, f"{self.source_prefix}/pred:{source}", plan_seq)
        except ValueError as exc:  # a plan the wire refuses (should not happen): hold
            return self.hold(inputs.state, stamp_ns, f"plan not publishable: {exc}", source)
        return StepResult(command, plan, prediction_source=source, solve_ms=out.stats.total_ms, fallback=fallback)
