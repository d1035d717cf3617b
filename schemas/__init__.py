"""SM2ITH wire contract: pydantic v2 messages, key expressions and JSON Schema export.

Decode a payload with :func:`decode` (raises :class:`DecodeError` naming the field at fault), encode
with :func:`encode`; find keys with :mod:`schemas.keys`.
"""

from schemas.base import SCHEMA_VERSION, FieldValueError, Message, WireModel
from schemas.codec import DecodeError, decode, encode
from schemas.humans import (
    Detection,
    HumanDetections,
    HumanPrediction,
    HumanPredictions,
    HumanTracks,
    Track,
)
from schemas.keys import MESSAGE_TYPES, key, key_for, model_for_key
from schemas.mission import MissionEvent
from schemas.mocap import MocapBasePose
from schemas.plan import HumanTrajectory, LevelStats, Plan, SolverStats
from schemas.robot import RobotCommand, RobotState, SafetyStatus
from schemas.status import ServiceHeartbeat
from schemas.tasks import (
    ArmPostureTask,
    BaseLineTask,
    BasePositionTask,
    EEPositionTask,
    TaskHierarchy,
    TaskSpec,
)
from schemas.world import (
    GroundTruthHuman,
    StaticObstacle,
    StaticObstacles,
    WorldClock,
    WorldGroundTruth,
    WorldObject,
    WorldObjects,
)

__all__ = [
    "SCHEMA_VERSION", "Message", "WireModel", "FieldValueError", "DecodeError", "decode", "encode",
    "MESSAGE_TYPES", "key", "key_for", "model_for_key",
    "RobotState", "RobotCommand", "SafetyStatus",
    "Detection", "HumanDetections", "Track", "HumanTracks", "HumanPrediction", "HumanPredictions",
    "GroundTruthHuman", "WorldGroundTruth", "WorldClock", "StaticObstacle", "StaticObstacles",
    "WorldObject", "WorldObjects",
    "EEPositionTask", "BasePositionTask", "BaseLineTask", "ArmPostureTask", "TaskSpec", "TaskHierarchy",
    "HumanTrajectory", "LevelStats", "SolverStats", "Plan",
    "MissionEvent", "ServiceHeartbeat", "MocapBasePose",
]  # fmt: skip
