"""The solver benchmark's pieces: scenarios beyond three humans, a (tiny) side-by-side case, the table,
the JSON fields and the scaling plot."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bench import solver as bs


def test_scenario_adds_walkers_beyond_three(ridgeback):
    three, eight = bs.scenario(ridgeback, 3, 0), bs.scenario(ridgeback, 8, 0)
    assert len(three.walkers) == 3 and len(eight.walkers) == 8
    assert [w.waypoints for w in eight.walkers[:3]] == [w.waypoints for w in three.walkers]
    assert all(abs(w.position(0.0)[1]) == pytest.approx(3.0) for w in eight.walkers)  # all start off the path
    with pytest.raises(ValueError, match="at most"):
        bs.scenario(ridgeback, 9, 0)


def test_tiny_case_reports_both_backends_with_ratios(ridgeback, tmp_path):
    runs = bs.run_case(ridgeback, 1, 10, ["ipopt", "sqp"], seeds=[0], duration=0.4, warmup=1)
    assert set(runs) == {"ipopt", "sqp"}
    for run in runs.values():
        assert run.steps == 3 and np.isfinite(run.median_ms) and run.max_ms >= run.p95_ms >= run.median_ms
        assert run.failures == 0 and run.ratio_median is not None
    assert runs["ipopt"].ratio_median == pytest.approx(1.0)
    case = {"kind": "sweep", "robot": "ridgeback_ur10", "humans": 1, "N": 10,
            "backends": {b: {k: v for k, v in vars(r).items() if k != "times_ms"} for b, r in runs.items()}}
    table = bs.format_table([case])
    assert "sqp" in table and "ipopt" in table and "x med" in table
    path = tmp_path / "plot.png"
    bs.plot_scaling([case, dict(case, humans=2)], path)
    assert path.stat().st_size > 1000
    json.dumps(case)  # serializable as written to solver.json
    for key in ("median_ms", "p95_ms", "max_ms", "failures", "ratio_median", "ratio_p95"):
        assert key in case["backends"]["sqp"]


def test_step_trace_prints_each_steps_source_and_levels(capsys):
    from bench.step_trace import main

    assert main(["--humans", "1", "--duration", "0.5", "--from", "1", "--to", "3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    steps = [ln for ln in lines if ln.strip() and ln.split()[0].isdigit()]
    assert [int(ln.split()[0]) for ln in steps] == [1, 2, 3]
    assert all(ln.split()[1] in ("none", "partial", "shifted", "rescue", "braking") for ln in steps)
    assert all("base_path:" in ln and "viol" in ln for ln in steps)
    assert lines[-1].startswith("executed plans by source: {")
