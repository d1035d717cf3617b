"""The world service over real Zenoh: a router and world processes, a stand-in answering their ticks.

Lockstep: the world advances exactly one control period per answered tick, publishes the configured
number of mocap frames per period (the last stamped t_k), and the same seed gives the same frames.
Without answers it advances after the grace period and reports itself degraded. Real time: it runs
for the requested simulated duration at the configured rates and exits cleanly; its publications are
best effort there, so those tests check what arrived, never that all (or the last) of it did.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import pytest
import yaml

from schemas import HumanDetections, ServiceHeartbeat, WorldClock, WorldGroundTruth
from schemas.keys import ROOT
from services.runtime import Node
from services.world.robot_base import RobotBaseReader
from services.world.standin import LockstepStandIn
from tests.testkit import wait_for

REPO = Path(__file__).resolve().parents[3]
PERIOD_NS = 100_000_000
FRAMES_PER_PERIOD = 5
ANSWERED = 12  # ticks answered per world: steps 0 .. ANSWERED - 1

SCENE = {
    "robot": {"name": "stretch3", "start": [-3.0, 0.0, 0.0]},
    "world": {
        "mocap": {"rate_hz": 50, "noise_std": 0.01, "dropout": 0.2},
        "walkers": {
            "a": {"kind": "reactive", "start": [0.0, -2.0], "waypoints": [[0.0, 2.0]], "speed": 1.0},
            "b": {"kind": "reactive", "start": [1.0, 2.0], "waypoints": [[-1.0, -2.0]], "speed": 0.8},
        },
    },
}


@pytest.fixture
def scene(tmp_path) -> Path:
    path = tmp_path / "lockstep_test.yaml"
    path.write_text(yaml.safe_dump(SCENE))
    return path


class Recorder:
    """Collects, per robot id, the distinct clock ticks, detection frames and heartbeats seen."""

    def __init__(self, node: Node) -> None:
        self.lock = threading.Lock()
        self.ticks: dict[str, list[tuple[int, int]]] = defaultdict(list)
        self.resends: dict[str, int] = defaultdict(int)
        self.frames: dict[str, dict[int, list]] = defaultdict(dict)
        self.truth: dict[str, list[WorldGroundTruth]] = defaultdict(list)
        self.states: dict[str, set[str]] = defaultdict(set)
        for model, callback in ((WorldClock, self.on_clock), (HumanDetections, self.on_frame),
                                (WorldGroundTruth, self.on_truth)):  # fmt: skip
            node.subscribe(model, callback, key_expr=f"{ROOT}/*/{model.topic}", with_key=True)
        node.subscribe(ServiceHeartbeat, self.on_heartbeat, key_expr=f"{ROOT}/*/status/world", with_key=True)

    @staticmethod
    def rid(key: str) -> str:
        return key.split("/")[1]

    def on_clock(self, msg: WorldClock, key: str) -> None:
        with self.lock:
            ticks = self.ticks[self.rid(key)]
            if ticks and ticks[-1] == (msg.step, msg.sim_time_ns):
                self.resends[self.rid(key)] += 1
            else:
                ticks.append((msg.step, msg.sim_time_ns))

    def on_frame(self, msg: HumanDetections, key: str) -> None:
        with self.lock:  # a re-published frame has the stamp of one already seen
            self.frames[self.rid(key)].setdefault(msg.stamp_ns, [d.position for d in msg.detections])

    def on_truth(self, msg: WorldGroundTruth, key: str) -> None:
        with self.lock:
            self.truth[self.rid(key)].append(msg)

    def on_heartbeat(self, msg: ServiceHeartbeat, key: str) -> None:
        with self.lock:
            self.states[self.rid(key)].add(msg.state)


@pytest.fixture
def spawn(tmp_path):
    """``spawn(module, *args) -> Popen``, output to a log file; everything is stopped at the end."""
    procs: list[tuple[subprocess.Popen, Path]] = []

    def start(module: str, *args: str) -> subprocess.Popen:
        log = tmp_path / f"{module}-{len(procs)}.log"
        proc = subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO, stdout=log.open("w"),
                                stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"))  # fmt: skip
        proc.log = log  # type: ignore[attr-defined]
        procs.append((proc, log))
        return proc

    yield start
    for proc, _ in procs:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def stop(proc: subprocess.Popen) -> int:
    proc.terminate()
    return proc.wait(10)


def test_lockstep_world_steps_once_per_answered_tick_and_is_seeded(router_process, client_config, spawn, scene):
    _, endpoint = router_process()
    node = Node(client_config("lockstep_test", endpoint), handle_signals=False)
    try:
        recorder = Recorder(node)
        reader = RobotBaseReader("stretch3")
        standin = LockstepStandIn(node, "stretch3", reader.start_q([-3.0, 0.0, 0.0]), robot_ids=["wa", "wb", "wc"],
                                  answer=lambda _rid, step: step < ANSWERED)  # fmt: skip
        time.sleep(0.3)  # let the subscriptions reach the router
        seeds = {"wa": 7, "wb": 7, "wc": 8}
        worlds = {
            rid: spawn("services.world", "--scene", str(scene), "--lockstep", "--seed", str(seed), "--robot-id", rid,
                       "--connect", endpoint, "--grace-s", "60", "--start-timeout-s", "60", "--resend-s", "0.2")
            for rid, seed in seeds.items()
        }  # fmt: skip
        # Each world is blocked at step ANSWERED once it re-publishes that tick (nobody answers it).
        assert wait_for(lambda: all(recorder.resends[r] >= 1 and recorder.ticks[r][-1][0] == ANSWERED
                                    for r in seeds), 40), (dict(recorder.ticks), dict(recorder.resends))  # fmt: skip
        with recorder.lock:
            ticks = {r: list(recorder.ticks[r]) for r in seeds}
            frames = {r: dict(recorder.frames[r]) for r in seeds}
            truth = {r: list(recorder.truth[r]) for r in seeds}
        for rid in seeds:
            # exactly one step per answered tick, and sim time advances one control period per step
            assert ticks[rid] == [(k, k * PERIOD_NS) for k in range(ANSWERED + 1)], rid
            assert standin.answered[rid] == list(range(ANSWERED))
            stamps = sorted(frames[rid])
            assert stamps[0] == 0 and stamps[-1] == ANSWERED * PERIOD_NS  # nothing beyond the pending tick
            for k in range(1, ANSWERED + 1):
                period = [s for s in stamps if (k - 1) * PERIOD_NS < s <= k * PERIOD_NS]
                assert len(period) == FRAMES_PER_PERIOD and period[-1] == k * PERIOD_NS, (rid, k, period)
            assert len(stamps) == 1 + FRAMES_PER_PERIOD * ANSWERED
            # ground truth of each answered step, at t_k, with the robot q the stand-in reported
            assert [t.sim_time_ns for t in truth[rid]] == [k * PERIOD_NS for k in range(ANSWERED)]
            assert truth[rid][-1].robot_q == pytest.approx(reader.start_q([-3.0, 0.0, 0.0]))
        assert frames["wa"] == frames["wb"], "same seed, same detections"
        assert frames["wa"] != frames["wc"], "another seed, other detections"
        assert all(stop(proc) == 0 for proc in worlds.values()), "clean exit on SIGTERM"
    finally:
        node.close()


def test_unanswered_lockstep_world_advances_after_the_grace_period_degraded(router_process, client_config, spawn,
                                                                           scene):
    _, endpoint = router_process()
    node = Node(client_config("lockstep_test", endpoint), handle_signals=False)
    try:
        recorder = Recorder(node)
        time.sleep(0.3)
        world = spawn("services.world", "--scene", str(scene), "--lockstep", "--robot-id", "wd", "--connect", endpoint,
                      "--grace-s", "0.1", "--start-timeout-s", "0.1", "--heartbeat-s", "0.1")  # fmt: skip
        assert wait_for(lambda: len(recorder.ticks["wd"]) >= 4 and "degraded" in recorder.states["wd"], 30)
        steps = [s for s, _ in recorder.ticks["wd"]]
        assert steps == list(range(len(steps)))
        assert stop(world) == 0
        assert "advancing anyway (degraded)" in world.log.read_text()
    finally:
        node.close()


def realtime_end(world: subprocess.Popen) -> str:
    """The world's own account of where a real-time run ended (its log line, written before it exits)."""
    text = world.log.read_text()  # type: ignore[attr-defined]
    lines = [line for line in text.splitlines() if "world stopped at" in line]
    assert len(lines) == 1, text
    return lines[0]


