"""The tracker service over real Zenoh.

In one process: one tracks message per detection frame with the frame's stamp, only confirmed and
lost tracks (unless asked for tentative ones), duplicate and out-of-order frames rejected, counted
and logged, a restarted world's clock starting tracking over. Across processes: world (lockstep,
answered by a stand-in) -> tracker, whose confirmed tracks match the ground truth within 0.1 m.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from schemas import Detection, HumanDetections, HumanTracks, WorldGroundTruth
from services.runtime import Node, load_config, open_session
from services.tracker.service import TrackerService
from services.tracker.tracking import TrackerConfig
from services.world.robot_base import RobotBaseReader
from services.world.standin import LockstepStandIn
from tests.testkit import Inbox, wait_for

REPO = Path(__file__).resolve().parents[3]
FRAME_NS = 20_000_000
DET_KEY = "sm2ith/r1/humans/detections"


@pytest.fixture
def nodes(free_port):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(load_config("router", {"listen": (endpoint,)}, env={}, mode="router"))
    made: list[Node] = []

    def make(service: str, **fields) -> Node:
        node = Node(load_config(service, {"connect": (endpoint,)}, env={}, **fields), handle_signals=False)
        made.append(node)
        return node

    yield make
    for node in made:
        node.close()
    router.close()


def wait_until_routed(tracker_node: Node, feeder: Node) -> None:
    """Both ways known to the router: the feeder's detections reach the tracker, its tracks the feeder."""
    assert feeder.wait_for_subscribers(HumanDetections, 60), "the tracker's subscription never reached the router"
    assert tracker_node.wait_for_subscribers(HumanTracks, 60), "the feeder's subscription never reached the router"


def frame(stamp_ns: int, *positions) -> HumanDetections:
    return HumanDetections(stamp_ns=stamp_ns, detections=[Detection(position=list(p)) for p in positions])


def test_each_frame_gets_tracks_with_its_stamp_and_bad_frames_are_rejected(nodes, caplog):
    tracker_node, test_node = nodes("tracker", reject_log_s=0.0), nodes("feeder")
    service = TrackerService(tracker_node, TrackerConfig(confirm_hits=3), reset_after_s=0.15)
    tracks = Inbox()
    test_node.subscribe(HumanTracks, tracks)
    pub = test_node.publisher(HumanDetections, reliable=True)  # a burst: Zenoh's DROP may lose some under load
    wait_until_routed(tracker_node, test_node)
    caplog.set_level(logging.WARNING, logger="sm2ith.tracker")
    rng = np.random.default_rng(0)
    stamps = [n * FRAME_NS for n in range(1, 11)]
    for n, stamp in enumerate(stamps):  # one person walking at 1 m/s along x
        pub.put(frame(stamp, (0.02 * n + rng.normal(0, 0.01), rng.normal(0, 0.01))))
    assert wait_for(lambda: len(tracks) == len(stamps))
    assert [m.stamp_ns for m in tracks.items] == stamps
    assert [len(m.tracks) for m in tracks.items] == [0, 0] + [1] * 8  # tentative ones are not published
    last = tracks.items[-1].tracks[0]
    assert last.status == "confirmed" and last.radius == 0.3 and last.last_seen_ns == stamps[-1]
    assert last.position == pytest.approx([0.18, 0.0], abs=0.05)

    pub.put(frame(stamps[-1], (0.2, 0.0)))  # a duplicate
    pub.put(frame(stamps[3], (0.06, 0.0)))  # out of order
    pub.put(HumanDetections(stamp_ns=stamps[-1] + FRAME_NS, frame="base", detections=[]))  # wrong frame
    assert wait_for(lambda: sum(tracker_node.stats.snapshot()[1].values()) == 3)
    assert tracker_node.stats.snapshot()[1] == {DET_KEY: 3} and len(tracks) == len(stamps)
    assert "is a duplicate of the last frame" in caplog.text and "is older than the last frame" in caplog.text
    assert "is not the tracking frame 'world'" in caplog.text

    pub.put(frame(FRAME_NS, (5.0, 5.0)))  # far back in time: the world restarted
    assert wait_for(lambda: len(tracks) == len(stamps) + 1)
    assert tracks.items[-1].tracks == [] and service.resets == 1 and len(service.tracker.tracks) == 1


