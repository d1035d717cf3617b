"""What the service needs of a source: a blocking ``run(stop, sink)`` that hands frames to a sink.

A source reports each frame it read (:meth:`Sink.frame`), each input it refused with the reason
(:meth:`Sink.reject`, keyed by where it came from), and its state (:meth:`Sink.status`). It returns
when ``stop`` is set, or raises :class:`SourceError` when it cannot go on (a missing package, a
server speaking an unsupported protocol version).
"""

from __future__ import annotations

import threading
from typing import Protocol

from services.mocap.frames import BodyFrame


class SourceError(RuntimeError):
    """The source cannot run; the message says why and what to do."""


class Sink(Protocol):
    def frame(self, frame: BodyFrame) -> None: ...

    def reject(self, where: str, reason: str) -> None: ...

    def status(self, text: str) -> None: ...


class Source(Protocol):
    #: "natnet", "vicon" or "ros2".
    kind: str

    def describe(self) -> str: ...

    def run(self, stop: threading.Event, sink: Sink) -> None: ...
