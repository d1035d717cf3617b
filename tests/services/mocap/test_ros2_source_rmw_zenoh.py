"""The mocap ROS 2 source with ``ros2.transport: rmw_zenoh``: a fake ROS 2 node (a real Zenoh session putting
rmw_zenoh's keys, attachments and liveliness tokens, tests/services/driver/rmw_zenoh_fake.py) publishes a
PoseArray serialized by rosbags; the service turns it into detections and announces its subscription."""

from __future__ import annotations

import logging
import threading

import pytest

from schemas import HumanDetections
from services.mocap.config import MocapConfig, MocapConfigError, load_mocap_config
from services.mocap.ros2_source import Ros2Source
from services.mocap.service import MocapService
from services.runtime import load_config, open_session
from tests.services.driver.rmw_zenoh_fake import JAZZY_HASHES, FakeRos2Node, data_key
from tests.services.mocap.test_ros2_source import pose_array
from tests.testkit import Inbox, wait_for

POSE_ARRAY = "geometry_msgs/msg/PoseArray"
TOPIC = "/lab/people/poses"


@pytest.fixture
def ros2_node(router_endpoint):
    session = open_session(load_config("ros2_node", {"connect": (router_endpoint,)}, env={}))
    node = FakeRos2Node(session, "people_tracker", "/lab", domain=7)
    yield node
    node.close()
    session.close()


def test_pose_arrays_from_an_rmw_zenoh_node_become_detections(nodes, ros2_node, caplog):
    config = MocapConfig.model_validate({"source": "ros2", "ros2": {"transport": "rmw_zenoh", "domain_id": 7,
                                                                    "namespace": "/lab", "topic": "people/poses"}})
    key = data_key(TOPIC, POSE_ARRAY, domain=7)
    node, listener = nodes("mocap", reject_log_s=0.0), nodes("listener")
    source = Ros2Source(config.ros2, node.session)
    assert repr(key) in source.describe() and "rmw_zenoh" in source.describe()
    detections = Inbox()
    listener.subscribe(HumanDetections, detections)
    caplog.set_level(logging.WARNING, logger="sm2ith.mocap")
    service = MocapService(node, config, source)
    thread = threading.Thread(target=service.run_source, daemon=True)
    thread.start()
    token = (f"/MS/%/%lab/sm2ith_mocap/%lab%people%poses/geometry_msgs::msg::dds_::PoseArray_/"
             f"{JAZZY_HASHES[POSE_ARRAY]}/::,10:,:,:,,")  # fmt: skip
    assert ros2_node.wait_graph(lambda graph: any(k.endswith(token) for k in graph)), ros2_node.graph

    publisher = ros2_node.publisher(TOPIC, POSE_ARRAY)
    publisher.put(pose_array("map", [(9.0, 9.0, 0.0)]), with_attachment=False)  # dropped, as rmw_zenoh does
    assert wait_for(lambda: node.stats.snapshot()[1].get(key) == 1, timeout_s=20)
    assert "no attachment" in caplog.text
    publisher.put(pose_array("map", [(1.0, 2.0, 0.0), (-3.5, 0.25, 1.0)]))
    assert wait_for(lambda: any(sorted(tuple(d.position) for d in m.detections) == [(-3.5, 0.25), (1.0, 2.0)]
                                for m in detections.snapshot()))  # fmt: skip
    assert not any((9.0, 9.0) in [tuple(d.position) for d in m.detections] for m in detections.snapshot())
    node.stop()
    thread.join(5)
    assert not thread.is_alive() and service.failure is None
    assert ros2_node.wait_graph(lambda graph: not any(k.endswith(token) for k in graph))


@pytest.mark.parametrize("ros2, expected", [
    ({"transport": "dds"}, "ros2.transport"),
    ({"transport": "rmw_zenoh", "namespace": "/bad ns"}, "not a name token"),
    ({"transport": "rmw_zenoh", "type_hash": "RIHS01_short"}, "64 lowercase hex"),
    ({"transport": "rmw_zenoh", "domain_id": 233}, "ros2.domain_id"),
])  # fmt: skip
def test_a_bad_ros2_transport_is_a_config_error(tmp_path, ros2, expected):
    path = tmp_path / "ros2.yaml"
    path.write_text("source: ros2\n")
    with pytest.raises(MocapConfigError, match=expected):
        load_mocap_config(path, source_overrides=ros2)


def test_a_configured_type_hash_and_distro_reach_the_key():
    custom = "RIHS01_" + "0f" * 32
    settings = MocapConfig.model_validate({"source": "ros2", "ros2": {"transport": "rmw_zenoh", "type_hash": custom,
                                                                      "topic": "/poses"}}).ros2  # fmt: skip
    assert settings.ros2_transport().key(settings.topic, POSE_ARRAY) == \
        f"0/poses/geometry_msgs::msg::dds_::PoseArray_/{custom}"  # fmt: skip
    humble = MocapConfig.model_validate({"source": "ros2", "ros2": {"transport": "rmw_zenoh", "distro": "humble"}})
    assert humble.ros2.ros2_transport().key("people/poses", POSE_ARRAY).endswith("/TypeHashNotSupported")
    bridge = MocapConfig.model_validate({"source": "ros2", "ros2": {"namespace": "/lab"}}).ros2
    assert bridge.ros2_transport().key(bridge.topic, POSE_ARRAY) == "lab/people/poses"
