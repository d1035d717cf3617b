"""Real-time discipline of the SQP backend: the step's wall-time budget, budget stops that are executed only
when feasible (and reported as unconverged), the controller's fallbacks when not, lifted CBF slacks, and the
sparse full-space QP path (same step and solution as the dense condensed one). Correctness only, no timing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sm2ith.backends.sqp import SqpBackend, SqpOptions, StepClock, level_share, variable_stages
from sm2ith.controller import Controller
from tests.sm2ith.test_fast_backend_sqp import _config, _guard_blocks, _residuals, _scene, _step

EQUALITIES = ("dynamics", "hum_dyn", "hum_kkt_stat", "hum_kkt_fb")


def _controller(ridgeback, n_humans: int = 3, **options) -> Controller:
    cfg = _config(n_humans, "sqp")
    opts = SqpOptions(**{"step_budget": None, "max_iter": 30, **options})
    return Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, opts))


def _set_options(hier, **changes) -> None:
    for solver in hier.solvers:
        solver.options = replace(solver.options, **changes)


def _advanced(state, dt: float = 0.1):
    """The scene's robot state one control period later (the warm start is then not a solution)."""
    q = state.q.copy()
    q[:2] += dt * state.nu[:2]
    return type(state)(q=q, nu=state.nu.copy())


def test_level_shares_and_the_shared_step_clock():
    assert level_share(0, 1, 0.6) == 1.0
    assert level_share(0, 2, 0.6) == pytest.approx(0.6) and level_share(1, 2, 0.6) == 1.0
    assert level_share(1, 3, 0.6) == pytest.approx(0.8)
    clock = StepClock()
    clock.begin(10.0)
    assert clock.started(10.05) == 10.0  # a lower level of the same step: the first level's start
    assert clock.started(10.0 + StepClock.STALE + 1.0) == pytest.approx(11.0 + StepClock.STALE)  # stale


def test_variable_stages_follow_the_block_layout(ridgeback):
    ctrl = _controller(ridgeback, 2)
    _, _, _, tasks = _scene(ridgeback, 2, 0)
    nlp = ctrl.hierarchy(tasks).first.nlp
    stages = variable_stages(nlp, 10, 10)
    x, hum = nlp.variables["x"], nlp.variables["hum_z"]
    assert np.array_equal(x.take(stages).reshape(x.shape, order="F")[0], np.arange(10))
    # human block: column j*K + k is human j at stage k
    assert np.array_equal(hum.take(stages).reshape(hum.shape, order="F")[1], np.tile(np.arange(10), 2))


def test_a_budget_stop_is_feasible_executed_and_reported(ridgeback):
    ctrl = _controller(ridgeback)
    state, humans, obstacles, tasks = _scene(ridgeback, 3, 0)
    out0, hier, _ = _step(ctrl, state, humans, obstacles, tasks)  # converged: the warm start of the next step
    assert all(lv.converged for lv in out0.stats.levels)
    # a budget that is spent at once: the first level makes its one mandatory iteration, the second none
    _set_options(hier, step_budget=1e-6)
    stops0 = [s.counters["budget_stops"] for s in hier.solvers]
    out, hier, recs = _step(ctrl, _advanced(state), humans, obstacles, tasks)
    assert out.stats.fallback == "none" and len(out.stats.levels) == 2
    for lv, rec, solver, n0 in zip(hier.levels, recs, hier.solvers, stops0):
        call = rec.calls[-1]
        res = call["res"]
        assert res.budget_stop and not res.converged and not res.success and res.fallback == ""
        assert res.status == "Maximum_WallTime_Exceeded" and "fallback" not in res.timings  # no IPOPT
        assert solver.counters["budget_stops"] == n0 + 1
        r = _residuals(lv, res.w, call["p"], call["lbw"], call["ubw"])
        for name in EQUALITIES:
            assert r[name] <= 1e-8, (name, r[name])
        for name in (*_guard_blocks(lv), "cbf", "self_collision", "bounds") + (("lex0",) if lv.level == 1 else ()):
            assert r[name] <= SqpOptions().violation_tol, (name, r[name])
    assert recs[0].calls[-1]["res"].sqp_iterations == 1 and recs[1].calls[-1]["res"].sqp_iterations == 0
    # the controller reports the levels as executed but not converged (not hidden)
    assert [lv.converged for lv in out.stats.levels] == [False, False]
    assert all(lv.success and lv.status == "Maximum_WallTime_Exceeded" for lv in out.stats.levels)


def test_an_infeasible_iterate_at_the_budget_fails_without_ipopt(ridgeback):
    ctrl = _controller(ridgeback)
    state, humans, obstacles, tasks = _scene(ridgeback, 3, 0)
    _, hier, _ = _step(ctrl, state, humans, obstacles, tasks)
    # nothing counts as feasible (negative tolerance) and the budget is spent: the level fails, IPOPT is not
    # called, and the controller executes one of its own fallbacks
    _set_options(hier, step_budget=1e-6, violation_tol=-1.0)
    fallbacks0 = hier.solvers[0].counters["fallbacks"]
    out, hier, recs = _step(ctrl, _advanced(state), humans, obstacles, tasks)
    res = recs[0].calls[-1]["res"]
    assert not res.success and not res.budget_stop and res.status.startswith("Sqp_Failed")
    assert "infeasible" in res.status and "fallback" not in res.timings
    assert hier.solvers[0].counters["fallbacks"] == fallbacks0 and hier.solvers[0].counters["late_failures"] >= 1
    assert out.stats.fallback in ("shifted", "rescue", "braking")
    assert not out.stats.levels[0].success


