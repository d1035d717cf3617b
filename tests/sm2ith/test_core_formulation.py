"""The STMPC formulation: dynamics, DT-CBF against humans/obstacles, masking of absent entities,
cylinder height, warm-start shifting, bounds around a measured state past a limit."""

from __future__ import annotations

import numpy as np
import pytest

from sm2ith.backends import get_backend
from sm2ith.config import ControllerConfig
from sm2ith.controller import Controller, shift_blocks
from sm2ith.formulation import build_level
from sm2ith.nlp import Block
from sm2ith.safety import barrier_function, exact_clearance
from sm2ith.state import RobotStateInput
from sm2ith.tasks import BasePositionTask

N = 10


@pytest.fixture(scope="module")
def single_level(ridgeback):
    """One level 'drive the base to (3, 0)' with one fixed-prediction human slot and one obstacle slot."""
    cfg = ControllerConfig(robot="ridgeback_ur10", method="react", N=N, max_humans=1, max_obstacles=1,
                           time_limit=30.0)
    task = BasePositionTask(target=(3.0, 0.0))
    level = build_level(ridgeback, cfg, [task], 0)
    solver = get_backend("ipopt", cfg).build(level.nlp)
    q0 = np.asarray(ridgeback.home_q, dtype=float).copy()
    q0[:3] = 0.0
    x0 = np.concatenate([q0, np.zeros(ridgeback.nv)])
    state = RobotStateInput(q0, np.zeros(ridgeback.nv))
    base_values = {"x0": x0, "ref0": task.references(ridgeback, state, N, 0.1), "w0": task.weights(ridgeback),
                   "hum_r": np.array([0.3]), "obst": np.array([[50.0], [50.0], [0.1]])}

    def solve(human_xy, human_flag, obstacle=None):
        values = dict(base_values)
        values["hum_traj"] = np.repeat(np.reshape(human_xy, (2, 1)), N + 1, axis=1)
        values["hum_active"] = np.array([human_flag])
        obst_flag = 0.0
        if obstacle is not None:
            values["obst"] = np.reshape(obstacle, (3, 1))
            obst_flag = 1.0
        values["cbf_active"] = np.array([human_flag, obst_flag])
        p = level.nlp.pack_parameters(values)
        res = solver.solve(level.nlp.w0, p)
        assert res.success, res.status
        x, u, _hxy, _hv, h, slack = (np.asarray(v) for v in level.plan_fn(res.w, p))
        return x, u, h, slack

    return ridgeback, cfg, solve


def test_plan_obeys_the_dynamics(single_level):
    robot, cfg, solve = single_level
    x, u, _h, _s = solve((50.0, 50.0), 0.0)
    step = robot.dynamics(cfg.dt)
    for k in range(N):
        np.testing.assert_allclose(np.asarray(step(x[:, k], u[:, k])).ravel(), x[:, k + 1], atol=1e-7)
    assert np.all(u <= robot.u_max[:, None] + 1e-7) and np.all(u >= robot.u_min[:, None] - 1e-7)
    assert x[0, -1] > 0.5  # it does drive towards the target


def test_present_human_blocks_and_absent_human_does_not(single_level):
    robot, cfg, solve = single_level
    free, _u, _h, _s = solve((50.0, 50.0), 1.0)  # far away
    blocker = (1.3, -0.7)  # beside the path: the base has to pass it
    blocked, _u, h, slack = solve(blocker, 1.0)
    masked, _u, _h, _s = solve(blocker, 0.0)  # same place, flagged absent
    np.testing.assert_allclose(masked, free, atol=1e-3)
    assert np.linalg.norm(blocked[:2, -1] - free[:2, -1]) > 0.05
    # DT-CBF (5f) holds for every sphere against the human, and no slack was needed
    rows = h[: len(robot.sphere_radii)]
    assert np.all(rows[:, 1:] - (1 - cfg.safety.gamma) * rows[:, :-1] >= -1e-6)
    assert np.max(slack) < 1e-6
    clearance = min(exact_clearance(robot, blocked[: robot.nq, k], np.array([blocker]), np.zeros((0, 3)), 0.3).min()
                    for k in range(N + 1))
    assert clearance >= cfg.safety.human_margin - 1e-3


