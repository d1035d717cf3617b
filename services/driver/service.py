"""The driver service (see :mod:`services.driver`): CLI, Zenoh wiring, tick sources."""

from __future__ import annotations

import argparse
import logging
import os
import threading
from collections.abc import Sequence

import numpy as np

import robots
from schemas import (
    HumanDetections,
    HumanTracks,
    MocapBasePose,
    RobotCommand,
    RobotState,
    SafetyStatus,
    WorldClock,
    WorldGroundTruth,
)
from services.driver import __doc__ as DRIVER_DOC
from services.driver.backends import BACKENDS, HARDWARE_ROBOT, BackendUnavailable, SimBackend
from services.driver.base_pose import MocapAnchor, MocapRejected
from services.driver.commands import CommandRejected
from services.driver.driver import Driver, TickResult
from services.driver.lockstep import LockstepGate
from services.driver.safety_monitor import SafetyMonitor, SeparationParameters
from services.driver.scene import SceneError, parse_pose, robot_section
from services.runtime import Node, Topic, run_node, service_parser
from services.runtime.cli import non_negative_float, positive_float
from services.runtime.clock import NS_PER_S
from services.runtime.pubsub import RateLimitedLog
from services.runtime.ros2_link import add_transport_options, transport_of_args

SERVICE = "driver"
#: Exit codes besides 0: bad options or scene (2), backend cannot start here (3).
EXIT_BAD_INPUT = 2
EXIT_BACKEND_UNAVAILABLE = 3
DEFAULT_MAX_FUTURE_S = 0.05
BASE_POSE_SOURCES = ("odom", "mocap")
#: The default of ``--base-pose-source`` (the compose hardware overrides set it; see deploy/README.md).
BASE_POSE_SOURCE_ENV = "SM2ITH_BASE_POSE_SOURCE"
#: The default of ``--ur-ip`` (deploy/compose/ur10.yml sets it from UR_IP).
UR_IP_ENV = "SM2ITH_UR_IP"
#: ``--safety-*`` option -> :class:`SeparationParameters` field.
MONITOR_OPTIONS = {
    "safety_human_speed": "human_speed",
    "safety_reaction_s": "reaction_time_s",
    "safety_intrusion_m": "intrusion_m",
    "safety_robot_uncertainty_m": "robot_uncertainty_m",
    "safety_detection_std_m": "detection_std_m",
    "safety_sigmas": "uncertainty_sigmas",
    "safety_human_radius_m": "human_radius_m",
    "safety_stale_s": "stale_s",
    "safety_track_fresh_s": "track_fresh_s",
}


class StartError(ValueError):
    """The robot, start pose or clock given cannot be used; the message says which and why."""


def resolve_robot(args: argparse.Namespace) -> tuple[str, np.ndarray]:
    """The robot name and start configuration from ``--scene``, ``--robot`` and ``--start``."""
    section = None
    if args.scene:
        try:
            section = robot_section(args.scene)
        except SceneError as exc:
            raise StartError(str(exc)) from None
    name = args.robot or (section.name if section else None)
    if name is None:
        raise StartError("give --robot (stretch3 | ridgeback_ur10) or a --scene with a robot section")
    if section is not None and args.robot and section.name != args.robot:
        raise StartError(f"--robot {args.robot} but scene {args.scene} is for {section.name}")
    hardware_robot = HARDWARE_ROBOT.get(args.backend)
    if hardware_robot is not None and hardware_robot != name:
        raise StartError(f"--backend {args.backend} drives {hardware_robot}, not {name}")
    model = robots.get_robot(name)
    q0 = section.start_q() if section is not None else model.home_q.copy()
    if args.start:
        try:
            q0[:3] = parse_pose(args.start)
        except ValueError as exc:
            raise StartError(f"--start: {exc}") from None
    return name, q0


def make_monitor(args: argparse.Namespace, model) -> SafetyMonitor | None:
    """The speed-and-separation monitor the options ask for (None with ``--no-safety-monitor``)."""
    if args.no_safety_monitor or args.safety_monitor == "off":
        return None
    try:
        params = SeparationParameters(**{field: getattr(args, opt) for opt, field in MONITOR_OPTIONS.items()})
    except ValueError as exc:
        raise StartError(str(exc)) from None
    return SafetyMonitor(model, params)


