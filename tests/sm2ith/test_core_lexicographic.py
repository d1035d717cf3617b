"""Lexicographic property of the hierarchy (2c) and the weighted-sum baseline."""

from __future__ import annotations

import numpy as np
import pytest

from sm2ith.backends.sqp import SqpOptions
from sm2ith.config import ControllerConfig
from sm2ith.controller import Controller
from sm2ith.state import RobotStateInput, StepStats
from sm2ith.tasks import BasePositionTask, EEPositionTask, task_cost_numeric

N = 8
TOL = 0.01


@pytest.fixture(scope="module")
def controllers(ridgeback):
    cfg = ControllerConfig(robot="ridgeback_ur10", method="cvmm", N=N, max_humans=0, max_obstacles=0,
                           lex_tolerance=TOL, time_limit=30.0, weighted_weights=(10.0, 1.0))
    return Controller(cfg, robot=ridgeback), Controller(cfg.replace(method="weighted"), robot=ridgeback)


def _errors(robot, plan, task, state):
    refs = task.references(robot, state, N, 0.1)
    f = task.error_function(robot)
    return np.stack([np.asarray(f(plan.q[k], plan.nu[k], refs[:, k])).ravel() for k in range(N + 1)], axis=1)


def _cost(robot, out, task, state):
    return task_cost_numeric(_errors(robot, out.plan, task, state), task.weights(robot))


def _conflicting_tasks(robot, rng):
    """A reachable EE target (the EE of a random nearby configuration) and a random base target that conflicts."""
    q_goal = np.asarray(robot.home_q, dtype=float).copy()
    q_goal[:3] = rng.uniform([-1, -1, -1], [1, 1, 1])
    q_goal[3:] += rng.uniform(-0.5, 0.5, robot.nq - 3)
    ee_task = EEPositionTask(target=np.asarray(robot.ee_position(q_goal)).ravel())
    return ee_task, BasePositionTask(target=q_goal[:2] + rng.uniform(-1.0, 1.0, 2))


def _solve(ctrl, state, tasks):
    ctrl.reset()
    out = ctrl.step(state, [], [], tasks)
    assert out.stats.fallback == "none", out.stats
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_top_task_with_hierarchy_is_within_tolerance_of_solving_it_alone(ridgeback, controllers, seed):
    lex, _ = controllers
    rng = np.random.default_rng(seed)
    state = RobotStateInput(np.asarray(ridgeback.home_q, dtype=float), np.zeros(ridgeback.nv))
    ee_task, base_task = _conflicting_tasks(ridgeback, rng)

    alone = _solve(lex, state, [ee_task])
    both = _solve(lex, state, [ee_task, base_task])
    assert [lv.task for lv in both.stats.levels] == ["ee_world", "base"]

    e_alone = _errors(ridgeback, alone.plan, ee_task, state)[:, 1:]
    e_both = _errors(ridgeback, both.plan, ee_task, state)[:, 1:]
    # (2c) per stage and axis, relaxed by the tolerance (plus the solver's constraint tolerance)
    assert np.all(np.abs(e_both) <= np.abs(e_alone) + TOL + 1e-4)
    # hence the top task's cost exceeds its optimum by at most what the tolerance allows
    w = ee_task.weights(ridgeback)
    allowance = task_cost_numeric(np.hstack([np.zeros((3, 1)), np.abs(e_alone) + TOL]), w) \
        - task_cost_numeric(np.hstack([np.zeros((3, 1)), np.abs(e_alone)]), w)
    j_alone, j_both = _cost(ridgeback, alone, ee_task, state), _cost(ridgeback, both, ee_task, state)
    assert j_both <= j_alone + allowance + 1e-4
    # and the second level used the freedom left: the base task is no worse than with the top task alone
    assert _cost(ridgeback, both, base_task, state) <= _cost(ridgeback, alone, base_task, state) + 1e-3


