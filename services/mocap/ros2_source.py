"""People as a ROS 2 ``geometry_msgs/msg/PoseArray`` on Zenoh, from zenoh-bridge-ros2dds or rmw_zenoh.

``ros2.transport`` says how the ROS 2 side reaches Zenoh (:mod:`services.runtime.ros2_link`): the bridge
publishes the topic on the Zenoh key named like it without its leading ``/`` (``/people/poses`` ->
``people/poses``); rmw_zenoh on ``<domain_id>/people/poses/geometry_msgs::msg::dds_::PoseArray_/<type
hash>`` with an attachment per sample (a sample without one is rejected, as rmw_zenoh drops it), and
the source announces its subscription to the ROS 2 graph. The payload is the message's CDR bytes
(decoded by rosbags). Each array is one frame; pose ``i`` is the body ``pose<i>`` (kind ``pose``, so
``people.poses`` selects them). ROS frames are z-up, metres. An array whose ``header.frame_id`` is not
the configured ``ros2.frame_id`` (when set) is rejected, as is a payload that is not a PoseArray.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

import zenoh

from services.mocap.config import POSE_ARRAY, Ros2Settings
from services.mocap.frames import Body, BodyFrame
from services.mocap.sources import Sink, SourceError
from services.runtime.ros2_link import Ros2Link
from services.runtime.ros2_types import CdrError, Ros2TypesUnavailable, deserialize, typestore

#: The source's node name in the ROS 2 graph (rmw_zenoh).
ROS2_NODE = "sm2ith_mocap"

log = logging.getLogger("sm2ith.mocap.ros2")


@dataclass(frozen=True)
class PoseArray:
    stamp_ns: int
    frame_id: str
    poses: tuple[tuple[tuple[float, float, float], tuple[float, float, float, float]], ...]


def decode_pose_array(payload: bytes) -> PoseArray:
    """Decode a ``geometry_msgs/msg/PoseArray`` CDR payload; :class:`CdrError` if it is not one."""
    msg = deserialize(payload, POSE_ARRAY)
    poses = []
    for pose in msg.poses:
        p, q = pose.position, pose.orientation
        poses.append(((float(p.x), float(p.y), float(p.z)), (float(q.x), float(q.y), float(q.z), float(q.w))))
    stamp = msg.header.stamp
    return PoseArray(stamp.sec * 1_000_000_000 + stamp.nanosec, msg.header.frame_id, tuple(poses))


def body_frame(array: PoseArray) -> BodyFrame:
    return BodyFrame(tuple(Body(f"pose{i}", "pose", p, q) for i, (p, q) in enumerate(array.poses)))


class Ros2Source:
    kind = "ros2"

    def __init__(self, settings: Ros2Settings, session: zenoh.Session) -> None:
        self.settings = settings
        self.session = session

    def describe(self) -> str:
        frame = f", frame_id {self.settings.frame_id!r}" if self.settings.frame_id else ""
        transport = self.settings.ros2_transport()
        try:
            where = f"Zenoh key {transport.key(self.settings.topic, POSE_ARRAY)!r}"
        except Ros2TypesUnavailable:  # run() says so
            where = f"topic {transport.topic(self.settings.topic)!r}"
        return f"ROS 2 PoseArray ({transport.kind}) on {where}{frame}"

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
        try:
            typestore()  # now rather than in the first sample's callback
        except Ros2TypesUnavailable as exc:
            raise SourceError(f"the ros2 source: {exc}") from None

        def on_payload(payload: bytes, key: str) -> None:
            self.on_payload(payload, key, sink)

        link = Ros2Link(self.session, self.settings.ros2_transport(), node=ROS2_NODE)
        try:
            sink.status(f"listening on {link.subscribe(self.settings.topic, POSE_ARRAY, on_payload, sink.reject)}")
            stop.wait()
        finally:
            link.close()