def make_base_pose(args: argparse.Namespace, max_future_s: float) -> MocapAnchor | None:
    """The mocap anchor ``--base-pose-source mocap`` asks for (None: the odometry as it is)."""
    if args.base_pose_source not in BASE_POSE_SOURCES:  # from the environment: argparse did not check it
        raise StartError(f"{BASE_POSE_SOURCE_ENV}={args.base_pose_source!r}: expected one of {BASE_POSE_SOURCES}")
    if args.base_pose_source == "odom":
        return None
    return MocapAnchor(args.mocap_frame, args.mocap_max_age_s, max_future_s)


def make_backend(args: argparse.Namespace, model, q0: np.ndarray, node: Node):
    """The backend ``args.backend`` (raises :class:`BackendUnavailable` for missing hardware)."""
    if args.backend == "sim":
        return SimBackend(model, q0)
    if args.backend == "stretch":
        from services.driver.backends.stretch import connect_stretch

        return connect_stretch(model, q0[:3])
    from services.driver.backends.ridgeback_ur10 import connect_ridgeback_ur10

    try:
        transport = transport_of_args(args)
    except ValueError as exc:
        raise StartError(str(exc)) from None
    return connect_ridgeback_ur10(model, q0[:3], node.session, ur_ip=args.ur_ip, cmd_vel_key=args.cmd_vel_key,
                                  odom_key=args.odom_key, odom_timeout_s=args.odom_timeout_s,
                                  control_rate_hz=args.rate_hz, transport=transport)  # fmt: skip


