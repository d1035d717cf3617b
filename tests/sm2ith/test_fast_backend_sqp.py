"""The real-time SQP backend: its solutions satisfy the NLP's constraints, match IPOPT on easy cases, and
it falls back when it does not converge (correctness only; the timing lives in ``python -m bench.solver``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sm2ith import sim
from sm2ith.backends import available_backends, get_backend
from sm2ith.backends.reduced import ReducedNlp, StructureError
from sm2ith.backends.sqp import SqpBackend, SqpOptions, SqpResult
from sm2ith.config import ControllerConfig, SafetyConfig
from sm2ith.controller import Controller
from sm2ith.formulation import build_level
from sm2ith.humans import HumanState
from sm2ith.state import RobotStateInput

N = 10


#: The problem these tests measured the SQP's machinery on (iteration counts, agreement with IPOPT, slack lifts):
#: the formulation as it was before the paper's defaults (the constant-velocity guard, a 0.05 m margin, a 0.01 m
#: lexicographic band, the base-only ORCA robot). The backend, not the method's defaults, is under test here;
#: tests/sm2ith/test_core_* and bench.fidelity run the defaults.
MEASURED_ON = dict(safety=SafetyConfig(reaction_steps=None, human_margin=0.05), lex_tolerance=0.01, orca_arm_discs=0)


def _config(n_humans: int, backend: str = "ipopt") -> ControllerConfig:
    # a generous wall-time limit: these tests check convergence and correctness, never speed
    return ControllerConfig(robot="ridgeback_ur10", max_humans=n_humans, max_obstacles=1, N=N, backend=backend,
                            time_limit=60.0, **MEASURED_ON)


def _scene(robot, n_humans: int, seed: int):
    """A robot cruising along x with walkers close ahead (seeded), and one static obstacle off the path."""
    rng = np.random.default_rng(seed)
    q = np.asarray(robot.home_q, dtype=float).copy()
    q[:3] = (1.0, 0.0, 0.0)
    nu = np.zeros(robot.nv)
    nu[0] = 0.5
    humans = []
    for j in range(n_humans):
        side = -1.0 if j % 2 == 0 else 1.0
        pos = np.array([2.4 + 0.5 * j + rng.uniform(-0.1, 0.1), side * (1.2 + rng.uniform(0.0, 0.3))])
        vel = np.array([rng.uniform(-0.1, 0.1), -side * rng.uniform(0.4, 0.7)])
        humans.append(HumanState(position=pos, velocity=vel))
    sc = sim.crossing_scenario(robot, 1, seed=seed)
    return RobotStateInput(q=q, nu=nu), humans, [(3.0, 2.0, 0.3)], sc.tasks


class _Recorder:
    """Wraps a level's solver and keeps every (inputs, result) of its solves."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def solve(self, w0, p, lam_x0=None, lam_g0=None, time_limit=None, lbw=None, ubw=None):
        res = self.inner.solve(w0, p, lam_x0, lam_g0, time_limit, lbw, ubw)
        self.calls.append({"w0": np.array(w0), "p": np.array(p), "lbw": np.array(lbw), "ubw": np.array(ubw),
                           "res": res})
        return res


def _step(ctrl: Controller, state, humans, obstacles, tasks):
    hier = ctrl.hierarchy(tasks)
    recorders = [_Recorder(s) for s in hier.solvers]
    originals = hier.solvers
    hier.solvers = recorders
    try:
        out = ctrl.step(state, humans, obstacles, tasks)
    finally:
        hier.solvers = originals
    return out, hier, recorders


@pytest.fixture(scope="module")
def strict_sqp(ridgeback):
    """A controller on the SQP backend without fallback (its own solutions only), 3 humans."""
    cfg = _config(3, "sqp")
    return Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(
        fallback="none", max_iter=30, step_budget=None)))


@pytest.fixture(scope="module")
def reference(ridgeback):
    return Controller(_config(3), robot=ridgeback)


def _guard_blocks(level) -> tuple[str, ...]:
    """The constant-velocity guard's block, where the level has it (``--cv-guard``; off by default)."""
    return ("cbf_reaction",) if "cbf_reaction" in level.nlp.constraints else ()


