"""Zenoh key expressions: ``sm2ith/<robot_id>/<topic>[/<suffix>...]``, liveliness ``.../alive/<service>``.

Data keys never contain a chunk starting with ``@`` (Zenoh's ``**`` would not match it) nor a wildcard.
"""

from __future__ import annotations

import re

from schemas.base import Message
from schemas.humans import HumanDetections, HumanPredictions, HumanTracks
from schemas.mission import MissionEvent
from schemas.mocap import MocapBasePose
from schemas.plan import Plan
from schemas.robot import RobotCommand, RobotState, SafetyStatus
from schemas.status import ServiceHeartbeat
from schemas.tasks import TaskHierarchy
from schemas.world import StaticObstacles, WorldClock, WorldGroundTruth, WorldObjects

ROOT = "sm2ith"
ALIVE = "alive"

_ROBOT_ID = re.compile(r"[A-Za-z0-9_-]+")
_CHUNK = re.compile(r"[A-Za-z0-9_.-]+")

#: Every wire message class, by class name.
MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.__name__: cls
    for cls in (
        RobotState, RobotCommand, SafetyStatus,
        HumanDetections, HumanTracks, HumanPredictions,
        WorldGroundTruth, WorldClock, StaticObstacles, WorldObjects,
        TaskHierarchy, Plan, MissionEvent, ServiceHeartbeat, MocapBasePose,
    )
}  # fmt: skip

# Longest topic first, so that a key matches its most specific topic.
_BY_TOPIC: list[tuple[str, type[Message]]] = sorted(
    ((cls.topic, cls) for cls in MESSAGE_TYPES.values()), key=lambda item: -len(item[0])
)
assert len({t for t, _ in _BY_TOPIC}) == len(_BY_TOPIC), "two message types share a topic"
assert ALIVE not in {t.split("/")[0] for t, _ in _BY_TOPIC}, "a topic collides with liveliness keys"


def validate_robot_id(robot_id: str) -> str:
    """Return ``robot_id`` if it is a non-empty string of ``[A-Za-z0-9_-]``; raise ``ValueError`` otherwise."""
    if not isinstance(robot_id, str) or not _ROBOT_ID.fullmatch(robot_id):
        raise ValueError(f"robot_id {robot_id!r} is invalid: use 1 or more of the characters A-Z a-z 0-9 _ -")
    return robot_id


def _validate_path(path: str, what: str) -> str:
    """A ``/``-separated path of non-empty ``[A-Za-z0-9_.-]`` chunks (so: no ``@``, no wildcards)."""
    if not isinstance(path, str) or not all(_CHUNK.fullmatch(chunk) for chunk in path.split("/")):
        raise ValueError(
            f"{what} {path!r} is invalid: use '/'-separated, non-empty chunks of A-Z a-z 0-9 _ . -"
        )
    return path


def key(robot_id: str, topic: str) -> str:
    """The data key ``sm2ith/<robot_id>/<topic>``."""
    result = f"{ROOT}/{validate_robot_id(robot_id)}/{_validate_path(topic, 'topic')}"
    assert not any(chunk.startswith("@") for chunk in result.split("/")), result
    return result


def key_for(model_cls: type[Message], robot_id: str, *suffix: str) -> str:
    """The key a message type is published on, e.g. ``key_for(ServiceHeartbeat, "r1", "tracker")``."""
    if not (isinstance(model_cls, type) and issubclass(model_cls, Message) and model_cls.topic):
        raise TypeError(f"{model_cls!r} is not a wire message type with a topic")
    return key(robot_id, "/".join((model_cls.topic, *suffix)))


def alive_prefix(robot_id: str) -> str:
    """``sm2ith/<robot_id>/alive``: the liveliness tokens of a robot's services live under it."""
    return key(robot_id, ALIVE)


def alive_key(robot_id: str, service: str) -> str:
    """The liveliness token key of one service: ``sm2ith/<robot_id>/alive/<service>``."""
    return key(robot_id, f"{ALIVE}/{_validate_path(service, 'service')}")


def model_for_key(key_expr: str) -> type[Message] | None:
    """The message type published on ``key_expr`` (a concrete data key), or ``None`` if none is."""
    parts = key_expr.split("/", 2) if isinstance(key_expr, str) else []
    if len(parts) != 3 or parts[0] != ROOT or not _ROBOT_ID.fullmatch(parts[1]):
        return None
    rest = parts[2]
    for topic, cls in _BY_TOPIC:
        if rest == topic or rest.startswith(topic + "/"):
            return cls
    return None
