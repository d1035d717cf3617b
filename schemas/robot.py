"""Robot-side messages: the measured state, the command to execute, and the driver's safety status.

Configuration ``q = (x, y, yaw, arm joints...)``; pseudo-velocity ``nu`` (see docs/architecture.md).
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import Field, model_validator

from schemas.base import (
    MAX_DOF,
    MAX_LIST,
    FieldValueError,
    JointVector,
    Message,
    Name,
    NonEmptyName,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    Text,
    Vec3,
)

RobotMode = Literal["running", "stopping", "stopped", "fault"]
SafetyState = Literal["ok", "slowing", "stopping", "stopped"]

#: Rows of a planned trajectory: one joint-space vector per future step (at least one step).
TrajectoryRows = Annotated[list[JointVector], Field(min_length=1, max_length=MAX_LIST)]


class RobotState(Message):
    """The robot's measured state, published by the driver."""

    topic: ClassVar[str] = "robot/state"

    robot_name: NonEmptyName = Field(description='Robot model, e.g. "stretch3" or "ridgeback_ur10"')
    q: JointVector = Field(description="Configuration (x, y, yaw, arm joints...)")
    nu: JointVector = Field(description="Pseudo-velocity")
    joint_names: Annotated[list[NonEmptyName], Field(min_length=1, max_length=MAX_DOF)] = Field(
        description="Name of each entry of q (same length as q)"
    )
    ee_position: Vec3 = Field(description="End-effector position, world frame, m")
    base_pose: Vec3 = Field(description="Base (x, y, yaw), world frame")
    mode: RobotMode

    @model_validator(mode="after")
    def _names_match_q(self) -> RobotState:
        if len(self.joint_names) != len(self.q):
            raise FieldValueError(
                "joint_names", f"has {len(self.joint_names)} names but q has {len(self.q)} entries"
            )
        return self


class RobotCommand(Message):
    """A planned trajectory for the driver to execute: per future step, pseudo-velocity and acceleration."""

    topic: ClassVar[str] = "robot/command"

    robot_name: NonEmptyName
    dt: PositiveFloat = Field(description="Time between rows, s")
    nu: TrajectoryRows = Field(description="Pseudo-velocity per future step")
    u: TrajectoryRows = Field(description="Acceleration (d nu / dt) per future step")
    valid_for_s: PositiveFloat = Field(description="Execute no longer than this after stamp_ns, s")
    source: Name = Field(description="Method/backend that made the plan")
    plan_seq: NonNegativeInt = Field(description="seq of the Plan this command came from")

    @model_validator(mode="after")
    def _rectangular(self) -> RobotCommand:
        if len(self.u) != len(self.nu):
            raise FieldValueError("u", f"has {len(self.u)} rows but nu has {len(self.nu)}")
        width = len(self.nu[0])
        for name in ("nu", "u"):
            for i, row in enumerate(getattr(self, name)):
                if len(row) != width:
                    raise FieldValueError(f"{name}.{i}", f"has {len(row)} entries, expected {width} (nu.0)")
        return self


class SafetyStatus(Message):
    """The driver's safety supervisor: what it is doing to the commands, and why."""

    topic: ClassVar[str] = "safety/status"

    state: SafetyState
    reason: Text = ""
    last_command_age_s: NonNegativeFloat | None = Field(
        default=None, description="Age of the newest command, s (None: no command received yet)"
    )
    interventions: NonNegativeInt = Field(
        default=0,
        description="Times the driver started overriding commands: watchdog stops, and the speed-and-separation "
        "monitor's ok -> slowing/stopping transitions (one per intervention, however long it lasts)",
    )
    substeps: NonNegativeInt = Field(
        default=0, description="Control substeps (10 ms, 100 Hz) the driver has executed (0: not counted)"
    )
    intervened_substeps: NonNegativeInt = Field(
        default=0,
        description="Substeps in which the speed-and-separation monitor changed the commanded velocity (slowed, "
        "stopped or ramping back); intervened_substeps / substeps is the share of time it intervened",
    )

    @model_validator(mode="after")
    def _intervened_within_substeps(self) -> SafetyStatus:
        if self.intervened_substeps > self.substeps:
            raise FieldValueError(
                "intervened_substeps", f"{self.intervened_substeps} exceeds substeps {self.substeps}"
            )
        return self
