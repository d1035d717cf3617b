"""The mocap service's configuration file (``deploy/mocap/*.yaml``), as typed models.

A file names its ``source`` and has that source's section; the rest is shared::

    source: natnet                 # natnet | vicon | ros2
    natnet: {server: 192.168.1.10, multicast: 239.255.42.99, command_port: 1510, data_port: 1511}
    world: {up_axis: y, yaw_deg: 0, translation: [0, 0, 0]}   # the mocap frame in the world
    people: {rigid_bodies: ["person*"], skeletons: ["*"]}       # glob patterns per kind of body
    robot: {body: stretch, forward_yaw_deg: 0}                  # optional: publishes MocapBasePose
    max_rate_hz: 50                # publish at most this often (Motive streams 120-360 Hz)
    stale_after_s: 0.5             # no frame for this long: the service reports "degraded"

``world.up_axis`` defaults to the source's convention: ``y`` for NatNet (Motive's default
streaming setting), ``z`` for Vicon and ROS 2.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from services.mocap.frames import Selector, UpAxis, WorldTransform
from services.runtime.ros2_link import TRANSPORTS, Ros2Transport
from services.runtime.ros2_types import DEFAULT_DISTRO, DISTROS

POSE_ARRAY = "geometry_msgs/msg/PoseArray"

Source = Literal["natnet", "vicon", "ros2"]
Port = int
DEFAULT_UP: dict[str, UpAxis] = {"natnet": "y", "vicon": "z", "ros2": "z"}


class MocapConfigError(ValueError):
    """A configuration that cannot be used; the message names the file and the field."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class NatNetSettings(_Section):
    """OptiTrack Motive streaming (NatNet 3.0 to 4.1)."""

    server: str = Field(default="127.0.0.1", min_length=1, description="Motive host (its command port answers)")
    local: str = Field(default="0.0.0.0", min_length=1, description="local address to receive on")
    multicast: str | None = Field(default="239.255.42.99", description="multicast group; null for unicast")
    command_port: Port = Field(default=1510, ge=1, le=65535)
    data_port: Port = Field(default=1511, ge=1, le=65535)
    version: str | None = Field(default=None, pattern=r"^\d+\.\d+$",
                                description='bitstream version, e.g. "4.1"; default: what the server reports')
    connect_timeout_s: float = Field(default=1.0, gt=0, description="wait this long for the server's answer")
    keepalive_s: float = Field(default=1.0, gt=0, description="unicast: keep-alive period")


class ViconSettings(_Section):
    """Vicon DataStream (Tracker / Nexus / Shogun), through ``pyvicon-datastream``."""

    server: str = Field(default="localhost:801", min_length=1, description="DataStream host[:port]")
    retry_s: float = Field(default=1.0, gt=0, description="wait between connection attempts")


class Ros2Settings(_Section):
    """A ``geometry_msgs/msg/PoseArray`` of people on Zenoh, from zenoh-bridge-ros2dds (``transport: bridge``,
    the default) or from ROS 2 nodes on rmw_zenoh (``transport: rmw_zenoh``, with ``domain_id``, ``distro``
    and optionally ``type_hash``); see :mod:`services.runtime.ros2_link`."""

    topic: str = Field(default="people/poses", min_length=1,
                       description="the topic, relative to namespace (bridge: the Zenoh key is the topic without '/')")
    frame_id: str | None = Field(default=None, description="reject arrays whose header.frame_id differs")
    transport: Literal[TRANSPORTS] = "bridge"  # type: ignore[valid-type]
    domain_id: int = Field(default=0, ge=0, le=232, description="rmw_zenoh: ROS_DOMAIN_ID")
    namespace: str = Field(default="", description="namespace of a relative topic, e.g. /lab")
    distro: Literal[tuple(DISTROS)] = Field(default=DEFAULT_DISTRO,  # type: ignore[valid-type]
                                             description="rmw_zenoh: its type hashes")
    type_hash: str | None = Field(default=None, description="rmw_zenoh: the PoseArray type hash, over the distro's")

    @model_validator(mode="after")
    def _valid_transport(self) -> Ros2Settings:
        self.ros2_transport()
        return self

    def ros2_transport(self) -> Ros2Transport:
        """The transport these settings describe (:class:`ValueError` if the namespace/topic/hash is invalid)."""
        hashes = {POSE_ARRAY: self.type_hash} if self.type_hash else {}
        transport = Ros2Transport(self.transport, self.domain_id, self.namespace, self.distro, hashes)
        transport.topic(self.topic)
        return transport


