"""A Zenoh session on the robot's router (through its published port) that timestamps what the robot side
carries: commands, states, tracks, mission events and liveliness, each with the monotonic time it arrived.

Waiting is on a condition variable (:meth:`Timeline.first` returns as soon as a matching message is
there), so the measured times are the arrival times, not a polling period.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from schemas import HumanTracks, MissionEvent, RobotCommand, RobotState
from services.runtime import Node, load_config

#: A braking command from the controller (services.controller.planner.Planner.hold) has this source.
HOLD_SOURCE = "hold"
#: |nu| below this (m/s, rad/s) on every joint: the robot stands still.
STOPPED_NU = 1e-3
KINDS = {"command": RobotCommand, "state": RobotState, "tracks": HumanTracks, "event": MissionEvent}


@dataclass(frozen=True)
class Seen:
    t: float  # time.monotonic() at arrival
    kind: str  # a key of KINDS, or "alive"
    msg: object  # the message; for "alive": (service, alive)


def is_hold(seen: Seen) -> bool:
    return seen.msg.source == HOLD_SOURCE  # type: ignore[attr-defined]


def is_stopped(seen: Seen) -> bool:
    return max(abs(v) for v in seen.msg.nu) < STOPPED_NU  # type: ignore[attr-defined]


def sim_s(seen: Seen) -> float:
    return seen.msg.stamp_ns * 1e-9  # type: ignore[attr-defined]


class Timeline:
    """Everything seen, in arrival order; thread-safe."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._seen: list[Seen] = []

    def record(self, kind: str, msg: object) -> None:
        with self._cond:
            self._seen.append(Seen(time.monotonic(), kind, msg))
            self._cond.notify_all()

    def items(self, kind: str, after: float = float("-inf"), before: float = float("inf")) -> list[Seen]:
        with self._cond:
            return [s for s in self._seen if s.kind == kind and after <= s.t < before]

    def first(self, kind: str, after: float, timeout_s: float,
              match: Callable[[Seen], bool] = lambda s: True) -> Seen | None:  # fmt: skip
        """The first ``kind`` that arrived at or after ``after`` and ``match``es, waiting up to ``timeout_s``."""
        found: list[Seen] = []

        def ready() -> bool:
            found[:] = [s for s in self._seen if s.kind == kind and s.t >= after and match(s)][:1]
            return bool(found)

        with self._cond:
            self._cond.wait_for(ready, timeout_s)
        return found[0] if found else None


class StackProbe:
    """``with StackProbe(port) as probe:`` a client of the router at ``tcp/127.0.0.1:port``."""

    def __init__(self, port: int) -> None:
        config = load_config("compose-probe", {"connect": (f"tcp/127.0.0.1:{port}",)}, env={})
        self.node = Node(config, handle_signals=False)
        self.timeline = Timeline()

    def __enter__(self) -> StackProbe:
        self.node.__enter__()
        for kind, model in KINDS.items():  # sim-time stamps: no age check against this process's clock
            self.node.subscribe(model, lambda msg, k=kind: self.timeline.record(k, msg), max_age_s=None,
                                max_future_s=None)  # fmt: skip
        self.node.watch_alive(lambda service, alive: self.timeline.record("alive", (service, alive)))
        return self

    def __exit__(self, *exc: object) -> None:
        self.node.__exit__(*exc)

    def alive_change(self, service: str, alive: bool, after: float, timeout_s: float) -> Seen | None:
        return self.timeline.first("alive", after, timeout_s, lambda s: s.msg == (service, alive))
