"""Node in one process: typed pub/sub, rejection at the boundary, heartbeats, liveliness, sim clock.

Real Zenoh sessions (a router session and client nodes) on a free loopback port.
"""

from __future__ import annotations

import json
import logging
import time

import pytest
import zenoh

from schemas import RobotState, ServiceHeartbeat, WorldClock
from services.runtime import Node, SimClock, load_config, open_session
from services.runtime.clock import NS_PER_S
from tests.testkit import Inbox, wait_for

STATE_KEY = "sm2ith/r1/robot/state"


def robot_state(stamp_ns: int = 1, **changes) -> RobotState:
    fields = dict(stamp_ns=stamp_ns, robot_name="demo", q=[0.0, 1.0, 0.5], nu=[0.0, 0.0, 0.0],
                  joint_names=["base_x", "base_y", "base_yaw"], ee_position=[0.0, 1.0, 1.0],
                  base_pose=[0.0, 1.0, 0.5], mode="running")  # fmt: skip
    return RobotState(**(fields | changes))


@pytest.fixture
def make_node(endpoint):
    nodes: list[Node] = []

    def make(service: str, **fields) -> Node:
        node = Node(load_config(service, {"connect": (endpoint,)}, env={}, **fields), handle_signals=False)
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.close()


@pytest.fixture
def raw_publisher(endpoint):
    """A plain Zenoh publisher on the state key (bypasses the typed one), once a subscriber is known."""
    session = open_session(load_config("raw", {"connect": (endpoint,)}, env={}))
    publishers = []

    def make() -> zenoh.Publisher:
        publisher = session.declare_publisher(STATE_KEY)
        publishers.append(publisher)
        assert wait_for(lambda: publisher.matching_status.matching, 10), "no subscriber"
        return publisher

    yield make
    for publisher in publishers:
        publisher.undeclare()
    session.close()


def test_typed_round_trip_fills_seq_and_names_the_schema(make_node):
    talker, listener = make_node("talker"), make_node("listener")
    inbox = Inbox()
    listener.subscribe(RobotState, inbox)
    encodings = Inbox()  # a raw subscriber on the same session, so both are known at once
    raw_sub = listener.session.declare_subscriber(STATE_KEY, lambda s: encodings(str(s.encoding)))
    publisher = talker.publisher(RobotState, reliable=True)  # a loaded CI box must not drop one of the three
    assert publisher.key == STATE_KEY
    assert publisher.wait_for_subscribers(10)
    sent = [publisher.put(robot_state(stamp_ns=i + 1)) for i in range(3)]
    assert [m.seq for m in sent] == [0, 1, 2]
    assert wait_for(lambda: len(inbox) == 3 and len(encodings) == 3)
    assert [m.seq for m in inbox.items] == [0, 1, 2]
    assert inbox.items[2] == sent[2]
    assert encodings.items[0] == "application/json;RobotState"
    assert listener.stats.snapshot()[0] == {STATE_KEY: 3}
    raw_sub.undeclare()
    with pytest.raises(TypeError, match="RobotState"):
        publisher.put(WorldClock(stamp_ns=0, sim_time_ns=0, lockstep=False, step=0))


def bad_payloads() -> dict[str, bytes]:
    good = json.loads(robot_state().model_dump_json())
    return {
        "<json>": b"{this is not json",
        "q.0": json.dumps(good | {"q": [float("nan"), 0.0, 0.0]}).encode(),
        "schema_version": json.dumps(good | {"schema_version": 99}).encode(),
        "ee_position": json.dumps(good | {"ee_position": [1.0, 2.0]}).encode(),
        "joint_names": json.dumps(good | {"q": [0.0, 1.0]}).encode(),
    }


def test_malformed_samples_are_rejected_counted_and_logged_by_field(make_node, raw_publisher, caplog):
    listener = make_node("listener", reject_log_s=0.0)
    inbox = Inbox()
    listener.subscribe(RobotState, inbox)
    raw = raw_publisher()
    caplog.set_level(logging.WARNING, logger="sm2ith.listener")
    payloads = bad_payloads()
    for payload in payloads.values():
        raw.put(payload)
    wrong_schema = zenoh.Encoding.APPLICATION_JSON.with_schema("Plan")
    raw.put(robot_state().model_dump_json(), encoding=wrong_schema)
    assert wait_for(lambda: listener.stats.snapshot()[1].get(STATE_KEY) == len(payloads) + 1)
    raw.put(robot_state().model_dump_json())
    assert wait_for(lambda: len(inbox) == 1), "a good message still gets through"
    text = caplog.text
    for field in [*payloads, "<encoding>"]:
        assert f"field {field}:" in text, field
    heartbeat = listener.heartbeat()
    assert heartbeat.rx_rejected == {STATE_KEY: len(payloads) + 1} and heartbeat.rx_ok == {STATE_KEY: 1}


def test_rejected_logs_are_rate_limited(make_node, raw_publisher, caplog):
    listener = make_node("listener", reject_log_s=60.0)
    listener.subscribe(RobotState, Inbox())
    raw = raw_publisher()
    caplog.set_level(logging.WARNING, logger="sm2ith.listener")
    for _ in range(20):
        raw.put(b"[]")
    assert wait_for(lambda: listener.stats.snapshot()[1].get(STATE_KEY) == 20)
    assert len([r for r in caplog.records if "rejected" in r.getMessage()]) == 1


