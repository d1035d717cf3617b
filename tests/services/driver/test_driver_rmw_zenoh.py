"""The Ridgeback base over rmw_zenoh (ROS 2's Zenoh RMW): names and attachments against ros2/rmw_zenoh's
docs/design.md examples, then the driver's base against a fake ROS 2 node made of a real Zenoh session
(tests/services/driver/rmw_zenoh_fake.py) on a loopback router; CDR checked with rosbags."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import threading
import time
import types

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

import robots
from services.driver.backends.base import BackendUnavailable
from services.driver.backends.ridgeback_ur10 import connect_ridgeback_ur10
from services.driver.service import build_parser
from services.runtime import load_config, open_session
from services.runtime import rmw_zenoh as rz
from services.runtime.ros2_link import Ros2Transport, transport_of_args
from tests.services.driver.driver_helpers import REPO
from tests.services.driver.hardware_fakes import Clock, FakeURControl, FakeURReceive
from tests.services.driver.rmw_zenoh_fake import JAZZY_HASHES, FakeRos2Node, data_key
from tests.services.driver.test_driver_backends import odometry_payload
from tests.testkit import wait_for

TYPES = get_typestore(Stores.ROS2_JAZZY)
TWIST, ODOM = "geometry_msgs/msg/Twist", "nav_msgs/msg/Odometry"
# docs/design.md's examples (demo_nodes_cpp talker / listener)
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
LISTENER_ZID, TALKER_ZID = "aac3178e146ba6f1fc6e6a4085e77f21", "8b20917502ee955ac4476e0266340d5c"
NS = "/r100_0000"


def test_keys_and_tokens_are_those_of_the_design_document():
    string = "std_msgs/msg/String"
    assert Ros2Transport("rmw_zenoh").key("chatter", string) == f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
    assert Ros2Transport("rmw_zenoh", namespace="/robot1").key("chatter", string) == \
        f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"  # fmt: skip
    assert rz.node_token(2, LISTENER_ZID, 0, "", "listener") == f"@ros2_lv/2/{LISTENER_ZID}/0/0/NN/%/%/listener"
    dds = "std_msgs::msg::dds_::String_"
    assert rz.entity_token(2, LISTENER_ZID, 0, 10, rz.SUBSCRIPTION, "", "listener", "/chatter", dds, STRING_HASH,
                           rz.Qos(depth=10)) == \
        f"@ros2_lv/2/{LISTENER_ZID}/0/10/MS/%/%/listener/%chatter/{dds}/{STRING_HASH}/::,10:,:,:,,"  # fmt: skip
    assert rz.entity_token(2, TALKER_ZID, 0, 10, rz.PUBLISHER, "", "talker", "/chatter", dds, STRING_HASH,
                           rz.Qos(depth=7)) == \
        f"@ros2_lv/2/{TALKER_ZID}/0/10/MP/%/%/talker/%chatter/{dds}/{STRING_HASH}/::,7:,:,:,,"  # fmt: skip
    assert rz.Qos(reliable=False, transient_local=True, depth=42).keyexpr() == "2:1:,:,:,:,,"


def test_type_hashes_are_the_published_ones_or_configured():
    jazzy = Ros2Transport("rmw_zenoh", domain_id=3, namespace=NS + "/")
    for msgtype, published in JAZZY_HASHES.items():
        assert jazzy.type_hash(msgtype) == published
    assert jazzy.key("odom", ODOM) == data_key(f"{NS}/odom", ODOM, domain=3)
    assert Ros2Transport("rmw_zenoh", distro="humble").key("/cmd_vel", TWIST) == \
        "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"  # fmt: skip
    custom = "RIHS01_" + "ab" * 32
    assert Ros2Transport("rmw_zenoh", type_hashes={TWIST: custom}).key("cmd_vel", TWIST).endswith("/" + custom)
    assert Ros2Transport(namespace=NS).key("cmd_vel", TWIST) == "r100_0000/cmd_vel"  # the bridge's key
    assert Ros2Transport().key("cmd_vel", TWIST) == "cmd_vel"
    with pytest.raises(ValueError, match="neither RIHS01_ and 64 lowercase hex"):
        Ros2Transport("rmw_zenoh", type_hashes={TWIST: "RIHS01_xyz"})
    with pytest.raises(ValueError, match="not a name token"):
        Ros2Transport("rmw_zenoh", namespace="/bad ns")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID 300"):
        Ros2Transport("rmw_zenoh", domain_id=300)


def test_the_attachment_is_the_documented_33_bytes():
    gid = bytes(range(16))
    raw = rz.Attachment(7, 1_700_000_000_123_456_789, gid).to_bytes()
    assert raw == struct.pack("<qqB16s", 7, 1_700_000_000_123_456_789, 16, gid)
    assert rz.Attachment.from_bytes(struct.pack("<qqB16s", -1, 5, 16, gid)) == rz.Attachment(-1, 5, gid)
    with pytest.raises(ValueError, match="not an rmw_zenoh attachment"):
        rz.Attachment.from_bytes(raw[:12])
    with pytest.raises(ValueError, match="4-byte GID"):
        rz.Attachment.from_bytes(struct.pack("<qqB4s", 1, 2, 4, b"abcd"))


@pytest.fixture
def sessions(free_port):
    """``sessions(n)``: n client sessions on a loopback router of their own."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(load_config("router", {"listen": (endpoint,)}, env={}, mode="router"))
    made = []

    def make(name: str):
        made.append(open_session(load_config(name, {"connect": (endpoint,)}, env={})))
        return made[-1]

    yield make
    for session in made:
        session.close()
    router.close()


