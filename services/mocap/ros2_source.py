"""People as a ROS 2 ``geometry_msgs/msg/PoseArray``, bridged onto Zenoh by zenoh-bridge-ros2dds.

The bridge publishes a ROS 2 topic on the Zenoh key named like the topic without its leading ``/``
(``/people/poses`` -> ``people/poses``, under the bridge's namespace if it has one), the payload
being the message's CDR bytes. Each array is one frame; pose ``i`` is the body ``pose<i>`` (kind
``pose``, so ``people.poses`` selects them). ROS frames are z-up, metres. An array whose
``header.frame_id`` is not the configured ``ros2.frame_id`` (when set) is rejected, as is a payload
that is not a PoseArray.

CDR layout (little endian, after the 4-byte encapsulation header): ``std_msgs/Header`` (int32 sec,
uint32 nanosec, string frame_id), uint32 pose count, then per pose 7 float64 (position x, y, z,
orientation x, y, z, w), aligned to 8 bytes.
"""

from __future__ import annotations

import logging
import struct
import threading
from dataclasses import dataclass

import zenoh

from services.driver.backends.ros2_cdr import CdrError, _Reader
from services.mocap.config import Ros2Settings
from services.mocap.frames import Body, BodyFrame
from services.mocap.sources import Sink

#: Bytes of one geometry_msgs/Pose on the wire (7 doubles).
POSE_BYTES = 56

log = logging.getLogger("sm2ith.mocap.ros2")


@dataclass(frozen=True)
class PoseArray:
    stamp_ns: int
    frame_id: str
    poses: tuple[tuple[tuple[float, float, float], tuple[float, float, float, float]], ...]


def decode_pose_array(payload: bytes) -> PoseArray:
    """Decode a ``geometry_msgs/msg/PoseArray`` CDR payload; :class:`CdrError` if it is not one."""
    r = _Reader(bytes(payload))
    sec = struct.unpack("<i", struct.pack("<I", r.uint32()))[0]
    nanosec = r.uint32()
    frame_id = r.string()
    count = r.uint32()
    if count * POSE_BYTES > len(r.data) - r.pos:
        raise CdrError(f"pose count {count} does not fit the {len(r.data) - r.pos} bytes left")
    poses = []
    for _ in range(count):
        x, y, z, qx, qy, qz, qw = r.doubles(7)
        poses.append(((x, y, z), (qx, qy, qz, qw)))
    if len(r.data) - r.pos > 3:  # CDR may pad the end to 4 bytes, nothing more
        raise CdrError(f"{len(r.data) - r.pos} bytes after the last pose")
    return PoseArray(sec * 1_000_000_000 + nanosec, frame_id, tuple(poses))


def body_frame(array: PoseArray) -> BodyFrame:
    return BodyFrame(tuple(Body(f"pose{i}", "pose", p, q) for i, (p, q) in enumerate(array.poses)))


class Ros2Source:
    kind = "ros2"

    def __init__(self, settings: Ros2Settings, session: zenoh.Session) -> None:
        self.settings = settings
        self.session = session

    def describe(self) -> str:
        frame = f", frame_id {self.settings.frame_id!r}" if self.settings.frame_id else ""
        return f"ROS 2 PoseArray on Zenoh key {self.settings.topic!r}{frame}"

    def on_payload(self, payload: bytes, key: str, sink: Sink) -> None:
        try:
            array = decode_pose_array(payload)
        except CdrError as exc:
            sink.reject(key, f"not a geometry_msgs/msg/PoseArray: {exc}")
            return
        expected = self.settings.frame_id
        if expected is not None and array.frame_id != expected:
            sink.reject(key, f"header.frame_id {array.frame_id!r} is not the configured {expected!r}")
            return
        sink.frame(body_frame(array))

    def run(self, stop: threading.Event, sink: Sink) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            self.on_payload(sample.payload.to_bytes(), str(sample.key_expr), sink)

        subscriber = self.session.declare_subscriber(self.settings.topic, on_sample)
        sink.status(f"listening on {self.settings.topic}")
        try:
            stop.wait()
        finally:
            try:
                subscriber.undeclare()
            except Exception:  # the session may be closing
                pass
