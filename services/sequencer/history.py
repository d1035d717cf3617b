"""The mission's event history, for late joiners: a Zenoh queryable the sequencer answers.

Mission events are published once. A service that subscribes after the sequencer sent ``started``
(the evaluator on a loaded machine, a restarted recorder) would never see it, and a mission time
needs both ends. So the sequencer keeps every event it published and answers a query on
``sm2ith/<robot_id>/mission/events/history`` with all of them, in order (one reply each, the same
JSON as on the wire). :func:`fetch_history` asks; it returns nothing when no sequencer answers.
"""

from __future__ import annotations

import logging
import threading

import zenoh

from schemas import MissionEvent
from schemas.codec import DecodeError, decode, encode
from services.runtime.pubsub import encoding_for

HISTORY_SUFFIX = "history"
log = logging.getLogger("sm2ith.sequencer.history")


class EventHistory:
    """The events published so far, served on ``key`` (call :meth:`close` to undeclare)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.key = key
        self._events: list[bytes] = []
        self._lock = threading.Lock()
        self._queryable = session.declare_queryable(key, self._on_query)

    def add(self, event: MissionEvent) -> None:
        with self._lock:
            self._events.append(encode(event))

    def __len__(self) -> int:
        with self._lock:
            return len(self._events)

    def _on_query(self, query: zenoh.Query) -> None:
        with self._lock:
            events = list(self._events)
        try:
            for payload in events:
                query.reply(self.key, payload, encoding=encoding_for(MissionEvent))
        except zenoh.ZError as exc:  # the querier went away: nothing to do
            log.debug("history reply failed: %s", exc)

    def close(self) -> None:
        try:
            self._queryable.undeclare()
        except zenoh.ZError:
            pass


def fetch_history(session: zenoh.Session, key: str, timeout_s: float = 2.0) -> list[MissionEvent]:
    """The events the sequencer answering on ``key`` has published (empty: none answered in time).
    Replies that do not decode as :class:`MissionEvent` are skipped (and logged)."""
    events = []
    for reply in session.get(key, timeout=timeout_s):
        sample = reply.ok
        if sample is None:
            continue
        try:
            events.append(decode(MissionEvent, sample.payload.to_bytes()))
        except DecodeError as exc:
            log.warning("ignoring a history reply on %s: %s", key, exc)
    return events
