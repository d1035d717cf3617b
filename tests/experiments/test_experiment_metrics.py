"""The paper's per-run metrics on hand-made trajectories with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.measure import measure, task_intervals
from experiments.metrics import (
    SETTLE_M,
    ee_tracking_errors,
    mean_nearest_distance,
    path_deviation,
    planned_advance,
    point_segment_distance,
    progress,
    straight_legs,
)
from experiments.recorded import Kinematics, RunTrace


def test_point_segment_distance_clamps_to_the_ends():
    d = point_segment_distance(np.array([[0.0, 1.0], [-2.0, 0.0], [5.0, 3.0], [1.0, 0.0]]), [0, 0], [4, 0])
    assert d == pytest.approx([1.0, 2.0, math.hypot(1, 3), 0.0])
    assert point_segment_distance(np.array([[3.0, 4.0]]), [0, 0], [0, 0]) == pytest.approx([5.0])


def test_ee_errors_count_from_settling_on():
    t = np.arange(7) * 0.1
    # within 0.05 m at index 2, still falling to index 4: settled there (the unfolding transient is not counted)
    errors = np.array([0.5, 0.2, 0.04, 0.02, 0.01, 0.08, 0.02])
    r = ee_tracking_errors(t, errors)
    assert r.settled and r.settle_s == pytest.approx(0.4)
    assert r.mean_m == pytest.approx(np.mean([0.01, 0.08, 0.02]))
    assert r.max_m == pytest.approx(0.08)
    # an EE that stops falling at the threshold settles there; NaN samples do not end the descent
    r = ee_tracking_errors(t, np.array([0.5, 0.04, math.nan, 0.03, 0.03, 0.02, 0.05]))
    assert r.settle_s == pytest.approx(0.3) and r.max_m == pytest.approx(0.05)


def test_ee_errors_never_settled_use_the_whole_run_and_ignore_nan():
    r = ee_tracking_errors(np.arange(3.0), np.array([0.3, math.nan, 0.2]), settle_m=0.1)
    assert not r.settled and math.isnan(r.settle_s)
    assert (r.mean_m, r.max_m) == pytest.approx((0.25, 0.3))
    none = ee_tracking_errors(np.arange(2.0), np.array([math.nan, math.nan]))
    assert math.isnan(none.mean_m) and math.isnan(none.max_m)


def test_path_deviation_uses_the_leg_each_sample_is_on():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    xy = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.0], [2.3, 1.0]])
    legs = [(0.0, 2.0, np.array([0.0, 0.0]), np.array([2.0, 0.0])),
            (2.0, 3.0, np.array([2.0, 0.0]), np.array([2.0, 2.0]))]
    # sample at t=2 belongs to the first leg; t=3 to the second, 0.3 m off it
    assert path_deviation(t, xy, legs) == pytest.approx(np.mean([0.0, 0.5, 0.0, 0.3]))
    assert math.isnan(path_deviation(t, xy, []))


def test_straight_legs_join_where_the_base_was_at_the_boundaries():
    t = np.array([0.0, 1.0, 2.0])
    xy = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])
    legs = straight_legs(t, xy, [0.0, 1.0, 1.0, 2.0])
    assert len(legs) == 2
    assert legs[0][2].tolist() == [0.0, 0.0] and legs[0][3].tolist() == [1.0, 1.0]
    assert legs[1][3].tolist() == [2.0, 0.0]


def test_mean_nearest_distance_takes_the_nearest_present_person():
    d = np.array([[1.0, 3.0], [math.nan, 2.0], [math.nan, math.nan]])
    assert mean_nearest_distance(d) == pytest.approx(1.5)
    assert math.isnan(mean_nearest_distance(np.zeros((0, 0))))


def test_progress_finds_the_retreat_and_when_it_turns_round():
    t = np.arange(8.0)
    goal = np.array([10.0, 0.0])
    x = np.array([0.0, 1.0, 2.0, 1.5, 1.0, 1.5, 2.5, 3.0])  # backs off 1 m between t=2 and t=4
    p = progress(t, np.c_[x, np.zeros_like(x)], goal)
    assert p.retreated and p.retreat_m == pytest.approx(1.0)
    assert (p.retreat_start_s, p.resume_s, p.resumed) == (2.0, 4.0, True)
    assert p.regained_s == 6.0 and p.final_progress_m == pytest.approx(3.0)


def test_progress_without_retreat_and_a_retreat_never_regained():
    t = np.arange(4.0)
    steady = progress(t, np.c_[np.arange(4.0), np.zeros(4)], [10.0, 0.0])
    assert not steady.retreated and math.isnan(steady.resume_s)
    lost = progress(t, np.c_[[0.0, 1.0, 0.0, -1.0], np.zeros(4)], [10.0, 0.0])
    assert lost.retreated and lost.resume_s == 3.0 and not lost.resumed and math.isnan(lost.regained_s)


def test_planned_advance_sign():
    assert planned_advance([0, 0], [1, 0], [5, 0]) == pytest.approx(1.0)
    assert planned_advance([0, 0], [-1, 0], [5, 0]) == pytest.approx(-1.0)


def _carry_trace() -> tuple[RunTrace, Kinematics]:
    """A base driving along x from -3 to 0 on the line (-3,0) -> (3,0), swerving 0.2 m at t=1..2,
    an EE that settles at t=1 and a person 2 m and then 1 m away."""
    t = np.arange(0.0, 3.01, 0.5)
    xs = -3.0 + t
    ys = np.where((t >= 1.0) & (t <= 2.0), 0.2, 0.0)
    q = np.c_[xs, ys, np.zeros_like(t)]
    target = [0.0, -0.8, 0.9]
    ee_err = np.array([0.5, 0.2, 0.01, 0.03, 0.02, 0.01, 0.0])
    ee_base = np.tile(target, (len(t), 1))
    ee_base[:, 0] += ee_err
    levels = [{"kind": "ee_position", "name": "banner", "target": target, "frame": "base"},
              {"kind": "base_line", "name": "to_goal", "start": [-3.0, 0.0], "goal": [3.0, 0.0], "cruise_speed": 0.2}]
    trace = RunTrace(t=t, q=q, humans=[np.zeros((1, 2))] * len(t), human_ids=[[0]] * len(t),
                     hierarchies=[(0.0, levels), (1.0, levels)], events=[(0.0, "started"), (3.0, "done")])
    dist = np.where(t < 1.5, 2.0, 1.0)[:, None]
    kin = Kinematics(base_xy=q[:, :2], yaw=q[:, 2], ee_world=ee_base.copy(), ee_base=ee_base, human_distance=dist)
    return trace, kin


def test_measure_combines_the_metrics_over_the_mission():
    trace, kin = _carry_trace()
    assert len(task_intervals(trace, (0.0, 3.0))) == 1  # equal hierarchies merged
    m = measure(trace, kin)
    assert m["ee_settle_s"] == pytest.approx(1.0)
    assert m["mean_ee_error_m"] == pytest.approx(np.mean([0.01, 0.03, 0.02, 0.01, 0.0]))
    assert m["max_ee_error_m"] == pytest.approx(0.03)
    assert m["path_deviation_m"] == pytest.approx(3 * 0.2 / 7)
    assert m["mean_human_distance_m"] == pytest.approx((3 * 2.0 + 4 * 1.0) / 7)
    assert m["retreated"] is False and m["retreat_m"] == pytest.approx(0.0)
    assert math.isnan(m["goal_arrival_s"])  # the base stops at x = 0, 3 m short of the goal
    assert SETTLE_M > 0.03


def test_measure_without_ee_or_line_tasks_gives_nan_and_straight_legs():
    trace, kin = _carry_trace()
    trace.hierarchies = [(0.0, [{"kind": "base_position", "name": "go", "target": [0.0, 0.0]}])]
    m = measure(trace, kin)
    assert math.isnan(m["mean_ee_error_m"])
    assert "retreat_m" not in m
    # the straight leg from (-3, 0) to (0, 0): the same 0.2 m swerve
    assert m["path_deviation_m"] == pytest.approx(3 * 0.2 / 7)


def test_arrival_time_is_the_first_time_within_reach():
    from experiments.metrics import arrival_time

    t = np.arange(5.0)
    xy = np.c_[[0.0, 1.0, 2.0, 2.9, 3.0], [0.0, 0.0, 0.0, 0.1, 0.15]]
    assert arrival_time(t, xy, np.array([3.0, 0.0]), within_m=0.2) == 3.0
    assert math.isnan(arrival_time(t, xy, np.array([9.0, 0.0])))


def test_time_within_counts_the_samples_with_someone_close():
    from experiments.metrics import time_within

    t = np.array([0.0, 0.1, 0.2, 0.3, 2.0])
    d = np.array([[2.0, math.nan], [1.0, 3.0], [math.nan, 0.5], [3.0, 3.0], [0.1, 0.1]])
    # samples 1 and 2 are inside (0.1 s each); the last sample stands for nothing
    assert time_within(t, d, radius=1.2) == pytest.approx(0.2)
    d[3, 0] = 1.0  # inside, standing for 1.7 s capped at 0.5 s
    assert time_within(t, d, radius=1.2) == pytest.approx(0.7)
    assert time_within(t[:1], d[:1]) == 0.0


def test_a_re_anchored_line_keeps_the_original_optimal_path():
    trace, kin = _carry_trace()
    levels = trace.hierarchies[0][1]
    moved = [levels[0], levels[1] | {"start": [-1.0, 0.2]}]  # the sequencer re-anchored the line at t = 2
    trace.hierarchies = [(0.0, levels), (2.0, moved)]
    assert len(task_intervals(trace, (0.0, 3.0))) == 2
    # measured against the re-anchored line the swerve at t = 2 would count 0; against the original it is 0.2 m
    assert measure(trace, kin)["path_deviation_m"] == pytest.approx(3 * 0.2 / 7)
    other_goal = [levels[0], levels[1] | {"start": [-1.0, 0.2], "goal": [-1.0, 2.0]}]
    trace.hierarchies = [(0.0, levels), (2.0, other_goal)]  # a new leg: its own start
    assert measure(trace, kin)["path_deviation_m"] != pytest.approx(3 * 0.2 / 7)
