"""The world service: runs :class:`~services.world.sim.WorldSim` on Zenoh and owns simulated time.

Two modes (docs/closed_loop.md):

- real time (``--realtime``, the default): simulated time advances at ``--rate`` times the wall
  clock; every physics step publishes a ``WorldClock`` (``step`` counts physics steps), every mocap
  frame its detections at once, every control period the ground truth, obstacles and objects;
- lockstep (``--lockstep``): one control period per step ``k``. The world publishes
  ``WorldClock(k, t_k)``, the period's mocap frames (the last stamped ``t_k``), the obstacles and
  the objects; it then waits until it holds a ``RobotCommand`` **and** a ``RobotState`` stamped
  ``t_k`` (re-publishing the tick and its frames every ``--resend-s`` wall seconds for late joiners:
  the tracker drops frames it has already fused), publishes
  the ground truth at ``t_k`` (people and the robot at ``t_k``), applies the mission events received
  and integrates to ``t_{k+1}`` with the robot base moving as the state at ``t_k`` says. After
  ``--grace-s`` wall seconds without an answer (``--start-timeout-s`` for step 0) it advances anyway,
  logs a warning and marks itself degraded for the rest of the run. In lockstep every output is
  published with congestion control BLOCK (:mod:`services.world.reliable`): nothing is dropped.

In real time, ``--start-after controller`` holds simulated time at 0 (re-publishing the first tick every
``--resend-s``) until the named services report ``running`` in their heartbeats, at most
``--start-timeout-s``: the people then start walking when the robot can move, as in lockstep, instead
of while the controller still builds its solvers (measured: ~6 s of a run).
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import deque
from collections.abc import Sequence

from schemas import (
    HumanDetections,
    MissionEvent,
    RobotCommand,
    RobotState,
    ServiceHeartbeat,
    StaticObstacles,
    WorldClock,
    WorldGroundTruth,
    WorldObjects,
)
from services.launcher.scenario import split_names
from services.runtime import Node, ServiceConfig, SimClock, Topic, run_node, service_parser
from services.runtime.cli import non_negative_int, positive_float
from services.runtime.clock import NS_PER_S
from services.runtime.pubsub import RateLimitedLog
from services.scene import SceneError
from services.world.config import RobotStart, WorldSection, load_world
from services.world.sim import Frame, WorldSim

SERVICE = "world"
#: How often (sim seconds) the world logs a progress line.
LOG_EVERY_S = 10.0


class Inbox:
    """What the world has received, shared between Zenoh callbacks and the stepping loop."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.state: RobotState | None = None
        self.command_stamp_ns = -1
        self.events: deque[MissionEvent] = deque(maxlen=1000)

    def put_state(self, state: RobotState) -> None:
        with self._cond:
            if self.state is None or state.stamp_ns >= self.state.stamp_ns:
                self.state = state
            self._cond.notify_all()

    def put_command(self, command: RobotCommand) -> None:
        with self._cond:
            self.command_stamp_ns = max(self.command_stamp_ns, command.stamp_ns)
            self._cond.notify_all()

    def put_event(self, event: MissionEvent) -> None:
        with self._cond:
            self.events.append(event)

    def take_events(self) -> list[MissionEvent]:
        with self._cond:
            events = list(self.events)
            self.events.clear()
        return events

    def answered(self, t_ns: int) -> bool:
        """True once a command and a robot state stamped ``t_ns`` (or later) are in."""
        return self.command_stamp_ns >= t_ns and self.state is not None and self.state.stamp_ns >= t_ns

    def wait_answer(self, t_ns: int, timeout_s: float, stop: threading.Event, resend_s: float, resend) -> bool:
        """Block until :meth:`answered` (True), ``timeout_s`` wall seconds pass or ``stop`` is set (False).

        Calls ``resend()`` every ``resend_s`` wall seconds while waiting.
        """
        deadline = time.monotonic() + timeout_s
        next_resend = time.monotonic() + resend_s
        with self._cond:
            while not self.answered(t_ns):
                now = time.monotonic()
                if stop.is_set() or now >= deadline:
                    return False
                if now >= next_resend:
                    self._cond.release()
                    try:
                        resend()
                    finally:
                        self._cond.acquire()
                    next_resend = now + resend_s
                self._cond.wait(min(deadline, next_resend, now + 0.05) - now)
            return True