def fake_rtde():
    return types.SimpleNamespace(RTDEControlInterface=lambda ip: FakeURControl(Clock()),
                                 RTDEReceiveInterface=lambda ip: FakeURReceive())  # fmt: skip


def twist_of(payload: bytes) -> tuple[float, ...]:
    msg = TYPES.deserialize_cdr(payload, TWIST)
    return (msg.linear.x, msg.linear.y, msg.linear.z, msg.angular.x, msg.angular.y, msg.angular.z)


def test_the_base_talks_to_an_rmw_zenoh_node(sessions):
    robot_session, driver_session = sessions("ridgeback"), sessions("driver")
    robot = FakeRos2Node(robot_session, "ridgeback", NS)
    odom, cmd = robot.publisher(f"{NS}/odom", ODOM), robot.subscribe(f"{NS}/cmd_vel", TWIST)
    stop = threading.Event()
    stream = odom.keep_publishing(odometry_payload(1.5, -2.0, math.pi / 2, 0.3, 0.1, 0.2), stop)
    transport = Ros2Transport("rmw_zenoh", namespace=NS)
    try:
        backend = connect_ridgeback_ur10(robots.get_robot("ridgeback_ur10"), (0.0, 0.0, math.pi / 2), driver_session,
                                         ur_ip="10.0.0.1", odom_timeout_s=20.0, transport=transport,
                                         importer=lambda name: fake_rtde())  # fmt: skip
    finally:
        stop.set()
        stream.join()
    base = backend.base
    assert (base.latest_odometry().x, base.latest_odometry().linear) == (1.5, (0.3, 0.1, 0.0))
    assert base.odom_key == data_key(f"{NS}/odom", ODOM) and base.cmd_vel_key == data_key(f"{NS}/cmd_vel", TWIST)

    # the driver is in the ROS 2 graph: its node, its cmd_vel publisher and odom subscription
    zid = str(driver_session.info.zid())
    node = f"@ros2_lv/0/{zid}/0/0/NN/%/%r100_0000/sm2ith_driver"
    pub = f"/MP/%/%r100_0000/sm2ith_driver/%r100_0000%cmd_vel/geometry_msgs::msg::dds_::Twist_/{JAZZY_HASHES[TWIST]}/"
    sub = f"/MS/%/%r100_0000/sm2ith_driver/%r100_0000%odom/nav_msgs::msg::dds_::Odometry_/{JAZZY_HASHES[ODOM]}/"
    ours = lambda g: [k for k in g if zid in k and (pub in k or sub in k)]  # noqa: E731
    assert robot.wait_graph(lambda g: node in g and len(ours(g)) == 2), robot.graph

    # commands: body-frame Twist (the base faces +y: world +x is its right), attachment per design.md
    backend.read_state()
    before = time.time_ns()
    assert wait_for(lambda: (backend.send_velocity([1.0, 0.0, 0.3, 0, 0, 0, 0, 0, 0]), cmd.wait(1, 0.1))[1], 20)
    n = len(cmd.samples)
    for _ in range(3):
        backend.send_velocity([0.0, 0.5, -0.2, 0, 0, 0, 0, 0, 0])
    assert cmd.wait(n + 3)
    after = time.time_ns()
    assert {s.key for s in cmd.samples} == {data_key(f"{NS}/cmd_vel", TWIST)}
    np.testing.assert_allclose(twist_of(cmd.samples[0].payload), (0.0, -1.0, 0.0, 0.0, 0.0, 0.3), atol=1e-12)
    np.testing.assert_allclose(twist_of(cmd.samples[-1].payload), (0.5, 0.0, 0.0, 0.0, 0.0, -0.2), atol=1e-12)
    parsed = [s.parsed() for s in cmd.samples]
    sequences, stamps = [p[0] for p in parsed], [p[1] for p in parsed]
    assert sequences == list(range(sequences[0], sequences[0] + len(parsed))) and sequences[0] >= 1
    assert before <= stamps[0] and stamps == sorted(stamps) and stamps[-1] <= after
    assert {(p[2], p[3]) for p in parsed} == {(16, parsed[0][3])}  # one 16-byte GID

    # a sample without attachment is refused (rmw_zenoh drops it too); the next one is used
    odom.put(odometry_payload(9.0, 9.0, 0.0, 0.0, 0.0, 0.0), with_attachment=False)
    odom.put(odometry_payload(2.5, 0.5, 0.0, 0.0, 0.0, 0.0))
    assert wait_for(lambda: base.latest_odometry().x == 2.5)
    assert base.bad_odometry == 1 and "no attachment" in base.rejected[-1]

    backend.close()  # a zero Twist, then the driver leaves the graph
    assert cmd.wait(n + 4) and twist_of(cmd.samples[-1].payload) == (0.0,) * 6
    assert robot.wait_graph(lambda g: not any(zid in k for k in g)), robot.graph
    robot.close()