def test_weighted_sum_gives_up_the_top_task_when_tasks_conflict(ridgeback, controllers):
    lex, weighted = controllers
    state = RobotStateInput(np.asarray(ridgeback.home_q, dtype=float), np.zeros(ridgeback.nv))
    # hold the base where it is, but reach 2.5 m ahead: impossible together
    base_task = BasePositionTask(target=(0.0, 0.0))
    ee_task = EEPositionTask(target=(2.5, 0.0, 1.0))
    hier = _solve(lex, state, [base_task, ee_task])
    wtd = _solve(weighted, state, [base_task, ee_task])
    assert [lv.task for lv in wtd.stats.levels] == ["weighted"]
    base_err_hier = np.abs(_errors(ridgeback, hier.plan, base_task, state)).max()
    base_err_wtd = np.abs(_errors(ridgeback, wtd.plan, base_task, state)).max()
    assert base_err_hier <= TOL + 1e-4  # the hierarchy holds the base (within its tolerance)
    assert base_err_wtd > 5 * TOL  # the weighted sum trades it for the EE task
    assert _cost(ridgeback, wtd, base_task, state) > 10 * _cost(ridgeback, hier, base_task, state)
    # and, of course, the weighted solution gets the EE closer
    assert _cost(ridgeback, wtd, ee_task, state) < _cost(ridgeback, hier, ee_task, state)


@pytest.mark.parametrize("backend, feasibility", [("ipopt", 1e-6), ("sqp", SqpOptions().violation_tol)])
def test_zero_tolerance_is_the_hard_lexicographic_constraint(ridgeback, backend, feasibility):
    """(2c) with tolerance 0, as HTMPC's SQP version states it: no stage or axis of the top task's error grows
    beyond its optimum by more than the solver's numerical feasibility tolerance when the lower level is added
    (the IPOPT reference: 1e-6; the real-time SQP accepts rows within its ``violation_tol``, 1e-4: measured
    3.3e-5 here)."""
    cfg = ControllerConfig(robot="ridgeback_ur10", method="cvmm", N=N, max_humans=0, max_obstacles=0,
                           lex_tolerance=0.0, time_limit=30.0, backend=backend)
    ctrl = Controller(cfg, robot=ridgeback)
    state = RobotStateInput(np.asarray(ridgeback.home_q, dtype=float), np.zeros(ridgeback.nv))
    ee_task, base_task = _conflicting_tasks(ridgeback, np.random.default_rng(7))
    ctrl.reset()
    tasks = [ee_task, base_task]
    result = ctrl._solve(ctrl.hierarchy(tasks), cfg, state, [], np.zeros((0, 3)), tasks, StepStats())
    assert result.complete and len(result.outcomes) == 2, [o.result.status for o in result.outcomes]
    top, low = result.outcomes
    e_star = np.abs(top.errors[0][:, 1:])  # the first level's optimum, stage by stage, axis by axis
    e_low = np.abs(low.errors[0][:, 1:])  # the same task's error in the second level's solution
    assert np.max(e_low - e_star) <= feasibility, np.max(e_low - e_star)
    # and the second level did lower the base task's cost within what that leaves
    assert low.task_costs[1] <= top.task_costs[1] + 1e-9, (low.task_costs, top.task_costs)


def test_default_tolerance_tracks_the_top_task_as_well_as_the_weighted_sum_without_conflict(ridgeback):
    """No conflict (the base target is where the base is, the EE target within reach): the hierarchy's top task
    settles within 0.5 mm of the weighted sum's, at the default tolerance."""
    cfg = ControllerConfig(robot="ridgeback_ur10", method="cvmm", max_humans=0, max_obstacles=0, time_limit=30.0)
    lex, wtd = Controller(cfg, robot=ridgeback), Controller(cfg.replace(method="weighted"), robot=ridgeback)
    q0 = np.asarray(ridgeback.home_q, dtype=float)
    ee_home = np.asarray(ridgeback.ee_position_base(q0)).ravel()
    tasks = [EEPositionTask(target=tuple(ee_home + np.array([0.05, -0.03, 0.04])), frame="base"),
             BasePositionTask(target=(0.0, 0.0))]
    finals = {}
    for name, ctrl in (("lex", lex), ("weighted", wtd)):
        ctrl.reset()
        x = np.concatenate([q0, np.zeros(ridgeback.nv)])
        step = ridgeback.dynamics(cfg.dt)
        for _ in range(40):
            state = RobotStateInput(x[: ridgeback.nq].copy(), x[ridgeback.nq:].copy())
            out = ctrl.step(state, [], [], tasks)
            x = np.asarray(step(x, out.command.u[0])).ravel()
        finals[name] = float(np.linalg.norm(tasks[0].error(ridgeback, RobotStateInput(x[: ridgeback.nq],
                                                                                        x[ridgeback.nq:]))))
    assert finals["lex"] <= finals["weighted"] + 5e-4, finals
