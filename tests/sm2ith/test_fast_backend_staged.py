"""Stage-wise restoration of the equalities, and the ORCA-KKT block limited to the first K stages."""

from __future__ import annotations

import numpy as np
import pytest

from sm2ith.backends.sqp import SqpBackend, SqpOptions
from sm2ith.backends.staged import StagedRestoration
from sm2ith.config import ControllerConfig
from sm2ith.controller import Controller
from sm2ith.formulation import build_level, exact_first_reaction
from tests.sm2ith.test_fast_backend_sqp import _config, _guard_blocks, _residuals, _scene, _step


def _solved(ridgeback, n_humans: int, K: int | None = None):
    """One strict SQP step (no fallback) on the seeded scene: the controller, its hierarchy and recorded solves."""
    cfg = _config(n_humans, "sqp").replace(human_kkt_stages=K)
    ctrl = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(cfg, SqpOptions(
        fallback="none", max_iter=30, step_budget=None)))
    state, humans, obstacles, tasks = _scene(ridgeback, n_humans, 0)
    out, hier, recs = _step(ctrl, state, humans, obstacles, tasks)
    return ctrl, out, hier, recs, (state, humans, obstacles, tasks)


@pytest.fixture(scope="module")
def solved3(ridgeback):
    return _solved(ridgeback, 3)


def _equality_residual(reduced, w, p) -> float:
    return float(np.max(np.abs(reduced.evaluators["equalities"](w, p)[0] - reduced.lbE)))


def test_staged_restoration_finds_the_root_newton_finds(solved3):
    _, _, hier, recs, _ = solved3
    red = hier.solvers[0].reduced
    staged = red.staged
    assert isinstance(staged, StagedRestoration)
    call = recs[0].calls[-1]
    rng = np.random.default_rng(3)
    w = call["res"].w.copy()
    w[red.V] = np.clip(w[red.V] + 0.2 * rng.normal(size=red.n_V), call["lbw"][red.V], call["ubw"][red.V])
    w_staged, ok = staged.restore(w, call["p"])
    assert ok and _equality_residual(red, w_staged, call["p"]) <= 1e-9
    np.testing.assert_array_equal(w_staged[red.V], w[red.V])  # the inputs and slacks are held
    w_newton, ok_newton, _ = red._newton_restore(w, call["p"], 1e-10, 40)
    assert ok_newton
    # every smoothed ORCA problem has one root: both methods land on the same point
    np.testing.assert_allclose(w_staged, w_newton, atol=1e-7)


def test_staged_restoration_recovers_from_a_useless_guess(solved3):
    """Human variables zeroed (no multiplier, no velocity): the whole-block Newton stalls, the per-problem one
    does not; and the exact solves (its last resort) find the same root."""
    _, _, hier, recs, _ = solved3
    red, lv = hier.solvers[0].reduced, hier.levels[0]
    staged = red.staged
    call = recs[0].calls[-1]
    w = call["res"].w.copy()
    for name in ("hum_z", "hum_zeta", "hum_lam", "hum_p"):
        w[lv.nlp.variables[name].slice] = 0.0
    assert not red._newton_restore(w, call["p"], 1e-10, 40)[1]  # the whole-block Newton stalls from here
    w_staged, ok = staged.restore(w, call["p"])
    assert ok and _equality_residual(red, w_staged, call["p"]) <= 1e-9
    np.testing.assert_allclose(w_staged, call["res"].w, atol=1e-7)
    # the last resort alone (no Newton from the guess: every problem solved exactly, then refined)
    before = staged.counters["exact_solves"]
    staged.max_iter = 0
    try:
        w_exact, ok = staged.restore(w, call["p"])
    finally:
        staged.max_iter = StagedRestoration(lv).max_iter
    assert ok and staged.counters["exact_solves"] - before >= 3 * lv.humans.N
    np.testing.assert_allclose(w_exact, call["res"].w, atol=1e-7)


def test_staged_mode_always_gives_a_feasible_converged_solution(ridgeback):
    cfg = _config(3, "sqp")
    ctrl = Controller(cfg, robot=ridgeback, backend=SqpBackend.from_config(
        cfg, SqpOptions(fallback="none", max_iter=30, staged_restoration="always",
                                                             step_budget=None)))
    state, humans, obstacles, tasks = _scene(ridgeback, 3, 1)
    out, hier, recs = _step(ctrl, state, humans, obstacles, tasks)
    assert out.stats.fallback == "none"
    for lv, rec in zip(hier.levels, recs):
        call = rec.calls[-1]
        assert call["res"].converged
        r = _residuals(lv, call["res"].w, call["p"], call["lbw"], call["ubw"])
        assert max(r[n] for n in ("dynamics", "hum_dyn", "hum_kkt_stat", "hum_kkt_fb")) <= 1e-8, r
        assert max(r[n] for n in (*_guard_blocks(lv), "cbf", "self_collision", "bounds")) <= 1e-4, r


def test_kkt_stages_config_is_validated():
    with pytest.raises(ValueError, match="human_kkt_stages"):
        ControllerConfig(human_kkt_stages=0)
    assert ControllerConfig(N=10).kkt_stages() == 10
    assert ControllerConfig(N=10, human_kkt_stages=4).kkt_stages() == 4
    assert ControllerConfig(N=10, human_kkt_stages=40).kkt_stages() == 10


def test_kkt_block_on_the_first_stages_then_constant_velocity(ridgeback):
    K = 3
    _, out, hier, recs, (state, humans, obstacles, _) = _solved(ridgeback, 2, K)
    lv = hier.levels[0]
    assert lv.nlp.variables["hum_z"].shape == (2, 2 * K)  # the block is K stages long
    assert out.stats.fallback == "none"
    for lvl, rec in zip(hier.levels, recs):
        call = rec.calls[-1]
        r = _residuals(lvl, call["res"].w, call["p"], call["lbw"], call["ubw"])
        assert max(r[n] for n in ("dynamics", "hum_dyn", "hum_kkt_stat", "hum_kkt_fb")) <= 1e-8, r
        assert max(r[n] for n in (*_guard_blocks(lvl), "cbf", "self_collision", "bounds")) <= 1e-4, r
    plan = out.plan
    N = plan.human_velocities.shape[1]
    for j in range(len(humans)):
        v_last = plan.human_velocities[j, K - 1]
        np.testing.assert_allclose(plan.human_velocities[j, K:], np.tile(v_last, (N - K, 1)), atol=1e-12)
        steps = np.arange(1, N - K + 1)[:, None] * 0.1
        np.testing.assert_allclose(plan.humans[j, K + 1:], plan.humans[j, K] + steps * v_last, atol=1e-9)
    # the first stage is still the exact ORCA reaction to the robot's current motion (its footprint discs)
    q, nu = state.q, state.nu
    humans = sorted(humans, key=lambda h: float(np.linalg.norm(np.asarray(h.position) - q[:2])))  # plan order
    exact = exact_first_reaction(ridgeback, hier.config, q, nu, humans, obstacles)
    for j, hum in enumerate(humans):
        np.testing.assert_allclose(plan.humans[j, 0], hum.position, atol=1e-12)
        assert np.linalg.norm(plan.human_velocities[j, 0] - exact[j]) <= 1e-3


def test_default_configs_keep_the_whole_horizon(ridgeback):
    cfg = _config(2)
    _, _, _, tasks = _scene(ridgeback, 2, 0)
    lv = build_level(ridgeback, cfg, tasks, 0)
    assert lv.nlp.variables["hum_z"].shape == (2, 2 * cfg.N)
