"""The mocap service on NatNet, over real UDP (a fake Motive on loopback) and real Zenoh.

In one process: NatNet 3.0 frames on the data port become HumanDetections and MocapBasePose with
names from the data descriptions; malformed packets are rejected, counted and logged, and the
service goes on; --max-rate-hz decimates; no frames: "degraded". As a process
(``python -m services.mocap``): the NatNet 4.1 unicast handshake, frames sent to the command
socket as Motive does, y-up converted, keep-alives, a clean exit.
"""

from __future__ import annotations

import logging
import math
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest
import yaml

from schemas import HumanDetections, MocapBasePose, ServiceHeartbeat
from services.mocap.config import MocapConfig
from services.mocap.natnet_source import NatNetSource
from services.mocap.service import MocapService
from tests.services.mocap.natnet_kit import (
    KEEPALIVE,
    RB,
    FakeMotive,
    FrameSpec,
    frame_packet,
    free_udp_port,
)
from tests.testkit import Inbox, stop_process, wait_for

REPO = Path(__file__).resolve().parents[3]
SIN, COS = math.sin(math.radians(15)), math.cos(math.radians(15))
ROBOT_Q = (0.0, SIN, 0.0, COS)  # +30 deg about Motive's y (up)


def people_frame(number: int, x_a: float) -> FrameSpec:
    return FrameSpec(
        number=number,
        rigid_bodies=[RB(1, (x_a, 1.7, -2.0)), RB(2, (0.5, 1.6, 0.5), tracked=False), RB(9, (-1.0, 0.3, 2.0), ROBOT_Q)],
        skeletons={7: [RB(0x70001, (3.0, 1.0, 0.5)), RB(0x70002, (3.0, 1.3, 0.5))]},
    )  # fmt: skip


def positions(msg: HumanDetections) -> list[tuple[float, float]]:
    return sorted((round(d.position[0], 4), round(d.position[1], 4)) for d in msg.detections)


def send_until(motive: FakeMotive, packet: bytes, to, predicate, timeout_s: float = 20.0) -> bool:
    """Send ``packet`` again each time ``predicate`` is still false (the subscriber may not be matched yet)."""

    def step() -> bool:
        if predicate():
            return True
        motive.send(packet, to)
        return wait_for(predicate, timeout_s=0.05)

    return wait_for(step, timeout_s=timeout_s, poll_s=0.0)


@pytest.fixture
def motive30():
    motive = FakeMotive((3, 0), {1: "person_a", 2: "person_b", 9: "stretch"}, {7: "walker"})
    yield motive
    motive.close()


def test_natnet_frames_become_detections_and_bad_packets_are_rejected(nodes, motive30, caplog):
    data_port = free_udp_port()
    config = MocapConfig.model_validate({
        "source": "natnet", "robot": {"body": "stretch"}, "stale_after_s": 0.3,
        "natnet": {"server": "127.0.0.1", "local": "127.0.0.1", "multicast": None, "command_port": motive30.port,
                   "data_port": data_port},
    })  # fmt: skip
    node, listener = nodes("mocap", reject_log_s=0.0), nodes("listener")
    detections, poses = Inbox(), Inbox()
    listener.subscribe(HumanDetections, detections)
    listener.subscribe(MocapBasePose, poses)
    caplog.set_level(logging.INFO, logger="sm2ith")
    service = MocapService(node, config, NatNetSource(config.natnet))
    thread = threading.Thread(target=service.run_source, daemon=True)
    thread.start()
    assert motive30.connected.wait(10) and motive30.described.wait(10)
    to_data = ("127.0.0.1", data_port)

    def seen(x: float):
        return lambda: any(positions(m) == sorted([(3.0, -0.5), (x, 2.0)]) for m in detections.snapshot())

    assert send_until(motive30, frame_packet((3, 0), people_frame(1, 1.0)), to_data, seen(1.0))
    assert wait_for(lambda: len(poses) >= 1)
    pose = poses.items[-1]
    assert pose.body == "stretch" and pose.pose == pytest.approx([-1.0, -2.0, math.radians(30)], abs=1e-6)
    assert pose.height == pytest.approx(0.3, abs=1e-6) and detections.items[-1].frame == "world"
    assert wait_for(lambda: "state degraded -> running" in caplog.text)
    assert "not tracked (occluded) " in service.detail()

    motive30.send(b"\x07\x00\x10\x00garbage", to_data)  # header says 16 bytes, 7 follow
    motive30.send(frame_packet((3, 0), people_frame(2, 9.0))[:-6], to_data)  # truncated, header wrong
    good = bytearray(frame_packet((3, 0), people_frame(3, 9.0)))
    good[-4:] = b"\x05\x00\x00\x00"  # end-of-data tag
    motive30.send(bytes(good), to_data)
    key = f"natnet/127.0.0.1:{motive30.port}"
    assert wait_for(lambda: node.stats.snapshot()[1].get(key) == 3)
    assert "end-of-data tag is 5, expected 0" in caplog.text and "header says 16 payload bytes" in caplog.text
    assert send_until(motive30, frame_packet((3, 0), people_frame(4, 2.0)), to_data, seen(2.0))  # still running
    assert not any(x == 9.0 for m in detections.snapshot() for x, _ in positions(m))

    assert wait_for(lambda: node.state == "degraded")  # no more frames
    assert "no frame for" in node.heartbeat().detail
    node.stop()
    thread.join(5)
    assert not thread.is_alive() and service.failure is None


