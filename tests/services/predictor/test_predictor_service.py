"""The predictor service over real Zenoh: every tracks message is answered with predictions of the
same stamp, models are swapped by stopping one predictor process and starting another, the orca
model takes the robot from RobotState, and a burst is answered up to its newest message.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from schemas import HumanPredictions, HumanTracks, RobotState, ServiceHeartbeat, Track
from services.runtime import Node
from services.world.robot_base import RobotBaseReader

REPO = Path(__file__).resolve().parents[3]
COV = [[0.01 if i == j else 0.0 for j in range(4)] for i in range(4)]


def tracks(stamp_ns: int, *people: tuple[tuple[float, float], tuple[float, float]]) -> HumanTracks:
    return HumanTracks(stamp_ns=stamp_ns, tracks=[
        Track(track_id=i + 1, status="confirmed", position=list(p), velocity=list(v), covariance=COV, radius=0.3,
              last_seen_ns=stamp_ns)
        for i, (p, v) in enumerate(people)
    ])  # fmt: skip


class Answers:
    def __init__(self) -> None:
        self.by_stamp: dict[int, HumanPredictions] = {}
        self.order: list[int] = []
        self.cond = threading.Condition()

    def __call__(self, msg: HumanPredictions) -> None:
        with self.cond:
            self.by_stamp[msg.stamp_ns] = msg
            self.order.append(msg.stamp_ns)
            self.cond.notify_all()

    def wait(self, stamp_ns: int, timeout_s: float = 10.0) -> HumanPredictions | None:
        with self.cond:
            self.cond.wait_for(lambda: stamp_ns in self.by_stamp, timeout=timeout_s)
            return self.by_stamp.get(stamp_ns)


class Predictor:
    """One predictor process; stopped with SIGTERM."""

    def __init__(self, endpoint: str, log: Path, *args: str) -> None:
        self.log = log
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services.predictor", "--connect", endpoint, *args], cwd=REPO,
            stdout=log.open("w"), stderr=subprocess.STDOUT, env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )  # fmt: skip

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            return self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


@pytest.fixture
def stack(router_process, client_config, tmp_path):
    _, endpoint = router_process()
    node = Node(client_config("predictor_test", endpoint), handle_signals=False)
    answers = Answers()
    node.subscribe(HumanPredictions, answers)
    pub = node.publisher(HumanTracks, reliable=True)  # a burst must reach the predictor whole (no congestion drop)
    started: list[Predictor] = []

    def start(*args: str) -> Predictor:
        predictor = Predictor(endpoint, tmp_path / f"predictor-{len(started)}.log", *args)
        started.append(predictor)
        assert node.wait_for_services(["predictor"], 20), predictor.log.read_text()
        return predictor

    yield node, pub, answers, start
    for predictor in started:
        predictor.stop()
    node.close()


def first_answer(pub, answers: Answers, msg: HumanTracks) -> HumanPredictions:
    """Publish ``msg`` until answered (the predictor's subscription may still be propagating)."""
    for _ in range(50):
        pub.put(msg)
        got = answers.wait(msg.stamp_ns, 0.2)
        if got is not None:
            return got
    raise AssertionError(f"no predictions stamped {msg.stamp_ns}")


WALKER = ((0.0, 0.0), (1.0, 0.5))


def test_each_tracks_message_is_answered_and_models_swap_while_running(stack):
    node, pub, answers, start = stack
    cvmm = start("--model", "cvmm", "--horizon", "8")
    first = first_answer(pub, answers, tracks(1_000, WALKER))
    for n in range(2, 10):  # one message at a time: every one is answered, with its stamp
        stamp = n * 20_000_000
        pub.put(tracks(stamp, WALKER, ((2.0, 2.0), (0.0, 0.0))))
        got = answers.wait(stamp)
        assert got is not None, f"no answer to the tracks stamped {stamp}"
        assert got.model == "cvmm" and got.horizon == 8 and got.dt == 0.1
        assert [p.track_id for p in got.predictions] == [1, 2]
        traj = np.array(got.predictions[0].trajectory)
        assert traj.shape == (9, 2) and traj[-1] == pytest.approx([0.8, 0.4])
    assert first.predictions[0].desired_velocity == [1.0, 0.5]
    assert cvmm.stop() == 0
    assert "answered 9 tracks message(s)" in cvmm.log.read_text()

    start("--model", "none", "--horizon", "5")  # another model takes over under the same name
    held = first_answer(pub, answers, tracks(1_000_000_000, WALKER))
    assert held.model == "none" and held.horizon == 5
    assert np.allclose(held.predictions[0].trajectory, [0.0, 0.0]) and len(held.predictions[0].trajectory) == 6

    burst = [1_000_000_000 + n * 20_000_000 for n in range(1, 21)]
    for stamp in burst:
        pub.put(tracks(stamp, WALKER))
    assert answers.wait(burst[-1]) is not None, "the newest message of a burst is always answered"
    with answers.cond:
        answered = [s for s in answers.order if s in burst]
    assert answered == sorted(answered) and len(set(answered)) == len(answered)


def test_orca_predictions_avoid_the_robot_from_its_state(stack):
    node, pub, answers, start = stack
    reader = RobotBaseReader("stretch3")
    model = reader.model
    q = reader.start_q([2.0, 0.0, np.pi])  # facing the person, 2 m ahead
    state_pub = node.publisher(RobotState)
    beats = []
    node.subscribe(ServiceHeartbeat, beats.append, "predictor")
    # counted received before its callback checks it; the first check loads the model (seconds under load):
    # the predictor waits for a state that is being checked, here for as long as that takes
    start("--model", "orca", "--horizon", "20", "--heartbeat-s", "0.1", "--robot-wait-s", "60")
    stamp = 2_000_000_000
    state = RobotState(stamp_ns=stamp, robot_name="stretch3", q=q, nu=[0.0] * model.nv, joint_names=model.joint_names,
                       ee_position=[2.0, 0.0, 0.8], base_pose=q[:3], mode="running")  # fmt: skip
    for _ in range(100):  # until the predictor's heartbeat counts a state received
        state_pub.put(state)
        time.sleep(0.1)
        if beats and beats[-1].rx_ok.get(state_pub.key):
            break
    assert beats and beats[-1].rx_ok.get(state_pub.key), "the predictor never got the robot state"
    got = first_answer(pub, answers, tracks(stamp, ((0.0, 0.0), (1.0, 0.0))))
    assert got.model == "orca" and got.horizon == 20
    traj = np.array(got.predictions[0].trajectory)
    centre = reader.disc.center(q[:3])
    assert np.min(np.linalg.norm(traj - centre, axis=1)) > 0.3 + reader.disc.radius - 0.02  # went round it
    assert traj[-1, 0] > 1.0  # and on
