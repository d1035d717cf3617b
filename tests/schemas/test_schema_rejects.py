"""Bad payloads are rejected with a DecodeError whose ``field`` names the field at fault."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from typing import Any

import pytest
from pydantic import ValidationError
from schema_examples import COV, examples

from schemas import DecodeError, HumanTracks, RobotState, Track, decode
from schemas.base import MAX_LIST, MAX_TEXT
from schemas.codec import MAX_PAYLOAD_BYTES

NAN, INF = math.nan, math.inf


def _data(name: str) -> dict[str, Any]:
    return examples()[name].model_dump(mode="json")


def _set(data: Any, path: str, value: Any) -> None:
    *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
    for part in parents:
        data = data[part]
    data[last] = value


def _rejected(name: str, data: Any) -> DecodeError:
    payload = data if isinstance(data, bytes) else json.dumps(data).encode()  # NaN/Infinity as JSON tokens
    with pytest.raises(DecodeError) as info:
        decode(type(examples()[name]), payload)
    error = info.value
    assert isinstance(error, ValueError) and str(error).startswith(f"{error.field}: ") and error.reason
    return error


def _setting(path: str, value: Any) -> Callable[[dict], None]:
    return lambda data: _set(data, path, value)


CASES = [
    # non-finite floats, deep inside
    ("HumanTracks", _setting("tracks.0.position.1", NAN), "tracks.0.position.1"),
    ("HumanTracks", _setting("tracks.0.covariance.3.2", INF), "tracks.0.covariance.3.2"),
    ("RobotCommand", _setting("u.1.0", -INF), "u.1.0"),
    ("Plan", _setting("q_trajectory.2.3", INF), "q_trajectory.2.3"),
    ("Plan", _setting("stats.levels.0.cost", NAN), "stats.levels.0.cost"),
    ("Plan", _setting("human_trajectories.0.trajectory.3.0", NAN), "human_trajectories.0.trajectory.3.0"),
    ("HumanPredictions", _setting("predictions.0.desired_velocity.0", NAN), "predictions.0.desired_velocity.0"),
    ("TaskHierarchy", _setting("levels.0.target.2", NAN), "levels.0.target.2"),
    ("TaskHierarchy", _setting("levels.1.cruise_speed", INF), "levels.1.cruise_speed"),
    ("SafetyStatus", _setting("last_command_age_s", NAN), "last_command_age_s"),
    ("ServiceHeartbeat", _setting("uptime_s", INF), "uptime_s"),
    # shapes
    ("Plan", lambda d: d["times"].pop(), "times"),
    ("Plan", lambda d: d["ee_trajectory"].append([0.0, 0.0, 0.0]), "ee_trajectory"),
    ("Plan", lambda d: d["human_trajectories"][0]["trajectory"].pop(), "human_trajectories.0.trajectory"),
    ("Plan", lambda d: d["q_trajectory"][2].pop(), "q_trajectory.2"),
    ("Plan", _setting("base_trajectory.1", [0.0, 0.0]), "base_trajectory.1"),
    ("RobotCommand", lambda d: d["nu"][1].append(0.0), "nu.1"),
    ("RobotCommand", lambda d: d["u"][0].pop(), "u.0"),
    ("RobotCommand", lambda d: d["u"].pop(), "u"),
    ("RobotCommand", _setting("nu", []), "nu"),
    ("HumanTracks", _setting("tracks.0.covariance", COV[:3]), "tracks.0.covariance"),
    ("HumanTracks", _setting("tracks.0.covariance.1", [0.0, 0.0, 0.0]), "tracks.0.covariance.1"),
    ("HumanTracks", _setting("tracks.0.covariance.0.1", 0.5), "tracks.0.covariance.0.1"),
    ("HumanTracks", _setting("tracks.0.covariance.2.2", -0.1), "tracks.0.covariance.2.2"),
    ("HumanPredictions", lambda d: d["predictions"][0]["trajectory"].pop(), "predictions.0.trajectory"),
    ("RobotState", lambda d: d["joint_names"].pop(), "joint_names"),
    ("RobotState", _setting("ee_position", [1.0, 2.0]), "ee_position"),
    ("HumanDetections", _setting("detections.1.position", [1.0, 2.0, 3.0]), "detections.1.position"),
    # enum values
    ("RobotState", _setting("mode", "flying"), "mode"),
    ("HumanTracks", _setting("tracks.0.status", "ghost"), "tracks.0.status"),
    ("Plan", _setting("stats.status", "meh"), "stats.status"),
    ("Plan", _setting("stats.step_kind", "guessed"), "stats.step_kind"),
    # a status that says otherwise than the step's kind (a rescue is not "ok")
    ("Plan", _setting("stats.step_kind", "rescue"), "stats.status"),
    ("Plan", lambda d: d["stats"].update(status="fallback_brake", step_kind="shifted"), "stats.status"),
    ("Plan", _setting("method", "magic"), "method"),
    ("StaticObstacles", _setting("obstacles.0.kind", "square"), "obstacles.0.kind"),
    ("TaskHierarchy", _setting("levels.0.frame", "robot"), "levels.0.frame"),
    ("MissionEvent", _setting("event", "exploded"), "event"),
    ("ServiceHeartbeat", _setting("state", "zombie"), "state"),
    ("HumanPredictions", _setting("model", "sfm"), "model"),
    ("SafetyStatus", _setting("state", "panic"), "state"),
    # versions, task kinds, unknown / missing fields, values out of range
    ("WorldClock", _setting("schema_version", 2), "schema_version"),
    ("TaskHierarchy", _setting("levels.1.kind", "teleport"), "levels.1.kind"),
    ("TaskHierarchy", lambda d: d["levels"][1].pop("kind"), "levels.1.kind"),
    ("TaskHierarchy", _setting("levels", []), "levels"),
    ("TaskHierarchy", _setting("levels.1.goal", [0.0, 0.0]), "levels.1.goal"),
    ("TaskHierarchy", _setting("levels.2.weight", 0.0), "levels.2.weight"),
    ("HumanTracks", _setting("tracks.0.colour", "red"), "tracks.0.colour"),
    ("RobotState", lambda d: d.pop("robot_name"), "robot_name"),
    ("RobotState", _setting("stamp_ns", -1), "stamp_ns"),
    ("RobotCommand", _setting("dt", 0.0), "dt"),
    ("HumanTracks", _setting("tracks.0.radius", -0.3), "tracks.0.radius"),
    ("HumanTracks", lambda d: d["tracks"].append(d["tracks"][0]), "tracks.1.track_id"),
    ("HumanPredictions", lambda d: d["predictions"].append(d["predictions"][0]), "predictions.1.track_id"),
    ("WorldObjects", lambda d: d["objects"].append(d["objects"][0]), "objects.1.object_id"),
    ("MissionEvent", _setting("event", "failed"), "reason"),
    ("MissionEvent", lambda d: d.update(event="failed", reason="  "), "reason"),
    # huge inputs
    ("HumanDetections", _setting("detections", [{"position": [0.0, 0.0]}] * (MAX_LIST + 1)), "detections"),
    ("Plan", _setting("times", [0.0] * (MAX_LIST + 1)), "times"),
    ("RobotState", _setting("q", [0.0] * 1000), "q"),
    ("ServiceHeartbeat", _setting("rx_ok", {f"k{i}": 1 for i in range(MAX_LIST + 1)}), "rx_ok"),
    ("ServiceHeartbeat", _setting("detail", "x" * (MAX_TEXT + 1)), "detail"),
]


@pytest.mark.parametrize(("name", "mutate", "field"), CASES, ids=[f"{c[0]}:{c[2]}" for c in CASES])
def test_rejected_naming_the_field(name, mutate, field):
    data = _data(name)
    mutate(data)
    assert _rejected(name, data).field == field


def test_failed_mission_event_with_a_reason_is_accepted():
    data = _data("MissionEvent") | {"event": "failed", "reason": "human blocked the door"}
    assert decode(type(examples()["MissionEvent"]), json.dumps(data)).reason == "human blocked the door"


@pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity", b"1e999"])
def test_non_finite_json_literals_are_rejected(literal):
    payload = json.dumps(_data("RobotState")).encode()
    payload = payload.replace(b'"ee_position": [0.8', b'"ee_position": [' + literal)
    assert b"[" + literal in payload
    assert _rejected("RobotState", payload).field == "ee_position.0"


@pytest.mark.parametrize("payload", [b"", b"{", b'{"stamp_ns": 1,}', b"not json", b"\xff\xfe{}"])
def test_bad_json(payload):
    assert _rejected("RobotState", payload).field == "<json>"


@pytest.mark.parametrize("payload", [b"[1, 2]", b"42", b'"robot"', b"null"])
def test_json_that_is_not_an_object(payload):
    assert _rejected("RobotState", payload).field == "<root>"


def test_oversized_payload_is_rejected_before_parsing():
    error = _rejected("HumanDetections", b" " * (MAX_PAYLOAD_BYTES + 1))
    assert error.field == "<payload>"


def test_reason_says_how_many_other_errors_there_were():
    data = _data("RobotState") | {"mode": "flying", "robot_name": ""}
    assert "1 more error" in _rejected("RobotState", data).reason


def test_constructing_in_python_rejects_nan_too():
    with pytest.raises(ValidationError, match="finite"):
        Track(track_id=1, status="confirmed", position=[NAN, 0.0], velocity=[0.0, 0.0], covariance=COV,
              radius=0.3, last_seen_ns=0)  # fmt: skip
    with pytest.raises(ValidationError, match="joint_names"):
        RobotState(**(_data("RobotState") | {"joint_names": ["a"]}))
    assert HumanTracks(stamp_ns=0, tracks=[]).tracks == []