def assert_on_the_realtime_grid(ticks: list[tuple[int, int]], stamps: list[int], truth: list[WorldGroundTruth]) -> None:
    """What arrived of a 1 s real-time run lies on its rates' grids, in order, and nothing lies past its end.

    Real time publishes best effort (congestion control DROP: a lagging receiver loses data, the world never
    stalls for it), so on a loaded machine any tick or frame may be missing - the last ones included. Only
    what did arrive is checked; that the run reached its duration is the world's own report.
    """
    steps = [s for s, _ in ticks]
    assert steps == sorted(set(steps)) and 0 <= steps[0] and steps[-1] <= 100, steps
    assert all(t == s * 10_000_000 for s, t in ticks)  # one clock per 10 ms physics step
    assert all(s % 20_000_000 == 0 and 0 <= s <= 1_000_000_000 for s in stamps)  # 50 Hz frames
    assert all(t.sim_time_ns % PERIOD_NS == 0 and t.sim_time_ns <= 1_000_000_000 for t in truth)  # 10 Hz truth


def test_realtime_world_runs_its_duration_at_the_configured_rates(router_process, client_config, spawn, scene):
    _, endpoint = router_process()
    node = Node(client_config("realtime_test", endpoint), handle_signals=False)
    try:
        recorder = Recorder(node)
        time.sleep(0.3)
        world = spawn("services.world", "--scene", str(scene), "--realtime", "--rate", "4", "--duration-s", "1.0",
                      "--robot-id", "wr", "--connect", endpoint)  # fmt: skip
        assert world.wait(60) == 0
        # 100 physics steps of 10 ms: the requested 1.0 s of simulated time, exactly
        assert "world stopped at step 100, t = 1.00 s (0 degraded step(s))" in realtime_end(world)
        # some of its 101 ticks and 51 frames arrive (which ones depends on the load)
        assert wait_for(lambda: recorder.ticks["wr"] and recorder.frames["wr"], 30)
        with recorder.lock:
            ticks, stamps = list(recorder.ticks["wr"]), sorted(recorder.frames["wr"])
            truth = list(recorder.truth["wr"])
        assert_on_the_realtime_grid(ticks, stamps, truth)
    finally:
        node.close()


