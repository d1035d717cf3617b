"""Tasks: errors against the robot's kinematics, references, weights, satisfaction, costs."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from sm2ith.state import RobotStateInput
from sm2ith.tasks import (
    ArmPostureTask,
    BasePathTask,
    BasePositionTask,
    EEPositionTask,
    task_cost,
    task_cost_numeric,
    time_indexed,
)


def _state(robot, rng):
    q = np.asarray(robot.home_q, dtype=float).copy()
    q[:3] = rng.uniform([-2, -2, -np.pi], [2, 2, np.pi])
    return RobotStateInput(q=q, nu=np.zeros(robot.nv))


@pytest.mark.parametrize("name", ["ridgeback_ur10", "stretch3"])
def test_ee_errors_match_forward_kinematics_in_both_frames(robot_models, name):
    robot = robot_models[name]
    rng = np.random.default_rng(1)
    st = _state(robot, rng)
    target = np.array([0.3, -0.2, 0.9])
    ee_world = np.asarray(robot.ee_position(st.q)).ravel()
    ee_base = np.asarray(robot.ee_position_base(st.q)).ravel()
    np.testing.assert_allclose(EEPositionTask(target=target).error(robot, st), ee_world - target, atol=1e-12)
    np.testing.assert_allclose(EEPositionTask(target=target, frame="base").error(robot, st), ee_base - target,
                               atol=1e-12)
    # the base frame rotates with the base: the two errors differ once the base is turned
    assert not np.allclose(ee_world, ee_base)


def test_base_path_reference_moves_at_cruise_speed_from_the_projection_and_stops_at_goal(ridgeback):
    task = BasePathTask(start=(0.0, 0.0), goal=(2.0, 0.0), cruise_speed=0.5)
    q = np.asarray(ridgeback.home_q, dtype=float).copy()
    q[:3] = (0.8, 0.3, 0.0)  # off the line: the reference starts at the projection (0.8, 0)
    refs = task.references(ridgeback, RobotStateInput(q, np.zeros(ridgeback.nv)), N=10, dt=0.1)
    assert refs.shape == (2, 11)
    np.testing.assert_allclose(refs[:, 0], [0.8, 0.0])
    np.testing.assert_allclose(np.diff(refs[0]), 0.05)
    q[:3] = (1.9, -0.1, 0.0)
    refs = task.references(ridgeback, RobotStateInput(q, np.zeros(ridgeback.nv)), N=10, dt=0.1)
    np.testing.assert_allclose(refs[0, -1], 2.0)  # clipped at the goal
    assert task.is_satisfied(ridgeback, RobotStateInput(q, np.zeros(ridgeback.nv)), 0.2)
    assert not task.is_satisfied(ridgeback, RobotStateInput(q, np.zeros(ridgeback.nv)), 0.05)


def test_a_time_indexed_base_path_runs_ahead_of_a_base_held_back(ridgeback):
    # the base has not moved for 4 s: the projection-based reference waits for it, the timed one is 2 m on
    task = BasePathTask(start=(0.0, 0.0), goal=(3.0, 0.0), cruise_speed=0.5)
    q = np.asarray(ridgeback.home_q, dtype=float).copy()
    q[:3] = (0.0, 0.0, 0.0)
    held = RobotStateInput(q, np.zeros(ridgeback.nv))
    timed = time_indexed(task, 4.0)
    assert timed.structure() == task.structure()  # the same solver: only the references change
    np.testing.assert_allclose(task.references(ridgeback, held, N=10, dt=0.1)[:, 0], [0.0, 0.0])
    refs = timed.references(ridgeback, held, N=10, dt=0.1)
    np.testing.assert_allclose(refs[:, 0], [2.0, 0.0])
    np.testing.assert_allclose(refs[0, -1], 2.5)
    np.testing.assert_allclose(timed.error(ridgeback, held), [-2.0, 0.0])  # the error grows while held
    np.testing.assert_allclose(time_indexed(task, 60.0).references(ridgeback, held, N=10, dt=0.1)[0], 3.0)
    np.testing.assert_allclose(time_indexed(task, -1.0).references(ridgeback, held, N=10, dt=0.1)[0, 0], 0.0)
    with pytest.raises(ValueError, match="reference_progress"):
        BasePathTask(reference_progress=float("nan"))


def test_heading_components_vanish_only_when_aligned_with_the_line(stretch):
    task = BasePathTask(start=(0.0, 0.0), goal=(0.0, 3.0), heading_weight=0.5)  # line along +y
    assert task.dim(stretch) == 4 and task.structure() != BasePathTask().structure()
    q = np.asarray(stretch.home_q, dtype=float).copy()
    q[2] = np.pi / 2
    e = task.error(stretch, RobotStateInput(q, np.zeros(stretch.nv)))
    np.testing.assert_allclose(e[2:], 0.0, atol=1e-12)
    q[2] = -np.pi / 2  # facing backwards along the line
    e = task.error(stretch, RobotStateInput(q, np.zeros(stretch.nv)))
    np.testing.assert_allclose(np.linalg.norm(e[2:]), 2.0, atol=1e-12)
    np.testing.assert_allclose(task.weights(stretch)[:, 0], [1.0, 1.0, 0.5, 0.5])


def test_posture_and_base_position_errors(ridgeback):
    q = np.asarray(ridgeback.home_q, dtype=float).copy()
    st = RobotStateInput(q, np.zeros(ridgeback.nv))
    posture = ArmPostureTask(posture=q[3:] + 0.1)
    np.testing.assert_allclose(posture.error(ridgeback, st), -0.1)
    assert posture.is_satisfied(ridgeback, st, 0.11) and not posture.is_satisfied(ridgeback, st, 0.09)
    base = BasePositionTask(target=(1.0, 2.0))
    np.testing.assert_allclose(base.error(ridgeback, st), [-1.0, -2.0])


def test_task_cost_is_half_stage_sum_plus_terminal_term():
    rng = np.random.default_rng(0)
    errors = rng.normal(size=(3, 6))
    weights = np.stack([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], axis=1)
    expected = 0.5 * sum(errors[:, k] @ (weights[:, 0] * errors[:, k]) for k in range(5)) \
        + errors[:, 5] @ (weights[:, 1] * errors[:, 5])
    assert task_cost_numeric(errors, weights) == pytest.approx(expected)
    assert float(task_cost(ca.DM(errors), ca.DM(weights))) == pytest.approx(expected)


def test_bad_task_parameters_are_rejected(ridgeback):
    with pytest.raises(ValueError, match="frame"):
        EEPositionTask(frame="tool")
    with pytest.raises(ValueError, match="cruise_speed"):
        BasePathTask(cruise_speed=0.0)
    with pytest.raises(ValueError, match="weight"):
        BasePositionTask(weight=(1.0, 2.0, 3.0)).weights(ridgeback)
    with pytest.raises(ValueError, match="weights"):
        BasePositionTask(weight=-1.0).weights(ridgeback)
