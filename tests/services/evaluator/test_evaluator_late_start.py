"""Real processes over real Zenoh: an evaluator that starts after the sequencer sent ``started`` still
gets it (from the sequencer's event history) and reports the mission time; a restarted evaluator
(same launcher) goes on from its predecessor's state instead of overwriting the summary."""

from __future__ import annotations

import json
import uuid

import numpy as np

from schemas import MissionEvent
from services.evaluator.service import STATE_FILE
from services.sequencer.history import HISTORY_SUFFIX, fetch_history
from tests.services.driver.driver_helpers import spawn_service
from tests.services.sequencer.test_sequencer_zenoh import Robot, mission_file, start_sequencer, wait_started
from tests.testkit import stop_process, wait_for as poll_until


def start_evaluator(endpoint: str, rid: str, out, *extra: str):
    return spawn_service("services.evaluator", "--connect", endpoint, "--robot-id", rid, "--robot", "stretch3",
                         "--out", str(out), "--write-s", "0.2", *extra)  # fmt: skip


def wait_for(predicate, timeout_s: float = 20.0, what: str = "") -> None:
    """:func:`tests.testkit.wait_for` (polling every 0.1 s), failing with what it waited for."""
    assert poll_until(predicate, timeout_s, poll_s=0.1), f"timed out waiting for {what}"


def summary_of(out) -> dict:
    try:
        return json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return {}


def test_a_late_evaluator_gets_the_started_event_from_the_sequencers_history(router_process, client_config,
                                                                            tmp_path):  # fmt: skip
    _, endpoint = router_process()
    rid = "e" + uuid.uuid4().hex[:8]
    robot = Robot(client_config, endpoint, rid)
    sequencer = start_sequencer(endpoint, rid, "--mission", str(mission_file(tmp_path)))
    evaluator = None
    try:
        wait_started(robot, sequencer)  # the mission started before any evaluator existed
        key = robot.node.key(MissionEvent, HISTORY_SUFFIX)
        history: list = []

        def answered() -> bool:  # the queryable's declaration may reach the router after the first event
            history[:] = fetch_history(robot.node.session, key)
            return bool(history)

        wait_for(answered, what="the sequencer's history to answer")
        assert [e.event for e in history] == ["started"]
        out = tmp_path / "run"
        evaluator = start_evaluator(endpoint, rid, out)
        wait_for(lambda: summary_of(out).get("mission_status") == "running", what="the evaluator to see `started`")
        t = robot.drive(sequencer, [(x, 0.0) for x in np.linspace(0.0, 1.0, 6)] + [(1.0, 0.0)] * 5, t0=1.0)
        robot.drive(sequencer, [(x, 0.0) for x in np.linspace(1.0, 0.0, 6)] + [(0.0, 0.0)] * 5, t0=t)
        assert sequencer.wait(15) == 0
        wait_for(lambda: summary_of(out).get("mission_status") == "done", what="`done`")
        summary = summary_of(out)
        assert summary["mission_time_s"] is not None and summary["mission_time_s"] > 2.0
        assert [e["event"] for e in summary["mission_events"]] == ["started", "task_switched", "done"]
    finally:
        print(stop_process(sequencer)[-2000:])
        if evaluator is not None:
            print(stop_process(evaluator)[-2000:])
        robot.node.close()


def test_an_evaluator_restarted_by_the_same_launcher_keeps_the_history(router_process, client_config, tmp_path):
    _, endpoint = router_process()
    rid = "e" + uuid.uuid4().hex[:8]
    robot = Robot(client_config, endpoint, rid)
    sequencer = start_sequencer(endpoint, rid, "--mission", str(mission_file(tmp_path)))
    out = tmp_path / "run"
    # --restore always stands in for "restarted by the same launcher" (this test is not a launcher)
    evaluator = start_evaluator(endpoint, rid, out, "--restore", "always")
    try:
        wait_started(robot, sequencer)
        wait_for(lambda: summary_of(out).get("mission_status") == "running", what="`started`")
        stop_process(evaluator)  # it dies mid-mission
        assert (out / STATE_FILE).is_file()
        t = robot.drive(sequencer, [(x, 0.0) for x in np.linspace(0.0, 1.0, 6)] + [(1.0, 0.0)] * 5, t0=1.0)
        evaluator = start_evaluator(endpoint, rid, out, "--restore", "always")
        # the restarted evaluator gets the `task_switched` it missed from the history (the sequencer still runs)
        wait_for(lambda: [e["event"] for e in summary_of(out).get("mission_events", [])] == ["started", "task_switched"],
                 what="the restarted evaluator to catch up")  # fmt: skip
        robot.drive(sequencer, [(x, 0.0) for x in np.linspace(1.0, 0.0, 6)] + [(0.0, 0.0)] * 5, t0=t)
        assert sequencer.wait(15) == 0
        wait_for(lambda: summary_of(out).get("mission_status") == "done", what="`done`")
        events = [e["event"] for e in summary_of(out)["mission_events"]]
        # `started` survived the restart; the `task_switched` sent while no evaluator ran came from the history
        assert events == ["started", "task_switched", "done"], events
        assert summary_of(out)["mission_time_s"] is not None
        assert "restarted: going on from" in stop_process(evaluator)
    finally:
        print(stop_process(sequencer)[-2000:])
        print(stop_process(evaluator)[-2000:])
        robot.node.close()
