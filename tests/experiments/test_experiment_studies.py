"""The studies' run lists (the paper's run counts) and that every scene they generate is valid for
the services that read it (world, driver, sequencer), with the number of people each run claims."""

from __future__ import annotations

from collections import Counter

import pytest

from experiments.cli import main
from experiments.runner import overrides_for, prepare
from experiments.scenes import B_YIELD_HORIZON_S, centre_standoff, random_crossers
from experiments.studies import STUDIES, plan_runs
from services.controller.service import level_weights
from services.driver.scene import robot_section
from services.scene import load_scene, scene_section
from services.sequencer.mission import mission_from_section
from services.world.config import WorldSection


def test_full_preset_has_the_papers_run_counts():
    everything = plan_runs(list(STUDIES), "full")
    assert Counter(r.monitor for r in everything if r.weight_ratio is None) == {"on": 193, "off": 193}
    runs = [r for r in everything if r.monitor == "on"]  # the paper's cells, as deployed
    a = [r for r in runs if r.study == "A"]
    assert len(a) == 60 and Counter(r.method for r in a) == {"sm2ith": 30, "weighted": 30}
    assert {(r.task, r.n_h) for r in a} == {(t, n) for t in ("banner", "cup") for n in (1, 2, 3)}
    # the paper's setting (no monitor) also runs the weighted sum at two more ratios: three in all
    ratios = Counter(r.weighted_ratio for r in everything if r.study == "A" and r.monitor == "off")
    assert ratios == {None: 30, 3.0: 30, 10.0: 30, 100.0: 30}
    b = [r for r in runs if r.study == "B" and r.task == "pick_place"]
    assert len(b) == 80 and Counter(r.method for r in b) == {"sm2ith": 40, "cvmm": 20, "react": 20}
    assert {r.robot for r in b} == {"stretch3", "ridgeback_ur10"}
    assert any(r.task == "random_pick_place" for r in runs)
    c = [r for r in runs if r.study == "C"]
    assert {r.method for r in c} == {"sm2ith", "cvmm"} and {r.robot for r in c} == {"stretch3"}
    assert max(r.n_h for r in runs if r.study == "sweep") == 6
    assert len({r.run_id for r in everything}) == len(everything)


def test_bad_study_or_preset_is_named():
    with pytest.raises(ValueError, match="unknown study 'D'"):
        plan_runs(["D"], "full")
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        plan_runs(["A"], "huge")


@pytest.mark.parametrize("preset", ["full", "quick", "smoke"])
def test_every_generated_scene_is_valid_and_has_its_people(preset, tmp_path):
    seen = set()
    for spec in plan_runs(list(STUDIES), preset):
        if spec.scene in seen:
            continue
        seen.add(spec.scene)
        scene = prepare(spec, tmp_path / spec.run_id)
        world = scene_section(scene, "world", WorldSection)
        robot = robot_section(scene)
        mission = mission_from_section(load_scene(scene)["mission"], scene=scene, robot=robot.name)
        assert robot.name == spec.robot
        assert sum(w.enabled for w in world.walkers.values()) == spec.n_h, spec.run_id
        if spec.study == "B":  # people who yield within the robot's plan (experiments.scenes)
            assert world.crowd.time_horizon == B_YIELD_HORIZON_S, spec.run_id
        assert mission.phases
        values = overrides_for(spec, scene, tmp_path, 7447)
        assert values["METHOD"] == spec.method and values["MAX_HUMANS"] == str(spec.max_humans)
        assert values["MONITOR"] == spec.monitor
        if spec.weight_ratio is None:
            assert "WEIGHTS" not in values
        else:  # the top task weighs 1, as each lexicographic level does; the next one 1/ratio
            top, lower = level_weights(values["WEIGHTS"])
            assert top == 1.0 and top / lower == pytest.approx(spec.weight_ratio, rel=1e-5)


def test_random_crossers_cross_the_robots_path_and_are_seeded():
    walkers = random_crossers(6, seed=4)
    assert len(walkers) == 6 and random_crossers(6, seed=4) == walkers != random_crossers(6, seed=5)
    for w in walkers.values():
        (_, y0), [(_, y1)] = w["start"], w["waypoints"]
        assert y0 * y1 < 0  # from one long wall to the other: across y = 0


def test_centre_standoff_is_reach_from_the_target_towards_the_rooms_axis():
    assert centre_standoff((2.5, 2.0, 0.7), reach=0.6) == pytest.approx([2.5, 1.4])
    assert centre_standoff((1.0, -1.5), reach=0.5) == pytest.approx([1.0, -1.0])


def test_cli_lists_runs_and_rejects_bad_arguments(capsys):
    assert main(["--list", "--quick", "--study", "C"]) == 0
    out = capsys.readouterr().out
    assert "C-adversarial-t75-stretch3-1h-sm2ith-s0" in out and "2 runs" in out
    with pytest.raises(SystemExit) as exc:
        main(["--jobs", "0"])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["--list", "--only", "no-such-run"])
    assert exc.value.code == 2