class WorldSettings(_Section):
    up_axis: UpAxis | None = None
    yaw_deg: float = Field(default=0.0, description="the mocap frame's x axis (after the up axis) in the world")
    translation: tuple[float, float, float] = Field(default=(0.0, 0.0, 0.0), description="mocap origin, m")


class PeopleSettings(_Section):
    """Glob patterns (``fnmatch``, case-sensitive) of the bodies that are people, per kind."""

    rigid_bodies: list[str] = Field(default_factory=lambda: ["person*", "human*"])
    skeletons: list[str] = Field(default_factory=lambda: ["*"])
    markersets: list[str] = Field(default_factory=list)
    subjects: list[str] = Field(default_factory=lambda: ["person*", "human*"], description="Vicon subjects")
    poses: list[str] = Field(default_factory=lambda: ["*"], description="ROS 2: poses are named pose<i>")


class RobotSettings(_Section):
    body: str | None = Field(default=None, min_length=1, description="name of the robot's body; null: none")
    forward_yaw_deg: float = Field(default=0.0, description="the robot's front, about its up axis from its x")


class MocapConfig(_Section):
    source: Source
    natnet: NatNetSettings | None = None
    vicon: ViconSettings | None = None
    ros2: Ros2Settings | None = None
    world: WorldSettings = Field(default_factory=WorldSettings)
    people: PeopleSettings = Field(default_factory=PeopleSettings)
    robot: RobotSettings = Field(default_factory=RobotSettings)
    frame: str = Field(default="world", min_length=1, description="frame named in the messages")
    max_rate_hz: float = Field(default=50.0, gt=0, le=1000)
    stale_after_s: float = Field(default=0.5, gt=0)

    @model_validator(mode="after")
    def _source_section(self) -> MocapConfig:
        if getattr(self, self.source) is None:
            setattr(self, self.source, {"natnet": NatNetSettings, "vicon": ViconSettings, "ros2": Ros2Settings}
                    [self.source]())  # fmt: skip
        if self.source == "ros2" and self.robot.body is not None:
            raise ValueError("robot.body: a ROS 2 PoseArray carries people only; leave robot.body unset")
        return self

    @property
    def up_axis(self) -> UpAxis:
        return self.world.up_axis or DEFAULT_UP[self.source]

    def transform(self) -> WorldTransform:
        return WorldTransform(self.up_axis, math.radians(self.world.yaw_deg), tuple(self.world.translation))

    def selector(self) -> Selector:
        p = self.people
        people = {"rigid_body": p.rigid_bodies, "skeleton": p.skeletons, "markerset": p.markersets,
                  "subject": p.subjects, "pose": p.poses}  # fmt: skip
        return Selector({kind: tuple(v) for kind, v in people.items()}, self.robot.body,
                        math.radians(self.robot.forward_yaw_deg))  # fmt: skip


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "<top level>"
    return f"{where}: {err['msg']}"


def _overlay(data: dict, section: str, values: dict) -> None:
    current = data.get(section)
    data[section] = {**(current if isinstance(current, dict) else {}), **values}


def load_mocap_config(path: str | Path, overrides: dict | None = None, source_overrides: dict | None = None
                      ) -> MocapConfig:  # fmt: skip
    """Read and validate a config file.

    ``overrides`` (``{"robot": {"body": "r"}, "max_rate_hz": 20}``) win over the file's sections;
    ``source_overrides`` (``{"server": "10.0.0.5"}``) over the section of the file's ``source``.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise MocapConfigError(f"config {path}: cannot be read: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise MocapConfigError(f"config {path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise MocapConfigError(f"config {path}: the top level must be a mapping with a 'source:' key")
    for section, values in (overrides or {}).items():
        if isinstance(values, dict):
            _overlay(data, section, values)
        else:
            data[section] = values
    if source_overrides and data.get("source") in DEFAULT_UP:
        _overlay(data, data["source"], source_overrides)
    try:
        return MocapConfig.model_validate(data)
    except ValidationError as exc:
        raise MocapConfigError(f"config {path}: {_first_error(exc)}") from None
