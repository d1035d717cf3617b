"""Every message type round-trips through its JSON payload, and the public surface is complete."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from schema_examples import examples

import schemas
from schemas import MESSAGE_TYPES, Message, RobotState, decode, encode
from schemas.plan import STATUS_OF_STEP_KIND, STEP_KINDS


def test_every_message_type_has_an_example_and_a_distinct_topic():
    assert set(examples()) == set(MESSAGE_TYPES)
    topics = [cls.topic for cls in MESSAGE_TYPES.values()]
    assert all(topics) and len(set(topics)) == len(topics)


def test_every_message_type_is_reexported_and_subclasses_message():
    for name, cls in MESSAGE_TYPES.items():
        assert getattr(schemas, name) is cls
        assert issubclass(cls, Message) and cls.schema_name() == name


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_round_trip(name):
    message = examples()[name]
    payload = encode(message)
    assert isinstance(payload, bytes)
    decoded = decode(type(message), payload)
    assert decoded == message
    assert encode(decoded) == payload


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_decode_accepts_str_bytearray_and_memoryview(name):
    message = examples()[name]
    payload = encode(message)
    for form in (payload.decode(), bytearray(payload), memoryview(payload)):
        assert decode(type(message), form) == message


def test_defaults_fill_seq_and_schema_version():
    state = decode(RobotState, encode(examples()["RobotState"]).replace(b'"seq":7,', b""))
    assert state.seq == 0 and state.schema_version == schemas.SCHEMA_VERSION


def test_task_labels_default_to_kind():
    levels = examples()["TaskHierarchy"].levels
    assert [level.label for level in levels] == ["hold cup", "base_line", "base_position", "arm_posture"]


def test_decode_rejects_a_non_message_type():
    with pytest.raises(TypeError):
        decode(dict, b"{}")


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=60, deadline=None)
@given(q=st.lists(finite, min_size=1, max_size=12), nu=st.lists(finite, min_size=1, max_size=12))
def test_any_finite_floats_round_trip_exactly(q, nu):
    base = examples()["RobotState"]
    message = base.model_copy(update={"q": q, "nu": nu, "joint_names": [f"j{i}" for i in range(len(q))]})
    decoded = decode(RobotState, encode(message))
    assert decoded.q == q and decoded.nu == nu
    assert all(math.copysign(1, a) == math.copysign(1, b) for a, b in zip(decoded.q, q))


@pytest.mark.parametrize(("status", "kind"), [("ok", "solved"), ("fallback_shifted", "shifted"),
                                              ("fallback_brake", "brake"), ("failed", "solved")])  # fmt: skip
def test_a_plan_from_before_step_kind_decodes_with_the_kind_its_status_tells(status, kind):
    plan = examples()["Plan"]
    old = plan.model_dump(mode="json")
    del old["stats"]["step_kind"]
    old["stats"]["status"] = status
    decoded = decode(type(plan), json.dumps(old))
    assert decoded.stats.step_kind == kind and decoded.stats.status == status


@pytest.mark.parametrize("kind", STEP_KINDS)
def test_every_step_kind_round_trips_with_its_status(kind):
    plan = examples()["Plan"]
    stats = plan.stats.model_copy(update={"step_kind": kind, "status": STATUS_OF_STEP_KIND[kind]})
    message = plan.model_copy(update={"stats": stats})
    decoded = decode(type(plan), encode(message))
    assert decoded == message and decoded.stats.step_kind == kind
    assert (decoded.stats.status == "ok") == (kind == "solved")