def test_realtime_world_holds_t0_until_the_start_after_services_report_running(router_process, client_config,
                                                                               spawn, scene):
    _, endpoint = router_process()
    node = Node(client_config("realtime_test", endpoint), handle_signals=False)
    controller = None
    try:
        recorder = Recorder(node)
        time.sleep(0.3)
        world = spawn("services.world", "--scene", str(scene), "--realtime", "--rate", "4", "--duration-s", "1.0",
                      "--start-after", "controller", "--resend-s", "0.2", "--robot-id", "ws", "--connect", endpoint)
        assert wait_for(lambda: recorder.resends["ws"] >= 3, 20), world.log.read_text()  # type: ignore[attr-defined]
        with recorder.lock:  # held: tick 0 re-published, time not advanced
            assert recorder.ticks["ws"] == [(0, 0)]
        assert world.poll() is None
        # a "controller" that is alive but still building its solvers does not start the world
        controller = Node(client_config("controller", endpoint, robot_id="ws"), handle_signals=False)
        controller.publish_heartbeat()
        time.sleep(0.6)
        with recorder.lock:
            assert recorder.ticks["ws"] == [(0, 0)]
        controller.set_state("running")
        controller.publish_heartbeat()
        assert world.wait(60) == 0
        assert "starting: controller running" in world.log.read_text()  # type: ignore[attr-defined]
        assert "world stopped at step 100, t = 1.00 s" in realtime_end(world)
        # time advanced once released: ticks past t = 0 arrived (best effort: not necessarily all of them)
        assert wait_for(lambda: recorder.ticks["ws"][-1][0] > 0, 30), recorder.ticks["ws"]
        with recorder.lock:
            ticks, stamps = list(recorder.ticks["ws"]), sorted(recorder.frames["ws"])
            truth = list(recorder.truth["ws"])
        assert ticks[0] == (0, 0)
        assert_on_the_realtime_grid(ticks, stamps, truth)
    finally:
        if controller is not None:
            controller.close()
        node.close()


def test_start_after_needs_service_names():
    from services.world.service import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["--scene", "x", "--start-after", " , "])
