"""A service's last messages go out before it exits: closing the node flushes what was put.

A child process opens a node, waits until the subscriber below is matched, puts N messages in one
burst on a reliable (congestion-blocking) publisher and leaves its ``with`` block at once - what a
service does when its work is done. Zenoh drains the transmission queues when the session closes,
so every one of the N must reach the subscriber, in order, whether the publisher is express (one
batch per message) or batching (the tail still sitting in an unsent batch at close). Waiting is on
events: the child's exit, then the N-th arrival (the timeout only bounds a failure).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from schemas import WorldClock
from services.runtime import Node, load_config

REPO = Path(__file__).resolve().parents[3]
N = 300

CHILD = """
import sys
from schemas import WorldClock
from services.runtime import Node, load_config

endpoint, n, express = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1"
with Node(load_config("flusher", {"connect": (endpoint,)}, env={}, robot_id="flush")) as node:
    pub = node.publisher(WorldClock, express=express, reliable=True)
    if not pub.wait_for_subscribers(60):
        sys.exit(3)
    for step in range(n):
        pub.put(WorldClock(stamp_ns=step, sim_time_ns=step, lockstep=False, step=step))
print("published", n, flush=True)
"""


@pytest.mark.parametrize("express", [True, False], ids=["express", "batched"])
def test_a_service_that_publishes_then_exits_delivers_every_message(endpoint, express):
    node = Node(load_config("flush_test", {"connect": (endpoint,)}, env={}, robot_id="flush"), handle_signals=False)
    steps: list[int] = []
    all_in = threading.Event()

    def on_clock(msg: WorldClock) -> None:
        steps.append(msg.step)
        if len(steps) >= N:
            all_in.set()

    try:
        node.subscribe(WorldClock, on_clock, max_age_s=None, max_future_s=None)
        child = subprocess.run(
            [sys.executable, "-c", CHILD, endpoint, str(N), "1" if express else "0"], cwd=REPO, capture_output=True,
            text=True, timeout=120, env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )  # fmt: skip
        assert child.returncode == 0, child.stdout + child.stderr
        assert "published" in child.stdout
        # the child is gone: whatever it flushed is on its way; wait for the last one to arrive
        assert all_in.wait(60), f"{len(steps)} of {N} received; missing from {sorted(set(range(N)) - set(steps))[:5]}"
        assert steps == list(range(N))
    finally:
        node.close()
