"""The mocap service: people (and optionally the robot's base) from a real motion-capture system.

On hardware this replaces the simulated world's detections. One source per process, named by the
config file's ``source:`` (see ``deploy/mocap/``):

- ``natnet``: OptiTrack Motive streaming (NatNet 3.0-4.1, unicast or multicast; the protocol is
  implemented here, no SDK needed);
- ``vicon``: Vicon DataStream, through the optional pyvicon-datastream package (pip install .[mocap]);
- ``ros2``: a geometry_msgs/msg/PoseArray of people as zenoh-bridge-ros2dds puts it on Zenoh.

Bodies are told apart by name (config ``people:`` glob patterns, ``robot.body``), converted to the
world frame (z up, metres; ``world.up_axis`` y for Motive's default), and published: one
HumanDetections per source frame (at most --max-rate-hz; also when nobody is seen), stamped on the
node's clock when the frame arrived, and a MocapBasePose whenever the robot's body is tracked.
Untracked/occluded bodies, NaNs and unlabelled markers are dropped (counted in the heartbeat);
malformed packets are rejected with the reason, counted and logged, and the service keeps running.
No frame for stale_after_s: the service reports "degraded" until frames come back.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import Counter
from collections.abc import Sequence

from schemas import Detection, HumanDetections, MocapBasePose
from services.mocap.config import MocapConfig, MocapConfigError, load_mocap_config
from services.mocap.frames import BodyFrame, convert
from services.mocap.sources import Source, SourceError
from services.runtime import Node, Topic, run_node, service_parser
from services.runtime.cli import positive_float
from services.runtime.clock import NS_PER_S
from services.runtime.pubsub import RateLimitedLog

SERVICE = "mocap"
#: How often the service checks that frames still arrive (s).
WATCH_PERIOD_S = 0.1


class MocapService:
    """The sink of a source: converts each frame and publishes it; watches that frames keep coming."""

    def __init__(self, node: Node, config: MocapConfig, source: Source) -> None:
        self.node = node
        self.config = config
        self.source = source
        self.selector = config.selector()
        self.transform = config.transform()
        self.min_period_ns = int(NS_PER_S / config.max_rate_hz)
        self.frames = 0
        self.published = 0
        self.robot_poses = 0
        self.dropped: Counter = Counter()
        self.source_status = source.describe()
        self.failure: str | None = None
        self._last_people = 0
        self._last_stamp: int | None = None
        self._last_frame_mono: float | None = None
        self._lock = threading.Lock()
        self._reject_log = RateLimitedLog(node.log, node.config.reject_log_s)
        self._pub = node.publisher(HumanDetections)
        self._robot_pub = node.publisher(MocapBasePose) if config.robot.body else None
        node.periodic(WATCH_PERIOD_S, self._watch, "watch")

    # ------------------------------------------------------------------ sink
    def frame(self, frame: BodyFrame) -> None:
        now = self.node.clock.now_ns()
        with self._lock:
            self.frames += 1
            self._last_frame_mono = time.monotonic()
            last = self._last_stamp
            if last is not None and now - last < self.min_period_ns:
                return  # above --max-rate-hz
            out = convert(frame, self.selector, self.transform)
            self.dropped.update(out.dropped)
            stamp = now if last is None or now > last else last + 1  # strictly increasing, for the tracker
            self._last_stamp = stamp
            detections = [Detection(position=[x, y], id_hint=hint) for x, y, hint in out.people]
            self._pub.put(HumanDetections(stamp_ns=stamp, frame=self.config.frame, detections=detections))
            self.published += 1
            self._last_people = len(detections)
            if out.robot is not None and self._robot_pub is not None:
                x, y, yaw, z = out.robot
                self._robot_pub.put(MocapBasePose(stamp_ns=stamp, frame=self.config.frame,
                                                  body=self.config.robot.body, pose=[x, y, yaw], height=z))  # fmt: skip
                self.robot_poses += 1

    def reject(self, where: str, reason: str) -> None:
        n = self.node.stats.count_rejected(where)
        self._reject_log.log(logging.WARNING, where, f"rejected a packet from {where} (#{n}): {reason}")

    def status(self, text: str) -> None:
        self.source_status = text

    # ----------------------------------------------------------------- watch
    def detail(self) -> str:
        dropped = ", ".join(f"{reason} {n}" for reason, n in sorted(self.dropped.items())) or "none"
        return (f"{self.source_status}; {self.frames} frame(s), {self.published} published, "
                f"{self._last_people} people in the last, {self.robot_poses} robot pose(s); dropped: {dropped}")

    def _watch(self) -> None:
        last = self._last_frame_mono
        if last is None or time.monotonic() - last > self.config.stale_after_s:
            silent = "no frame yet" if last is None else f"no frame for {time.monotonic() - last:.1f} s"
            self.node.set_state("degraded", f"{silent} from {self.source.describe()}")
        else:
            self.node.set_state("running", self.detail())

    def run_source(self) -> None:
        """The source's loop (in its own thread); a failure stops the service."""
        try:
            self.source.run(self.node.stop_event, self)
        except SourceError as exc:
            self.failure = str(exc)
            self.node.log.error("%s", exc)
        except Exception as exc:  # a bug: say so, and stop rather than publish nothing silently
            self.failure = repr(exc)
            self.node.log.exception("the %s source failed", self.source.kind)
        finally:
            self.node.stop()