def _residuals(level, w, p, lbw, ubw):
    nlp = level.nlp
    import casadi as ca

    g = np.asarray(ca.Function("g", [nlp.w, nlp.p], [nlp.g])(w, p)).ravel()
    out = {}
    for name, blk in nlp.constraints.items():
        lo, hi, val = nlp.lbg[blk.slice], nlp.ubg[blk.slice], g[blk.slice]
        out[name] = float(np.max(np.maximum(lo - val, val - hi), initial=0.0))
    out["bounds"] = float(np.max(np.maximum(lbw - w, w - ubw), initial=0.0))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_sqp_solution_satisfies_every_constraint(ridgeback, strict_sqp, seed):
    state, humans, obstacles, tasks = _scene(ridgeback, 3, seed)
    strict_sqp.reset()
    out, hier, recs = _step(strict_sqp, state, humans, obstacles, tasks)
    assert out.stats.fallback == "none" and len(out.stats.levels) == 2
    for lv, rec in zip(hier.levels, recs):
        call = rec.calls[-1]
        res: SqpResult = call["res"]
        assert res.converged and res.success and res.fallback == ""
        r = _residuals(lv, res.w, call["p"], call["lbw"], call["ubw"])
        # equalities: dynamics and the humans' ORCA-KKT block hold to round-off (every iterate is restored)
        for name in ("dynamics", "hum_dyn", "hum_kkt_stat", "hum_kkt_fb"):
            assert r[name] <= 1e-8, (name, r[name])
        # inequalities: DT-CBF (both blocks), self-collision, lexicographic rows, bounds
        for name in (*_guard_blocks(lv), "cbf", "self_collision", "bounds") + (("lex0",) if lv.level == 1 else ()):
            assert r[name] <= SqpOptions().violation_tol, (name, r[name])
    # the humans' multipliers stay dual feasible (FB roots have lambda > 0)
    lam = hier.levels[0].nlp.variables["hum_lam"].take(recs[0].calls[-1]["res"].w)
    assert np.all(lam > 0)


def test_sqp_matches_ipopt_on_an_easy_case(ridgeback, reference):
    cfg = _config(1, "sqp")
    fast = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(
        fallback="none", max_iter=30, step_budget=None)))
    ref = Controller(_config(1), robot=ridgeback)
    state, humans, obstacles, tasks = _scene(ridgeback, 1, 3)
    out_f, _, recs_f = _step(fast, state, humans, obstacles, tasks)
    out_r, _, recs_r = _step(ref, state, humans, obstacles, tasks)
    assert all(rec.calls[-1]["res"].converged for rec in recs_f)
    for rf, rr in zip(recs_f, recs_r):
        # IPOPT stops with the ORCA-KKT rows satisfied to ~1e-4, which the sharp (mu = 1e-6) complementarity
        # turns into a few % of cost; the SQP keeps them to round-off: costs agree to 10 %
        assert rr.calls[-1]["res"].success
        cf, cr = rf.calls[-1]["res"].cost, rr.calls[-1]["res"].cost
        assert abs(cf - cr) <= 0.1 * abs(cr) + 1e-5, (cf, cr)
    np.testing.assert_allclose(out_f.command.u[0], out_r.command.u[0], atol=0.05)
    np.testing.assert_allclose(out_f.plan.q, out_r.plan.q, atol=5e-3)
    np.testing.assert_allclose(out_f.plan.humans, out_r.plan.humans, atol=5e-3)
    np.testing.assert_allclose(out_f.plan.ee, out_r.plan.ee, atol=5e-3)


def test_not_converged_falls_back_to_ipopt(ridgeback):
    cfg = _config(1, "sqp")
    one = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(
        max_iter=1, step_tol=1e-12, fallback="ipopt", step_budget=None)))
    state, humans, obstacles, tasks = _scene(ridgeback, 1, 0)
    out, hier, recs = _step(one, state, humans, obstacles, tasks)
    res = recs[0].calls[-1]["res"]
    assert not res.converged and res.fallback == "not converged"
    assert res.success and "fallback" in res.timings  # IPOPT finished the job
    assert hier.solvers[0].counters["fallbacks"] >= 1
    assert out.stats.fallback == "none"


def test_without_fallback_an_unconverged_solve_is_a_budget_stop(ridgeback):
    cfg = _config(1, "sqp")
    ctrl = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(
        max_iter=1, step_tol=1e-12, fallback="none", step_budget=None)))
    state, humans, obstacles, tasks = _scene(ridgeback, 1, 0)
    _, _, recs = _step(ctrl, state, humans, obstacles, tasks)
    res = recs[0].calls[-1]["res"]
    assert res.status == "Maximum_Iterations_Exceeded" and not res.success and not res.converged


