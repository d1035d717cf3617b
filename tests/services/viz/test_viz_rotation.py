"""A long ``--save`` is cut into complete parts (bounded memory) and nothing logged is lost at a cut."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr

from schemas import MissionEvent
from services.viz.logger import VizLogger
from services.viz.sinks import FileRotation, SinkOptions, close_recording, open_recording, unused_path
from tests.services.viz.rrd_kit import entity_rows

STEPS = 3000


def test_rotation_cuts_complete_parts_and_loses_nothing(tmp_path):
    path = str(tmp_path / "viz.rrd")
    recording = open_recording(SinkOptions(save=path), recording_name="rotation test")
    rotation = FileRotation(recording, path, max_mb=0.3, recording_name="rotation test", check_every=50)
    rng = np.random.default_rng(0)
    for k in range(STEPS):
        recording.set_time("stamp", duration=0.1 * k)
        recording.log("world/points", rr.Points3D(rng.random((40, 3))))
        if (k + 1) % 50 == 0:  # on disk before the size check (the file sink writes on its own thread)
            recording.flush(timeout_sec=10)
        rotation.after_log()
    close_recording(recording)
    assert len(rotation.parts) >= 3, rotation.parts
    assert rotation.parts[:3] == [path, str(tmp_path / "viz.1.rrd"), str(tmp_path / "viz.2.rrd")]
    rows = [entity_rows(part)["/world/points"] for part in rotation.parts]  # each part verifies on its own
    # every step is in exactly one part (a cut just before the end may leave the last part without points)
    assert sum(rows) == STEPS and sum(r > 0 for r in rows) >= 3, rows


def test_the_logging_thread_calls_the_hook_and_survives_its_errors(tmp_path):
    calls = []

    def hook() -> None:
        calls.append(1)
        raise OSError("disk full")

    recording = rr.RecordingStream("sm2ith-test")
    recording.save(str(tmp_path / "x.rrd"))
    viz = VizLogger(recording, after_log=hook)
    viz.start()
    for k in range(3):
        viz.submit(MissionEvent(stamp_ns=k, mission_id="m", event="started", active_level_names=["reach"]))
    viz.stop()
    assert len(calls) == 3 and viz.logged["MissionEvent"] == 3


def test_a_part_name_is_never_reused(tmp_path):
    first = tmp_path / "viz.rrd"
    assert unused_path(str(first)) == str(first)
    first.write_bytes(b"x")
    (tmp_path / "viz.1.rrd").write_bytes(b"x")
    assert unused_path(str(first)) == str(tmp_path / "viz.2.rrd")
    with pytest.raises(ValueError, match="max_mb"):
        FileRotation(rr.RecordingStream("sm2ith-test"), str(first), max_mb=0)
