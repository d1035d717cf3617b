"""What ``make run`` does (``python -m services.evaluator.session`` on deploy/scenarios/default.yaml),
with every service of the scenario — recorder and viz included — on a one-person scene: the run
ends when the mission is done, prints the metrics summary and leaves its session folder
(``summary.json``, one log per service, the MCAP recording, the Rerun file)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.integration.stack_kit import REPO, free_port


@pytest.mark.slow
def test_make_run_session_leaves_a_folder_and_prints_the_summary(tmp_path):
    runs = tmp_path / "runs"
    result = subprocess.run(
        [sys.executable, "-m", "services.evaluator.session", "--runs-dir", str(runs), "--no-color",
         "--set", f"ROUTER_PORT={free_port()}", "--set", "SCENE=fig6_ridgeback_1h", "--set", "MAX_HUMANS=1"],
        cwd=REPO, capture_output=True, text=True, timeout=540,  # a cap for a hung run (297 s seen at a load of 11)
    )  # fmt: skip
    out = result.stdout
    assert result.returncode == 0, out[-6000:] + result.stderr[-2000:]
    (folder,) = runs.iterdir()
    summary = json.loads((folder / "summary.json").read_text())
    printed = out[out.index("SM2ITH run summary"):]
    print("\n" + printed)
    assert summary["mission_status"] == "done" and summary["collisions"] == 0
    assert summary["exit_reason"].startswith("sequencer exited") and summary["exit_code"] == 0
    for key in ("mission_time_s", "min_human_distance_m", "time_in_intimate_space_s", "solver_p50_ms", "solver_p95_ms",
                "wall_time_s"):
        assert summary[key] is not None, key
    assert f"session         {folder}" in printed and "done in" in printed and "p95" in printed
    services = {"router", "world", "driver", "tracker", "predictor", "sequencer", "controller", "evaluator",
                "recorder", "viz"}  # fmt: skip
    assert set(summary["services"]) == services
    assert all(s["restarts"] == 0 for s in summary["services"].values())
    logs = {p.stem for p in (folder / "logs").glob("*.log")}
    assert services | {"launcher"} <= logs
    assert "controller for ridgeback_ur10" in (folder / "logs" / "controller.log").read_text()
    assert list((folder / "recording").glob("*.mcap")) and (folder / "viz.rrd").stat().st_size > 0
