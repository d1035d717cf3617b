"""``Node``: the one object a service process builds on.

A node owns the Zenoh session, declares the service's liveliness token
(``sm2ith/<rid>/alive/<service>``), publishes a ``ServiceHeartbeat`` every ``heartbeat_s`` on
``sm2ith/<rid>/status/<service>`` with its receive counters, hands out typed publishers and
validating subscribers, tracks which services are alive, owns the clock, and shuts everything down
cleanly on SIGINT/SIGTERM or when leaving its ``with`` block::

    with Node(load_config("tracker")) as node:
        pub = node.publisher(HumanTracks)
        node.subscribe(HumanDetections, on_detections)
        node.run_forever()
"""

from __future__ import annotations

import atexit
import logging
import os
import signal
import threading
import time
import weakref
from collections.abc import Callable, Iterable
from typing import TypeVar

import zenoh

from schemas import Message, ServiceHeartbeat, WorldClock
from schemas.base import MAX_TEXT
from schemas.keys import alive_key, alive_prefix, key_for
from services.runtime.clock import NS_PER_S, Clock, SimClock, make_clock
from services.runtime.config import ServiceConfig, open_session
from services.runtime.pubsub import Latest, RateLimitedLog, RxStats, StampCheck, TypedPublisher, TypedSubscriber

M = TypeVar("M", bound=Message)

STATES = ("starting", "running", "degraded", "stopping")
#: Marker: take the stamp limits from the node's config.
FROM_CONFIG = object()

AliveCallback = Callable[[str, bool], object]


