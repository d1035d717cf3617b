"""Run metrics from what the stack published; pure computation, no I/O.

Safety numbers come from the world's ground truth only (``WorldGroundTruth``: the people as they
really are and the robot's true configuration), never from the controller's view: the robot's
collision spheres (``robots.get_robot(name).sphere_centers_numeric(q)``) against each person's
vertical cylinder (planar distance, as the controller models people) and each static obstacle.

- clearance: distance between the robot's body (its spheres) and a person's cylinder; < 0 is a
  collision. ``collisions`` counts contact *episodes* (a person entering contact), ``collision_time_s``
  the time spent in contact;
- intimate space (Hall, 0.45 m): time during which some person's centre is within 0.45 m of the
  robot's body;
- each ground-truth sample stands for the time until the next one (at most :data:`MAX_SAMPLE_S`).

Solver numbers come from the controller's ``Plan`` stats, mission numbers from ``MissionEvent``
stamps (simulated time in simulation), command numbers from ``RobotCommand`` stamps.

Control steps, by what they executed (``steps``): each ``Plan``'s ``stats.step_kind`` (``solved``,
``partial``, ``unconverged``, ``rescue``, ``shifted``, ``brake``), and ``hold`` for each hold command
(``RobotCommand.source == "hold"``: the controller held the robot still without a solve and publishes
no plan for it; a repeated answer to the same tick, same stamp, is one step). ``fallback_steps``: every
step that was not ``solved``. ``steps_held_by_monitor``: the steps during which the driver's separation
monitor held the command back (:class:`MonitorLog`).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import robots
from schemas import MissionEvent, Plan, RobotCommand, RobotState, SafetyStatus, StaticObstacles, WorldGroundTruth
from schemas.plan import STEP_KINDS

INTIMATE_SPACE_M = 0.45
#: Version of :meth:`RunMetrics.state` (a restarted evaluator only takes a state of this version).
#: 2: step kinds, step times, the separation monitor's statuses.
STATE_VERSION = 2
#: The step kind of a hold command (the controller sends no plan for it).
HOLD = "hold"
#: The driver's safety states in which a command is being held back (slowed or stopped).
HOLDING_STATES = ("slowing", "stopping", "stopped")
#: Longest time one ground-truth sample is taken to stand for, s.
MAX_SAMPLE_S = 0.5
NS_PER_S = 1e9


@dataclass
class MissionLog:
    """The mission as its events tell it; events may come late and out of order (from the sequencer's
    history), each counted once."""

    mission_id: str = ""
    status: str = "not started"  # not started | running | done | failed
    started_ns: int | None = None
    ended_ns: int | None = None
    started_wall: float | None = None
    ended_wall: float | None = None
    reason: str = ""
    events: list[dict[str, Any]] = field(default_factory=list)
    _seen: set[tuple[str, int, int]] = field(default_factory=set, repr=False)

    def on_event(self, ev: MissionEvent, wall: float) -> bool:
        """Take one event; False if it was seen already (same kind, stamp and sequence number)."""
        ident = (ev.event, ev.stamp_ns, ev.seq)
        if ident in self._seen:
            return False
        self._seen.add(ident)
        self.events.append({"t_s": ev.stamp_ns / NS_PER_S, "event": ev.event, "detail": ev.detail[:300],
                            "seq": ev.seq})  # fmt: skip
        self.events.sort(key=lambda e: (e["t_s"], e.get("seq") or 0))
        self.mission_id = ev.mission_id
        if ev.event == "started" and (self.started_ns is None or ev.stamp_ns < self.started_ns):
            self.started_ns, self.started_wall = ev.stamp_ns, wall
        elif ev.event in ("done", "failed") and self.ended_ns is None:
            self.ended_ns, self.ended_wall, self.status = ev.stamp_ns, wall, ev.event
            self.reason = ev.reason or ""
        if self.ended_ns is None and self.started_ns is not None:
            self.status = "running"
        return True

    @property
    def has_start(self) -> bool:
        return self.started_ns is not None

    @property
    def time_s(self) -> float | None:
        if self.started_ns is None or self.ended_ns is None:
            return None
        return (self.ended_ns - self.started_ns) / NS_PER_S

    @property
    def wall_s(self) -> float | None:
        if self.started_wall is None or self.ended_wall is None:
            return None
        return self.ended_wall - self.started_wall

    def state(self) -> dict[str, Any]:
        return {"mission_id": self.mission_id, "status": self.status, "started_ns": self.started_ns,
                "ended_ns": self.ended_ns, "started_wall": self.started_wall, "ended_wall": self.ended_wall,
                "reason": self.reason, "events": self.events, "seen": sorted(self._seen)}  # fmt: skip

    def restore(self, data: dict[str, Any]) -> None:
        for name in ("mission_id", "status", "started_ns", "ended_ns", "started_wall", "ended_wall", "reason"):
            setattr(self, name, data[name])
        self.events = list(data["events"])
        self._seen = {(str(k), int(t), int(q)) for k, t, q in data["seen"]}


class SafetyLog:
    """Clearances from ground truth (see the module docstring)."""

    def __init__(self, robot_name: str | None = None) -> None:
        self.robot = robots.get_robot(robot_name) if robot_name else None
        self.obstacles = np.zeros((0, 3))
        self.samples = 0
        self.last_ns: int | None = None
        self.min_human = math.inf
        self.min_obstacle = math.inf
        self.collisions = 0
        self.obstacle_collisions = 0
        self.collision_time_s = 0.0
        self.intimate_time_s = 0.0
        self._in_contact: set[int] = set()
        self._obstacle_contact: set[int] = set()
        self._pending: tuple[bool, bool] | None = None  # the last sample: (in contact, in intimate space)

    def set_robot(self, name: str) -> None:
        if self.robot is None:
            self.robot = robots.get_robot(name)

    def on_obstacles(self, msg: StaticObstacles) -> None:
        self.obstacles = np.array([(o.center[0], o.center[1], o.radius) for o in msg.obstacles]).reshape(-1, 3)

    def clearances(self, q: np.ndarray, humans: np.ndarray,
                   radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
        """Per person: body-to-cylinder clearance and body-to-centre distance; per obstacle: clearance."""
        centers = self.robot.sphere_centers_numeric(q)
        sphere_r = np.asarray(self.robot.sphere_radii, dtype=float)
        cx, cy = centers[0], centers[1]
        to_centre = np.array([np.min(np.hypot(cx - x, cy - y) - sphere_r) for x, y in humans]).reshape(-1)
        to_obst = np.array([np.min(np.hypot(cx - x, cy - y) - sphere_r - r) for x, y, r in self.obstacles]).reshape(-1)
        return to_centre - radii, to_centre, to_obst

    def on_ground_truth(self, gt: WorldGroundTruth) -> None:
        if self.robot is None or (self.last_ns is not None and gt.sim_time_ns <= self.last_ns):
            return
        if len(gt.robot_q) != self.robot.nq:
            return
        dt = 0.0 if self.last_ns is None else min((gt.sim_time_ns - self.last_ns) / NS_PER_S, MAX_SAMPLE_S)
        self._account(dt)
        self.last_ns = gt.sim_time_ns
        self.samples += 1
        humans = np.array([h.position for h in gt.humans], dtype=float).reshape(-1, 2)
        radii = np.array([h.radius for h in gt.humans], dtype=float)
        clear, centre, obst = self.clearances(np.asarray(gt.robot_q, dtype=float), humans, radii)
        ids = [h.human_id for h in gt.humans]
        contact = {hid for hid, c in zip(ids, clear) if c < 0}
        self.collisions += len(contact - self._in_contact)
        self._in_contact = contact
        o_contact = {i for i, c in enumerate(obst) if c < 0}
        self.obstacle_collisions += len(o_contact - self._obstacle_contact)
        self._obstacle_contact = o_contact
        if clear.size:
            self.min_human = min(self.min_human, float(clear.min()))
        if obst.size:
            self.min_obstacle = min(self.min_obstacle, float(obst.min()))
        self._pending = (bool(contact), bool(centre.size and centre.min() < INTIMATE_SPACE_M))

    _STATE = ("samples", "last_ns", "min_human", "min_obstacle", "collisions", "obstacle_collisions",
              "collision_time_s", "intimate_time_s")

    def state(self) -> dict[str, Any]:
        """What :meth:`restore` needs to go on where this log stopped (JSON-ready; inf as None)."""
        out = {name: getattr(self, name) for name in self._STATE}
        out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
        return out | {"robot": self.robot.name if self.robot else None, "in_contact": sorted(self._in_contact),
                      "obstacle_contact": sorted(self._obstacle_contact),
                      "pending": list(self._pending) if self._pending else None}  # fmt: skip

    def restore(self, data: dict[str, Any]) -> None:
        for name in self._STATE:
            value = data[name]
            setattr(self, name, math.inf if value is None and name.startswith("min_") else value)
        if data.get("robot"):
            self.set_robot(data["robot"])
        self._in_contact, self._obstacle_contact = set(data["in_contact"]), set(data["obstacle_contact"])
        self._pending = tuple(data["pending"]) if data.get("pending") else None

    def _account(self, dt: float) -> None:
        """Credit the previous sample with the time until this one."""
        if self._pending is None:
            return
        contact, intimate = self._pending
        self.collision_time_s += dt if contact else 0.0
        self.intimate_time_s += dt if intimate else 0.0


class SolverLog:
    """Step times, statuses and step kinds from the controller's plans; commands and holds from its
    commands; when each step ran (for :meth:`MonitorLog.held_steps`)."""

    def __init__(self) -> None:
        self.step_ms: list[float] = []
        self.statuses: Counter[str] = Counter()
        self.kinds: Counter[str] = Counter()  # plans by step_kind
        self.methods: Counter[str] = Counter()
        self.options: Counter[str] = Counter()  # plans per named non-paper option (Plan.options)
        self.commands = 0
        self.holds = 0  # hold commands, a repeated answer to a tick included
        self.hold_steps = 0  # hold commands of distinct stamps
        self.sources: Counter[str] = Counter()
        self.last_command_ns: int | None = None
        self.last_hold_ns: int | None = None
        self.max_gap_s = 0.0
        self.step_times: list[tuple[int, int]] = []  # (stamp_ns, dt_ns) of every step: plans and holds

    def on_plan(self, plan: Plan) -> None:
        self.step_ms.append(plan.stats.total_ms)
        self.statuses[plan.stats.status] += 1
        self.methods[plan.method] += 1
        self.options.update(plan.options)
        if plan.stats.step_kind != HOLD:  # a hold is counted from its command
            self.kinds[plan.stats.step_kind] += 1
            self.step_times.append((plan.stamp_ns, round(plan.dt * NS_PER_S)))

    def on_command(self, cmd: RobotCommand) -> None:
        self.commands += 1
        self.sources[cmd.source] += 1
        if cmd.source == HOLD:
            self.holds += 1
            if cmd.stamp_ns != self.last_hold_ns:
                self.hold_steps += 1
                self.step_times.append((cmd.stamp_ns, round(cmd.dt * NS_PER_S)))
            self.last_hold_ns = cmd.stamp_ns
        if self.last_command_ns is not None and cmd.stamp_ns > self.last_command_ns:
            self.max_gap_s = max(self.max_gap_s, (cmd.stamp_ns - self.last_command_ns) / NS_PER_S)
        if self.last_command_ns is None or cmd.stamp_ns > self.last_command_ns:
            self.last_command_ns = cmd.stamp_ns

    def steps(self) -> dict[str, int]:
        """Control steps per kind, every kind listed (0 if none)."""
        return {kind: self.hold_steps if kind == HOLD else self.kinds.get(kind, 0) for kind in STEP_KINDS}

    def state(self) -> dict[str, Any]:
        return {"step_ms": [round(x, 3) for x in self.step_ms], "statuses": dict(self.statuses),
                "kinds": dict(self.kinds), "methods": dict(self.methods), "options": dict(self.options),
                "commands": self.commands,
                "holds": self.holds, "hold_steps": self.hold_steps, "sources": dict(self.sources),
                "last_command_ns": self.last_command_ns, "last_hold_ns": self.last_hold_ns,
                "max_gap_s": self.max_gap_s, "step_times": [list(t) for t in self.step_times]}  # fmt: skip

    def restore(self, data: dict[str, Any]) -> None:
        self.step_ms = [float(x) for x in data["step_ms"]]
        self.statuses, self.methods = Counter(data["statuses"]), Counter(data["methods"])
        self.kinds = Counter(data["kinds"])
        self.options = Counter(data.get("options", {}))
        self.commands, self.holds, self.hold_steps = int(data["commands"]), int(data["holds"]), int(data["hold_steps"])
        self.sources = Counter(data["sources"])
        self.last_command_ns, self.max_gap_s = data["last_command_ns"], float(data["max_gap_s"])
        self.last_hold_ns = data["last_hold_ns"]
        self.step_times = [(int(t), int(dt)) for t, dt in data["step_times"]]

    def percentile(self, q: float) -> float | None:
        return float(np.percentile(self.step_ms, q)) if self.step_ms else None


def monitor_substeps(status: SafetyStatus) -> tuple[int, int] | None:
    """``(intervened_substeps, substeps)`` of a ``SafetyStatus``: the driver's 10 ms substeps since it
    started in which the separation monitor changed the commanded velocity, and all of them; None if the
    status does not count them (``substeps`` 0, or a driver from before the counters)."""
    intervened, substeps = getattr(status, "intervened_substeps", None), getattr(status, "substeps", None)
    if isinstance(intervened, int) and isinstance(substeps, int) and substeps > 0:
        return intervened, substeps
    return None


class MonitorLog:
    """When the driver's speed-and-separation monitor held commands back, from ``SafetyStatus`` (and
    ``RobotState``, for a driver without substep counters).

    A status describes the driver's tick that ended at its stamp, and the driver publishes one on every
    change of state and periodically. A control step stamped ``t`` with period ``dt`` ran its command over
    ``(t, t + dt]``; it was held by the monitor if

    - the driver counts substeps (some status has ``substeps`` > 0, :func:`monitor_substeps`): the monitor
      changed the velocity in a substep between a status and the one before it (``intervened_substeps``
      grew), and that stretch overlaps the step;
    - else (a driver without the counters), by state: a status stamped in ``(t, t + dt]`` (with none in
      it, the last one before) is ``slowing``, ``stopping`` or ``stopped`` and not the watchdog's. The
      status is the watchdog's (supervisor's) while it overrides the command, else the monitor's;
      ``RobotState.mode`` follows the watchdog only (``running`` while it lets the command through), so a
      holding status stamped like a non-running robot state is the watchdog's.

    ``time_share``: ``intervened_substeps / substeps`` of the newest counts (since the driver started).
    """

    def __init__(self) -> None:
        self.stamps: list[int] = []
        self.states: list[str] = []
        self.intervened: list[int] = []  # intervened_substeps of each status (0 if it has none)
        self.counting = False  # some status counted substeps: the driver has the counters
        self.watchdog_runs: list[list[int]] = []  # [first, last] stamps of consecutive non-running robot states
        self._in_run = False
        self.substeps: tuple[int, int] | None = None  # the newest (intervened_substeps, substeps)
        self._newest_counted_ns = -1

    def on_safety(self, status: SafetyStatus) -> None:
        counts = monitor_substeps(status)
        self.stamps.append(status.stamp_ns)
        self.states.append(status.state)
        self.intervened.append(int(getattr(status, "intervened_substeps", 0) or 0))
        self.counting |= counts is not None
        if counts is not None and (self.substeps is None or status.stamp_ns >= self._newest_counted_ns):
            self.substeps, self._newest_counted_ns = counts, status.stamp_ns

    def on_state(self, state: RobotState) -> None:
        if state.mode == "running":
            self._in_run = False
        elif self._in_run and state.stamp_ns >= self.watchdog_runs[-1][1]:
            self.watchdog_runs[-1][1] = state.stamp_ns
        else:
            self.watchdog_runs.append([state.stamp_ns, state.stamp_ns])
            self._in_run = True

    def _watchdog_at(self, stamps: np.ndarray) -> np.ndarray:
        out = np.zeros(len(stamps), dtype=bool)
        for first, last in self.watchdog_runs:
            out |= (stamps >= first) & (stamps <= last)
        return out

    def held_steps(self, step_times: list[tuple[int, int]]) -> int:
        """How many of the steps ``(stamp_ns, dt_ns)`` the monitor held back (see the class docstring)."""
        if not self.stamps or not step_times:
            return 0
        order = np.argsort(np.asarray(self.stamps, dtype=np.int64), kind="stable")
        stamps = np.asarray(self.stamps, dtype=np.int64)[order]
        times = np.asarray(step_times, dtype=np.int64).reshape(-1, 2)
        start, end = times[:, 0], times[:, 0] + times[:, 1]
        lo = np.searchsorted(stamps, start, side="right")  # the first status after the step's start
        if self.counting:
            counts = np.asarray(self.intervened, dtype=np.int64)[order]
            grew = np.diff(counts, prepend=0)
            flags = np.where(grew >= 0, grew, counts) > 0  # a restarted driver counts from 0 again
            # the statuses whose stretch (previous stamp, stamp] overlaps (start, end]: lo .. the first at/after end
            # (no status after the start yet: hi == lo, not held)
            hi = np.minimum(np.searchsorted(stamps, end, side="left"), len(stamps) - 1) + 1
        else:
            flags = np.isin(np.asarray(self.states)[order], HOLDING_STATES) & ~self._watchdog_at(stamps)
            hi = np.searchsorted(stamps, end, side="right")  # past the last status at or before the end
        before = np.concatenate([[0], np.cumsum(flags)])  # flagged statuses among the first i
        inside = before[hi] - before[lo] > 0
        if self.counting:
            return int(np.sum(inside))
        previous = np.where(lo > 0, flags[np.maximum(lo - 1, 0)], False)
        return int(np.sum(np.where(hi > lo, inside, previous)))

    def time_share(self) -> float | None:
        """The share of the driver's substeps in which the monitor changed the command (None: not counted)."""
        return None if self.substeps is None else self.substeps[0] / self.substeps[1]

    def state(self) -> dict[str, Any]:
        return {"stamps": self.stamps, "states": self.states, "intervened": self.intervened,
                "counting": self.counting, "watchdog_runs": self.watchdog_runs, "in_run": self._in_run,
                "substeps": list(self.substeps) if self.substeps else None,
                "newest_counted_ns": self._newest_counted_ns}  # fmt: skip

    def restore(self, data: dict[str, Any]) -> None:
        self.stamps, self.states = [int(t) for t in data["stamps"]], [str(s) for s in data["states"]]
        self.intervened, self.counting = [int(c) for c in data["intervened"]], bool(data["counting"])
        if not len(self.stamps) == len(self.states) == len(self.intervened):
            raise ValueError("monitor: stamps, states and intervened differ in length")
        self.watchdog_runs = [[int(a), int(b)] for a, b in data["watchdog_runs"]]
        self._in_run = bool(data["in_run"])
        counts = data["substeps"]
        self.substeps = (int(counts[0]), int(counts[1])) if counts else None
        self._newest_counted_ns = int(data["newest_counted_ns"])


