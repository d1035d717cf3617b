"""From what a mocap system reports to the stack's messages: frames, units, selection. Pure, no I/O.

Every source hands over a :class:`BodyFrame`: the bodies it saw (rigid bodies, skeletons, marker sets,
Vicon subjects, ROS poses), positions in metres in the *source's* frame, orientations as unit
quaternions (x, y, z, w). :class:`WorldTransform` takes them to the world frame (z up, metres):
first the up axis (OptiTrack streams y-up by default: (x, y, z) -> (x, -z, y), a +90 deg rotation
about x), then the mocap origin's pose in the world (yaw about z, then a translation).
:class:`Selector` tells people from the robot by name (glob patterns); :func:`convert` drops what
cannot be used (untracked/occluded, NaN, unnamed) with a reason for each, and returns the people's
(x, y) and the robot's (x, y, yaw, z).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from functools import cached_property
from typing import Literal

import numpy as np

BodyKind = Literal["rigid_body", "skeleton", "markerset", "subject", "pose"]
UpAxis = Literal["y", "z"]

#: Rotation taking a y-up frame to a z-up one (about x by +90 deg): (x, y, z) -> (x, -z, y).
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class Body:
    """One body as the source reports it: metres and a unit quaternion (x, y, z, w), source frame."""

    name: str
    kind: BodyKind
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] | None = None
    tracked: bool = True
    body_id: int | None = None


@dataclass(frozen=True)
class BodyFrame:
    """What one source frame held; ``dropped`` counts what the source itself discarded, by reason."""

    bodies: tuple[Body, ...] = ()
    dropped: Counter = field(default_factory=Counter)


def rotation_of_quaternion(q: tuple[float, float, float, float]) -> np.ndarray:
    """The 3x3 rotation matrix of a quaternion (x, y, z, w); it is normalized first."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion {q} has no direction (norm {n})")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


@dataclass(frozen=True)
class WorldTransform:
    """Source frame -> world frame: the up axis, then the source origin's yaw and offset in the world."""

    up_axis: UpAxis = "z"
    yaw: float = 0.0  # rad, the source's (z-up) x axis measured in the world
    translation: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the source origin in the world, m

    @cached_property
    def rotation(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        about_z = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return about_z @ (Y_UP_TO_Z_UP if self.up_axis == "y" else np.eye(3))

    def point(self, p: tuple[float, float, float]) -> np.ndarray:
        """A source-frame point in the world frame, m."""
        return self.rotation @ np.asarray(p, dtype=float) + self._offset

    @cached_property
    def _offset(self) -> np.ndarray:
        return np.asarray(self.translation, dtype=float)

    def heading(self, q: tuple[float, float, float, float], forward_yaw: float = 0.0) -> float:
        """Yaw in the world of the body axis at ``forward_yaw`` about the body's up axis from its x axis.

        The body's axes follow the source's convention (for a y-up source, the body's up is its y).
        """
        c, s = math.cos(forward_yaw), math.sin(forward_yaw)
        local = np.array([c, 0.0, -s]) if self.up_axis == "y" else np.array([c, s, 0.0])
        d = self.rotation @ rotation_of_quaternion(q) @ local
        return math.atan2(d[1], d[0])


@dataclass(frozen=True)
class Selector:
    """Which bodies are people (glob patterns per kind) and which one is the robot (exact name)."""

    people: dict[str, tuple[str, ...]] = field(default_factory=dict)  # kind -> patterns
    robot: str | None = None
    robot_forward_yaw: float = 0.0  # rad: where the robot's front is, about its up axis from its x axis

    def is_robot(self, body: Body) -> bool:
        return self.robot is not None and body.name == self.robot

    def is_person(self, body: Body) -> bool:
        return any(fnmatchcase(body.name, pattern) for pattern in self.people.get(body.kind, ()))


@dataclass
class Converted:
    """The people's positions (x, y, id hint) and the robot's (x, y, yaw, z) of one frame, world frame."""

    people: list[tuple[float, float, int | None]]
    robot: tuple[float, float, float, float] | None
    dropped: Counter


def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


def convert(frame: BodyFrame, selector: Selector, transform: WorldTransform) -> Converted:
    """Select and convert one frame; what is dropped is counted by reason (``not tracked``, ...)."""
    dropped: Counter = Counter(frame.dropped)
    people: list[tuple[float, float, int | None]] = []
    robot = None
    for body in frame.bodies:
        robot_body, person = selector.is_robot(body), selector.is_person(body)
        if not (robot_body or person):
            dropped["not selected"] += 1
            continue
        if not body.tracked:
            dropped["not tracked (occluded)"] += 1
            continue
        if not _finite(body.position):
            dropped["non-finite position"] += 1
            continue
        p = transform.point(body.position)
        if robot_body:
            q = body.orientation
            if q is None or not _finite(q):
                dropped["robot without a finite orientation"] += 1
                continue
            try:
                yaw = transform.heading(q, selector.robot_forward_yaw)
            except ValueError:
                dropped["robot without a finite orientation"] += 1
                continue
            robot = (float(p[0]), float(p[1]), yaw, float(p[2]))
        else:
            hint = body.body_id if body.body_id is not None and body.body_id >= 0 else None
            people.append((float(p[0]), float(p[1]), hint))
    return Converted(people=people, robot=robot, dropped=dropped)
