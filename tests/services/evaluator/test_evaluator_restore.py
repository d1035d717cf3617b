"""The evaluator survives a restart (it goes on from the state it left next to the summary) and takes
mission events late, out of order and twice without miscounting (the sequencer's history)."""

from __future__ import annotations

import json
import logging
import os

import pytest

from schemas import MissionEvent
from services.evaluator.metrics import RunMetrics
from services.evaluator.service import STATE_FILE, restored_metrics, supervisor, write_json
from schemas.plan import STATUS_OF_STEP_KIND
from tests.services.evaluator.test_evaluator_metrics import (
    NS, ROBOT, command, plan, position_at_clearance, robot_state, safety, truth,
)  # fmt: skip

LOG = logging.getLogger("test")


def event(kind: str, t_s: float, seq: int, reason: str | None = None) -> MissionEvent:
    return MissionEvent(stamp_ns=int(t_s * NS), seq=seq, mission_id="m", event=kind, active_level_names=[],
                        detail=f"{kind} at {t_s}", reason=reason)  # fmt: skip


def test_events_late_out_of_order_and_repeated_count_once():
    m = RunMetrics(ROBOT.name)
    assert m.on_event(event("task_switched", 5.0, 1))
    assert m.on_event(event("done", 12.5, 2))
    assert m.mission.status == "done" and m.mission.time_s is None  # `started` was missed live
    assert m.on_event(event("started", 0.5, 0))  # from the sequencer's history
    assert not m.on_event(event("task_switched", 5.0, 1))  # already counted
    s = m.summary()
    assert s["mission_status"] == "done" and s["mission_time_s"] == pytest.approx(12.0)
    assert [e["event"] for e in s["mission_events"]] == ["started", "task_switched", "done"]


KINDS = ("solved", "rescue", "solved", "brake", "partial", "solved", "shifted")
MONITOR = ("ok", "slowing", "ok", "stopping", "stopped", "ok")


def accumulate(m: RunMetrics, t0: float, n: int) -> None:
    touching = position_at_clearance(m.safety, -0.05)
    far = (touching[0] + 5.0, touching[1])
    for k in range(n):
        t = t0 + 0.1 * k
        m.safety.on_ground_truth(truth(t, touching if k % 4 == 1 else far))
        kind = KINDS[round(t * 10) % len(KINDS)]
        m.solver.on_plan(plan(10.0 + k, STATUS_OF_STEP_KIND[kind], t, kind))
        m.solver.on_command(command(t, "hold" if k == 3 else "sm2ith/ipopt/pred:cvmm"))
        state = MONITOR[round(t * 10) % len(MONITOR)]
        m.on_state(robot_state(t + 0.1, "stopped" if k == 5 and state == "stopped" else "running"))
        m.on_safety(safety(t + 0.1, state))


def comparable(summary: dict) -> dict:
    """The summary without its wall times (they depend on how busy the machine is)."""
    return {k: v for k, v in summary.items() if k not in ("wall_time_s", "mission_wall_time_s")}


def test_state_round_trips_through_json_and_a_restored_run_goes_on_as_if_never_stopped():
    whole, first = RunMetrics(ROBOT.name), RunMetrics(ROBOT.name)
    for m in (whole, first):
        m.on_event(event("started", 0.0, 0))
        accumulate(m, 0.0, 8)
    second = RunMetrics(ROBOT.name)
    second.restore(json.loads(json.dumps(first.state())))
    for m in (whole, second):
        accumulate(m, 0.8, 8)
        m.on_event(event("done", 1.6, 1))
    assert second.safety.collisions == 4 and second.solver.commands == 16
    summary = second.summary()
    assert summary["steps"]["rescue"] > 0 and summary["steps"]["hold"] == 2 and summary["steps_held_by_monitor"] > 0
    assert comparable(summary) == comparable(whole.summary())


def test_a_bad_state_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="version"):
        RunMetrics(ROBOT.name).restore({"version": 99})
    broken = RunMetrics(ROBOT.name).state()
    del broken["safety"]["collisions"]
    with pytest.raises(ValueError, match="collisions"):
        RunMetrics(ROBOT.name).restore(broken)


def saved_run(tmp_path, who: dict) -> None:
    m = RunMetrics(ROBOT.name)
    m.on_event(event("started", 0.0, 0))
    accumulate(m, 0.0, 8)
    write_json(tmp_path / STATE_FILE, {"supervisor": who, "metrics": m.state()})


def test_restart_by_the_same_launcher_restores_another_run_starts_afresh(tmp_path, monkeypatch):
    monkeypatch.setenv("SM2ITH_UNDER_LAUNCHER", "1")
    saved_run(tmp_path, supervisor())
    restored = restored_metrics(tmp_path, ROBOT.name, {}, "auto", LOG)
    assert restored.safety.collisions == 2 and restored.mission.has_start and restored.solver.commands == 8
    assert restored_metrics(tmp_path, ROBOT.name, {}, "never", LOG).safety.samples == 0
    saved_run(tmp_path, {"ppid": os.getppid() + 1, "under_launcher": True})  # another launcher's run
    assert restored_metrics(tmp_path, ROBOT.name, {}, "auto", LOG).safety.samples == 0
    assert restored_metrics(tmp_path, ROBOT.name, {}, "always", LOG).safety.samples == 8
    monkeypatch.delenv("SM2ITH_UNDER_LAUNCHER")
    saved_run(tmp_path, supervisor())  # not under a launcher: a rerun by hand, not a restart
    assert restored_metrics(tmp_path, ROBOT.name, {}, "auto", LOG).safety.samples == 0


def test_a_corrupt_state_file_is_reported_and_ignored(tmp_path, caplog):
    (tmp_path / STATE_FILE).write_text("{not json")
    with caplog.at_level(logging.WARNING):
        fresh = restored_metrics(tmp_path, ROBOT.name, {}, "always", LOG)
    assert fresh.safety.samples == 0 and "cannot go on from" in caplog.text