class RunMetrics:
    """Everything the evaluator accumulates, and the summary it writes."""

    def __init__(self, robot_name: str | None = None, labels: dict[str, str] | None = None) -> None:
        self.labels = dict(labels or {})
        self.mission = MissionLog()
        self.safety = SafetyLog(robot_name)
        self.solver = SolverLog()
        self.monitor = MonitorLog()
        self.interventions = 0
        self.safety_states: Counter[str] = Counter()
        self._last_safety = ""
        self.started_wall = time.monotonic()

    def on_safety(self, status: SafetyStatus) -> None:
        self.monitor.on_safety(status)
        self.interventions = max(self.interventions, status.interventions)
        if status.state != self._last_safety:
            self.safety_states[status.state] += 1
            self._last_safety = status.state

    def on_state(self, state: RobotState) -> None:
        self.monitor.on_state(state)

    def on_event(self, ev: MissionEvent) -> bool:
        """Take a mission event (live or from the sequencer's history); False if already counted."""
        return self.mission.on_event(ev, time.monotonic())

    def state(self) -> dict[str, Any]:
        """Everything accumulated so far (JSON-ready): a restarted evaluator goes on from it (:meth:`restore`)."""
        return {"version": STATE_VERSION, "labels": self.labels, "mission": self.mission.state(),
                "safety": self.safety.state(), "solver": self.solver.state(), "monitor": self.monitor.state(),
                "interventions": self.interventions,
                "safety_states": dict(self.safety_states), "last_safety": self._last_safety,
                "started_wall": self.started_wall}  # fmt: skip

    def restore(self, data: dict[str, Any]) -> None:
        """Go on from a :meth:`state` (``ValueError`` naming what is wrong if it does not fit)."""
        if not isinstance(data, dict) or data.get("version") != STATE_VERSION:
            raise ValueError(f"evaluator state: version {data.get('version') if isinstance(data, dict) else None!r}, "
                             f"expected {STATE_VERSION}")  # fmt: skip
        try:
            self.mission.restore(data["mission"])
            self.safety.restore(data["safety"])
            self.solver.restore(data["solver"])
            self.monitor.restore(data["monitor"])
            self.interventions = int(data["interventions"])
            self.safety_states = Counter(data["safety_states"])
            self._last_safety = str(data["last_safety"])
            self.started_wall = float(data["started_wall"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"evaluator state: {type(exc).__name__}: {exc}") from None

    def summary(self) -> dict[str, Any]:
        """The run's numbers (JSON-ready; distances None when nothing was measured)."""
        s, m, v = self.safety, self.mission, self.solver
        steps = v.steps()
        share = self.monitor.time_share()

        def finite(x: float) -> float | None:
            return round(x, 4) if math.isfinite(x) else None

        def ms(x: float | None) -> float | None:
            return None if x is None else round(x, 1)

        return {
            **self.labels,
            "robot": s.robot.name if s.robot else None,
            "mission_id": m.mission_id,
            "mission_status": m.status,
            "mission_time_s": None if m.time_s is None else round(m.time_s, 2),
            "mission_reason": m.reason,
            "collisions": s.collisions,
            "collision_time_s": round(s.collision_time_s, 2),
            "obstacle_collisions": s.obstacle_collisions,
            "min_human_distance_m": finite(s.min_human),
            "min_obstacle_distance_m": finite(s.min_obstacle),
            "time_in_intimate_space_s": round(s.intimate_time_s, 2),
            "intimate_space_m": INTIMATE_SPACE_M,
            "solver_p50_ms": ms(v.percentile(50)),
            "solver_p95_ms": ms(v.percentile(95)),
            "solver_max_ms": ms(max(v.step_ms) if v.step_ms else None),
            "solver_steps": len(v.step_ms),
            "solver_statuses": dict(v.statuses),
            "method_options": sorted(v.options),
            "steps": steps,
            "fallback_steps": sum(n for kind, n in steps.items() if kind != "solved"),
            "steps_held_by_monitor": self.monitor.held_steps(v.step_times),
            "monitor_time_share": None if share is None else round(share, 4),
            "commands": v.commands,
            "holds": v.holds,
            "command_sources": dict(v.sources),
            "max_command_gap_s": round(v.max_gap_s, 3),
            "driver_interventions": self.interventions,
            "ground_truth_samples": s.samples,
            "sim_time_s": None if s.last_ns is None else round(s.last_ns / NS_PER_S, 2),
            "mission_wall_time_s": None if m.wall_s is None else round(m.wall_s, 1),
            "wall_time_s": round(time.monotonic() - self.started_wall, 1),
            "mission_events": m.events,
        }
