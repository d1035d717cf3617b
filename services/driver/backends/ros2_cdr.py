"""The two ROS 2 messages the Ridgeback base needs, as CDR bytes (serialized by ``rosbags``, see
:mod:`services.runtime.ros2_types`):

- ``geometry_msgs/msg/Twist`` (``cmd_vel``): :func:`encode_twist`;
- ``nav_msgs/msg/Odometry`` (``odom``): :func:`decode_odometry` (pose x, y, yaw and body twist).

Both transports (zenoh-bridge-ros2dds and rmw_zenoh, :mod:`services.runtime.ros2_link`) carry these
bytes as the sample payload. The two messages are the same on every distro.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from services.runtime.ros2_types import CdrError, deserialize, message, serialize

__all__ = ["CdrError", "Odometry", "TWIST", "ODOMETRY", "encode_twist", "decode_odometry", "yaw_of_quaternion"]

TWIST, ODOMETRY = "geometry_msgs/msg/Twist", "nav_msgs/msg/Odometry"


def encode_twist(linear: tuple[float, float, float], angular: tuple[float, float, float]) -> bytes:
    """A ``geometry_msgs/msg/Twist`` (body frame: linear m/s, angular rad/s) as CDR bytes."""
    values = [float(v) for v in (*linear, *angular)]
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"a Twist needs 6 finite values, got {values}")
    lx, ly, lz, ax, ay, az = values
    vector = "geometry_msgs/msg/Vector3"
    msg = message(TWIST, linear=message(vector, x=lx, y=ly, z=lz), angular=message(vector, x=ax, y=ay, z=az))
    return serialize(msg, TWIST)


@dataclass(frozen=True)
class Odometry:
    """What the driver uses of a ``nav_msgs/msg/Odometry``."""

    stamp_ns: int
    frame_id: str
    x: float
    y: float
    yaw: float
    linear: tuple[float, float, float]  # body frame (child_frame_id), m/s
    angular: tuple[float, float, float]  # rad/s


def yaw_of_quaternion(qx: float, qy: float, qz: float, qw: float) -> float:
    """Rotation about z of a unit quaternion (ZYX yaw)."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _xyz(v) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def decode_odometry(payload: bytes) -> Odometry:
    """Decode a ``nav_msgs/msg/Odometry`` CDR payload; :class:`CdrError` if it is not one."""
    msg = deserialize(payload, ODOMETRY)
    pose, twist, stamp = msg.pose.pose, msg.twist.twist, msg.header.stamp
    q = pose.orientation
    linear, angular = _xyz(twist.linear), _xyz(twist.angular)
    values = (pose.position.x, pose.position.y, q.x, q.y, q.z, q.w, *linear, *angular)
    if not all(math.isfinite(v) for v in values):
        raise CdrError("odometry has non-finite values")
    return Odometry(stamp.sec * 1_000_000_000 + stamp.nanosec, msg.header.frame_id, float(pose.position.x),
                    float(pose.position.y), yaw_of_quaternion(q.x, q.y, q.z, q.w), linear, angular)  # fmt: skip
