"""The viz draws its high-rate streams at most ``max_rate_hz`` each, by stamp, and everything else in full."""

from __future__ import annotations

import rerun as rr

from schemas import MissionEvent, SafetyStatus
from services.viz.logger import VizLogger

NS = 1_000_000_000


def status(stamp_ns: int) -> SafetyStatus:
    return SafetyStatus(stamp_ns=stamp_ns, state="ok")


def event(stamp_ns: int) -> MissionEvent:
    return MissionEvent(stamp_ns=stamp_ns, mission_id="m", event="started", active_level_names=["reach"])


def drawn(tmp_path, max_rate_hz, messages) -> VizLogger:
    recording = rr.RecordingStream("sm2ith-test")
    recording.save(str(tmp_path / "thin.rrd"))
    viz = VizLogger(recording, max_rate_hz=max_rate_hz)
    viz.start()
    queued = [viz.submit(m) for m in messages]
    viz.stop()
    assert sum(queued) == sum(viz.logged.values())
    return viz


def test_a_100_hz_stream_is_drawn_at_10_hz_and_events_in_full(tmp_path):
    second = [status(k * NS // 100) for k in range(100)] + [event(k) for k in range(30)]
    viz = drawn(tmp_path, 10.0, second)
    assert viz.logged["SafetyStatus"] == 10 and viz.thinned == 90  # one every 0.1 s of stamps
    assert viz.logged["MissionEvent"] == 30  # not a thinned stream
    assert "thinned 90" in viz.status()[1]


def test_a_stamp_that_goes_back_is_drawn_and_zero_draws_all(tmp_path):
    restarted = [status(5 * NS), status(5 * NS + 1), status(NS)]  # a restarted source's clock starts over
    assert drawn(tmp_path, 10.0, restarted).logged["SafetyStatus"] == 2
    assert drawn(tmp_path, 0.0, [status(k) for k in range(50)]).logged["SafetyStatus"] == 50
