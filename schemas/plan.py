"""The controller's plan: the robot's and the humans' trajectories over the horizon, with solver stats.

Every trajectory has ``horizon + 1`` points (stage 0 is the current state). ``stats.step_kind`` says
what the step executed (a full solve or which fallback), ``stats.status`` the same as the older
status vocabulary (one status per kind, :data:`STATUS_OF_STEP_KIND`).
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar, Literal

from pydantic import Field, model_validator

from schemas.base import (
    MAX_LIST,
    BoundedList,
    FieldValueError,
    JointVector,
    Message,
    Name,
    NonEmptyName,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    Vec2,
    Vec3,
    WireModel,
)

PlanMethod = Literal["sm2ith", "cvmm", "react", "weighted"]
#: What one control step executed (see :class:`SolverStats`).
StepKind = Literal["solved", "partial", "unconverged", "rescue", "shifted", "brake", "hold"]
#: The step kinds, in order; every kind but ``solved`` is a fallback.
STEP_KINDS: tuple[str, ...] = StepKind.__args__  # type: ignore[attr-defined]
#: The step's verdict in the older status vocabulary: ``ok`` only for a step that solved.
SolveStatus = Literal["ok", "fallback_partial", "fallback_unconverged", "fallback_rescue", "fallback_shifted",
                      "fallback_brake", "fallback_hold", "failed"]  # fmt: skip
#: The status of each step kind (``failed`` is not among them: see :class:`SolverStats`).
STATUS_OF_STEP_KIND: dict[str, str] = {"solved": "ok", **{k: f"fallback_{k}" for k in STEP_KINDS if k != "solved"}}
#: A message without ``step_kind`` (from before it existed): the kind its status tells. Those controllers
#: sent ``ok`` for partial, rescue and unconverged steps too, so ``ok`` reads as ``solved``; they sent
#: ``failed`` for a fallback kind they did not know, which no controller produced.
STEP_KIND_OF_STATUS: dict[str, str] = {v: k for k, v in STATUS_OF_STEP_KIND.items()} | {"failed": "solved"}
STEP_KIND_DESCRIPTION = (
    "What this control step executed: "
    "'solved' - every level of the hierarchy solved (converged, or stopped on its budget at a feasible iterate); "
    "'partial' - a lower level failed: the plan of the last level that solved (the upper levels only); "
    "'unconverged' - the first level failed, and braking would violate the barrier against constant-velocity "
    "people: the first level's feasible but unconverged iterate (refused only by the SQP's slack rule); "
    "'rescue' - the first level failed: a re-plan of the top task with fixed constant-velocity predictions; "
    "'shifted' - the first level failed: the previous plan shifted by one step and re-checked; "
    "'brake' - the first level failed and nothing else was admissible: decelerate to rest within the limits; "
    "'hold' - no solve: the controller held the robot still (no task hierarchy, a rejected input, stale tracks, "
    "a core error; today such steps publish no Plan, only a RobotCommand with source 'hold'). "
    "Every kind but 'solved' is a fallback. Default for messages from before this field: inferred from status "
    "(fallback_shifted -> shifted, fallback_brake -> brake, ok -> solved)."
)


class LevelStats(WireModel):
    """How the solve of one hierarchy level went."""

    level: NonNegativeInt
    task: Name
    status: Name = Field(description="Backend-specific return status")
    iterations: NonNegativeInt
    solve_ms: NonNegativeFloat
    cost: float


class SolverStats(WireModel):
    """How the whole step's solve went, and what it executed.

    ``step_kind`` is what the step executed; ``status`` is the same in the older vocabulary
    (:data:`STATUS_OF_STEP_KIND`: ``ok`` for ``solved`` only, else ``fallback_<kind>``), kept for the
    readers of ``status``. Given both, they must agree; given only ``status`` (a message from before
    ``step_kind``), the kind is inferred from it (:data:`STEP_KIND_OF_STATUS`).
    """

    backend: NonEmptyName
    status: SolveStatus = Field(description="The step's verdict: 'ok' if it solved, else 'fallback_<step_kind>' "
                                            "('failed': a fallback the controller did not know; no longer sent)")
    step_kind: StepKind = Field(default="solved", description=STEP_KIND_DESCRIPTION)
    levels: BoundedList[LevelStats]
    total_ms: NonNegativeFloat
    step: NonNegativeInt = Field(description="Control step counter")

    @model_validator(mode="before")
    @classmethod
    def _kind_from_status(cls, data: Any) -> Any:
        if not isinstance(data, dict) or not isinstance(data.get("status"), str):
            return data
        status = data["status"]
        if status not in STEP_KIND_OF_STATUS:
            return data  # the field's own validation names it
        if "step_kind" not in data:
            return {**data, "step_kind": STEP_KIND_OF_STATUS[status]}
        kind = data["step_kind"]
        if isinstance(kind, str) and kind in STATUS_OF_STEP_KIND and status != STATUS_OF_STEP_KIND[kind]:
            raise FieldValueError("status", f"{status!r} contradicts step_kind {kind!r} "
                                            f"(whose status is {STATUS_OF_STEP_KIND[kind]!r})")  # fmt: skip
        return data


class HumanTrajectory(WireModel):
    """One human's trajectory as the controller predicted it."""

    track_id: NonNegativeInt
    trajectory: BoundedList[Vec2]


class Plan(Message):
    """The plan of one control step."""

    topic: ClassVar[str] = "controller/plan"

    robot_name: NonEmptyName
    method: PlanMethod
    dt: PositiveFloat
    horizon: Annotated[int, Field(ge=1, le=MAX_LIST - 1)] = Field(description="N; trajectories have N + 1 points")
    times: BoundedList[float] = Field(description="Time of each stage, s (relative to stamp_ns)")
    base_trajectory: BoundedList[Vec3] = Field(description="Base (x, y, yaw) per stage")
    ee_trajectory: BoundedList[Vec3] = Field(description="End-effector position per stage, world frame")
    q_trajectory: BoundedList[JointVector] = Field(description="Configuration per stage")
    human_trajectories: BoundedList[HumanTrajectory]
    stats: SolverStats
    options: BoundedList[Name] = Field(
        default_factory=list,
        description="What this controller adds to or changes in the paper's method, by name (e.g. 'detour', "
                    "'cv_guard=6', 'orca_robot=base'); empty: the paper's formulation as specified",
    )

    @model_validator(mode="after")
    def _lengths_match_horizon(self) -> Plan:
        points = self.horizon + 1
        names = ("times", "base_trajectory", "ee_trajectory", "q_trajectory")
        arrays = {name: getattr(self, name) for name in names}
        for i, human in enumerate(self.human_trajectories):
            arrays[f"human_trajectories.{i}.trajectory"] = human.trajectory
        for name, array in arrays.items():
            if len(array) != points:
                raise FieldValueError(name, f"has {len(array)} points, expected horizon + 1 = {points}")
        width = len(self.q_trajectory[0])
        for i, row in enumerate(self.q_trajectory):
            if len(row) != width:
                raise FieldValueError(f"q_trajectory.{i}", f"has {len(row)} entries, expected {width}")
        return self