class DriverService:
    """Publishes what the :class:`Driver` produces and feeds it commands and clock ticks."""

    def __init__(self, node: Node, driver: Driver, status_period_s: float, follow_world: bool) -> None:
        self.node = node
        self.driver = driver
        self.follow_world = follow_world
        self.status_period_ns = int(status_period_s * NS_PER_S)
        self.state_pub = node.publisher(RobotState)
        self.safety_pub = node.publisher(SafetyStatus)
        self.reject_log = RateLimitedLog(node.log, node.config.reject_log_s)
        self.command_key = node.key(RobotCommand)
        self.mocap_key = node.key(MocapBasePose)
        self._base_pose_fresh: bool | None = None
        self._last_status_ns: int | None = None
        self._last_safety = ""
        self.gate: LockstepGate[WorldClock] = LockstepGate()
        self._tick_lock = threading.Lock()  # ticks come from the clock callback, the command callback and a timer
        # sim: a driver joining a world already past t = 0 (a restart) resumes where the world has the robot
        self._pose_lock = threading.Lock()
        self.placed = not follow_world
        self.awaiting_pose = False

    def on_command(self, msg: RobotCommand) -> None:
        now = None if self.follow_world else self.node.clock.now_ns()
        try:
            self.driver.on_command(msg, now)
            self._process(self.gate.on_command(msg.stamp_ns))
        except CommandRejected as exc:
            n = self.driver.rejected[exc.reason]
            self.node.stats.count_rejected(f"{self.command_key} ({exc.reason})")  # shows in the heartbeat
            self.reject_log.log(logging.WARNING, exc.reason,
                                f"rejected RobotCommand seq {msg.seq} ({exc.reason} #{n}): {exc}")  # fmt: skip

    def on_mocap(self, msg: MocapBasePose) -> None:
        now = None if self.follow_world else self.node.clock.now_ns()
        try:
            self.driver.on_mocap(msg, now)
        except MocapRejected as exc:
            n = self.driver.base_pose.rejected[exc.reason]
            self.node.stats.count_rejected(f"{self.mocap_key} ({exc.reason})")
            self.reject_log.log(logging.WARNING, "mocap " + exc.reason,
                                f"rejected MocapBasePose seq {msg.seq} ({exc.reason} #{n}): {exc}")  # fmt: skip

    def on_tracks(self, msg: HumanTracks) -> None:
        self.driver.on_tracks(msg)

    def on_detections(self, msg: HumanDetections) -> None:
        try:
            self.driver.on_detections(msg)
        except ValueError as exc:
            self.node.stats.count_rejected(f"{self.node.key(HumanDetections)} (frame)")
            self.reject_log.log(logging.WARNING, "detections", f"ignored HumanDetections seq {msg.seq}: {exc}")

    def on_world_clock(self, msg: WorldClock) -> None:
        if self._waiting_for_pose(msg):
            return
        ready = self.gate.on_tick(msg.sim_time_ns, msg, msg.lockstep)
        if not ready:  # held until the command answering the previous tick arrives (see services.driver.lockstep)
            timer = threading.Timer(self.gate.hold_s, lambda: self._process(self.gate.expire()))
            timer.daemon = True
            timer.start()
        self._process(ready)

    def _waiting_for_pose(self, tick: WorldClock) -> bool:
        """True while this sim driver, whose first tick finds the world past t = 0 (it was restarted),
        holds its ticks until the world's ground truth says where the robot is: the plant must resume
        there, not at the start pose (see :meth:`on_ground_truth`)."""
        with self._pose_lock:
            if self.placed:
                return False
            if tick.sim_time_ns == 0:  # started with the world: the start pose is right
                self.placed = True
                return False
            if not self.awaiting_pose:
                self.awaiting_pose = True
                self.node.log.warning("joined a running world at t = %.2f s: holding ticks until its ground truth "
                                      "gives the robot's configuration", tick.sim_time_ns / NS_PER_S)  # fmt: skip
            return True

    def on_ground_truth(self, msg: WorldGroundTruth) -> None:
        """Sim: resume the plant (at rest) at the world's ``robot_q`` once, if :meth:`_waiting_for_pose`."""
        with self._pose_lock:
            if self.placed or not self.awaiting_pose:
                return
            try:
                self.driver.backend.place(msg.robot_q)
            except ValueError as exc:
                self.reject_log.log(logging.WARNING, "ground_truth", f"cannot resume from the ground truth: {exc}")
                return
            self.placed, self.awaiting_pose = True, False
        self.node.log.warning("resumed the robot at rest at q = %s (the world's ground truth at t = %.2f s)",
                              np.round(msg.robot_q, 3).tolist(), msg.sim_time_ns / NS_PER_S)  # fmt: skip

    def _process(self, ticks: list[WorldClock]) -> None:
        for msg in ticks:
            with self._tick_lock:
                self.publish(self.driver.tick(msg.sim_time_ns))

    def on_timer(self) -> None:
        self.publish(self.driver.tick(self.node.clock.now_ns()))

    def publish(self, result: TickResult) -> None:
        self.state_pub.put(result.state)
        self._watch_base_pose(result.base_pose_stale)
        t = result.safety.stamp_ns
        due = self._last_status_ns is None or t - self._last_status_ns >= self.status_period_ns or t < self._last_status_ns
        if result.safety_changed or due:
            self.safety_pub.put(result.safety)
            self._last_status_ns = t
            degraded = self.driver.fault or result.base_pose_stale
            self.node.set_state("degraded" if degraded else "running", self.driver.summary())
        if result.safety_changed:
            safety = result.safety
            level = logging.WARNING if safety.state == "stopping" or self.driver.fault else logging.INFO
            self.node.log.log(level, "safety %s -> %s%s", self._last_safety or "start", safety.state,
                              f": {safety.reason}" if safety.reason else "")  # fmt: skip
            self._last_safety = safety.state

    def _watch_base_pose(self, stale: str | None) -> None:
        """Log each change between a base pose anchored to fresh mocap poses and a stale one."""
        fresh = stale is None
        if self.driver.base_pose is None or fresh == self._base_pose_fresh:
            return
        self._base_pose_fresh = fresh
        if fresh:
            self.node.log.info("base pose anchored to fresh mocap poses")
            return
        carried = "the last mocap-anchored pose carried by" if self.driver.base_pose.accepted else "the bare"
        self.node.log.warning("base pose STALE: %s; reporting %s odometry (heartbeat 'degraded' until fresh mocap "
                              "poses arrive)", stale, carried)  # fmt: skip