def test_tentative_tracks_on_request(nodes):
    tracker_node, test_node = nodes("tracker"), nodes("feeder")
    TrackerService(tracker_node, TrackerConfig(), include_tentative=True)
    tracks = Inbox()
    test_node.subscribe(HumanTracks, tracks)
    pub = test_node.publisher(HumanDetections)
    wait_until_routed(tracker_node, test_node)
    pub.put(frame(FRAME_NS, (1.0, 1.0), (-1.0, 2.0)))
    assert wait_for(lambda: len(tracks) == 1)
    assert sorted(t.status for t in tracks.items[0].tracks) == ["tentative", "tentative"]


SCENE = {
    "robot": {"name": "stretch3", "start": [-3.0, 0.0, 0.0]},
    "world": {
        "mocap": {"rate_hz": 50, "noise_std": 0.01, "dropout": 0.0},
        "walkers": {
            "a": {"kind": "reactive", "start": [0.0, -2.0], "waypoints": [[0.0, 2.0]], "speed": 0.8},
            "b": {"kind": "scripted", "start": [2.0, 1.0], "waypoints": [[-2.0, 1.0]], "speed": 0.6},
        },
    },
}
STEPS = 40


def test_world_to_tracker_tracks_match_the_ground_truth(router_process, client_config, tmp_path):
    _, endpoint = router_process()
    scene = tmp_path / "tracker_test.yaml"
    scene.write_text(yaml.safe_dump(SCENE))
    node = Node(client_config("tracker_test", endpoint), handle_signals=False)
    procs: list[subprocess.Popen] = []
    try:
        tracks, truth = {}, {}
        lock = threading.Lock()

        def on_tracks(msg: HumanTracks) -> None:
            with lock:
                tracks[msg.stamp_ns] = msg

        def on_truth(msg: WorldGroundTruth) -> None:
            with lock:
                truth[msg.sim_time_ns] = msg

        node.subscribe(HumanTracks, on_tracks)
        node.subscribe(WorldGroundTruth, on_truth)
        standin = LockstepStandIn(node, "stretch3", RobotBaseReader("stretch3").start_q([-3.0, 0.0, 0.0]),
                                  answer=lambda _rid, step: step < STEPS)  # fmt: skip
        time.sleep(0.3)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        tracker_log = (tmp_path / "tracker.log").open("w")
        procs.append(subprocess.Popen([sys.executable, "-m", "services.tracker", "--connect", endpoint], cwd=REPO,
                                      env=env, stdout=tracker_log, stderr=subprocess.STDOUT))  # fmt: skip
        # the world starts once the tracker is alive, so that the tracker sees every frame
        assert node.wait_for_services(["tracker"], 20), (tmp_path / "tracker.log").read_text()
        time.sleep(0.3)
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "services.world", "--scene", str(scene), "--lockstep", "--seed", "1",
             "--connect", endpoint, "--grace-s", "60", "--start-timeout-s", "60", "--resend-s", "0.2"],
            cwd=REPO, env=env, stdout=(tmp_path / "world.log").open("w"), stderr=subprocess.STDOUT,
        ))  # fmt: skip
        period_ns = 100_000_000
        assert wait_for(lambda: (STEPS - 1) * period_ns in truth and STEPS * period_ns in tracks, 40), (
            sorted(truth)[-3:], len(tracks), (tmp_path / "world.log").read_text()[-2000:])  # fmt: skip
        assert standin.answered["r1"] == list(range(STEPS))
        checked = 0
        for k in range(10, STEPS):  # after a 1 s warm-up
            t = k * period_ns
            people = np.array([h.position for h in truth[t].humans])
            confirmed = [trk for trk in tracks[t].tracks if trk.status == "confirmed"]
            assert len(confirmed) == len(people), (k, tracks[t])
            got = np.array([trk.position for trk in confirmed])
            err = np.linalg.norm(people[:, None] - got[None], axis=2).min(axis=1)
            assert np.all(err < 0.1), (k, err)
            checked += 1
        assert checked == STEPS - 10
        assert all(s % 20_000_000 == 0 for s in tracks)  # every tracks message carries a frame's stamp
    finally:
        for proc in procs:
            proc.terminate()
            try:
                proc.wait(5)
            except subprocess.TimeoutExpired:
                proc.kill()
        node.close()
