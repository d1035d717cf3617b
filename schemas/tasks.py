"""The task hierarchy the controller executes: prioritized task specs, highest priority first.

A :data:`TaskSpec` is one of four kinds, told apart by its ``kind`` field.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal, Union

from pydantic import Field, model_validator

from schemas.base import (
    NonNegativeFloat,
    MAX_DOF,
    FieldValueError,
    JointVector,
    Message,
    Name,
    NonEmptyName,
    PositiveFloat,
    Vec2,
    Vec3,
    WireModel,
)

TaskFrame = Literal["world", "base"]

#: Default slack of the lexicographic constraint (2c), m per axis and stage: 0, the hard constraint of HTMPC's SQP
#: version (its acados version relaxes it by ~0.01, which lets a lower level park the higher task's error anywhere
#: in the band: a banner EE settled 1.8 mm off with nobody around at 0.001, 16 mm at 0.01). At 0 the top task
#: settles within 0.3 mm of the weighted sum's with no conflict (tests/sm2ith/test_core_lexicographic.py).
DEFAULT_TOLERANCE = 0.0


class _TaskBase(WireModel):
    """What every task spec has: an optional name, a weight and a tolerance."""

    name: Name = Field(default="", description="Label for logs and mission events (default: the kind)")
    weight: PositiveFloat = Field(default=1.0, description="Cost weight")
    tolerance: NonNegativeFloat = Field(
        default=DEFAULT_TOLERANCE,
        description="Per-axis slack of the lexicographic constraint (2c) that freezes this level once solved, m "
                    "(0: the hard constraint |e| <= |e*|, up to the solver's feasibility tolerance)",
    )

    @property
    def label(self) -> str:
        """``name`` if given, else the kind."""
        return self.name or self.kind  # type: ignore[attr-defined]


class EEPositionTask(_TaskBase):
    """Bring the end effector to ``target`` (in ``frame``)."""

    kind: Literal["ee_position"] = "ee_position"
    target: Vec3
    frame: TaskFrame = "world"


class BasePositionTask(_TaskBase):
    """Bring the base to ``target`` (x, y), world frame."""

    kind: Literal["base_position"] = "base_position"
    target: Vec2


class BaseLineTask(_TaskBase):
    """Drive the base along the straight line ``start`` → ``goal`` at ``cruise_speed``."""

    kind: Literal["base_line"] = "base_line"
    start: Vec2
    goal: Vec2
    cruise_speed: PositiveFloat = Field(description="m/s")
    timed_from_ns: int | None = Field(
        default=None, ge=0,
        description="Time-indexed: the reference point leaves start at this stamp (the robot state's clock, ns) "
                    "and moves on at cruise_speed whatever the base does, so a base held back falls behind it "
                    "(a path-following task). None: the point starts each step at the base's projection onto "
                    "the line (HTMPC's base path task: a base held back is never pulled after a reference "
                    "that ran away)")

    @model_validator(mode="after")
    def _has_direction(self) -> BaseLineTask:
        if self.start == self.goal:
            raise FieldValueError("goal", "equals start, so the line has no direction")
        return self


class ArmPostureTask(_TaskBase):
    """Hold the arm joints at ``target``."""

    kind: Literal["arm_posture"] = "arm_posture"
    target: JointVector = Field(description=f"Arm joint positions (at most {MAX_DOF})")


TaskSpec = Annotated[
    Union[EEPositionTask, BasePositionTask, BaseLineTask, ArmPostureTask], Field(discriminator="kind")
]
TASK_KINDS: tuple[str, ...] = ("ee_position", "base_position", "base_line", "arm_posture")


class TaskHierarchy(Message):
    """The tasks to execute, ``levels[0]`` being the highest priority."""

    topic: ClassVar[str] = "tasks/hierarchy"

    mission_id: NonEmptyName
    levels: Annotated[list[TaskSpec], Field(min_length=1, max_length=MAX_DOF)]