def drive(node: Node, args: argparse.Namespace) -> int:
    """Run the driver until stopped; exit 2 on a bad robot/scene/clock, 3 if the backend cannot start."""
    try:
        name, q0 = resolve_robot(args)
        if args.backend != "sim" and node.config.clock == "sim":
            raise StartError(f"--backend {args.backend} drives real hardware on wall time: drop --clock sim")
        model = robots.get_robot(name)
        monitor = make_monitor(args, model)
        max_future = node.config.max_future_s or DEFAULT_MAX_FUTURE_S
        base_pose = make_base_pose(args, max_future)
    except StartError as exc:
        node.log.error("%s", exc)
        return EXIT_BAD_INPUT
    try:
        backend = make_backend(args, model, q0, node)
    except StartError as exc:
        node.log.error("%s", exc)
        return EXIT_BAD_INPUT
    except BackendUnavailable as exc:
        node.log.error("backend %s cannot start: %s", args.backend, exc)
        return EXIT_BACKEND_UNAVAILABLE
    driver = Driver(model, backend, watchdog_s=args.watchdog_s, max_future_s=max_future, monitor=monitor,
                    base_pose=base_pose)  # fmt: skip
    follow_world = node.config.clock == "sim"
    service = DriverService(node, driver, args.status_period_s, follow_world)
    node.subscribe(RobotCommand, service.on_command, max_age_s=None, max_future_s=None)
    if monitor is not None:  # the monitor judges the data's age itself
        node.subscribe(HumanTracks, service.on_tracks, max_age_s=None, max_future_s=None)
        node.subscribe(HumanDetections, service.on_detections, max_age_s=None, max_future_s=None)
        node.log.info("separation monitor on: %s", monitor.params)
    else:
        node.log.warning("separation monitor OFF (--safety-monitor off): humans are not monitored by the driver")
    if base_pose is not None:  # the anchor judges the data's age itself
        node.subscribe(MocapBasePose, service.on_mocap, max_age_s=None, max_future_s=None)
        node.log.info("base pose from mocap (%s, frame %r, max age %g s), carried by odometry between poses",
                      service.mocap_key, base_pose.frame, args.mocap_max_age_s)  # fmt: skip
    if follow_world:
        node.subscribe(WorldClock, service.on_world_clock, max_age_s=None, max_future_s=None)
        node.subscribe(WorldGroundTruth, service.on_ground_truth, max_age_s=None, max_future_s=None)
        source = "the world's clock"
    else:
        node.periodic(1.0 / args.rate_hz, service.on_timer, "tick")
        source = f"wall time at {args.rate_hz:g} Hz"
    node.log.info("driving %s with backend %s on %s, start q %s, watchdog %.2f s", name, args.backend, source,
                  np.round(q0, 3).tolist(), args.watchdog_s)  # fmt: skip
    node.set_state("running" if base_pose is None else "degraded", driver.summary())  # mocap: no pose yet
    try:
        node.run_forever()
    finally:
        try:
            backend.close()
        except Exception as exc:
            node.log.warning("backend close failed: %r", exc)
        node.log.info("%s", driver.summary())
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        SERVICE, DRIVER_DOC,
        inputs=[Topic(RobotCommand), Topic(WorldClock, note="sim backend: the ticks it integrates to"),
                Topic(WorldGroundTruth, note="sim backend, restarted: the robot's configuration to resume at"),
                Topic(HumanTracks, note="safety monitor"), Topic(HumanDetections, note="safety monitor"),
                Topic(MocapBasePose, note="--base-pose-source mocap")],
        outputs=[Topic(RobotState), Topic(SafetyStatus, note="on change and every --status-period-s")],
    )  # fmt: skip
    drv = parser.add_argument_group("driver options")
    drv.add_argument("--robot", choices=robots.ROBOT_NAMES, help="robot model (default: the scene's)")
    drv.add_argument("--backend", choices=BACKENDS, default="sim", help="sim (default) or real hardware")
    drv.add_argument("--scene", help="scene name or file: its robot section gives the robot and start pose")
    drv.add_argument("--start", metavar="X,Y,YAW", help="base start pose (overrides the scene's)")
    drv.add_argument("--watchdog-s", type=positive_float, default=0.3,
                     help="stop when no fresh command for this long, s (default 0.3)")  # fmt: skip
    drv.add_argument("--status-period-s", type=positive_float, default=0.1,
                     help="publish SafetyStatus at least this often, s of the node's clock (default 0.1)")  # fmt: skip
    drv.add_argument("--rate-hz", type=positive_float, default=100.0,
                     help="tick rate on wall time (hardware, or sim with --clock real), default 100")  # fmt: skip
    add_base_pose_options(parser)
    add_monitor_options(parser)
    hw = parser.add_argument_group("ridgeback_ur10 backend")
    hw.add_argument("--ur-ip", default=os.environ.get(UR_IP_ENV, "192.168.131.40"),
                    help=f"UR10 controller address (default: ${UR_IP_ENV}, else 192.168.131.40)")  # fmt: skip
    hw.add_argument("--cmd-vel-key", default="cmd_vel",
                    help="the base's velocity topic: with the bridge its Zenoh key (default cmd_vel)")  # fmt: skip
    hw.add_argument("--odom-key", default="odom",
                    help="the base's odometry topic: with the bridge its Zenoh key (default odom)")  # fmt: skip
    hw.add_argument("--odom-timeout-s", type=positive_float, default=3.0,
                    help="wait this long for the first odometry at start, s (default 3)")  # fmt: skip
    add_transport_options(hw)
    return parser