def test_max_rate_decimates_frames(nodes, motive30):
    data_port = free_udp_port()
    config = MocapConfig.model_validate({
        "source": "natnet", "max_rate_hz": 0.001,
        "natnet": {"server": "127.0.0.1", "local": "127.0.0.1", "multicast": None, "command_port": motive30.port,
                   "data_port": data_port, "version": "3.0"},
    })  # fmt: skip
    node, listener = nodes("mocap"), nodes("listener")
    detections = Inbox()
    listener.subscribe(HumanDetections, detections)
    service = MocapService(node, config, NatNetSource(config.natnet))
    threading.Thread(target=service.run_source, daemon=True).start()
    assert motive30.described.wait(10)
    packet = frame_packet((3, 0), people_frame(1, 1.0))
    assert send_until(motive30, packet, ("127.0.0.1", data_port), lambda: len(detections) >= 1)
    read = service.frames
    for _ in range(20):
        motive30.send(packet, ("127.0.0.1", data_port))
    assert wait_for(lambda: service.frames >= read + 20)
    assert len(detections) == 1 and service.published == 1


def test_the_service_process_on_natnet_41_unicast(router_endpoint, nodes, tmp_path):
    motive = FakeMotive((4, 1), {11: "person_a", 12: "person_b", 20: "robot"})
    config = tmp_path / "natnet.yaml"
    config.write_text(yaml.safe_dump({
        "source": "natnet", "robot": {"body": "robot"},
        "natnet": {"server": "192.0.2.1", "local": "127.0.0.1", "multicast": "239.255.42.99", "command_port": 1,
                   "data_port": free_udp_port(), "keepalive_s": 0.2},
    }))  # fmt: skip
    listener = nodes("listener")
    detections, poses, beats = Inbox(), Inbox(), Inbox()
    listener.subscribe(HumanDetections, detections)
    listener.subscribe(MocapBasePose, poses)
    listener.subscribe(ServiceHeartbeat, beats, "mocap")
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.mocap", "--config", str(config), "--connect", router_endpoint,
         "--server", "127.0.0.1", "--command-port", str(motive.port), "--multicast-group", "off",
         "--heartbeat-s", "0.2"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip
    try:
        assert motive.connected.wait(30) and motive.described.wait(30), stop_process(proc)
        spec = FrameSpec(rigid_bodies=[RB(11, (1.0, 1.7, -2.0)), RB(12, (-3.0, 1.7, 1.5)), RB(20, (0.0, 0.4, 0.0))])
        expected = [(-3.0, -1.5), (1.0, 2.0)]
        assert send_until(motive, frame_packet((4, 1), spec), None,
                          lambda: any(positions(m) == expected for m in detections.snapshot()), 30), stop_process(proc)
        assert wait_for(lambda: len(poses) >= 1) and poses.items[-1].pose == pytest.approx([0.0, 0.0, 0.0])
        motive.send(frame_packet((3, 0), spec))  # a 3.0 frame where 4.1 is spoken: malformed
        assert wait_for(lambda: any(sum(b.rx_rejected.values()) == 1 for b in beats.snapshot()))
        assert wait_for(lambda: KEEPALIVE in motive.received)  # unicast keep-alive
        assert proc.poll() is None
    finally:
        output = stop_process(proc)
        motive.close()
    assert proc.returncode == 0, output
    assert "NatNet: server Motive 3.1.0.0, NatNet 4.1.0.0, reading bitstream 4.1" in output
    assert "rejected a packet from natnet/127.0.0.1" in output


def test_a_bad_config_exits_2_with_the_reason(router_endpoint, tmp_path):
    config = tmp_path / "bad.yaml"
    config.write_text("source: natnet\nnatnet: {data_port: 0}\n")
    result = subprocess.run([sys.executable, "-m", "services.mocap", "--config", str(config), "--connect",
                             router_endpoint], capture_output=True, text=True, timeout=60, cwd=REPO)  # fmt: skip
    assert result.returncode == 2
    assert "natnet.data_port: Input should be greater than or equal to 1" in result.stderr
    assert "Traceback" not in result.stderr
