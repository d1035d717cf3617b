"""The fidelity benchmark's pieces (bench.fidelity): the crossing scene, one closed-loop run among RVO2 people,
the identical-to-CVMM test and the JSON the quick preset writes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench import fidelity as bf


def test_the_people_cross_the_robots_path_timed_to_meet_it(ridgeback, stretch):
    for robot in (ridgeback, stretch):
        scene = bf.crossing_scene(robot, 4, seed=3)
        assert len(scene.walkers) == 4 and all(w.kind == "reactive" for w in scene.walkers)
        sides = [np.sign(w.start[1]) for w in scene.walkers]
        assert sides == [-1.0, 1.0, -1.0, 1.0]  # alternating sides
        for w in scene.walkers:
            (end,) = w.waypoints
            assert np.sign(end[1]) == -np.sign(w.start[1])  # across the path
            assert end[0] < w.start[0]  # and toward the robot (45 degrees by default)
            assert w.radius == pytest.approx(0.3)  # the body; RVO2 adds the world's personal space
    assert bf.crossing_scene(ridgeback, 2, 0) == bf.crossing_scene(ridgeback, 2, 0)  # seeded


def test_identical_means_within_a_centimetre_throughout_and_ending_together():
    a = bf.FidelityRun("r", "sm2ith", 0, 2, 1.0, 0.0, 0.5, 0.0, 0, base_xy=[[0, 0], [0.1, 0], [0.2, 0]])
    b = bf.FidelityRun("r", "cvmm", 0, 2, 1.0, 0.0, 0.5, 0.0, 0, base_xy=[[0, 0], [0.1, 0.005], [0.2, 0.009]])
    assert bf.same_trajectory(a, b)
    b.base_xy[1] = [0.1, 0.02]
    assert not bf.same_trajectory(a, b)
    b.base_xy = [[0, 0]] * 6
    assert not bf.same_trajectory(a, b)


@pytest.mark.slow
def test_quick_preset_runs_the_closed_loop_and_writes_every_field(tmp_path):
    assert bf.main(["--quick", "--robots", "stretch3", "--methods", "sm2ith", "cvmm", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "fidelity.json").read_text())
    runs = data["runs"]
    assert {r["method"] for r in runs} == {"sm2ith", "cvmm"} and data["cv_guard"] == 0
    assert data["walker_horizon_s"] == bf.WALKER_HORIZON_S
    for r in runs:
        for key in ("robot", "method", "seed", "nav_time_s", "path_deviation_m", "min_human_distance_m",
                    "time_in_intimate_space_s", "collisions", "steps", "identical_to_cvmm"):
            assert key in r, key
        assert r["nav_time_s"] is not None  # the robot got there
        assert r["collisions"] == 0 and r["min_human_distance_m"] > 0.0
        assert sum(r["steps"].values()) >= r["nav_time_s"] / 0.1 - 1
    sm2ith = next(r for r in runs if r["method"] == "sm2ith")
    assert isinstance(sm2ith["identical_to_cvmm"], bool)
    assert next(r for r in runs if r["method"] == "cvmm")["prediction_shift_m"] == 0.0
    assert "stretch3/sm2ith" in data["summary"]


def test_the_people_look_as_far_ahead_as_the_worlds_unless_asked():
    from services.world.crowd import CrowdConfig

    assert bf.WALKER_HORIZON_S == CrowdConfig().time_horizon
    with pytest.raises(SystemExit):
        bf.main(["--walker-horizon", "0"])