def test_a_robot_on_another_type_hash_is_named_in_the_error(sessions):
    robot_session, driver_session = sessions("ridgeback"), sessions("driver")
    robot = FakeRos2Node(robot_session, "ridgeback", NS)
    robot.publisher(f"{NS}/odom", ODOM, type_hash="TypeHashNotSupported")  # a Humble robot

    def announced() -> bool:
        return any("/MP/" in str(r.ok.key_expr) for r in driver_session.liveliness().get("@ros2_lv/0/**") if r.ok)

    assert wait_for(announced)
    with pytest.raises(BackendUnavailable) as exc:
        connect_ridgeback_ur10(robots.get_robot("ridgeback_ur10"), (0, 0, 0), driver_session, ur_ip="10.0.0.1",
                               odom_timeout_s=0.3, transport=Ros2Transport("rmw_zenoh", namespace=NS),
                               importer=lambda name: fake_rtde())  # fmt: skip
    text = str(exc.value)
    assert data_key(f"{NS}/odom", ODOM) in text and "rmw_zenoh_cpp" in text and "--ros2-distro" in text
    assert "%r100_0000%odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported" in text
    robot.close()


def test_the_cli_options_make_the_transport():
    parse = build_parser().parse_args
    default = transport_of_args(parse([]))
    assert default == Ros2Transport() and default.key("cmd_vel", TWIST) == "cmd_vel"
    args = parse(["--ros2-transport", "rmw_zenoh", "--ros2-domain-id", "3", "--ros2-namespace", NS,
                  "--ros2-distro", "kilted", "--ros2-type-hash", f"{ODOM}=TypeHashNotSupported"])  # fmt: skip
    transport = transport_of_args(args)
    assert transport.key(args.odom_key, ODOM) == f"3{NS}/odom/nav_msgs::msg::dds_::Odometry_/TypeHashNotSupported"
    with pytest.raises(ValueError, match="give TYPE=HASH"):
        transport_of_args(parse(["--ros2-type-hash", "RIHS01_abc"]))


def test_the_driver_exits_2_on_a_bad_type_hash(free_port):
    cmd = [sys.executable, "-m", "services.driver", "--robot", "ridgeback_ur10", "--backend", "ridgeback_ur10",
           "--mode", "peer", "--listen", f"tcp/127.0.0.1:{free_port()}", "--ros2-transport", "rmw_zenoh",
           "--ros2-type-hash", f"{TWIST}=RIHS01_nothex"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=REPO, env={"PATH": "/usr/bin:/bin"}, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "RIHS01_nothex" in proc.stderr and "64 lowercase hex" in proc.stderr and "Traceback" not in proc.stderr
