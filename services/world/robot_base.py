"""The robot in the plane: what the simulated people (RVO2) and the open-loop ORCA predictor see of it.

- :class:`BaseDisc`: one disc enclosing the robot model's base collision spheres (they are fixed to
  the base, so their offsets in the base frame are read once at the home configuration). Its centre
  and velocity come from a :class:`~schemas.RobotState`: base pose, and the planar base velocity
  ``base_velocity_world(q, ν)`` plus the yaw rate's contribution at the disc centre.
- :class:`Footprint`: the arm's collision spheres that can reach beyond that disc, projected onto the
  floor (people are vertical cylinders: an arm reaching out at any height is in their way), at the
  state's true configuration; their velocities by finite differences between states.

Pure numerics, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robots import get_robot
from robots.model import RobotModel
from schemas import RobotState


@dataclass(frozen=True)
class BaseDisc:
    """A disc fixed to the robot base: centre ``offset`` (base frame, m) and ``radius`` (m)."""

    offset: tuple[float, float]
    radius: float

    @classmethod
    def of(cls, model: RobotModel) -> BaseDisc:
        """The disc about the centroid of ``model``'s base spheres that encloses all of them."""
        q = np.array(model.home_q, dtype=float)
        q[:3] = 0.0
        nb = model.n_base_spheres
        centers = np.asarray(model.sphere_centers_numeric(q), dtype=float)[:2, :nb]
        radii = np.asarray(model.sphere_radii, dtype=float)[:nb]
        mid = centers.mean(axis=1)
        radius = float(np.max(np.linalg.norm(centers - mid[:, None], axis=0) + radii))
        return cls((float(mid[0]), float(mid[1])), radius)

    def center(self, base_pose) -> np.ndarray:
        """World position of the disc centre for the base pose ``(x, y, yaw)``."""
        x, y, yaw = (float(v) for v in base_pose[:3])
        c, s = math.cos(yaw), math.sin(yaw)
        ox, oy = self.offset
        return np.array([x + c * ox - s * oy, y + s * ox + c * oy])

    def velocity(self, base_pose, base_velocity, yaw_rate: float) -> np.ndarray:
        """World velocity of the disc centre: base velocity plus ``ω × r`` (r the rotated offset)."""
        r = self.center(base_pose) - np.asarray(base_pose[:2], dtype=float)
        return np.asarray(base_velocity, dtype=float) + yaw_rate * np.array([-r[1], r[0]])


@dataclass(frozen=True)
class BaseMotion:
    """Where the base disc is and how it moves at ``stamp_ns``."""

    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray
    radius: float

    def position_at(self, t_ns: int, max_extrapolation_s: float = 0.5) -> np.ndarray:
        """The position extrapolated at constant velocity to ``t_ns`` (at most ``max_extrapolation_s``)."""
        dt = min(max((t_ns - self.stamp_ns) * 1e-9, 0.0), max_extrapolation_s)
        return self.position + dt * self.velocity


#: Longest time a footprint finite difference may span, s (older: the base's rigid motion instead).
MAX_DIFFERENCE_S = 0.5


@dataclass(frozen=True)
class Footprint:
    """The robot's non-base collision spheres that can stick out of the base disc, as floor circles."""

    indices: tuple[int, ...]  # columns of ``model.sphere_centers``
    radii: tuple[float, ...]

    @classmethod
    def of(cls, model: RobotModel, disc: BaseDisc, samples: int = 24, seed: int = 0) -> Footprint:
        """The spheres that leave ``disc`` at the home posture or at any of ``samples`` random arm
        postures within the joint limits (the mast of a Stretch, say, never does: it is left out)."""
        rng = np.random.default_rng(seed)
        lo, hi = np.asarray(model.q_min, dtype=float)[3:], np.asarray(model.q_max, dtype=float)[3:]
        lo, hi = np.where(np.isfinite(lo), lo, -math.pi), np.where(np.isfinite(hi), hi, math.pi)
        postures = [np.asarray(model.home_q, dtype=float)[3:]] + [rng.uniform(lo, hi) for _ in range(samples)]
        radii = np.asarray(model.sphere_radii, dtype=float)
        out = np.zeros(radii.size, dtype=bool)
        for arm in postures:
            q = np.concatenate([np.zeros(3), arm])
            xy = np.asarray(model.sphere_centers_numeric(q), dtype=float)[:2]
            out |= np.hypot(xy[0] - disc.offset[0], xy[1] - disc.offset[1]) + radii > disc.radius + 1e-6
        chosen = [i for i in range(model.n_base_spheres, radii.size) if out[i]]
        return cls(tuple(chosen), tuple(float(radii[i]) for i in chosen))

    def centres(self, model: RobotModel, q) -> np.ndarray:
        """World xy of the circles at configuration ``q`` (k x 2)."""
        if not self.indices:
            return np.zeros((0, 2))
        xy = np.asarray(model.sphere_centers_numeric(np.asarray(q, dtype=float)), dtype=float)[:2]
        return xy[:, list(self.indices)].T.copy()