def add_base_pose_options(parser: argparse.ArgumentParser) -> None:
    """``--base-pose-source`` and the mocap anchor's options (see services/driver/base_pose.py)."""
    pose = parser.add_argument_group(
        "base pose", "where RobotState's base pose (q[:3], base_pose) comes from; the controller plans from it")
    pose.add_argument("--base-pose-source", choices=BASE_POSE_SOURCES,
                      default=os.environ.get(BASE_POSE_SOURCE_ENV, "odom"),
                      help="odom: the backend's odometry (sim: the simulated truth) anchored at the start pose; it "
                           "drifts on hardware. mocap: the newest MocapBasePose (services.mocap, robot.body set) "
                           "moved by the odometry increment since its stamp, so the pose is mocap's world frame at "
                           "the driver's rate; with no mocap pose newer than --mocap-max-age-s it stays the last "
                           "anchored pose carried by odometry and the heartbeat says 'degraded' (default: "
                           f"${BASE_POSE_SOURCE_ENV}, else odom)")  # fmt: skip
    pose.add_argument("--mocap-max-age-s", type=positive_float, default=0.5,
                      help="mocap: reject poses older than this, and report the base pose stale when none newer has "
                           "arrived, s of the node's clock (default 0.5)")  # fmt: skip
    pose.add_argument("--mocap-frame", default="world", metavar="FRAME",
                      help="mocap: reject poses in another frame (the mocap config's frame:, default world)")


def add_monitor_options(parser: argparse.ArgumentParser) -> None:
    """``--no-safety-monitor`` and the ``--safety-*`` parameters (defaults: :class:`SeparationParameters`)."""
    d = SeparationParameters()
    mon = parser.add_argument_group(
        "safety monitor", "speed and separation monitoring (ISO/TS 15066): slows or stops a command's approach "
        "to a human closer than the protective separation distance; see services/driver/safety_monitor.py")
    mon.add_argument("--no-safety-monitor", action="store_true", help="do not monitor humans (on by default)")
    mon.add_argument("--safety-monitor", choices=("on", "off"), default="on",
                     help="the same as a value (scenario files: MONITOR=off is the paper's setting, which had no "
                          "such layer); off with either option")
    specs = [
        ("safety_human_speed", "m/s", "human speed v_h where it is not monitored (ISO 13855 walking speed)"),
        ("safety_reaction_s", "s", "reaction time T_r, besides the age of the human data"),
        ("safety_intrusion_m", "m", "intrusion distance C"),
        ("safety_robot_uncertainty_m", "m", "robot position uncertainty Z_r"),
        ("safety_detection_std_m", "m", "position std of a raw detection"),
        ("safety_sigmas", "", "uncertainty multiplier k for Z_d (k sigma)"),
        ("safety_human_radius_m", "m", "cylinder radius of a raw detection"),
        ("safety_stale_s", "s", "a track unseen this long is dismissed if fresh detections show nobody there"),
        ("safety_track_fresh_s", "s", "a confirmed track's velocity is the monitored v_h (its directed speed) "
         "while its last detection is at most this old"),
    ]
    for opt, unit, text in specs:
        default = getattr(d, MONITOR_OPTIONS[opt])
        kind = positive_float if MONITOR_OPTIONS[opt] in ("human_radius_m", "stale_s") else non_negative_float
        mon.add_argument("--" + opt.replace("_", "-"), dest=opt, type=kind, default=default,
                         metavar=unit.upper() or "K",
                         help=f"{text} (default {default:.3g}{' ' + unit if unit else ''})")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    known, _ = parser.parse_known_args(argv)
    clock = "sim" if known.backend == "sim" else "real"
    return run_node(parser, SERVICE, drive, argv, clock=clock)
