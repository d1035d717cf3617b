"""Helpers for the recorder, replay and viz tests: service subprocesses, publishing, heartbeats.

Not a test module. The replay and viz tests import it by putting this directory on ``sys.path``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import pytest

from schemas import Message, ServiceHeartbeat
from services.runtime import Node

REPO = Path(__file__).resolve().parents[3]
PROBE_KEY = "sm2ith/r1/test/probe"


def start_service(module: str, *args: str) -> subprocess.Popen:
    """``python -m services.<module> ARGS`` with its output captured."""
    return subprocess.Popen(
        [sys.executable, "-m", f"services.{module}", *args],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip


@pytest.fixture
def services() -> Iterator[Callable[..., subprocess.Popen]]:
    """``services(module, *args)`` starts a service; any still running at teardown (a failed test) is killed.

    Import it into a test module to use it as a fixture.
    """
    procs: list[subprocess.Popen] = []

    def start(module: str, *args: str) -> subprocess.Popen:
        proc = start_service(module, *args)
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        if proc.stdout:
            proc.stdout.close()


def stop_service(proc: subprocess.Popen, sig: int = signal.SIGTERM, timeout_s: float = 20) -> tuple[int, str]:
    """Send ``sig``, wait for the exit; (exit code, output)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError(f"service did not stop within {timeout_s} s:\n{out}")
    return proc.returncode, out


class HeartbeatWatch:
    """The latest heartbeat of one service, seen by ``node``."""

    def __init__(self, node: Node, service: str) -> None:
        self.latest: ServiceHeartbeat | None = None
        self._cond = threading.Condition()
        node.subscribe(ServiceHeartbeat, self._on, service)

    def _on(self, hb: ServiceHeartbeat) -> None:
        with self._cond:
            self.latest = hb
            self._cond.notify_all()

    def wait(self, predicate: Callable[[ServiceHeartbeat], bool], timeout_s: float, proc=None) -> ServiceHeartbeat:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.latest is None or not predicate(self.latest):
                left = deadline - time.monotonic()
                if left <= 0 or (proc is not None and proc.poll() is not None):
                    raise AssertionError(f"heartbeat condition not met; last heartbeat: {self.latest}")
                self._cond.wait(min(left, 0.1))
            return self.latest


class Publisher:
    """Publishes (key, message) pairs from one node, one declared publisher per key.

    Reliable publishers (block, never drop under congestion): the tests count every message at the far
    end, and a loaded machine did drop one best-effort prediction of twelve."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self._pubs: dict[str, object] = {}

    def put(self, key: str, msg: Message) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.node.publisher(type(msg), key_expr=key, auto_seq=False, reliable=True)
        pub.put(msg)

    def put_all(self, items: Iterable[tuple[str, Message]], pause_s: float = 0.002) -> dict[str, int]:
        counts: dict[str, int] = {}
        for key, msg in items:
            self.put(key, msg)
            counts[key] = counts.get(key, 0) + 1
            time.sleep(pause_s)
        return counts


def probe_until_seen(node: Node, watch: HeartbeatWatch, key: str = PROBE_KEY, timeout_s: float = 20, proc=None) -> int:
    """Publish a raw probe on ``key`` until the service's heartbeat counts it; returns probes sent.

    Makes sure the service's subscription is in place before the real messages go out. The probe
    is not a valid message: a validating subscriber counts it as rejected, which counts as seen.
    """
    deadline = time.monotonic() + timeout_s
    sent = 0
    while time.monotonic() < deadline:
        node.session.put(key, b'{"probe": true}')
        sent += 1
        try:
            watch.wait(lambda hb: hb.rx_ok.get(key, 0) + hb.rx_rejected.get(key, 0) > 0, 0.3, proc)
            return sent
        except AssertionError:
            if proc is not None and proc.poll() is not None:
                raise AssertionError(f"service exited early:\n{proc.stdout.read()}") from None
    raise AssertionError(f"the service never counted a probe on {key}")
