"""Logging converted messages into a Rerun recording from one thread.

Rerun's current time is per thread, and Zenoh calls subscribers on its own threads, so messages
go through a bounded queue to one logging thread. A full queue drops the message; drops are
counted and reported (the viz is a view, it must never slow the robot down).

The high-rate streams (:data:`THINNED`: 50 Hz tracks and detections, predictions answering each of them,
100 Hz states on hardware) are thinned to at most ``max_rate_hz`` per stream by their stamps before they are
queued: drawing them at full rate cost the viz most of its CPU (a 30 s run: 14 of 56 s in the tracks alone),
for frames no one can tell apart. Thinned messages are counted, not lost: the recorder keeps every one.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable

import rerun as rr

from schemas import (
    HumanDetections, HumanPredictions, HumanTracks, Message, RobotState, SafetyStatus, ServiceHeartbeat, WorldGroundTruth,
)
from services.runtime.pubsub import RateLimitedLog
from services.viz.scene import TIMELINE, SceneConverter, TimeMapper

log = logging.getLogger("sm2ith.viz")

DEFAULT_QUEUE = 2000
#: Streams drawn at most ``max_rate_hz`` (by stamp); the others (plans, hierarchies, events, ...) all.
THINNED = (HumanTracks, HumanDetections, HumanPredictions, RobotState, WorldGroundTruth, SafetyStatus)
#: Default of ``max_rate_hz``: the control rate, one frame per plan.
DEFAULT_MAX_RATE_HZ = 10.0
#: A drop or draw error within this many seconds keeps the viz ``degraded``.
DEGRADED_FOR_S = 5.0
_STOP = object()


class VizLogger:
    """``submit(msg)`` from any thread; ``log_message(msg)`` on the calling thread (offline use)."""

    def __init__(self, recording: rr.RecordingStream, converter: SceneConverter | None = None,
                 queue_size: int = DEFAULT_QUEUE, after_log: Callable[[], None] | None = None,
                 wall_clock: bool | None = None, max_rate_hz: float | None = None) -> None:  # fmt: skip
        self.recording = recording
        self._min_gap_ns = int(1e9 / max_rate_hz) if max_rate_hz else 0  # None or 0: draw every message
        self._last_drawn: dict[type, int] = {}
        self.thinned = 0
        self.after_log = after_log  # e.g. a file rotation's check, on the logging thread
        self.converter = converter or SceneConverter()
        self.times = TimeMapper(wall_clock)  # None: the kind of the first stamp
        self.logged: Counter[str] = Counter()
        self.dropped = 0
        self.errors = 0
        self._last_problem = float("-inf")
        self._queue: queue.Queue = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._error_log = RateLimitedLog(log, 1.0)

    def log_message(self, msg: Message) -> int:
        """Convert and log one message at its stamp; the number of entities logged (errors: counted, 0)."""
        try:
            items = self.converter.convert(msg)
            foreign = self.times.foreign
            self.recording.set_time(TIMELINE, **self.times.kwargs(msg.stamp_ns))
            if self.times.foreign > foreign and not isinstance(msg, ServiceHeartbeat):  # the router's are expected
                self._error_log.log(logging.WARNING, "clock",
                                    f"a {type(msg).__name__} is stamped on another clock than the viz's timeline "
                                    f"({'wall' if self.times.wall_clock else 'simulated'} time): drawn at the "
                                    "latest time; run the viz on the robot's clock (--clock sim|real)")  # fmt: skip
            for item in items:
                self.recording.log(item.path, item.archetype, static=item.static)
        except Exception as exc:  # a message the converter cannot draw must not stop the viz
            with self._lock:
                self.errors += 1
                self._last_problem = time.monotonic()
            self._error_log.log(logging.WARNING, type(msg).__name__,
                                f"could not draw a {type(msg).__name__}: {exc!r}")  # fmt: skip
            return 0
        with self._lock:
            self.logged[type(msg).__name__] += 1
        return len(items)

    def thin(self, msg: Message) -> bool:
        """Whether ``msg`` falls within ``1 / max_rate_hz`` after the last one drawn of its stream."""
        kind = type(msg)
        if not self._min_gap_ns or kind not in THINNED:
            return False
        with self._lock:
            last = self._last_drawn.get(kind)
            if last is not None and 0 <= msg.stamp_ns - last < self._min_gap_ns:  # a clock that went back: drawn
                self.thinned += 1
                return True
            self._last_drawn[kind] = msg.stamp_ns
        return False

    def submit(self, msg: Message) -> bool:
        """Queue ``msg`` for drawing; False if it was not (thinned, or the queue is full)."""
        if self.thin(msg):
            return False
        try:
            self._queue.put_nowait(msg)
            return True
        except queue.Full:
            with self._lock:
                self.dropped += 1
                dropped = self.dropped
                self._last_problem = time.monotonic()
            self._error_log.log(logging.WARNING, "drop", f"viz queue full: dropped a message ({dropped} in total)")
            return False

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="viz-logger", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            msg = self._queue.get()
            if msg is _STOP:
                return
            self.log_message(msg)
            if self.after_log is not None:
                try:
                    self.after_log()
                except Exception as exc:  # noqa: BLE001 - e.g. a full disk: drawing goes on, the problem is logged
                    self._error_log.log(logging.ERROR, "after_log", f"after logging: {exc!r}")

    def stop(self, timeout_s: float = 10.0) -> None:
        """Log what is queued, then stop the thread."""
        if self._thread is None:
            return
        try:
            self._queue.put(_STOP, timeout=timeout_s)
        except queue.Full:
            log.error("viz logging thread is stuck; stopping without draining")
        self._thread.join(timeout_s)
        self._thread = None

    def status(self) -> tuple[str, str]:
        with self._lock:
            total = sum(self.logged.values())
            detail = (f"logged {total} messages, queued {self._queue.qsize()}, dropped {self.dropped} (queue full), "
                      f"thinned {self.thinned}, draw errors {self.errors}")
            degraded = time.monotonic() - self._last_problem < DEGRADED_FOR_S
        return ("degraded" if degraded else "running"), detail