@pytest.mark.parametrize("method", ["sm2ith", "weighted", "cvmm"])
def test_cost_residuals_reproduce_the_cost(ridgeback, method):
    import casadi as ca

    cfg = _config(2).replace(method=method)
    _, _, _, tasks = _scene(ridgeback, 2, 0)
    for level in ([None] if method == "weighted" else [0, 1]):
        lv = build_level(ridgeback, cfg, tasks, level)
        nlp = lv.nlp
        rng = np.random.default_rng(1)
        w, p = rng.normal(size=nlp.w.numel()), rng.uniform(0.2, 2.0, nlp.p.numel())
        f = float(ca.Function("f", [nlp.w, nlp.p], [nlp.f])(w, p))
        r = np.asarray(lv.cost_residuals(w, p)).ravel()
        slack = nlp.variables.get("cbf_slack")
        linear = cfg.safety.slack_penalty_l1 * float(np.sum(w[slack.slice])) if slack is not None else 0.0
        assert f == pytest.approx(0.5 * r @ r + linear, rel=1e-9, abs=1e-9)
        ReducedNlp(nlp, lv.cost_residuals)  # the square equality structure is found


def test_structure_error_names_the_mismatch(ridgeback):
    _, _, _, tasks = _scene(ridgeback, 1, 0)
    lv = build_level(ridgeback, _config(1), tasks, 0)
    with pytest.raises(StructureError, match="equality rows"):
        ReducedNlp(lv.nlp, lv.cost_residuals, independent=("cbf_slack",))


def test_registered_and_default_stays_ipopt(ridgeback):
    assert "sqp" in available_backends() and ControllerConfig().backend == "ipopt"
    backend = get_backend("sqp", _config(1, "sqp"))
    assert backend.name == "sqp" and backend.handles_human_warm_start
    with pytest.raises(StructureError, match="cost residuals"):
        backend.build(build_level(ridgeback, _config(1), _scene(ridgeback, 1, 0)[3], 0).nlp)


def test_a_custom_backend_never_gets_another_backends_cached_solvers(ridgeback):
    # the controller keys custom backends by id(), which Python reuses once an object is freed: a new backend
    # under a recycled key must get solvers built with its own options (CI once ran max_iter=1 as max_iter=30)
    from sm2ith.htmpc import get_hierarchy

    cfg = _config(1, "sqp")
    tasks = _scene(ridgeback, 1, 0)[3]
    first = SqpBackend.from_config(cfg, SqpOptions(max_iter=30, step_budget=None))
    second = SqpBackend.from_config(cfg, SqpOptions(max_iter=1, step_budget=None))
    key = ("custom", "recycled-id")
    assert get_hierarchy(ridgeback, cfg, tasks, first, key).backend is first
    hier = get_hierarchy(ridgeback, cfg, tasks, second, key)
    assert hier.backend is second
    assert all(s.options.max_iter == 1 for s in hier.solvers)


def test_cold_steps_leave_the_human_block_to_the_sqp_restoration(ridgeback, monkeypatch):
    # the numeric ORCA rollout cost ~100 ms on cold steps (first, after a fallback); the SQP's staged restoration
    # solves the same block itself, so the controller must not run the rollout for it (it still does for IPOPT)
    from sm2ith.humans import InteractiveHumans

    calls = []
    original = InteractiveHumans.warm_start
    monkeypatch.setattr(InteractiveHumans, "warm_start", lambda self, *a, **k: calls.append(1) or original(self, *a, **k))
    state, humans, obstacles, tasks = _scene(ridgeback, 2, 1)
    cfg = _config(2, "sqp")
    fast = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(
        fallback="none", step_budget=None)))
    out, _, recs = _step(fast, state, humans, obstacles, tasks)
    assert not calls and out.stats.fallback == "none"
    assert all(rec.calls[-1]["res"].converged for rec in recs)
    _step(Controller(_config(2), robot=ridgeback), state, humans, obstacles, tasks)
    assert calls  # the reference backend's cold start still rolls the humans out


def _refused_main_result(ctrl, state, humans, obstacles, tasks):
    """The main hierarchy's real solve, its first level then marked as refused by the slack rule."""
    import dataclasses

    from sm2ith.state import StepStats
    from sm2ith.validation import validate_humans, validate_obstacles, validate_robot_state

    vcfg = ctrl.config.validation
    st = validate_robot_state(ctrl.robot, state, vcfg)
    hs, obst = validate_humans(humans, vcfg), validate_obstacles(obstacles, vcfg)
    result = ctrl._solve(ctrl.hierarchy(tasks), ctrl.config, st, hs, obst, tasks, StepStats())
    first = result.outcomes[0]
    result.outcomes[0] = dataclasses.replace(first, result=dataclasses.replace(first.result, slack_refused=0.02),
                                             usable=False)
    return st, hs, obst, result, first.result.w


