"""The runner's pieces that need no stack: how a run's end is classified, ports, log files, records."""

from __future__ import annotations

import json

from experiments.runner import FileSink, PortPool, load_record, outcome, remeasure, run_folder
from experiments.studies import plan_runs


def test_outcome_names_how_the_run_ended():
    done = outcome({"mission_status": "done"}, {"exit_reason": "sequencer exited (code 0)"}, 60)
    assert done == {"status": "done", "success": True, "ended": True}
    failed = outcome({"mission_status": "failed", "mission_reason": "phase 'carry' timed out"}, {}, 60)
    assert failed["status"] == "failed: phase 'carry' timed out" and failed["ended"] and not failed["success"]
    slow = outcome({"mission_status": "running"}, {"exit_reason": "duration elapsed"}, 300)
    assert slow["status"].startswith("timeout: ") and "300 s" in slow["status"] and not slow["ended"]
    broken = outcome({}, {"error": "launch: router not ready"}, 60)
    assert broken["status"] == "error: launch: router not ready" and not broken["ended"]
    assert outcome({}, {"exit_reason": "stopped"}, 60)["status"].startswith("error: no summary.json")


def test_port_pool_never_gives_a_port_twice():
    pool = PortPool()
    ports = [pool.take() for _ in range(20)]
    assert len(set(ports)) == 20 and all(1024 < p < 65536 for p in ports)


def test_file_sink_writes_one_log_per_service(tmp_path):
    sink = FileSink(tmp_path / "logs")
    sink("world", "step 1")
    sink("driver", "ok")
    sink("world", "step 2")
    assert (tmp_path / "logs" / "world.log").read_text() == "step 1\nstep 2\n"  # readable while running
    sink.close()
    assert (tmp_path / "logs" / "driver.log").read_text() == "ok\n"


def test_resume_keeps_only_runs_that_ended(tmp_path):
    spec = plan_runs(["C"], "smoke")[0]
    folder = run_folder(tmp_path / "C", spec)
    folder.mkdir(parents=True)
    assert load_record(tmp_path / "C", spec) is None
    (folder / "metrics.json").write_text(json.dumps({"run_id": spec.run_id, "ended": False}))
    assert load_record(tmp_path / "C", spec) is None
    (folder / "metrics.json").write_text(json.dumps({"run_id": spec.run_id, "ended": True}))
    assert load_record(tmp_path / "C", spec)["ended"] is True


def test_remeasure_leaves_records_without_recordings_alone(tmp_path):
    record = {"run_id": "x", "robot": "stretch3", "run_dir": str(tmp_path), "mean_ee_error_m": 0.1}
    assert remeasure(record) == record
    assert remeasure({"run_id": "y"}) == {"run_id": "y"}


def test_nav_time_falls_back_on_the_recording_when_the_evaluator_missed_the_start():
    from experiments.runner import nav_time

    assert nav_time({"success": True, "mission_time_s": 38.8, "recorded_mission_time_s": 38.9}) == 38.8
    assert nav_time({"success": True, "mission_time_s": None, "recorded_mission_time_s": 38.8}) == 38.8
    assert nav_time({"success": False, "mission_time_s": 90.0}) is None


def test_step_counts_are_a_column_per_kind_and_fallbacks_are_every_step_not_solved():
    from experiments.runner import step_counts

    summary = {"steps": {"solved": 90, "partial": 1, "unconverged": 2, "rescue": 3, "shifted": 4, "brake": 5,
                         "hold": 6},
               "solver_statuses": {"ok": 90, "fallback_partial": 1, "fallback_unconverged": 2, "fallback_rescue": 3,
                                   "fallback_shifted": 4, "fallback_brake": 5}}  # fmt: skip
    counts = step_counts(summary)
    assert counts == {"steps_solved": 90, "steps_partial": 1, "steps_unconverged": 2, "steps_rescue": 3,
                      "steps_shifted": 4, "steps_brake": 5, "steps_hold": 6, "control_steps": 111,
                      "fallback_steps": 21}  # fmt: skip
    rescued = step_counts({"steps": {"solved": 0, "rescue": 1}})  # a rescue is a fallback, not "ok"
    assert rescued["steps_rescue"] == 1 and rescued["fallback_steps"] == 1 and rescued["steps_hold"] == 0
    old = step_counts({"solver_statuses": {"ok": 7, "fallback_brake": 2}})  # an evaluator from before step kinds
    assert old["fallback_steps"] == 2 and old["steps_rescue"] is None and old["control_steps"] is None
