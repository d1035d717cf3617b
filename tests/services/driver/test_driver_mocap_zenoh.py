"""``--base-pose-source mocap`` end to end: a real router, the real driver process (sim backend, lockstep on
this test's world clock) and this test publishing MocapBasePose at an offset from the sim's start pose. The
state follows the mocap poses, bad poses are rejected without a crash, and a stopped stream is reported."""

from __future__ import annotations

import json
import queue
import time
from collections.abc import Callable

import numpy as np
import pytest

from schemas import MocapBasePose, RobotState, ServiceHeartbeat, decode, encode, key_for
from services.runtime.pubsub import encoding_for
from tests.services.driver.test_driver_zenoh import Peer, driver_process

START = (1.0, -0.5, 0.3)
STEP_NS = 100_000_000
WAIT_S = 60.0  # the machine may be loaded: every wait is on an event, bounded by this


@pytest.fixture
def router_port(router_process):
    _, endpoint = router_process()
    return int(endpoint.rsplit(":", 1)[1])


def at(pose) -> Callable[[RobotState], bool]:
    """A state whose base pose (``base_pose`` and ``q[:3]``) is ``pose`` within 1e-6."""
    return lambda s: np.allclose(s.base_pose, pose, rtol=0, atol=1e-6) and s.q[:3] == s.base_pose


class World:
    """The test's world clock: ticks a time (again, the robot being still) until the driver's state there fits."""

    def __init__(self, peer: Peer, proc) -> None:
        self.peer, self.proc = peer, proc
        self.step = 0

    def states_until(self, t_ns: int, done: Callable[[RobotState], bool], what: str) -> list[RobotState]:
        """Every state at ``t_ns`` received until one is ``done``; fails after WAIT_S."""
        self.step += 1
        deadline, seen = time.monotonic() + WAIT_S, []
        while not seen or not done(seen[-1]):
            assert self.proc.poll() is None, "the driver died"
            assert time.monotonic() < deadline, f"no state at t = {t_ns / 1e9} s with {what}; last {seen[-1:]}"
            self.peer.clock(t_ns, self.step)
            try:
                seen.append(self.peer.state_at(t_ns, timeout_s=1.0))
            except queue.Empty:
                pass
        return seen


def heartbeat_where(beats: queue.Queue, done: Callable[[ServiceHeartbeat], bool], what: str) -> ServiceHeartbeat:
    deadline = time.monotonic() + WAIT_S
    while time.monotonic() < deadline:
        try:
            beat = beats.get(timeout=1.0)
        except queue.Empty:
            continue
        if done(beat):
            return beat
    raise AssertionError(f"no driver heartbeat with {what} in {WAIT_S} s")


def test_sim_driver_follows_mocap_rejects_bad_poses_and_marks_a_stopped_stream_stale(router_port):
    args = ("--backend", "sim", "--base-pose-source", "mocap", "--start", ",".join(map(str, START)))
    with driver_process(router_port, *args) as (proc, peer):
        key = key_for(MocapBasePose, peer.rid)
        mocap = peer.session.declare_publisher(key, encoding=encoding_for(MocapBasePose))

        def put(t_ns: int, pose, frame: str = "world") -> None:
            mocap.put(encode(MocapBasePose(stamp_ns=t_ns, frame=frame, body="robot", pose=list(pose), height=0.3)))

        beats: queue.Queue[ServiceHeartbeat] = queue.Queue()
        on_beat = lambda s: beats.put(decode(ServiceHeartbeat, s.payload.to_bytes()))  # noqa: E731
        hb_sub = peer.session.declare_subscriber(key_for(ServiceHeartbeat, peer.rid, "driver"), on_beat)
        world = World(peer, proc)

        # mocap poses at an offset from the sim's start, creeping as a drifting odometry would see them; each
        # stamped at a tick: the state there is the previous pose (first: the odometry), then this one
        poses = [(START[0] + 0.25 + 0.01 * k, START[1] - 0.4 + 0.005 * k, START[2] + 0.2 - 0.01 * k) for k in range(8)]
        previous = START
        for k, pose in enumerate(poses):
            world.states_until(k * STEP_NS, at(previous), f"mocap pose {k - 1} carried on" if k else "the start pose")
            put(k * STEP_NS, pose)
            seen = world.states_until(k * STEP_NS, at(pose), f"mocap pose {k}")
            assert all(at(previous)(s) or at(pose)(s) for s in seen), [s.base_pose for s in seen]
            previous = pose
        t_last = (len(poses) - 1) * STEP_NS
        heartbeat_where(beats, lambda b: b.state == "running" and "base pose from mocap fresh" in b.detail,
                        "state running, base pose fresh")  # fmt: skip

        # bad poses: NaN (the schema rejects it on arrival), stale, older than the newest, another frame
        nan = {"stamp_ns": t_last, "frame": "world", "body": "robot", "pose": [float("nan"), 0.0, 0.0], "height": 0.3}
        mocap.put(json.dumps(nan).encode())
        put(t_last - 6 * STEP_NS, (9.0, 9.0, 0.0))
        put(t_last - STEP_NS // 2, (9.0, 9.0, 0.0))
        put(t_last, (9.0, 9.0, 0.0), frame="mocap")
        wanted = {key} | {f"{key} ({reason})" for reason in ("stale", "out_of_order", "wrong_frame")}
        heartbeat_where(beats, lambda b: wanted <= set(b.rx_rejected), f"rejections {sorted(wanted)}")
        world.states_until(t_last, at(poses[-1]), "the last good pose (the driver keeps publishing)")

        # the stream stops: the last anchored pose goes on (carried by odometry; the robot is still), marked stale
        for k in range(1, 8):
            world.states_until(t_last + k * STEP_NS, at(poses[-1]), "the last mocap pose")
        stale = "base pose from mocap STALE (newest mocap pose 0.70 s old (limit 0.5 s)), carried by odometry"
        heartbeat_where(beats, lambda b: b.state == "degraded" and stale in b.detail, f"state degraded, {stale!r}")

        # and fresh again with the next pose
        t_back = t_last + 8 * STEP_NS
        world.states_until(t_back, at(poses[-1]), "the last mocap pose")
        put(t_back, poses[0])
        world.states_until(t_back, at(poses[0]), "the new mocap pose")
        world.states_until(t_back + STEP_NS, at(poses[0]), "the new mocap pose, a tick later")
        heartbeat_where(beats, lambda b: b.state == "running", "state running again")
        hb_sub.undeclare()
