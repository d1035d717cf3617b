"""The soak's mechanics: ``python -m bench.soak --quick`` (the full stack in lockstep for one simulated
minute) samples every service's RSS, writes soak.json and soak.png and passes with nothing crashed;
and the report arithmetic (warm-up sample, growth, what fails the soak) on made-up samples."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from bench.soak import SCENARIO, Sample, ServiceMemory, memory_report, problems_of, read_rss_kb
from services.launcher.scenario import load_scenario
from tests.integration.stack_kit import REPO

SERVICES = set(load_scenario(SCENARIO, {"RUN_DIR": "unused"}).names())


def test_rss_is_read_from_proc_and_a_gone_process_has_none():
    own = read_rss_kb(os.getpid())
    assert own is not None and 10_000 < own < 50_000_000  # this interpreter: tens of MB, in kB
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert read_rss_kb(child.pid) is None


def test_growth_is_measured_from_the_first_sample_after_the_warm_up():
    samples = [Sample(wall_s=t, sim_s=10.0 * t, rss_kb={"a": 1000 + 500 * (t < 2) + 10 * t, "b": 2048 * (1 + t)})
               for t in range(11)]  # fmt: skip
    report = memory_report(samples, warm_sim_s=20.0)  # warm-up: the sample at sim 20 s (t = 2)
    assert report["a"].warm_mb == pytest.approx(1020 / 1024) and report["a"].end_mb == pytest.approx(1100 / 1024)
    assert report["a"].growth_pct == pytest.approx(80 / 1020 * 100, abs=0.01)
    assert report["a"].peak_mb == pytest.approx(1510 / 1024)  # the start-up peak before the warm-up
    assert report["b"].growth_pct == pytest.approx((11 - 3) / 3 * 100, abs=0.01)
    assert report["a"].samples == report["b"].samples == 11


def test_growth_at_the_limit_a_restart_an_exit_or_no_sample_fails_the_soak():
    ok = ServiceMemory(100.0, 105.0, 106.0, 5.0, 30)
    assert problems_of({"a": ok}, ["a"], limit_pct=10.0) == []
    grown = ServiceMemory(100.0, 110.0, 110.0, 10.0, 30)
    restarted = ServiceMemory(100.0, 101.0, 101.0, 1.0, 30, restarts=1, exit_codes=[-9])
    exited = ServiceMemory(100.0, 101.0, 101.0, 1.0, 30, exit_codes=[0])
    problems = problems_of({"a": grown, "b": restarted, "c": exited}, ["a", "b", "c", "d"], limit_pct=10.0)
    assert [p.split(":")[0] for p in problems] == ["a", "b", "c", "d"]
    assert "grew 10.0 %" in problems[0] and "restarted 1" in problems[1] and "exited" in problems[2]
    assert "no RSS" in problems[3]


@pytest.mark.slow
def test_quick_soak_samples_every_service_and_passes(tmp_path):
    out = tmp_path / "soak"
    done = subprocess.run([sys.executable, "-m", "bench.soak", "--quick", "--out", str(out), "--no-progress"],
                          cwd=REPO, capture_output=True, text=True, timeout=300)  # fmt: skip
    print(done.stdout[-3000:])
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-3000:]
    result = json.loads((out / "soak.json").read_text())
    assert result["passed"] and result["problems"] == []
    assert result["sim_s"] >= 60.0 and result["settings"]["mode"] == "lockstep"
    assert set(result["services"]) == SERVICES  # every process of `make run`, sampled
    for name, mem in result["services"].items():
        assert mem["restarts"] == 0 and mem["exit_codes"] == [], name  # nothing crashed
        assert mem["samples"] >= 10 and 5.0 < mem["warm_mb"] < 5000.0, name
        assert mem["growth_pct"] == pytest.approx((mem["end_mb"] - mem["warm_mb"]) / mem["warm_mb"] * 100, abs=0.01)
    sims = [s["sim_s"] for s in result["samples"]]
    assert sims == sorted(sims) and sims[-1] >= 60.0
    assert (out / "soak.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert result["run_summary"]["collisions"] == 0 and result["run_summary"]["solver_steps"] > 300
    for name in SERVICES:  # each service's output kept
        assert (out / "run" / "logs" / f"{name}.log").stat().st_size > 0, name
    assert "soak passed" in done.stdout and "growth" in done.stdout