def test_static_obstacle_is_avoided(single_level):
    robot, cfg, solve = single_level
    free, _u, _h, _s = solve((50.0, 50.0), 0.0)
    obstacle = (1.3, -0.75, 0.2)
    x, _u, h, _s = solve((50.0, 50.0), 0.0, obstacle)
    assert np.linalg.norm(x[:2, -1] - free[:2, -1]) > 0.05
    rows = h[len(robot.sphere_radii):]
    assert np.all(rows >= -1e-6)
    assert np.all(rows[:, 1:] - (1 - cfg.safety.gamma) * rows[:, :-1] >= -1e-6)


def test_finite_cylinder_height_frees_spheres_above_it(ridgeback):
    q = np.asarray(ridgeback.home_q, dtype=float)
    centers = np.asarray(ridgeback.sphere_centers(q))
    top = np.argmax(centers[2])  # a sphere on the raised arm (z ~ 1.44 m)
    human = centers[:2, top].reshape(2, 1)  # a human standing right under it
    infinite = barrier_function(ridgeback, 1, 0, 0.0, 0.0, 1e-9, None)
    short = barrier_function(ridgeback, 1, 0, 0.0, 0.0, 1e-9, 1.0)
    h_inf = np.asarray(infinite(q, human, [0.3], np.zeros((3, 0)))).ravel()
    h_short = np.asarray(short(q, human, [0.3], np.zeros((3, 0)))).ravel()
    r = ridgeback.sphere_radii[top]
    assert h_inf[top] < 0  # inside an infinitely tall cylinder
    assert h_short[top] == pytest.approx(centers[2, top] - 1.0 - r, abs=1e-3)  # above a 1 m one
    assert h_short[0] == pytest.approx(h_inf[0], abs=1e-3)  # the base sphere is below the top either way


def test_shift_blocks_moves_each_stage_group_one_stage_ahead():
    N_ = 3
    blocks = {"x": Block("x", 0, (2, N_)), "grouped": Block("grouped", 6, (1, 2 * N_)), "static": Block("s", 12, (2, 1))}
    vec = np.arange(14.0)
    out = shift_blocks(vec, blocks, N_)
    np.testing.assert_array_equal(blocks["x"].take(out), [[2, 4, 4], [3, 5, 5]])
    np.testing.assert_array_equal(blocks["grouped"].take(out), [[7, 8, 8, 10, 11, 11]])
    np.testing.assert_array_equal(out[12:], vec[12:])


def test_shift_blocks_shifts_the_human_block_by_its_own_kkt_stages():
    # N = 4 stages, the human block on K = 2 (two humans: 4 columns, a multiple of N too)
    blocks = {"x": Block("x", 0, (1, 4)), "hum_z": Block("hum_z", 4, (1, 4))}
    vec = np.arange(8.0)
    out = shift_blocks(vec, blocks, 4, human_stages=2)
    np.testing.assert_array_equal(blocks["x"].take(out), [[1, 2, 3, 3]])
    np.testing.assert_array_equal(blocks["hum_z"].take(out), [[5, 5, 7, 7]])  # per human: stage 1, repeated
    wrong = shift_blocks(vec, blocks, 4)  # by N: the two humans' columns mixed
    np.testing.assert_array_equal(blocks["hum_z"].take(wrong), [[5, 6, 7, 7]])


def test_measured_state_slightly_past_a_joint_limit_is_still_solved(stretch):
    cfg = ControllerConfig(robot="stretch3", method="cvmm", max_humans=1, max_obstacles=0, time_limit=30.0)
    ctrl = Controller(cfg, robot=stretch)
    q0 = np.asarray(stretch.home_q, dtype=float).copy()
    i = stretch.joint_names.index("lift")
    q0[i] = stretch.q_max[i] + 0.02  # within the validation margin, outside the model's limit
    nu0 = np.zeros(stretch.nv)
    nu0[stretch.velocity_names.index("lift")] = 0.1  # still moving outwards
    out = ctrl.step(RobotStateInput(q0, nu0), [], [], [BasePositionTask(target=(0.5, 0.0))])
    assert out.stats.fallback == "none", out.stats.message
    j = stretch.velocity_names.index("lift")
    stopping = nu0[j] ** 2 / (2 * stretch.u_max[j]) + nu0[j] * cfg.dt  # the widened bound: brake at once
    assert np.all(out.plan.q[:, i] <= q0[i] + stopping + 1e-6)  # it stops without wandering further out
    assert out.plan.nu[-1, j] <= 1e-6
