"""Motion-capture messages beyond the people: the robot's base pose as the mocap system measures it.

Published by ``services/mocap`` when a tracked body is configured as the robot; world frame, SI units.
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field

from schemas.base import Message, NonEmptyName, Vec3


class MocapBasePose(Message):
    """The robot base's pose measured by motion capture: planar (x, y, yaw) and the body's height."""

    topic: ClassVar[str] = "mocap/base_pose"

    frame: NonEmptyName = Field(default="world", description="Frame the pose is in")
    body: NonEmptyName = Field(description="Name of the tracked body (rigid body, subject) that is the robot")
    pose: Vec3 = Field(description="Base (x, y, yaw): position in m, yaw in rad about z (up)")
    height: float = Field(description="z of the tracked body, m")