class Node:
    """A service's connection to the SM2ITH network (see the module docstring).

    ``session``: use an already open session (the node will not close it); ``clock``: override the
    clock chosen by ``config.clock``; ``handle_signals``: install SIGINT/SIGTERM handlers that call
    :meth:`stop` (only possible from the main thread; ignored elsewhere).
    """

    def __init__(
        self,
        config: ServiceConfig,
        *,
        session: zenoh.Session | None = None,
        clock: Clock | None = None,
        handle_signals: bool = True,
    ) -> None:
        self.config = config
        self.service = config.service
        self.robot_id = config.robot_id
        self.log = logging.getLogger(f"sm2ith.{self.service}")
        self.stop_event = threading.Event()
        self.stats = RxStats()
        self.clock: Clock = clock if clock is not None else make_clock(config.clock)
        self._follow_world_clock = clock is None and isinstance(self.clock, SimClock)
        self._reject_log = RateLimitedLog(self.log, config.reject_log_s)
        self._state = "starting"
        self._detail = ""
        self._started_mono = time.monotonic()
        self._lock = threading.Lock()
        self._closed = False
        self._threads: list[threading.Thread] = []
        self._subscribers: list[TypedSubscriber] = []
        self._publishers: list[TypedPublisher] = []
        self._alive: set[str] = set()
        self._alive_watchers: list[AliveCallback] = []
        self._previous_signals: dict[int, object] = {}

        self._owns_session = session is None
        self.session = session if session is not None else open_session(config)
        _close_at_exit(self)
        try:
            self._declare_basics()
        except BaseException:
            self.close()
            raise
        if handle_signals:
            self._install_signal_handlers()

    # ----------------------------------------------------------------- set-up
    def _declare_basics(self) -> None:
        liveliness = self.session.liveliness()
        self._alive_prefix = alive_prefix(self.robot_id)
        self._alive_sub = liveliness.declare_subscriber(f"{self._alive_prefix}/**", self._on_alive, history=True)
        self._token = liveliness.declare_token(alive_key(self.robot_id, self.service))
        self._heartbeat_pub = self.publisher(ServiceHeartbeat, self.service)
        if self._follow_world_clock:
            self.subscribe(WorldClock, self.clock.on_world_clock, max_age_s=None, max_future_s=None)
        self._spawn(self._heartbeat_loop, "heartbeat")
        self.log.debug("node %s up on robot %s (session %s)", self.service, self.robot_id, self.session.zid())

    def _install_signal_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous_signals[sig] = signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, _frame: object) -> None:
        if self.stop_event.is_set():  # second signal: give up on a clean stop
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            return
        self.log.info("%s received, stopping", signal.Signals(signum).name)
        self.stop()

    def _spawn(self, target: Callable[[], None], name: str) -> threading.Thread:
        thread = threading.Thread(target=target, name=f"{self.service}-{name}", daemon=True)
        self._threads.append(thread)
        thread.start()
        return thread

    # ------------------------------------------------------------ pub / sub
    def key(self, model_cls: type[Message], *suffix: str, robot_id: str | None = None) -> str:
        """The key ``model_cls`` is published on for this node's robot (``schemas.keys.key_for``)."""
        return key_for(model_cls, robot_id or self.robot_id, *suffix)

    def publisher(
        self, model_cls: type[M], *suffix: str, key_expr: str | None = None, express: bool = True,
        auto_seq: bool = True, reliable: bool = False,
    ) -> TypedPublisher[M]:  # fmt: skip
        """A publisher of ``model_cls`` on ``key_for(model_cls, robot_id, *suffix)`` (or ``key_expr``).

        ``reliable``: block rather than drop under congestion (lockstep chains; see TypedPublisher)."""
        publisher = TypedPublisher(
            self.session, model_cls, key_expr or self.key(model_cls, *suffix), express=express, auto_seq=auto_seq,
            reliable=reliable,
        )
        self._publishers.append(publisher)
        return publisher

    def subscribe(
        self,
        model_cls: type[M],
        callback: Callable[..., object],
        *suffix: str,
        key_expr: str | None = None,
        with_key: bool = False,
        max_age_s: float | None | object = FROM_CONFIG,
        max_future_s: float | None | object = FROM_CONFIG,
    ) -> TypedSubscriber[M]:
        """Call ``callback(msg)`` (``callback(msg, key)`` if ``with_key``) for each valid ``model_cls``.

        The key is ``key_for(model_cls, robot_id, *suffix)`` unless ``key_expr`` is given (wildcards
        allowed there, e.g. ``node.key(ServiceHeartbeat) + "/*"``). Stamp limits default to the
        config's ``max_age_s``/``max_future_s``; pass ``None`` to disable for this subscription.
        """
        age = self.config.max_age_s if max_age_s is FROM_CONFIG else max_age_s
        future = self.config.max_future_s if max_future_s is FROM_CONFIG else max_future_s
        subscriber = TypedSubscriber(
            self.session,
            model_cls,
            key_expr or self.key(model_cls, *suffix),
            callback,
            stats=self.stats,
            stamp_check=StampCheck(self.clock, age, future),  # type: ignore[arg-type]
            reject_log=self._reject_log,
            with_key=with_key,
        )
        self._subscribers.append(subscriber)
        return subscriber

    def latest(self, model_cls: type[M], *suffix: str, key_expr: str | None = None, **options: object) -> Latest[M]:
        """Subscribe and keep only the newest valid message: ``node.latest(RobotState).get()``.

        ``options`` are those of :meth:`subscribe` (``max_age_s``, ``max_future_s``).
        """
        holder: Latest[M] = Latest(self.clock)
        self.subscribe(model_cls, holder, *suffix, key_expr=key_expr, **options)  # type: ignore[arg-type]
        return holder

    # ------------------------------------------------------------ liveliness
    def _on_alive(self, sample: zenoh.Sample) -> None:
        service = str(sample.key_expr)[len(self._alive_prefix) + 1 :]
        alive = sample.kind == zenoh.SampleKind.PUT
        with self._lock:
            changed = (service in self._alive) != alive
            (self._alive.add if alive else self._alive.discard)(service)
            watchers = list(self._alive_watchers)
        if changed:
            self.log.debug("service %s %s", service, "alive" if alive else "gone")
            for watcher in watchers:
                self._call_watcher(watcher, service, alive)

    def _call_watcher(self, watcher: AliveCallback, service: str, alive: bool) -> None:
        try:
            watcher(service, alive)
        except Exception:
            self.log.exception("liveliness watcher %r failed", watcher)

    def watch_alive(self, callback: AliveCallback) -> Callable[[], None]:
        """Call ``callback(service, alive)`` on every change (first for each service alive now).

        Returns a function that removes the watcher.
        """
        with self._lock:
            self._alive_watchers.append(callback)
            current = sorted(self._alive)
        for service in current:
            self._call_watcher(callback, service, True)

        def cancel() -> None:
            with self._lock:
                if callback in self._alive_watchers:
                    self._alive_watchers.remove(callback)

        return cancel

    def alive_services(self) -> set[str]:
        """Services of this robot whose liveliness token is currently seen (this one included)."""
        with self._lock:
            return set(self._alive)

    def wait_for_services(self, services: Iterable[str], timeout_s: float) -> bool:
        """Wait (real time) until every service in ``services`` is alive; False on timeout or stop."""
        wanted = set(services)
        deadline = time.monotonic() + timeout_s
        while not wanted <= self.alive_services():
            if time.monotonic() >= deadline or self.stop_event.wait(0.02):
                return False
        return True

    def wait_for_subscribers(self, model_cls: type[Message], timeout_s: float) -> bool:
        """Wait (real time) until each of this node's publishers of ``model_cls`` knows a subscriber (Zenoh
        matching status, so the router routes what is put next: TypedPublisher.wait_for_subscribers); False on
        timeout or when the node has no such publisher."""
        publishers = [p for p in self._publishers if p.model is model_cls]
        deadline = time.monotonic() + timeout_s
        return bool(publishers) and all(p.wait_for_subscribers(deadline - time.monotonic()) for p in publishers)

    # ------------------------------------------------------------- heartbeat
    @property
    def state(self) -> str:
        return self._state

    def set_state(self, state: str, detail: str | None = None) -> None:
        """Set the state reported in heartbeats (``running``, ``degraded``...) and optionally the detail."""
        if state not in STATES:
            raise ValueError(f"state {state!r} is not one of {STATES}")
        if state != self._state:
            self.log.info("state %s -> %s%s", self._state, state, f" ({detail})" if detail else "")
        self._state = state
        if detail is not None:
            self._detail = detail

    def uptime_s(self) -> float:
        return time.monotonic() - self._started_mono

    def heartbeat(self) -> ServiceHeartbeat:
        """The heartbeat this node would publish now."""
        ok, rejected, failed = self.stats.snapshot()
        detail = self._detail
        if failed:
            detail = f"{detail} | callback errors: {failed}".lstrip(" |")
        return ServiceHeartbeat(
            stamp_ns=self.clock.now_ns(),
            service=self.service,
            pid=os.getpid(),
            state=self._state,  # type: ignore[arg-type]
            uptime_s=self.uptime_s(),
            rx_ok=ok,
            rx_rejected=rejected,
            detail=detail[:MAX_TEXT],
        )

    def publish_heartbeat(self) -> None:
        try:
            self._heartbeat_pub.put(self.heartbeat())
        except Exception as exc:  # the session may be closing
            self.log.debug("heartbeat not sent: %r", exc)

    def _heartbeat_loop(self) -> None:
        while not self.stop_event.is_set():
            self.publish_heartbeat()
            self.stop_event.wait(self.config.heartbeat_s)

    # ------------------------------------------------------------ run / stop
    def periodic(self, period_s: float, fn: Callable[[], object], name: str = "periodic") -> threading.Thread:
        """Call ``fn()`` every ``period_s`` of the node's clock (sim time under ``--clock sim``) until stop.

        Missed deadlines are skipped, not queued; an exception is logged and the loop goes on.
        """
        if period_s <= 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        period_ns = int(period_s * NS_PER_S)

        def loop() -> None:
            next_ns = self.clock.now_ns()
            while not self.stop_event.is_set():
                if not self.clock.wait_until(next_ns, self.stop_event):
                    return
                try:
                    fn()
                except Exception:
                    self.log.exception("periodic %s failed", name)
                now = self.clock.now_ns()
                next_ns += period_ns
                if next_ns <= now:  # overran: skip the missed ticks
                    next_ns = now + period_ns - (now - next_ns) % period_ns

        return self._spawn(loop, name)

    @property
    def stopped(self) -> bool:
        return self.stop_event.is_set()

    def stop(self) -> None:
        """Ask the service to stop (what SIGINT/SIGTERM do); :meth:`run_forever` returns."""
        self.stop_event.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until stopped (True) or ``timeout_s`` real seconds passed (False)."""
        return self.stop_event.wait(timeout_s)

    def run_forever(self, timeout_s: float | None = None) -> None:
        """Mark the service running and block until stopped (or ``timeout_s`` passed)."""
        if self._state == "starting":
            self.set_state("running")
        self.wait(timeout_s)

    def close(self) -> None:
        """Stop, send a last ``stopping`` heartbeat, undeclare everything and close the session. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self.stop_event.set()
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)
        if hasattr(self, "_heartbeat_pub"):
            self._state = "stopping"
            self.publish_heartbeat()
        for subscriber in self._subscribers:
            subscriber.undeclare()
        for entity in (getattr(self, "_alive_sub", None), getattr(self, "_token", None)):
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception:
                    pass
        for publisher in self._publishers:
            publisher.undeclare()
        if self._owns_session:
            try:
                self.session.close()
            except Exception as exc:
                self.log.debug("session close: %r", exc)
        for sig, handler in self._previous_signals.items():
            try:
                signal.signal(sig, handler)  # type: ignore[arg-type]
            except (ValueError, TypeError):
                pass
        self._previous_signals.clear()

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def _close_at_exit(node: Node) -> None:
    """Close ``node`` at interpreter exit if nobody did.

    Needed because a Zenoh session with Python callbacks still declared keeps the interpreter from
    exiting. ``threading._register_atexit`` runs before the interpreter waits for threads (plain
    ``atexit`` runs too late for that); fall back to ``atexit`` where it does not exist.
    """
    ref = weakref.ref(node)

    def close() -> None:
        alive = ref()
        if alive is not None:
            alive.close()

    register = getattr(threading, "_register_atexit", atexit.register)
    try:
        register(close)
    except RuntimeError:  # interpreter already shutting down
        pass
