"""The mocap service on a ROS 2 PoseArray as zenoh-bridge-ros2dds publishes it: the topic's name as the
Zenoh key, CDR payloads — serialized here by ``rosbags``, not by the code under test — over real Zenoh.
"""

from __future__ import annotations

import logging
import threading

import pytest
from rosbags.typesys import Stores, get_typestore

from schemas import HumanDetections
from services.mocap.config import MocapConfig
from services.mocap.ros2_source import Ros2Source, decode_pose_array
from services.mocap.service import MocapService
from services.runtime import load_config, open_session
from tests.testkit import Inbox, wait_for

TOPIC = "people/poses"
STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types


def pose_array(frame_id: str, points: list[tuple[float, float, float]], sec: int = 7) -> bytes:
    pt, quat, pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=5), frame_id=frame_id)
    poses = [pose(position=pt(x=x, y=y, z=z), orientation=quat(x=0.0, y=0.0, z=0.0, w=1.0)) for x, y, z in points]
    msg = T["geometry_msgs/msg/PoseArray"](header=header, poses=poses)
    return bytes(STORE.serialize_cdr(msg, "geometry_msgs/msg/PoseArray"))


def test_the_cdr_decoder_reads_what_rosbags_writes():
    array = decode_pose_array(pose_array("map", [(1.0, 2.0, 0.0), (-3.5, 0.25, 1.0)]))
    assert array.stamp_ns == 7_000_000_005 and array.frame_id == "map"
    assert [p for p, _ in array.poses] == [(1.0, 2.0, 0.0), (-3.5, 0.25, 1.0)]
    assert decode_pose_array(pose_array("", [])).poses == ()


@pytest.fixture
def bridge(router_endpoint):
    """A plain Zenoh session standing in for zenoh-bridge-ros2dds."""
    session = open_session(load_config("bridge", {"connect": (router_endpoint,)}, env={}))
    yield session
    session.close()


def test_pose_arrays_over_zenoh_become_detections(nodes, bridge, caplog):
    config = MocapConfig.model_validate({"source": "ros2", "ros2": {"topic": TOPIC, "frame_id": "map"},
                                         "world": {"translation": [10.0, 0.0, 0.0]}})  # fmt: skip
    node, listener = nodes("mocap", reject_log_s=0.0), nodes("listener")
    detections = Inbox()
    listener.subscribe(HumanDetections, detections)
    caplog.set_level(logging.WARNING, logger="sm2ith.mocap")
    service = MocapService(node, config, Ros2Source(config.ros2, node.session))
    thread = threading.Thread(target=service.run_source, daemon=True)
    thread.start()
    publisher = bridge.declare_publisher(TOPIC)

    def received(expected):
        return lambda: any(sorted(tuple(d.position) for d in m.detections) == expected for m in detections.snapshot())

    def send_until(payload: bytes, predicate) -> bool:
        def step() -> bool:
            publisher.put(payload)
            return wait_for(predicate, timeout_s=0.05)

        return wait_for(step, timeout_s=20, poll_s=0.0)

    assert send_until(pose_array("map", [(1.0, 2.0, 0.0), (-3.5, 0.25, 1.0)]),
                      received([(6.5, 0.25), (11.0, 2.0)]))  # fmt: skip

    publisher.put(b"\x00\x01\x00\x00\x01")  # truncated
    publisher.put(pose_array("odom", [(0.0, 0.0, 0.0)]))  # another frame
    assert wait_for(lambda: node.stats.snapshot()[1].get(TOPIC) == 2)
    assert "not a geometry_msgs/msg/PoseArray" in caplog.text and "header.frame_id 'odom'" in caplog.text
    assert send_until(pose_array("map", []), lambda: any(not m.detections for m in detections.snapshot()))
    node.stop()
    thread.join(5)
    assert not thread.is_alive() and service.failure is None
