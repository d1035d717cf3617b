"""The experiments' scenario: make run's default.yaml with the controller's backend set and no prebuild."""

from __future__ import annotations

import pytest

from experiments.scenario import BASE_SCENARIO, experiment_scenario, write_scenario
from services.launcher.scenario import load_scenario


def controller_args(scenario) -> list[str]:
    return list(next(s for s in scenario.services if s.name == "controller").argv)


def test_the_controller_gets_the_backend_and_no_prebuild_and_nothing_else_changes(tmp_path):
    path = write_scenario(tmp_path, "sqp")
    derived = load_scenario(path, {"RUN_DIR": str(tmp_path)})
    base = load_scenario(BASE_SCENARIO, {"RUN_DIR": str(tmp_path)})
    args = controller_args(derived)
    assert args[args.index("--backend") + 1] == "sqp" and "--no-prebuild" in args
    assert args == controller_args(base) + ["--no-prebuild"]  # make run's controller: the SQP by default too
    assert derived.names() == base.names()
    for name in base.names():
        if name != "controller":
            assert next(s for s in derived.services if s.name == name).argv == \
                next(s for s in base.services if s.name == name).argv
    ipopt = load_scenario(write_scenario(tmp_path, "ipopt", prebuild=True), {"BACKEND": "ipopt"})
    args = controller_args(ipopt)
    assert args[args.index("--backend") + 1] == "ipopt" and "--no-prebuild" not in args


def test_an_unknown_backend_is_named():
    with pytest.raises(ValueError, match="backend 'fast' is not available"):
        experiment_scenario("fast")


def test_a_base_scenario_whose_controller_does_not_take_the_backend_variable_is_refused(tmp_path):
    text = BASE_SCENARIO.read_text().replace('--backend, "${BACKEND}", ', "")
    assert text != BASE_SCENARIO.read_text()
    base = tmp_path / "base.yaml"
    base.write_text(text)
    with pytest.raises(ValueError, match=r"must take --backend \$\{BACKEND\}"):
        experiment_scenario("sqp", base=base)