class StartGate:
    """Which of ``names`` have not yet reported ``running`` in a heartbeat (real time's start)."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self.waiting = set(self.names)
        self._ready = threading.Event()
        if not self.waiting:
            self._ready.set()
        self._lock = threading.Lock()

    def on_heartbeat(self, beat: ServiceHeartbeat) -> None:
        if beat.state != "running":
            return
        with self._lock:
            self.waiting.discard(beat.service)
            if not self.waiting:
                self._ready.set()

    def wait(self, timeout_s: float, stop: threading.Event, resend_s: float, resend) -> bool:
        """Block until every named service has reported running (True), ``timeout_s`` wall seconds pass or
        ``stop`` is set (False); ``resend()`` every ``resend_s`` meanwhile."""
        deadline = time.monotonic() + timeout_s
        while not self._ready.wait(min(resend_s, max(0.0, deadline - time.monotonic()))):
            if stop.is_set() or time.monotonic() >= deadline:
                return False
            resend()
        return True


class WorldService:
    """The world's publishers, subscriptions and stepping loops around one :class:`WorldSim`."""

    def __init__(self, node: Node, sim: WorldSim, args: argparse.Namespace) -> None:
        self.node = node
        self.sim = sim
        self.args = args
        self.clock: SimClock = node.clock  # type: ignore[assignment]
        self.lockstep = bool(args.lockstep)
        self.inbox = Inbox()
        self.degraded_steps = 0
        self._reject_log = RateLimitedLog(node.log, node.config.reject_log_s)
        # lockstep: nothing may be dropped (determinism); real time: a lagging receiver loses old data
        self._pub_clock = node.publisher(WorldClock, reliable=self.lockstep)
        self._pub_detections = node.publisher(HumanDetections, reliable=self.lockstep)
        self._pub_truth = node.publisher(WorldGroundTruth, reliable=self.lockstep)
        self._pub_obstacles = node.publisher(StaticObstacles, reliable=self.lockstep)
        self._pub_objects = node.publisher(WorldObjects, reliable=self.lockstep)
        node.subscribe(RobotState, self._on_state, with_key=True)
        node.subscribe(MissionEvent, self.inbox.put_event)
        if self.lockstep:
            node.subscribe(RobotCommand, self.inbox.put_command, max_age_s=None, max_future_s=None)
        self.start_gate = StartGate(getattr(args, "start_after", ()) or ())
        for name in self.start_gate.waiting:
            node.subscribe(ServiceHeartbeat, self.start_gate.on_heartbeat, name, max_age_s=None, max_future_s=None)
        self._last_log_ns = 0

    # ------------------------------------------------------------ callbacks
    def _on_state(self, state: RobotState, key: str) -> None:
        try:
            self.sim.robot.check(state)
        except ValueError as exc:
            n = self.node.stats.count_rejected(key)
            self._reject_log.log(logging.WARNING, key, f"rejected RobotState on {key} (#{n}): {exc}")
            return
        self.inbox.put_state(state)

    # -------------------------------------------------------------- publish
    def _publish_clock(self, step: int) -> None:
        self.clock.set_time(self.sim.now_ns, step, self.lockstep)
        self._pub_clock.put(WorldClock(stamp_ns=self.sim.now_ns, sim_time_ns=self.sim.now_ns,
                                       lockstep=self.lockstep, step=step))  # fmt: skip

    def _publish_frames(self, frames: list[Frame]) -> None:
        for frame in frames:
            self._pub_detections.put(frame.message())

    def _publish_scene(self) -> None:
        self._pub_obstacles.put(self.sim.obstacles_message())
        self._pub_objects.put(self.sim.objects_message())

    def _apply_inputs(self, state: RobotState | None) -> None:
        if state is not None:
            try:
                self.sim.set_robot(state)
            except ValueError as exc:  # checked on arrival already; never let it stop the world
                self.node.log.warning("robot state stamped %d not used: %s", state.stamp_ns, exc)
        for event in self.inbox.take_events():
            change = self.sim.apply_event(event)
            if change:
                self.node.log.info("t = %.2f s: mission event %s", self.sim.now_ns / NS_PER_S, change)

    def _progress(self, step: int) -> None:
        detail = f"step {step}, t = {self.sim.now_ns / NS_PER_S:.1f} s"
        if self.degraded_steps:
            detail += f", {self.degraded_steps} step(s) advanced without an answer"
        self.node.set_state("degraded" if self.degraded_steps else "running", detail)
        if self.sim.now_ns - self._last_log_ns >= LOG_EVERY_S * NS_PER_S:
            self._last_log_ns = self.sim.now_ns
            self.node.log.info("%s", detail)

    def _done(self, step: int) -> bool:
        a = self.args
        if a.steps and step >= a.steps:
            return True
        return bool(a.duration_s) and self.sim.now_ns >= a.duration_s * NS_PER_S

    # ----------------------------------------------------------------- loops
    def run(self) -> int:
        self.node.log.info(
            "world up: %s mode, %d walker(s), %d obstacle(s), %d object(s), robot %s (base disc r = %.3f m), "
            "mocap %.0f Hz, physics %.0f Hz", "lockstep" if self.lockstep else f"real-time x{self.args.rate:g}",
            len(self.sim.radii), len(self.sim.section.obstacles), len(self.sim.objects), self.sim.robot.robot_name,
            self.sim.robot.disc.radius, self.sim.section.mocap.rate_hz, self.sim.section.physics_hz,
        )  # fmt: skip
        self.node.set_state("running")
        step = self.run_lockstep() if self.lockstep else self.run_realtime()
        self.node.log.info("world stopped at step %d, t = %.2f s (%d degraded step(s))", step,
                           self.sim.now_ns / NS_PER_S, self.degraded_steps)  # fmt: skip
        return 0

    def run_lockstep(self) -> int:
        sim, stop, a = self.sim, self.node.stop_event, self.args
        step = 0
        frames = [sim.measure()]
        while True:
            t_k = sim.now_ns
            self._publish_clock(step)
            self._publish_frames(frames)
            self._publish_scene()
            self._progress(step)
            if self._done(step):
                break
            timeout = a.start_timeout_s if step == 0 else a.grace_s
            answered = self.inbox.wait_answer(t_k, timeout, stop, a.resend_s, lambda: self._resend(step, frames))
            if stop.is_set():
                break
            if not answered:
                self.degraded_steps += 1
                self.node.log.warning(
                    "step %d (t = %.2f s): no %s stamped t_k after %.1f s wall; advancing anyway (degraded)",
                    step, t_k / NS_PER_S, self._missing(t_k), timeout,
                )  # fmt: skip
            self._apply_inputs(self.inbox.state)
            self._pub_truth.put(sim.ground_truth())
            frames = sim.advance(sim.section.physics_steps_per_period)
            step += 1
        return step

    def _missing(self, t_ns: int) -> str:
        missing = []
        if self.inbox.command_stamp_ns < t_ns:
            missing.append("RobotCommand")
        if self.inbox.state is None or self.inbox.state.stamp_ns < t_ns:
            missing.append("RobotState")
        return " and ".join(missing) or "answer"

    def _resend(self, step: int, frames: list[Frame]) -> None:
        """Re-publish the pending tick for late joiners (receivers drop what they already have)."""
        self._publish_clock(step)
        self._publish_frames(frames)
        self._publish_scene()

    def run_realtime(self) -> int:
        sim, stop, a = self.sim, self.node.stop_event, self.args
        per_period = sim.section.physics_steps_per_period
        frames = [sim.measure()]
        self._publish_clock(0)
        self._publish_frames(frames)
        self._publish_scene()
        self._pub_truth.put(sim.ground_truth())
        if self.start_gate.waiting:
            self.node.log.info("t = 0 held until %s report running", ", ".join(sorted(self.start_gate.waiting)))
            if self.start_gate.wait(a.start_timeout_s, stop, a.resend_s, lambda: self._resend(0, frames)):
                self.node.log.info("starting: %s running", ", ".join(self.start_gate.names))
            elif not stop.is_set():
                self.node.log.warning("starting after %.0f s without %s running", a.start_timeout_s,
                                      ", ".join(sorted(self.start_gate.waiting)))  # fmt: skip
        wall0, sim0 = time.monotonic(), sim.now_ns
        step = 0
        applied_stamp = -1
        while not stop.is_set() and not self._done(step // per_period):
            state = self.inbox.state
            if state is not None and state.stamp_ns != applied_stamp:
                applied_stamp = state.stamp_ns
            else:
                state = None
            self._apply_inputs(state)
            frames = sim.advance(1)
            step += 1
            self._publish_clock(step)
            self._publish_frames(frames)
            if step % per_period == 0:
                self._pub_truth.put(sim.ground_truth())
                self._publish_scene()
                self._progress(step)
            delay = wall0 + (sim.now_ns - sim0) / NS_PER_S / a.rate - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
        return step


def world_node(config: ServiceConfig) -> Node:
    """A node whose clock is the world's own simulated clock (it does not follow any WorldClock)."""
    return Node(config, clock=SimClock())


def serve(node: Node, args: argparse.Namespace, section: WorldSection, robot_start: RobotStart) -> int:
    try:
        sim = WorldSim(section, robot_start, seed=args.seed)
    except ValueError as exc:
        node.log.error("cannot start the world: %s", exc)
        return 2
    return WorldService(node, sim, args).run()


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        SERVICE, __doc__,
        inputs=[Topic(RobotState, note="the robot base for the people; the EE for held objects"),
                Topic(RobotCommand, note="lockstep only: the go signal (its stamp)"),
                Topic(MissionEvent, note="releases on_event walkers; picked/placed objects")],
        outputs=[Topic(WorldClock), Topic(HumanDetections, note="mocap frames, positions only"),
                 Topic(WorldGroundTruth, note="evaluation only"), Topic(StaticObstacles), Topic(WorldObjects)],
    )  # fmt: skip
    w = parser.add_argument_group("world options")
    w.add_argument("--scene", required=True, help="scene name in deploy/scenes/ or a path to a scene YAML")
    mode = w.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="advance one control period per answered tick")
    mode.add_argument("--realtime", action="store_true", help="advance at --rate x wall time (the default)")
    w.add_argument("--seed", type=int, default=0, help="seed of the mocap noise and crowd perturbations (default 0)")
    w.add_argument("--rate", type=positive_float, default=1.0,
                   help="real-time mode: simulated seconds per wall second (default 1)")  # fmt: skip
    w.add_argument("--grace-s", dest="grace_s", type=positive_float, default=2.0,
                   help="lockstep: wall seconds to wait for the answer to a tick before advancing degraded (default 2)")
    w.add_argument("--start-timeout-s", dest="start_timeout_s", type=positive_float, default=60.0,
                   help="lockstep: the same for step 0, while the stack comes up; real time: the longest wait of "
                        "--start-after (default 60)")  # fmt: skip
    w.add_argument("--start-after", dest="start_after", type=split_names, default=(), metavar="NAMES",
                   help="real time: hold t = 0 until these services (comma-separated) report running, e.g. the "
                        "controller once its solvers are built (default: start at once; lockstep waits anyway)")
    w.add_argument("--resend-s", dest="resend_s", type=positive_float, default=0.5,
                   help="re-publish the pending tick this often, wall s (lockstep; real time while --start-after "
                        "holds t = 0; default 0.5)")  # fmt: skip
    w.add_argument("--duration-s", dest="duration_s", type=positive_float, default=None,
                   help="stop after this many simulated seconds (default: run until stopped)")  # fmt: skip
    w.add_argument("--steps", type=non_negative_int, default=0,
                   help="stop after this many control periods (default 0: no limit)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:  # a bad scene fails before any network is touched
        section, robot_start = load_world(args.scene)
    except SceneError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    return run_node(parser, SERVICE, lambda node, a: serve(node, a, section, robot_start), argv,
                    node_factory=world_node, clock="sim")  # fmt: skip