def test_stale_and_future_stamps_are_rejected(make_node):
    talker = make_node("talker")
    # limits far above any delivery delay of a loaded machine (a 1 s limit failed under a load of 6 on 2 cores)
    listener = make_node("listener", max_age_s=30.0, max_future_s=30.0)
    inbox = Inbox()
    listener.subscribe(RobotState, inbox)
    unchecked = Inbox()
    listener.subscribe(RobotState, unchecked, max_age_s=None, max_future_s=None)
    publisher = talker.publisher(RobotState)
    assert publisher.wait_for_subscribers(10)
    now = time.time_ns()
    publisher.put(robot_state(stamp_ns=now - 120 * NS_PER_S))
    publisher.put(robot_state(stamp_ns=now + 120 * NS_PER_S))
    publisher.put(robot_state(stamp_ns=now))
    assert wait_for(lambda: len(unchecked) == 3 and len(inbox) == 1)
    assert inbox.items[0].stamp_ns == now
    assert listener.stats.snapshot()[1] == {STATE_KEY: 2}


def test_a_raising_callback_is_counted_and_the_service_goes_on(make_node, caplog):
    talker, listener = make_node("talker"), make_node("listener")
    calls = Inbox()

    def flaky(msg: RobotState) -> None:
        calls(msg)
        if msg.seq == 0:
            raise RuntimeError("boom")

    listener.subscribe(RobotState, flaky)
    publisher = talker.publisher(RobotState)
    assert publisher.wait_for_subscribers(10)
    caplog.set_level(logging.ERROR, logger="sm2ith.listener")
    publisher.put(robot_state())
    publisher.put(robot_state())
    assert wait_for(lambda: len(calls) == 2)
    assert listener.stats.snapshot()[2] == {STATE_KEY: 1}
    assert "boom" in caplog.text
    assert "callback errors" in listener.heartbeat().detail


def test_heartbeats_carry_state_and_counters(make_node):
    watcher = make_node("watcher")
    beats = Inbox()
    watcher.subscribe(ServiceHeartbeat, beats, key_expr=watcher.key(ServiceHeartbeat) + "/*", with_key=True)
    node = make_node("worker", heartbeat_s=0.1)
    node.set_state("degraded", "no predictor")
    assert wait_for(lambda: any(b.service == "worker" and b.state == "degraded" for b, _ in list(beats.items)))
    beat, key = next((b, k) for b, k in beats.items if b.service == "worker" and b.state == "degraded")
    assert key == "sm2ith/r1/status/worker"
    assert beat.detail == "no predictor" and beat.pid > 0 and beat.uptime_s >= 0
    node.close()
    assert wait_for(lambda: beats.items[-1][0].service == "worker" and beats.items[-1][0].state == "stopping")
    with pytest.raises(ValueError, match="asleep"):
        watcher.set_state("asleep")


def test_liveliness_watch_sees_services_come_and_go(make_node):
    watcher = make_node("watcher")
    events = Inbox()
    cancel = watcher.watch_alive(lambda service, alive: events((service, alive)))
    assert ("watcher", True) in events.items, "the current services are replayed"
    other = make_node("other")
    assert wait_for(lambda: ("other", True) in events.items)
    assert watcher.wait_for_services({"watcher", "other"}, 5)
    other.close()
    assert wait_for(lambda: ("other", False) in events.items)
    assert "other" not in watcher.alive_services()
    cancel()
    make_node("third")
    assert watcher.wait_for_services({"third"}, 5)
    assert ("third", True) not in events.items, "a cancelled watcher is not called"


def test_sim_clock_node_follows_the_world_clock_and_runs_periodic_in_sim_time(make_node):
    world = make_node("world")
    node = make_node("controller", clock="sim")
    assert isinstance(node.clock, SimClock) and not node.clock.started
    ticks = Inbox()
    node.periodic(0.1, lambda: ticks(node.clock.now_ns()), "control")
    clock_pub = world.publisher(WorldClock)
    assert clock_pub.wait_for_subscribers(10)
    for step in range(11):
        clock_pub.put(WorldClock(stamp_ns=0, sim_time_ns=step * NS_PER_S // 10, lockstep=True, step=step))
        time.sleep(0.01)
    assert wait_for(lambda: node.clock.now_ns() == NS_PER_S and len(ticks) >= 10)
    assert node.clock.lockstep is True and node.clock.step == 10
    assert ticks.items == sorted(ticks.items), "one tick per 0.1 s of simulated time, in order"
    assert len(ticks) <= 11


def test_latest_keeps_the_newest_message_and_its_age(make_node):
    talker, controller = make_node("talker"), make_node("controller")
    state = controller.latest(RobotState)
    assert state.get() is None and state.age_s() is None
    assert state.wait(0.05) is None, "nothing arrived"
    publisher = talker.publisher(RobotState)
    assert publisher.wait_for_subscribers(10)
    for i in range(3):
        publisher.put(robot_state(stamp_ns=i + 1))
    assert wait_for(lambda: state.received == 3)
    assert state.get().stamp_ns == 3 and state.age_s() >= 0
    assert state.wait(0.05) is None, "no message newer than the one already returned"
    publisher.put(robot_state(stamp_ns=9))
    assert state.wait(5).stamp_ns == 9


def test_close_is_idempotent_and_closes_the_session(make_node):
    node = make_node("short")
    node.close()
    node.close()
    assert node.session.is_closed() and node.stopped


def test_a_node_waits_for_its_publishers_of_a_model_to_know_a_subscriber(make_node):
    talker, listener = make_node("talker"), make_node("listener")
    assert not talker.wait_for_subscribers(RobotState, 0.05)  # no publisher of it: nothing to wait for
    talker.publisher(RobotState)
    assert not talker.wait_for_subscribers(RobotState, 0.2)  # nobody subscribes yet
    listener.subscribe(RobotState, Inbox())
    assert talker.wait_for_subscribers(RobotState, 30)