def test_lifted_slacks_are_the_least_that_satisfy_the_cbf_rows(ridgeback):
    from sm2ith.humans import HumanState

    ctrl = _controller(ridgeback)
    state, humans, obstacles, tasks = _scene(ridgeback, 3, 1)
    # a walker heading straight at the robot from close ahead: the braking warm start violates its DT-CBF
    humans[0] = HumanState(position=state.q[:2] + np.array([1.2, 0.0]), velocity=np.array([-1.2, 0.0]))
    _, hier, recs = _step(ctrl, state, humans, obstacles, tasks)
    red, call = hier.solvers[0].reduced, recs[0].calls[-1]
    assert red.can_lift_slacks
    p, lbw, ubw = call["p"], call["lbw"], call["ubw"]
    w, ok, _ = red.restore(call["w0"], p, 1e-9, 40)
    assert ok
    w[red.slack_idx] = 0.0
    _, G, _ = red.merit_terms(w, p)
    lifted = red.lift_slacks(w, G, ubw)
    assert lifted is not None, "the scene's warm start must need some slack"
    _, G2, E2 = red.merit_terms(lifted, p)
    assert red.violation(G2, lifted, lbw, ubw) <= 1e-12  # every inequality holds (slacks soften only the CBF)
    assert np.max(np.abs(E2)) <= 1e-8  # the equalities are untouched
    rows, cols = red._slack_rows
    raised = np.flatnonzero(lifted[red.slack_idx] > 0)
    for c in raised:  # least: some row of each raised slack is active
        assert np.min(G2[rows[cols == c]] - red.lbG[rows[cols == c]]) <= 1e-9


def test_sparse_qp_gives_the_dense_step(ridgeback):
    ctrl = _controller(ridgeback, qp_solver="dense")
    state, humans, obstacles, tasks = _scene(ridgeback, 3, 0)
    _, hier, recs = _step(ctrl, state, humans, obstacles, tasks)
    for solver, rec in zip(hier.solvers, recs):
        call, red = rec.calls[-1], solver.reduced
        p, lbw, ubw = call["p"], call["lbw"], call["ubw"]
        w, ok, _ = red.restore(call["w0"], p, 1e-9, 40)
        lin = red.linearize(w, p)
        qp = solver._reduced_qp(lin, w, lbw, ubw)
        d, lam, ok = solver._solve_qp(qp)
        assert ok
        solver._stage_order = np.argsort(variable_stages(solver.nlp, 10, 10)[np.concatenate([red.S, red.V])],
                                         kind="stable")
        lin_s = red.linearize(w, p, sensitivity=False)
        assert lin_s.Z is None
        dS_s, d_s, lam_s, ok_s = solver._solve_sparse_qp(solver._full_qp(lin_s, w, lbw, ubw))
        assert ok_s
        scale = 1.0 + np.max(np.abs(d))
        np.testing.assert_allclose(d_s, d, atol=2e-4 * scale)
        np.testing.assert_allclose(dS_s, lin.Z @ d + qp.dS0, atol=2e-4 * scale)


def test_sparse_path_solves_to_the_same_solution(ridgeback):
    state, humans, obstacles, tasks = _scene(ridgeback, 2, 0)
    results = {}
    for mode in ("dense", "sparse"):
        ctrl = _controller(ridgeback, 2, qp_solver=mode, fallback="none")
        out, hier, recs = _step(ctrl, state, humans, obstacles, tasks)
        assert all(s.sparse == (mode == "sparse") for s in hier.solvers)
        assert all(rec.calls[-1]["res"].converged for rec in recs)
        for lv, rec in zip(hier.levels, recs):
            call = rec.calls[-1]
            r = _residuals(lv, call["res"].w, call["p"], call["lbw"], call["ubw"])
            assert max(r[n] for n in EQUALITIES) <= 1e-8
        results[mode] = (out, [rec.calls[-1]["res"].cost for rec in recs])
    (dense, cd), (sparse, cs) = results["dense"], results["sparse"]
    np.testing.assert_allclose(cs, cd, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(sparse.plan.q, dense.plan.q, atol=1e-3)
    np.testing.assert_allclose(sparse.command.u[0], dense.command.u[0], atol=1e-2)


def test_auto_picks_sparse_from_the_threshold(ridgeback):
    cfg = _config(1, "sqp")
    _, _, _, tasks = _scene(ridgeback, 1, 0)
    small = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(sparse_min_horizon=11)))
    large = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(sparse_min_horizon=10)))
    assert not any(s.sparse for s in small.hierarchy(tasks).solvers)
    assert all(s.sparse for s in large.hierarchy(tasks).solvers)


@pytest.mark.parametrize("bad, match", [({"step_budget": 0.0}, "step_budget"), ({"first_level_share": 1.5},
                                        "first_level_share"), ({"qp_solver": "banded"}, "qp_solver"),
                                        ({"fallback": "osqp"}, "fallback")])
def test_bad_options_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        SqpOptions(**bad)


def test_the_backend_takes_its_step_budget_from_the_config():
    from sm2ith.backends.sqp import SqpBackend
    from sm2ith.config import ControllerConfig

    assert SqpBackend.from_config(ControllerConfig(backend="sqp")).options.step_budget is None
    assert SqpBackend.from_config(ControllerConfig(backend="sqp", step_budget=0.05)).options.step_budget == 0.05
    with pytest.raises(ValueError, match="step_budget"):
        ControllerConfig(step_budget=0.0)