def make_source(config: MocapConfig, node: Node) -> Source:
    if config.source == "natnet":
        from services.mocap.natnet_source import NatNetSource  # noqa: PLC0415

        return NatNetSource(config.natnet)  # type: ignore[arg-type]
    if config.source == "vicon":
        from services.mocap.vicon_source import ViconSource  # noqa: PLC0415

        return ViconSource(config.vicon)  # type: ignore[arg-type]
    from services.mocap.ros2_source import Ros2Source  # noqa: PLC0415

    return Ros2Source(config.ros2, node.session)  # type: ignore[arg-type]


def config_of_args(args: argparse.Namespace) -> MocapConfig:
    """The config file with the command line's overrides."""
    source = {name: getattr(args, name) for name in ("server", "command_port", "data_port", "topic")
              if getattr(args, name) is not None}  # fmt: skip
    if args.multicast_group is not None:
        source["multicast"] = None if args.multicast_group == "off" else args.multicast_group
    if args.natnet_version is not None:
        source["version"] = args.natnet_version
    top: dict = {}
    if args.robot_body is not None:
        top["robot"] = {"body": None if args.robot_body == "none" else args.robot_body}
    if args.up_axis is not None:
        top["world"] = {"up_axis": args.up_axis}
    if args.max_rate_hz is not None:
        top["max_rate_hz"] = args.max_rate_hz
    return load_mocap_config(args.config, top, source)


def serve(node: Node, args: argparse.Namespace) -> int:
    try:
        config = config_of_args(args)
        source = make_source(config, node)
    except (MocapConfigError, SourceError) as exc:
        node.log.error("%s", exc)
        return 2
    service = MocapService(node, config, source)
    robot = f", robot {config.robot.body!r}" if config.robot.body else ", no robot body"
    node.log.info("people from %s (up axis %s%s), at most %g Hz", source.describe(), config.up_axis, robot,
                  config.max_rate_hz)  # fmt: skip
    thread = threading.Thread(target=service.run_source, name="mocap-source", daemon=True)
    thread.start()
    node.run_forever()
    thread.join(timeout=2.0)
    node.log.info("%d frame(s) read, %d published, %d robot pose(s); %d packet(s) rejected", service.frames,
                  service.published, service.robot_poses, sum(node.stats.snapshot()[1].values()))  # fmt: skip
    return 1 if service.failure else 0


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        SERVICE, __doc__, inputs=[],
        outputs=[Topic(HumanDetections, note="one per source frame (at most --max-rate-hz)"),
                 Topic(MocapBasePose, note="when robot.body is set and tracked")],
    )  # fmt: skip
    m = parser.add_argument_group("mocap options (override the config file)")
    m.add_argument("--config", required=True, metavar="FILE",
                   help="mocap config: deploy/mocap/natnet.yaml, vicon.yaml or ros2.yaml")  # fmt: skip
    m.add_argument("--server", metavar="HOST", help="natnet: Motive host; vicon: DataStream host[:port]")
    m.add_argument("--command-port", dest="command_port", type=int, metavar="PORT", help="natnet (default 1510)")
    m.add_argument("--data-port", dest="data_port", type=int, metavar="PORT", help="natnet (default 1511)")
    m.add_argument("--multicast-group", dest="multicast_group", metavar="ADDR|off",
                   help="natnet: multicast group, or off for unicast")  # fmt: skip
    m.add_argument("--natnet-version", dest="natnet_version", metavar="MAJOR.MINOR",
                   help="natnet: bitstream version (default: the server's)")  # fmt: skip
    m.add_argument("--topic", metavar="KEY", help="ros2: Zenoh key of the PoseArray (the topic without '/')")
    m.add_argument("--robot-body", dest="robot_body", metavar="NAME|none", help="the robot's body name")
    m.add_argument("--up-axis", dest="up_axis", choices=("y", "z"), help="the source's up axis")
    m.add_argument("--max-rate-hz", dest="max_rate_hz", type=positive_float, help="publish at most this often")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(build_parser(), SERVICE, serve, argv)
