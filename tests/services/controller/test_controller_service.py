"""The controller as a real process over real Zenoh, in lockstep, with this test standing in for the
world, driver, tracker, sequencer and predictor: it holds still without a hierarchy, answers a
repeated tick without solving again, plans with the tracks while no predictor is alive and with the
predictor's desired velocities while one is, holds on implausible tracks and never answers (nor
crashes on) a state of another robot."""

from __future__ import annotations

import queue
import time
import uuid

import numpy as np
import pytest

import robots
from schemas import (
    HumanPredictions, HumanTracks, Plan, RobotCommand, RobotState, ServiceHeartbeat, TaskHierarchy, WorldClock,
)  # fmt: skip
from schemas.humans import HumanPrediction, Track
from services.runtime import Node
from tests.services.driver.driver_helpers import spawn_service, stop_process
from tests.testkit import wait_for

ROBOT = robots.get_robot("ridgeback_ur10")
NS = 1_000_000_000
COV = [[0.01 if i == j else 0.0 for j in range(4)] for i in range(4)]
WAIT_S = 60.0  # the first solve builds the solver


class FakeStack:
    """World, driver, tracker and sequencer in one test node; the controller's outputs in queues."""

    def __init__(self, make_config, endpoint: str, rid: str) -> None:
        self.node = Node(make_config("teststack", endpoint, robot_id=rid), handle_signals=False)
        self.pubs = {cls: self.node.publisher(cls, reliable=True)
                     for cls in (WorldClock, RobotState, HumanTracks, TaskHierarchy)}  # fmt: skip
        self.commands: queue.Queue[RobotCommand] = queue.Queue()
        self.plans: queue.Queue[Plan] = queue.Queue()
        self.heartbeats: queue.Queue[ServiceHeartbeat] = queue.Queue()
        self.node.subscribe(RobotCommand, self.commands.put)
        self.node.subscribe(Plan, self.plans.put)
        self.node.subscribe(ServiceHeartbeat, self.heartbeats.put, "controller")

    def state(self, t_ns: int, nu=None, **changes) -> RobotState:
        q = ROBOT.home_q.copy()
        q[:3] = [-2.0, 0.0, 0.0]
        fields = dict(stamp_ns=t_ns, robot_name=ROBOT.name, q=q.tolist(),
                      nu=list(nu) if nu is not None else [0.0] * ROBOT.nv, joint_names=list(ROBOT.joint_names),
                      ee_position=[0.0, 0.0, 1.0], base_pose=q[:3].tolist(), mode="running")  # fmt: skip
        fields.update(changes)
        return RobotState(**fields)

    def tick(self, k: int, state: RobotState | None = None, velocity=(0.0, -0.5)) -> int:
        """Publish the state, tracks and clock of step ``k``; ``command_at`` re-sends them as the world does."""
        t_ns = k * NS // 10
        track = Track(track_id=4, status="confirmed", position=[0.0, 1.5], velocity=list(velocity), covariance=COV,
                      radius=0.3, last_seen_ns=t_ns)  # fmt: skip
        self.pending = [state or self.state(t_ns), HumanTracks(stamp_ns=t_ns, tracks=[track]),
                        WorldClock(stamp_ns=t_ns, sim_time_ns=t_ns, lockstep=True, step=k)]  # fmt: skip
        self.resend()
        return t_ns

    def resend(self) -> None:
        for msg in self.pending:
            self.pubs[type(msg)].put(msg)

    def command_at(self, t_ns: int, timeout_s: float = WAIT_S) -> RobotCommand | None:
        """The first command stamped ``t_ns``, re-sending the pending tick every 0.5 s while waiting."""
        deadline = time.monotonic() + timeout_s
        next_resend = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            if time.monotonic() >= next_resend:
                self.resend()
                next_resend += 0.5
            try:
                cmd = self.commands.get(timeout=0.05)
            except queue.Empty:
                continue
            if cmd.stamp_ns == t_ns:
                return cmd
        return None

    def heartbeat_where(self, predicate, timeout_s: float = WAIT_S) -> ServiceHeartbeat | None:
        """The first controller heartbeat from now on for which ``predicate`` holds (None on timeout)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                beat = self.heartbeats.get(timeout=0.1)
            except queue.Empty:
                continue
            if predicate(beat):
                return beat
        return None

    def wait_accepted(self, model_cls: type, timeout_s: float = WAIT_S) -> bool:
        """Wait until a controller heartbeat counts a ``model_cls`` message as accepted (an event, not a sleep)."""
        key = self.node.key(model_cls)
        return self.heartbeat_where(lambda beat: beat.rx_ok.get(key, 0) >= 1, timeout_s) is not None

    def close(self) -> None:
        self.node.close()


@pytest.fixture
def stack(router_process, client_config):
    _, endpoint = router_process()
    rid = f"c{uuid.uuid4().hex[:8]}"
    controller = spawn_service("services.controller", "--robot", ROBOT.name, "--lockstep", "--no-prebuild",
                               "--max-humans", "1", "--max-obstacles", "0", "--start-wait-s", "0",
                               "--prediction-wait-s", "5", "--heartbeat-s", "0.2", "--connect", endpoint,
                               "--robot-id", rid)  # fmt: skip
    fake = FakeStack(client_config, endpoint, rid)
    assert fake.node.wait_for_services(["controller"], 30), stop_process(controller)
    yield fake, controller, (client_config, endpoint, rid)
    fake.close()
    out = stop_process(controller)
    print(out[-3000:])
    assert "Traceback" not in out


def test_controller_lockstep_holds_plans_and_swaps_predictions(stack):
    fake, controller, (make_config, endpoint, rid) = stack
    moving = np.zeros(ROBOT.nv)
    moving[0] = 0.4
    # step 0, no hierarchy: hold still, braking from the measured velocity
    hold = fake.command_at(fake.tick(0, fake.state(0, nu=moving)))
    assert hold is not None and hold.source == "hold"
    np.testing.assert_allclose(hold.nu[0], moving)
    assert np.all(np.asarray(hold.u)[:, 0] <= 0) and hold.nu[-1][0] == pytest.approx(0.0)
    # the same tick again: the same answer, not a second step
    fake.resend()
    again = fake.command_at(0, 10)
    assert again is not None and again.model_dump(exclude={"seq"}) == hold.model_dump(exclude={"seq"})
    while not fake.heartbeats.empty():  # heartbeats from before the repeat was answered
        fake.heartbeats.get()
    beat = fake.heartbeat_where(lambda hb: True)  # the next one: one step done, the repeat not counted as one
    assert beat is not None and "step 1," in beat.detail, beat

    # a hierarchy (the sequencer's answer to the state at t_0); no predictor alive: constant velocity
    target = [-0.8, 0.3, 1.0]
    fake.pubs[TaskHierarchy].put(TaskHierarchy(stamp_ns=0, mission_id="m",
                                               levels=[{"kind": "ee_position", "target": target}]))  # fmt: skip
    assert fake.wait_accepted(TaskHierarchy), "the controller never took the hierarchy"  # (in the stack: a step)
    t1 = fake.tick(1)
    planned = fake.command_at(t1)
    assert planned is not None and planned.source == "sm2ith/ipopt/pred:tracks", planned
    plan = next(p for p in iter(lambda: fake.plans.get(timeout=10), None) if p.stamp_ns == t1)
    assert planned.plan_seq == plan.seq and plan.method == "sm2ith"
    assert [h.track_id for h in plan.human_trajectories] == [4]
    np.testing.assert_allclose(plan.human_trajectories[0].trajectory[0], [0.0, 1.5], atol=1e-6)
    assert np.linalg.norm(np.subtract(plan.ee_trajectory[-1], target)) < np.linalg.norm(
        np.subtract(plan.ee_trajectory[0], target))  # the plan moves the EE towards the target

    # a predictor appears: its desired velocities are used (it answers the tracks of t_2)
    predictor = Node(make_config("predictor", endpoint, robot_id=rid), handle_signals=False)
    pred_pub = predictor.publisher(HumanPredictions, reliable=True)
    assert predictor.wait_for_subscribers(HumanPredictions, WAIT_S), "the controller's subscription never arrived"
    assert fake.node.wait_for_services(["predictor"], WAIT_S)  # its liveliness token is out
    t2 = 2 * NS // 10
    pred_pub.put(HumanPredictions(stamp_ns=t2, model="orca", dt=0.1, horizon=1, predictions=[
        HumanPrediction(track_id=4, desired_velocity=[0.0, 0.0], trajectory=[[0.0, 1.5], [0.0, 1.5]])]))
    fake.tick(2)
    with_predictor = fake.command_at(t2)
    assert with_predictor is not None and with_predictor.source == "sm2ith/ipopt/pred:orca"
    # it disappears: back to the tracks, without waiting for predictions that will not come
    predictor.close()
    assert wait_for(lambda: "predictor" not in fake.node.alive_services(), WAIT_S), "its liveliness token stayed"
    t3 = fake.tick(3)
    started = time.monotonic()
    without = fake.command_at(t3)
    assert without is not None and without.source == "sm2ith/ipopt/pred:tracks"
    print(f"answer without a predictor after {time.monotonic() - started:.2f} s (prediction wait 5 s)")

    # implausible tracks (7 m/s) never reach the core: the robot is held
    t4 = fake.tick(4, velocity=(7.0, 0.0))
    rejected = fake.command_at(t4)
    assert rejected is not None and rejected.source == "hold"
    # a state of another robot gets no answer at all; the controller lives on and answers a good one
    t5 = 5 * NS // 10
    fake.tick(5, state=fake.state(t5, robot_name="stretch3"))
    assert fake.command_at(t5, 4.0) is None
    assert controller.poll() is None
    fake.tick(5)
    assert fake.command_at(t5) is not None
