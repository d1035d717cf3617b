"""The ORCA-KKT block inside the full SM2ITH formulation predicts what ORCA itself would do."""

from __future__ import annotations

import numpy as np
import pytest

from sm2ith.config import ControllerConfig
from sm2ith.controller import Controller
from sm2ith.formulation import default_human_params, orca_footprint
from sm2ith.humans import HumanState, solve_orca_qp
from sm2ith.state import RobotStateInput
from sm2ith.tasks import BasePathTask, EEPositionTask


# ``ahead``: 2 m from the Ridgeback's base disc to the first person once its arm disc (reaching 1.3 m) is counted
@pytest.mark.parametrize("backend", ["ipopt", "sqp"])
@pytest.mark.parametrize("name, ahead", [("ridgeback_ur10", 3.3), ("stretch3", 1.7)])
def test_first_stage_human_velocity_is_the_exact_orca_solution(robot_models, name, ahead, backend):
    robot = robot_models[name]
    cfg = ControllerConfig(robot=name, method="sm2ith", max_humans=2, max_obstacles=1, time_limit=30.0,
                           backend=backend)
    ctrl = Controller(cfg, robot=robot)
    q0 = np.asarray(robot.home_q, dtype=float).copy()
    q0[:3] = (0.0, 0.0, 0.0)
    nu0 = np.zeros(robot.nv)
    nu0[0] = 0.25  # moving forward
    state = RobotStateInput(q0, nu0)
    humans = [HumanState(position=(ahead, 0.25), velocity=(-0.8, 0.0)),
              HumanState(position=(ahead + 0.1, -0.45), velocity=(-0.6, 0.2), desired_velocity=(-0.7, 0.0))]
    obstacles = [(ahead - 0.6, 1.1, 0.3)]
    tasks = [BasePathTask(start=(0, 0), goal=(3, 0), cruise_speed=0.25),
             EEPositionTask(target=tuple(np.asarray(robot.ee_position_base(q0)).ravel()), frame="base")]
    out = ctrl.step(state, humans, obstacles, tasks)
    assert out.stats.fallback == "none", out.stats

    params = default_human_params(cfg)
    # the robot as the people's model sees it: base and arm discs, each person avoiding the one nearest to it
    footprint = orca_footprint(robot, cfg)
    assert footprint.n_discs > 1
    centres, velocities = footprint.at(robot, q0, nu0)
    nearest = footprint.nearest(centres, np.array([h.position for h in humans]))
    deviations = []
    for j, hum in enumerate(humans):
        other = humans[1 - j]
        i = nearest[j]
        others = [(np.asarray(other.position), np.asarray(other.velocity), 2 * params.radius, params.responsibility_human),
                  (centres[i], velocities[i], params.radius + footprint.radii[i], params.responsibility_robot)]
        obst = [(np.array(obstacles[0][:2]), obstacles[0][2] + params.radius)]
        v_des = hum.velocity if hum.desired_velocity is None else hum.desired_velocity
        exact = solve_orca_qp(hum.position, hum.velocity, v_des, others, obst, params).z
        predicted = out.plan.human_velocities[j, 0]
        assert np.linalg.norm(predicted - exact) <= 1e-3, (j, predicted, exact)
        deviations.append(np.linalg.norm(exact - np.asarray(v_des)))
    # and ORCA is actually doing something here (the robot and the other human are in the way)
    assert max(deviations) > 0.05, deviations
    # the predicted trajectories integrate the predicted velocities from the measured positions
    for j, hum in enumerate(humans):
        np.testing.assert_allclose(out.plan.humans[j, 0], hum.position, atol=1e-9)
        np.testing.assert_allclose(np.diff(out.plan.humans[j], axis=0) / cfg.dt, out.plan.human_velocities[j],
                                   atol=1e-9)
