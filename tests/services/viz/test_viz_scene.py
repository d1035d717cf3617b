"""The message -> Rerun conversion (pure: no Zenoh, no viewer)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robots
from schemas import (
    EEPositionTask,
    HumanTracks,
    Plan,
    RobotState,
    SafetyStatus,
    StaticObstacle,
    StaticObstacles,
    TaskHierarchy,
    Track,
)
from services.replay.synthetic import synthetic_session
from services.viz.scene import INTIMATE_SPACE_M, SceneConverter, TimeMapper, covariance_ellipse


def _data(batch) -> list:
    return batch.as_arrow_array().to_pylist()


def _by_path(items) -> dict:
    return {item.path: item.archetype for item in items}


def _first(model_cls, steps: int = 3):
    return next(msg for _, msg in synthetic_session(steps=steps) if isinstance(msg, model_cls))


def _track(track_id: int, position, cov_xy, status: str = "confirmed") -> Track:
    cov = np.zeros((4, 4))
    cov[:2, :2] = cov_xy
    cov[2, 2] = cov[3, 3] = 0.1
    return Track(track_id=track_id, status=status, position=position, velocity=[0.5, 0.0], covariance=cov.tolist(),
                 radius=0.3, last_seen_ns=0)  # fmt: skip


def test_covariance_ellipse_axes_and_orientation():
    (a, b), angle = covariance_ellipse([[4.0, 0.0], [0.0, 1.0]], sigma=2.0)
    assert (a, b) == pytest.approx((4.0, 2.0)) and math.sin(angle) == pytest.approx(0.0, abs=1e-12)
    rot = np.array([[1, -1], [1, 1]]) / math.sqrt(2)  # 45 degrees
    (a, b), angle = covariance_ellipse(rot @ np.diag([9.0, 1.0]) @ rot.T, sigma=1.0)
    assert (a, b) == pytest.approx((3.0, 1.0))
    assert abs(math.tan(angle)) == pytest.approx(1.0)


def test_robot_is_drawn_as_its_collision_spheres():
    state = _first(RobotState)
    model = robots.get_robot(state.robot_name)
    items = _by_path(SceneConverter().convert(state))
    spheres = items["world/robot/spheres"]
    centers = np.array(_data(spheres.centers))
    expected = np.asarray(model.sphere_centers(np.asarray(state.q))).T
    assert centers.shape == (len(model.sphere_radii), 3)
    np.testing.assert_allclose(centers, expected, atol=1e-6)
    np.testing.assert_allclose(np.array(_data(spheres.half_sizes))[:, 0], model.sphere_radii, rtol=1e-6)
    np.testing.assert_allclose(_data(items["world/robot/ee"].positions), [state.ee_position], rtol=1e-6)


def test_an_unknown_robot_or_a_wrong_joint_count_still_draws_base_and_ee():
    state = _first(RobotState)
    unknown = SceneConverter().convert(state.model_copy(update={"robot_name": "no_such_robot"}))
    assert {"world/robot/base", "world/robot/ee"} <= set(_by_path(unknown))
    assert "world/robot/spheres" not in _by_path(unknown)
    short = state.model_copy(update={"q": state.q[:4], "joint_names": state.joint_names[:4]})
    converter = SceneConverter()
    first, second = _by_path(converter.convert(short)), _by_path(converter.convert(short))
    assert "world/robot/spheres" not in first
    assert "has 4 joints" in _data(first["log/robot"].text)[0]
    assert "log/robot" not in second  # warned once


def test_plan_draws_base_ee_and_the_humans_as_planned_and_plots_the_solver():
    plan = _first(Plan)
    items = _by_path(SceneConverter().convert(plan))
    [base] = _data(items["world/plan/base"].strips)
    assert np.array(base)[:, :2] == pytest.approx(np.array(plan.base_trajectory)[:, :2])
    [ee] = _data(items["world/plan/ee"].strips)
    np.testing.assert_allclose(ee, plan.ee_trajectory, rtol=1e-6)
    humans = _data(items["world/plan/humans"].strips)
    assert len(humans) == len(plan.human_trajectories) == 2
    assert np.array(humans[1])[:, :2] == pytest.approx(np.array(plan.human_trajectories[1].trajectory))
    assert _data(items["plots/solver_ms/total"].scalars) == [pytest.approx(plan.stats.total_ms)]
    assert _data(items["plots/status/solve"].scalars) == [0.0]
    assert _data(items["plots/iterations/total"].scalars) == [sum(lv.iterations for lv in plan.stats.levels)]
    assert "log/solver" not in items
    failed = plan.model_copy(update={"stats": plan.stats.model_copy(update={"status": "failed"})})
    items = _by_path(SceneConverter().convert(failed))
    assert _data(items["plots/status/solve"].scalars) == [3.0]
    assert _data(items["log/solver"].level) == ["ERROR"]


def test_tracks_get_covariance_ellipses_and_intimate_space_circles_and_lost_ones_are_hidden():
    msg = HumanTracks(stamp_ns=5, tracks=[_track(1, [1.0, 2.0], [[0.04, 0.0], [0.0, 0.01]]),
                                          _track(2, [5.0, 5.0], np.eye(2) * 0.01, status="lost")])  # fmt: skip
    items = _by_path(SceneConverter().convert(msg))
    assert _data(items["world/humans/tracks"].labels) == ["#1"]
    [circle] = _data(items["world/humans/intimate_space"].strips)
    distances = np.linalg.norm(np.array(circle)[:, :2] - [1.0, 2.0], axis=1)
    assert distances == pytest.approx(np.full(len(circle), INTIMATE_SPACE_M))
    [half] = _data(items["world/humans/covariance"].half_sizes)
    assert half[:2] == pytest.approx([2 * 0.2, 2 * 0.1])  # 2 sigma


def test_distance_to_the_nearest_human_is_plotted_once_the_robot_is_known():
    converter = SceneConverter(robot_loader=None)
    tracks = HumanTracks(stamp_ns=5, tracks=[_track(1, [3.0, 4.0], np.eye(2) * 0.01)])
    assert "plots/humans/nearest_base_distance_m" not in _by_path(converter.convert(tracks))
    converter.convert(_first(RobotState).model_copy(update={"base_pose": [0.0, 0.0, 0.0]}))
    items = _by_path(converter.convert(tracks))
    assert _data(items["plots/humans/nearest_base_distance_m"].scalars) == [pytest.approx(5.0)]


def test_tasks_highlight_the_active_level_and_place_base_frame_targets():
    converter = SceneConverter(robot_loader=None)
    state = _first(RobotState).model_copy(update={"base_pose": [1.0, 2.0, math.pi / 2]})
    converter.convert(state)
    hierarchy = TaskHierarchy(stamp_ns=1, mission_id="m", levels=[
        EEPositionTask(name="reach", target=[0.5, 0.0, 1.0], frame="base"),
        EEPositionTask(name="cup", target=[3.0, 3.0, 0.8]),
    ])  # fmt: skip
    items = _by_path(converter.convert(hierarchy))
    targets = items["world/tasks/targets"]
    assert _data(targets.labels) == ["L0 reach (active) [base frame]", "L1 cup"]
    assert np.array(_data(targets.positions)) == pytest.approx(np.array([[1.0, 2.5, 1.0], [3.0, 3.0, 0.8]]))
    assert "mission m: L0 reach" in _data(items["log/tasks"].text)[0]
    assert "log/tasks" not in _by_path(converter.convert(hierarchy))  # unchanged: no new log line


def test_obstacles_and_safety_changes():
    converter = SceneConverter(robot_loader=None)
    obstacles = StaticObstacles(stamp_ns=0, obstacles=[StaticObstacle(obstacle_id="p", center=[1.0, 1.0], radius=0.2)])
    cylinders = _by_path(converter.convert(obstacles))["world/obstacles"]
    assert _data(cylinders.radii) == [pytest.approx(0.2)] and _data(cylinders.labels) == ["p"]
    slowing = SafetyStatus(stamp_ns=1, state="slowing", reason="human close")
    assert "log/safety" in _by_path(converter.convert(slowing))
    assert set(_by_path(converter.convert(slowing))) == {"plots/safety/state"}


def test_time_mapper_keeps_the_kind_of_its_first_stamp():
    sim = TimeMapper()
    assert sim.kwargs(2_500_000_000) == {"duration": 2.5}
    assert sim.kwargs(1_700_000_000 * 10**9) == {"duration": 2.5}
    wall = TimeMapper()
    assert wall.kwargs(1_700_000_000 * 10**9) == {"timestamp": pytest.approx(1.7e9)}


def test_a_stamp_of_another_clock_is_drawn_at_the_latest_time_of_the_timeline():
    wall_ns = 1_700_000_000 * 10**9
    sim = TimeMapper(wall_clock=False)
    assert sim.kwargs(wall_ns) == {"duration": 0.0}  # the router's heartbeat before any simulated stamp
    assert sim.kwargs(2_000_000_000) == {"duration": 2.0}
    assert sim.kwargs(wall_ns) == {"duration": 2.0} and sim.kwargs(1_000_000_000) == {"duration": 1.0}
    assert sim.kwargs(wall_ns) == {"duration": 2.0} and sim.foreign == 3
    wall = TimeMapper(wall_clock=True)  # a robot on real time: the kind does not hang on the first stamp
    assert wall.kwargs(3_000_000_000)["timestamp"] > 1.7e9
    assert wall.kwargs(wall_ns) == {"timestamp": pytest.approx(1.7e9)}
    assert wall.kwargs(5) == {"timestamp": pytest.approx(1.7e9)} and wall.foreign == 2


def test_every_message_of_a_session_converts():
    converter = SceneConverter()
    paths = set()
    for _, msg in synthetic_session(steps=4):
        paths |= set(_by_path(converter.convert(msg)))
    assert {"world/plan/base", "world/plan/ee", "world/plan/humans", "world/humans/predictions",
            "world/humans/tracks", "world/robot/spheres", "world/obstacles", "world/tasks/targets",
            "plots/solver_ms/total", "log/mission"} <= paths  # fmt: skip


def test_the_base_trail_grows_only_when_the_base_moves():
    converter = SceneConverter(robot_loader=None)
    state = _first(RobotState)
    assert "world/robot/trail" in _by_path(converter.convert(state))
    assert "world/robot/trail" not in _by_path(converter.convert(state))  # did not move: nothing new to draw
    moved = state.model_copy(update={"base_pose": [state.base_pose[0] + 0.5, state.base_pose[1], 0.0]})
    [trail] = _data(_by_path(converter.convert(moved))["world/robot/trail"].strips)
    assert len(trail) == 2
