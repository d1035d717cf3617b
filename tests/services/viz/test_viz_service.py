"""The viz as a process: live over Zenoh into an .rrd, and offline from an MCAP recording; the
.rrd files are checked with the ``rerun`` CLI (``rrd verify``, ``rrd print``)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from schemas import encode
from services.recorder.writer import SessionWriter
from services.replay.synthetic import synthetic_session
from services.runtime import Node

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recorder"))
from session_kit import (  # noqa: E402,F401 (services is a fixture)
    REPO,
    HeartbeatWatch,
    Publisher,
    probe_until_seen,
    services,
    stop_service,
)

from tests.services.viz.rrd_kit import entity_rows  # noqa: E402

pytestmark = pytest.mark.timeout(120)
PROBE = "sm2ith/r1/mission/events"  # a key the viz subscribes to (the invalid probe is rejected)
DRAWN_ENTITIES = ("/world/plan/base", "/world/plan/ee", "/world/plan/humans", "/world/humans/predictions",
                  "/world/humans/tracks", "/world/humans/covariance", "/world/humans/intimate_space",
                  "/world/robot/spheres", "/world/obstacles", "/world/tasks/targets", "/plots/solver_ms/total",
                  "/plots/iterations/total", "/plots/status/solve")  # fmt: skip


def _logged(detail: str) -> int:
    """Messages drawn or thinned (the high-rate streams are drawn at most --max-rate-hz)."""
    drawn, thinned = re.search(r"logged (\d+) messages", detail), re.search(r"thinned (\d+)", detail)
    return int(drawn.group(1)) + int(thinned.group(1)) if drawn and thinned else -1


def test_live_viz_writes_a_valid_rrd_with_plans_and_predictions(router_process, client_config, services, tmp_path):
    _, endpoint = router_process()
    rrd = tmp_path / "live.rrd"
    proc = services("viz", "--connect", endpoint, "--save", str(rrd), "--heartbeat-s", "0.2", "--clock", "sim")
    steps = 12
    with Node(client_config("testpub", endpoint), handle_signals=False) as node:
        watch = HeartbeatWatch(node, "viz")
        probe_until_seen(node, watch, key=PROBE, proc=proc)
        published = Publisher(node).put_all(synthetic_session(steps=steps))
        watch.wait(lambda hb: all(hb.rx_ok.get(k, 0) >= n for k, n in published.items() if "/clock" not in k
                                  and "/robot/command" not in k), 20, proc)  # fmt: skip
        # Drained: its queue is empty and it has drawn at least every non-heartbeat message it accepted
        # (heartbeats keep arriving, so the total drawn lags the total received by the ones in flight).
        hb = watch.wait(lambda hb: "queued 0," in hb.detail and _logged(hb.detail) >= sum(
            n for k, n in hb.rx_ok.items() if "/status/" not in k), 10, proc)
    code, out = stop_service(proc)
    assert code == 0, out
    assert "dropped 0" in hb.detail and "draw errors 0" in hb.detail, hb.detail

    rows = entity_rows(rrd)
    for entity in DRAWN_ENTITIES:
        assert rows[entity] >= 1, (entity, sorted(rows))
    assert rows["/world/plan/base"] == steps and rows["/world/humans/predictions"] == steps


def test_convert_draws_a_recording_offline(tmp_path):
    writer = SessionWriter(tmp_path / "rec")
    for i, (key, msg) in enumerate(synthetic_session(steps=8)):
        writer.write(key, f"application/json;{type(msg).__name__}", encode(msg), log_time_ns=i)
    writer.write("sm2ith/r1/controller/plan", "application/json;Plan", b'{"broken": 1}', log_time_ns=10**6)
    [mcap] = writer.close()
    rrd = tmp_path / "offline.rrd"
    done = subprocess.run([sys.executable, "-m", "services.viz", "convert", str(mcap), "--save", str(rrd)],
                          capture_output=True, text=True, timeout=60, cwd=REPO)  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "skipped invalid: {'sm2ith/r1/controller/plan': 1}" in done.stdout  # reported, not fatal
    rows = entity_rows(rrd)
    assert rows["/world/plan/base"] == 8 and rows["/world/humans/predictions"] == 8
    assert rows["/world/robot/spheres"] == 8


def test_viz_without_a_sink_says_what_to_choose(tmp_path):
    done = subprocess.run([sys.executable, "-m", "services.viz", "convert", str(tmp_path / "x.mcap")],
                          capture_output=True, text=True, timeout=60, cwd=REPO)  # fmt: skip
    assert done.returncode == 2 and "--save FILE.rrd" in done.stderr
