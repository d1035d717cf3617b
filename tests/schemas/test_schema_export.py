"""JSON Schema export: one object schema per message, written by the CLI, that every example satisfies."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from schema_examples import examples

from schemas import MESSAGE_TYPES
from schemas.export import JSON_SCHEMA_DIALECT, export_schemas, json_schema
from schemas.plan import STATUS_OF_STEP_KIND, STEP_KINDS

try:
    import jsonschema

    def validate(instance, schema):
        jsonschema.Draft202012Validator(schema).validate(instance)

    Violation: type[Exception] = jsonschema.ValidationError
except ImportError:
    from mini_jsonschema import SchemaViolation as Violation
    from mini_jsonschema import validate

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_schema_is_an_object_schema_that_its_example_satisfies(name):
    schema = json_schema(MESSAGE_TYPES[name])
    assert schema["type"] == "object" and schema["title"] == name and schema["$schema"] == JSON_SCHEMA_DIALECT
    assert {"stamp_ns", "seq", "schema_version"} <= set(schema["properties"])
    assert "topic" not in schema["properties"]
    json.dumps(schema, allow_nan=False)  # plain JSON
    validate(examples()[name].model_dump(mode="json"), schema)


@pytest.mark.parametrize(
    ("name", "field", "value"),
    [("RobotState", "mode", "flying"), ("RobotState", "ee_position", [1.0]), ("HumanTracks", "extra", 1),
     ("TaskHierarchy", "levels", [{"kind": "teleport"}]), ("WorldClock", "step", -1),
     ("WorldClock", "schema_version", 2), ("ServiceHeartbeat", "rx_ok", {"a": "many"})],
)  # fmt: skip
def test_schema_rejects_what_the_model_rejects(name, field, value):
    data = examples()[name].model_dump(mode="json") | {field: value}
    with pytest.raises(Violation):
        validate(data, json_schema(MESSAGE_TYPES[name]))


def test_task_spec_schema_is_discriminated_on_kind():
    levels = json_schema(MESSAGE_TYPES["TaskHierarchy"])["properties"]["levels"]["items"]
    assert levels["discriminator"]["propertyName"] == "kind"
    assert set(levels["discriminator"]["mapping"]) == {"ee_position", "base_position", "base_line", "arm_posture"}


def test_export_writes_one_file_per_message(tmp_path):
    written = export_schemas(tmp_path / "out")
    assert sorted(p.name for p in written) == sorted(f"{n}.json" for n in MESSAGE_TYPES)
    for path in written:
        assert json.loads(path.read_text()) == json_schema(MESSAGE_TYPES[path.stem])


def test_cli_export_and_help(tmp_path):
    run = [sys.executable, "-m", "schemas"]
    result = subprocess.run(
        [*run, "export", str(tmp_path)], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert len(result.stdout.split()) == len(MESSAGE_TYPES) == len(list(tmp_path.glob("*.json")))
    assert json.loads((tmp_path / "Plan.json").read_text())["type"] == "object"
    help_text = subprocess.run([*run, "--help"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    assert "export" in help_text
    assert subprocess.run([*run], cwd=REPO, capture_output=True).returncode != 0


def test_plan_schema_lists_every_step_kind_and_keeps_older_plans_valid():
    stats = json_schema(MESSAGE_TYPES["Plan"])["$defs"]["SolverStats"]
    kind = stats["properties"]["step_kind"]
    assert kind["enum"] == list(STEP_KINDS) and kind["default"] == "solved"
    assert all(f"'{k}'" in kind["description"] for k in STEP_KINDS)  # each kind is documented
    assert "step_kind" not in stats["required"] and "status" in stats["required"]
    assert set(STATUS_OF_STEP_KIND.values()) <= set(stats["properties"]["status"]["enum"])
    plan = json_schema(MESSAGE_TYPES["Plan"])
    data = examples()["Plan"].model_dump(mode="json")
    del data["stats"]["step_kind"]
    validate(data, plan)  # a plan from before step_kind
    with pytest.raises(Violation):
        validate(data | {"stats": data["stats"] | {"step_kind": "guessed"}}, plan)