@pytest.mark.parametrize("walker_ahead, expected", [(True, "unconverged"), (False, "braking")])
def test_a_refused_iterate_is_executed_only_when_braking_would_violate_the_barrier(ridgeback, walker_ahead,
                                                                                   expected):
    # a crowd needs CBF slack; refusing every such iterate made the robot brake while walkers walked into it
    # (-0.65 m); braking stays the choice whenever braking itself keeps the barrier
    from sm2ith.state import StepStats

    cfg = _config(1, "sqp").replace(rescue_method=None)
    ctrl = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(
        fallback="none", step_budget=None)))
    state, _, _, tasks = _scene(ridgeback, 1, 0)
    # cruising at 0.5 m/s; a person 1.4 m ahead walking at the robot (braking runs into them), or far away
    pos = np.array([2.4, 0.0]) if walker_ahead else np.array([2.4, 5.0])
    humans = [HumanState(position=pos, velocity=np.array([-1.0, 0.0]) if walker_ahead else np.zeros(2))]
    st, hs, obst, main, w = _refused_main_result(ctrl, state, humans, [], tasks)
    ctrl.reset()  # no previous plan to shift
    plan, kind = ctrl._fallback(st, hs, obst, tasks, StepStats(), main)
    assert kind == expected
    if expected == "unconverged":
        np.testing.assert_allclose(plan.q, ctrl._plan_from_solution(main.outcomes[0], 1, 0).q)


def test_a_trial_left_outside_the_band_by_its_cbf_rows_is_accepted_with_its_slacks_lifted(ridgeback):
    """People crossing in front of the robot (the bench's 3-human scenario): level-0 line searches whose
    full QP step the linearization error leaves just outside the DT-CBF rows. With the trial's slacks lifted
    onto those rows the search accepts a longer step than backtracking alone does from the same iterate
    (which crawls at short steps or fails), and what it accepts is within the feasibility band.

    The iteration counts this saves over whole solves depend on the machine's floating point (53 against 68
    over 10 solves here, 51 against 52 on CI's machine), so they are not asserted; the step each
    correction buys is exact."""
    from bench import solver as bs

    ctrl = bs.make_controller("sqp", ridgeback, 3, N, SqpOptions(
        fallback="none", max_iter=30, step_budget=None, lift_trial_slacks=True), **MEASURED_ON)
    sc = bs.scenario(ridgeback, 3, 0)
    solver = ctrl.hierarchy(sc.tasks).solvers[0]
    searches, search = [], solver._line_search

    def watched(slope, dS, d, point, p, lbw, ubw, lu, deadline):
        before = solver.counters["slack_corrections"]
        accepted = search(slope, dS, d, point, p, lbw, ubw, lu, deadline)
        if solver.counters["slack_corrections"] > before:
            searches.append((dict(slope=slope, dS=dS.copy(), d=d.copy(), point=point, p=np.array(p),
                                  lbw=np.array(lbw), ubw=np.array(ubw), lu=lu), accepted))
        return accepted

    solver._line_search = watched
    sim.run(ctrl, sc, duration=4.0, stop_at_goal=False)
    assert searches, "no level-0 line search needed a slack correction while the people crossed"
    lifted_options = solver.options
    for args, (trial, alpha) in searches:
        assert solver._theta(trial, args["lbw"], args["ubw"]) <= max(
            solver._theta(args["point"], args["lbw"], args["ubw"]), lifted_options.violation_tol)
        solver.options = replace(lifted_options, lift_trial_slacks=False)
        try:
            plain = search(args["slope"], args["dS"], args["d"], args["point"], args["p"], args["lbw"],
                           args["ubw"], args["lu"], float("inf"))
        finally:
            solver.options = lifted_options
        assert plain is None or plain[1] < alpha, (alpha, plain and plain[1])


@pytest.mark.parametrize("stop_before", [True, False])
def test_a_short_step_at_a_feasible_iterate_ends_the_solve_with_or_without_taking_it(ridgeback, stop_before):
    cfg = _config(3, "sqp")
    ctrl = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(
        fallback="none", max_iter=30, step_budget=None, stop_before_short_step=stop_before)))
    state, humans, obstacles, tasks = _scene(ridgeback, 3, 0)
    hier = ctrl.hierarchy(tasks)
    for solver in hier.solvers:
        solver.trace = []
    out, hier, recs = _step(ctrl, state, humans, obstacles, tasks)
    for solver, rec in zip(hier.solvers, recs):
        res = rec.calls[-1]["res"]
        steps_taken = [t for t in solver.trace if "it" in t]
        assert res.converged and res.iterations >= 2
        # stopping before it: the last iteration only checked (linearization and QP), it took no step
        assert len(steps_taken) == res.iterations - (1 if stop_before else 0)
        assert steps_taken[-1]["f"] == pytest.approx(res.cost)
