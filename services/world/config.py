"""The ``world`` section of a scene file, as typed models, and the world's reading of ``robot``.

A world section (every field optional except the walkers' ``start``)::

    world:
      physics_hz: 100              # crowd integration rate
      control_period_s: 0.1        # one lockstep step (the controller's dt)
      room: {center: [0, 0], size: [8, 6]}   # optional; walkers' routes and objects must lie inside
      mocap: {rate_hz: 50, noise_std: 0.01, dropout: 0.0}
      crowd: {time_horizon: 2.0, perturbation: 0.05, ...}   # RVO2 settings (CrowdSettings)
      walkers:                     # a mapping, so that `extends:` variants can change one walker
        h1: {kind: scripted, start: [0, 2.5], waypoints: [[0, -2.5]], route: once, speed: 0.5}
        h2: {kind: reactive, start: [3, 0], waypoints: [[-3, 0], [3, 0]], route: on_event,
             release_on: [started, task_switched], enabled: false}
      obstacles: {pillar: {center: [1, 2], radius: 0.3}}
      objects: {hat: {position: [2, 2, 0.75]}}

Walker kinds and routes are those of :mod:`services.world.crowd`. A walker with ``route: on_event``
stands at its start and walks to its next waypoint (cyclically) each time a mission event listed in
its ``release_on`` arrives. ``enabled: false`` keeps a walker in the file but out of the world, so
the paper's 1-, 2- and 3-human variants differ by one line each.

The robot section belongs to the driver's and sequencer's formats; the world reads only its
``name`` and ``start`` (:class:`RobotStart`) and ignores the rest.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from schemas.mission import MissionEventKind
from services.scene import scene_section
from services.world.crowd import PERSONAL_SPACE_M, CircleObstacle, CrowdConfig, WalkerKind, WalkerSpec

Point2 = tuple[float, float]
Point3 = tuple[float, float, float]
_ID = re.compile(r"[A-Za-z0-9_.-]+")
#: Relative slack when checking that one rate divides another.
_RATIO_TOL = 1e-6


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class WalkerConfig(_Section):
    """One simulated person; the fields of :class:`~services.world.crowd.WalkerSpec` plus scene-only ones."""

    kind: WalkerKind = "scripted"
    start: Point2
    waypoints: list[Point2] = Field(default_factory=list)
    route: Literal["once", "loop", "pingpong", "on_event"] = "pingpong"
    speed: float = Field(default=1.0, gt=0, le=5.0, description="preferred walking speed, m/s")
    radius: float = Field(default=0.3, gt=0, le=2.0, description="m")
    start_delay_s: float = Field(default=0.0, ge=0)
    dwell_s: float = Field(default=0.0, ge=0, description="stand this long at each waypoint")
    release_delay_s: float = Field(default=0.0, ge=0, description="on_event: wait this long after a release")
    arrive_tol: float = Field(default=0.1, gt=0)
    block_s: float | None = Field(
        default=None, ge=0, description="adversarial: after blocking the robot this long (from first reaching its "
                                        "standoff) walk the waypoints instead (none: stand); default never")
    leave_when_unyielding_s: float | None = Field(
        default=None, gt=0, description="adversarial: once at the robot, give up as soon as the robot has not backed "
                                        "away from them for this long (it stopped yielding); block_s is then the cap")
    release_on: list[MissionEventKind] = Field(
        default_factory=lambda: ["started", "task_switched"], description="on_event: mission events that release"
    )
    enabled: bool = True

    @model_validator(mode="after")
    def _route_fits_kind(self) -> WalkerConfig:
        if self.kind != "adversarial" and not self.waypoints:
            raise ValueError(f"a {self.kind} walker needs at least one waypoint")
        return self

    def spec(self, name: str) -> WalkerSpec:
        return WalkerSpec(
            name=name, start=tuple(self.start), waypoints=tuple(tuple(w) for w in self.waypoints), kind=self.kind,
            speed=self.speed, radius=self.radius, route=self.route, start_delay_s=self.start_delay_s,
            dwell_s=self.dwell_s, release_delay_s=self.release_delay_s, arrive_tol=self.arrive_tol,
            block_s=self.block_s, leave_when_unyielding_s=self.leave_when_unyielding_s,
        )  # fmt: skip


class ObstacleConfig(_Section):
    """A static vertical cylinder."""

    center: Point2
    radius: float = Field(gt=0, le=10.0)


class ObjectConfig(_Section):
    """A pick-and-place object at its initial position."""

    position: Point3


class MocapConfig(_Section):
    """What the simulated motion-capture system reports."""

    rate_hz: float = Field(default=50.0, gt=0, le=1000.0)
    noise_std: float = Field(default=0.01, ge=0, le=1.0, description="position noise per axis, m")
    dropout: float = Field(default=0.0, ge=0, lt=1.0, description="probability a person is missed in a frame")


class CrowdSettings(_Section):
    """RVO2 settings of the simulated people (see :class:`~services.world.crowd.CrowdConfig`)."""

    neighbor_dist: float = Field(default=5.0, gt=0)
    max_neighbors: int = Field(default=10, ge=1)
    time_horizon: float = Field(default=2.0, gt=0)
    time_horizon_obst: float = Field(default=1.0, gt=0)
    adversary_standoff: float = Field(default=0.0, ge=0)
    perturbation: float = Field(default=0.05, ge=0)
    personal_space: float = Field(default=PERSONAL_SPACE_M, ge=0, le=2.0,
                                  description="m a reacting walker keeps clear beyond its body (Hall: 0.45 m from "
                                              "its centre); 0: the RVO2 body radius alone")

    def crowd_config(self, dt: float, seed: int) -> CrowdConfig:
        return CrowdConfig(dt=dt, seed=seed, **self.model_dump())


class RoomConfig(_Section):
    """The walkable rectangle (for checks and viewers)."""

    center: Point2 = (0.0, 0.0)
    size: Point2

    @field_validator("size")
    @classmethod
    def _positive(cls, size: Point2) -> Point2:
        if min(size) <= 0:
            raise ValueError(f"both sides must be > 0, got {list(size)}")
        return size

    def contains(self, point: Point2) -> bool:
        return all(abs(p - c) <= s / 2 + 1e-9 for p, c, s in zip(point, self.center, self.size))


def _whole(ratio: float) -> bool:
    return ratio >= 1 - _RATIO_TOL and abs(ratio - round(ratio)) <= _RATIO_TOL * max(1.0, ratio)


class WorldSection(_Section):
    """The ``world`` section of a scene."""

    physics_hz: float = Field(default=100.0, gt=0, le=10_000.0)
    control_period_s: float = Field(default=0.1, gt=0, le=10.0)
    room: RoomConfig | None = None
    mocap: MocapConfig = Field(default_factory=MocapConfig)
    crowd: CrowdSettings = Field(default_factory=CrowdSettings)
    walkers: dict[str, WalkerConfig] = Field(default_factory=dict)
    obstacles: dict[str, ObstacleConfig] = Field(default_factory=dict)
    objects: dict[str, ObjectConfig] = Field(default_factory=dict)

    @field_validator("walkers", "obstacles", "objects")
    @classmethod
    def _valid_names(cls, items: dict) -> dict:
        for name in items:
            if not _ID.fullmatch(name):
                raise ValueError(f"name {name!r} is invalid: use 1 or more of A-Z a-z 0-9 _ . -")
        return items

    @model_validator(mode="after")
    def _rates_divide(self) -> WorldSection:
        per_frame = self.physics_hz / self.mocap.rate_hz
        if not _whole(per_frame):
            raise ValueError(f"mocap.rate_hz {self.mocap.rate_hz} must divide physics_hz {self.physics_hz}")
        per_period = self.control_period_s * self.mocap.rate_hz
        if not _whole(per_period):
            raise ValueError(
                f"control_period_s {self.control_period_s} must be a whole number of mocap frames "
                f"(1/{self.mocap.rate_hz} s)"
            )
        if self.room is not None:
            self._check_inside_room()
        return self

    def _check_inside_room(self) -> None:
        room = self.room
        for name, walker in self.walkers.items():
            for i, point in enumerate([walker.start, *walker.waypoints]):
                if not room.contains(point):
                    where = "start" if i == 0 else f"waypoints.{i - 1}"
                    raise ValueError(f"walkers.{name}.{where} {list(point)} lies outside the room")
        for name, obj in self.objects.items():
            if not room.contains(obj.position[:2]):
                raise ValueError(f"objects.{name}.position {list(obj.position)} lies outside the room")

    # --------------------------------------------------------------- derived
    @property
    def physics_steps_per_frame(self) -> int:
        return round(self.physics_hz / self.mocap.rate_hz)

    @property
    def frames_per_period(self) -> int:
        return round(self.control_period_s * self.mocap.rate_hz)

    @property
    def physics_steps_per_period(self) -> int:
        return self.physics_steps_per_frame * self.frames_per_period

    @property
    def physics_dt_ns(self) -> int:
        """The physics step in ns; the control period is exactly ``physics_steps_per_period`` of them."""
        return round(1e9 * self.control_period_s / self.physics_steps_per_period)

    def enabled_walkers(self) -> list[tuple[str, WalkerConfig]]:
        """The walkers in the world, in file order (their index is the ground truth's ``human_id``)."""
        return [(name, w) for name, w in self.walkers.items() if w.enabled]

    def walker_specs(self) -> list[WalkerSpec]:
        return [w.spec(name) for name, w in self.enabled_walkers()]

    def circle_obstacles(self) -> list[CircleObstacle]:
        return [CircleObstacle(name, tuple(o.center), o.radius) for name, o in self.obstacles.items()]


class RobotStart(BaseModel):
    """What the world reads of the ``robot`` section: the robot's name and start pose (x, y, yaw)."""

    model_config = ConfigDict(extra="ignore", allow_inf_nan=False)

    name: str
    start: Point3 = (0.0, 0.0, 0.0)

    @field_validator("start")
    @classmethod
    def _finite(cls, start: Point3) -> Point3:
        if not all(math.isfinite(v) for v in start):
            raise ValueError("start must be finite")
        return start


def load_world(scene: str | Path) -> tuple[WorldSection, RobotStart]:
    """The scene's world section and robot start; :class:`~services.scene.SceneError` names what is wrong."""
    return scene_section(scene, "world", WorldSection), scene_section(scene, "robot", RobotStart)