@dataclass(frozen=True)
class FootprintMotion:
    """Where the footprint circles are and how they move at ``stamp_ns``."""

    stamp_ns: int
    centres: np.ndarray  # (k, 2)
    velocities: np.ndarray  # (k, 2)

    def at(self, t_ns: int, max_extrapolation_s: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
        """(centres, velocities) extrapolated at constant velocity to ``t_ns``."""
        dt = min(max((t_ns - self.stamp_ns) * 1e-9, 0.0), max_extrapolation_s)
        return self.centres + dt * self.velocities, self.velocities


class RobotBaseReader:
    """Turns :class:`RobotState` messages of one robot into :class:`BaseMotion` (checks sizes and name)."""

    def __init__(self, robot_name: str) -> None:
        self.model = get_robot(robot_name)
        self.disc = BaseDisc.of(self.model)
        self.footprint = Footprint.of(self.model, self.disc)
        self._omega = self.model.velocity_names.index("omega")

    @property
    def robot_name(self) -> str:
        return self.model.name

    def check(self, state: RobotState) -> None:
        """Raise ``ValueError`` naming the field if ``state`` does not fit this robot."""
        m = self.model
        if state.robot_name != m.name:
            raise ValueError(f"robot_name {state.robot_name!r} is not this scene's robot {m.name!r}")
        if len(state.q) != m.nq:
            raise ValueError(f"q has {len(state.q)} entries, {m.name} has nq = {m.nq}")
        if len(state.nu) != m.nv:
            raise ValueError(f"nu has {len(state.nu)} entries, {m.name} has nv = {m.nv}")

    def motion(self, state: RobotState) -> BaseMotion:
        """The base disc's motion in ``state`` (call :meth:`check` first for a clear error)."""
        self.check(state)
        v_base = np.asarray(self.model.base_velocity_world(state.q, state.nu), dtype=float).reshape(-1)[:2]
        pose = state.base_pose
        return BaseMotion(
            state.stamp_ns, self.disc.center(pose), self.disc.velocity(pose, v_base, state.nu[self._omega]),
            self.disc.radius,
        )

    def footprint_motion(self, state: RobotState, previous: FootprintMotion | None = None) -> FootprintMotion:
        """The footprint circles in ``state``; velocities from ``previous`` (finite differences, which
        include the arm's own motion), else the base's rigid motion (call :meth:`check` first)."""
        centres = self.footprint.centres(self.model, state.q)
        dt = None if previous is None else (state.stamp_ns - previous.stamp_ns) * 1e-9
        if dt is not None and 0.0 < dt <= MAX_DIFFERENCE_S and previous.centres.shape == centres.shape:
            return FootprintMotion(state.stamp_ns, centres, (centres - previous.centres) / dt)
        v_base = np.asarray(self.model.base_velocity_world(state.q, state.nu), dtype=float).reshape(-1)[:2]
        r = centres - np.asarray(state.base_pose[:2], dtype=float)
        omega = float(state.nu[self._omega])
        return FootprintMotion(state.stamp_ns, centres, v_base + omega * np.stack([-r[:, 1], r[:, 0]], axis=1))

    def footprint_at_rest(self, q, stamp_ns: int = 0) -> FootprintMotion:
        """The footprint standing still at configuration ``q``."""
        centres = self.footprint.centres(self.model, q)
        return FootprintMotion(stamp_ns, centres, np.zeros_like(centres))

    def motion_at_rest(self, base_pose, stamp_ns: int = 0) -> BaseMotion:
        """The disc standing still at ``base_pose`` (before any state has arrived)."""
        return BaseMotion(stamp_ns, self.disc.center(base_pose), np.zeros(2), self.disc.radius)

    def start_q(self, base_pose) -> list[float]:
        """The home configuration with the base at ``base_pose``."""
        q = np.array(self.model.home_q, dtype=float)
        q[:3] = np.asarray(base_pose, dtype=float)[:3]
        return q.tolist()
