"""Hardware backends: their command/state conversions at the hardware boundary (fake hardware objects),
the ROS 2 wire format (checked against rosbags' independent CDR implementation), and the clear
failure when a package or the hardware is missing."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from rosbags.typesys import Stores, get_typestore

import robots
from services.driver.backends.base import Backend, BackendUnavailable
from services.driver.backends.odometry import OdometryAnchor
from services.driver.backends.ridgeback_ur10 import RidgebackUR10Backend, ZenohRosBase, connect_ridgeback_ur10
from services.driver.backends.ros2_cdr import CdrError, Odometry, decode_odometry, encode_twist
from services.driver.backends.stretch import StretchBackend, connect_stretch

REPO = Path(__file__).resolve().parents[3]
TYPES = get_typestore(Stores.ROS2_HUMBLE)
TWIST, ODOM = "geometry_msgs/msg/Twist", "nav_msgs/msg/Odometry"


# ---------------------------------------------------------------- fake hardware
class FakeJoint:
    def __init__(self, pos=0.0, vel=0.0):
        self.status = {"pos": pos, "vel": vel}
        self.commands: list[float] = []

    def set_velocity(self, v, *args, **kwargs):
        self.commands.append(v)


class FakeBase:
    def __init__(self):
        self.status = {"x": 0.0, "y": 0.0, "theta": 0.0, "x_vel": 0.0, "theta_vel": 0.0}
        self.commands: list[tuple[float, float]] = []

    def set_velocity(self, v_m, w_r, *args, **kwargs):
        self.commands.append((v_m, w_r))


class FakeEndOfArm:
    def __init__(self):
        self.joints = {name: FakeJoint() for name in ("wrist_yaw", "wrist_pitch", "wrist_roll")}

    def get_joint(self, name):
        return self.joints[name]


class FakeStretchRobot:
    """The part of ``stretch_body.robot.Robot`` the backend uses."""

    def __init__(self, starts=True, homed=True):
        self.base, self.lift, self.arm, self.end_of_arm = FakeBase(), FakeJoint(0.6), FakeJoint(0.1), FakeEndOfArm()
        self.pushes = 0
        self.stopped = False
        self._starts, self._homed = starts, homed

    def startup(self):
        return self._starts

    def is_homed(self):
        return self._homed

    def push_command(self):
        self.pushes += 1

    def stop(self):
        self.stopped = True


class FakeRtdeControl:
    def __init__(self):
        self.calls = []
        self.watchdog_hz, self.kicks = None, 0

    def setWatchdog(self, min_frequency):
        self.watchdog_hz = min_frequency
        return True

    def kickWatchdog(self):
        self.kicks += 1
        return True

    def speedJ(self, qd, acceleration, time):
        self.calls.append(("speedJ", list(qd), acceleration, time))
        return True

    def speedStop(self, a):
        self.calls.append(("speedStop", a))
        return True

    def stopScript(self):
        self.calls.append(("stopScript",))

    def disconnect(self):
        self.calls.append(("disconnect",))


class FakeRtdeReceive:
    def __init__(self, q, qd):
        self.q, self.qd = q, qd

    def getActualQ(self):
        return list(self.q)

    def getActualQd(self):
        return list(self.qd)

    def disconnect(self):
        pass


class FakeRosBase:
    """Stands in for :class:`ZenohRosBase`: records the Twist payloads, returns a set odometry."""

    def __init__(self, odom: Odometry):
        self.odom = odom
        self.payloads: list[bytes] = []

    def latest_odometry(self):
        return self.odom

    def send_twist(self, payload):
        self.payloads.append(payload)

    def close(self):
        pass


def odometry(x=0.0, y=0.0, yaw=0.0, linear=(0.0, 0.0, 0.0), angular=(0.0, 0.0, 0.0)) -> Odometry:
    return Odometry(0, "odom", x, y, yaw, tuple(linear), tuple(angular))


def twist_of(payload: bytes):
    msg = TYPES.deserialize_cdr(payload, TWIST)
    return (msg.linear.x, msg.linear.y, msg.linear.z), (msg.angular.x, msg.angular.y, msg.angular.z)


def odometry_payload(x, y, yaw, vx_body, vy_body, wz, frame="odom") -> bytes:
    T = TYPES.types
    stamp = T["builtin_interfaces/msg/Time"](sec=12, nanosec=345)
    header = T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
    )
    twist = T["geometry_msgs/msg/Twist"](
        linear=T["geometry_msgs/msg/Vector3"](x=vx_body, y=vy_body, z=0.0),
        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=wz),
    )
    msg = T[ODOM](
        header=header, child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.arange(36, dtype=float)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )  # fmt: skip
    return bytes(TYPES.serialize_cdr(msg, ODOM))


# ---------------------------------------------------------------- Stretch
def test_stretch_commands_reach_each_joint_through_stretch_body_calls():
    robot = robots.get_robot("stretch3")
    hw = FakeStretchRobot()
    backend = StretchBackend(robot, hw, start_pose=(0.0, 0.0, 0.0))
    assert isinstance(backend, Backend)
    backend.send_velocity([0.2, -0.5, 0.1, -0.3, 1.0, -2.0, 3.0])
    assert hw.base.commands == [(0.2, -0.5)]
    assert hw.lift.commands == [0.1] and hw.arm.commands == [-0.3]
    assert [hw.end_of_arm.joints[n].commands for n in ("wrist_yaw", "wrist_pitch", "wrist_roll")] == [[1.0], [-2.0], [3.0]]
    assert hw.pushes == 1
    with pytest.raises(ValueError, match="expected 7 values"):
        backend.send_velocity([0.0] * 6)
    backend.close()
    assert hw.base.commands[-1] == (0.0, 0.0) and hw.stopped


def test_stretch_state_is_anchored_at_the_start_pose_with_continuous_yaw():
    robot = robots.get_robot("stretch3")
    hw = FakeStretchRobot()
    backend = StretchBackend(robot, hw, start_pose=(1.0, 2.0, math.pi / 2))
    hw.base.status.update(x=0.3, y=-0.1, theta=0.2)  # odometry wherever the robot was switched on
    q, nu = backend.read_state()
    np.testing.assert_allclose(q[:3], [1.0, 2.0, math.pi / 2])
    np.testing.assert_allclose(q[3:], [0.6, 0.1, 0.0, 0.0, 0.0])
    # 1 m forward in the odometry frame (along its theta = 0.2) is 1 m along +y in the world
    hw.base.status.update(x=0.3 + math.cos(0.2), y=-0.1 + math.sin(0.2), x_vel=0.25, theta_vel=-0.1)
    hw.lift.status.update(pos=0.7, vel=0.05)
    q, nu = backend.read_state()
    np.testing.assert_allclose(q[:3], [1.0, 3.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(nu[:3], [0.25, -0.1, 0.05])
    # stretch_body reports theta in [0, 2 pi): crossing 0 must not make yaw jump by 2 pi
    hw.base.status.update(theta=2 * math.pi - 0.1)
    q, _ = backend.read_state()
    assert q[2] == pytest.approx(math.pi / 2 - 0.3)


def test_stretch_missing_package_fails_with_how_to_install():
    def no_stretch_body(name):
        raise ModuleNotFoundError(f"No module named '{name.split('.')[0]}'")

    with pytest.raises(BackendUnavailable) as exc:
        connect_stretch(robots.get_robot("stretch3"), (0, 0, 0), importer=no_stretch_body)
    text = str(exc.value)
    assert "hello-robot-stretch-body" in text and "pip install" in text and "on the Stretch" in text


@pytest.mark.parametrize("starts, homed, expected", [(False, True, "no working Stretch hardware"),
                                                      (True, False, "not homed")])  # fmt: skip
def test_stretch_missing_or_unready_hardware_fails_clearly(starts, homed, expected):
    fake = FakeStretchRobot(starts=starts, homed=homed)
    module = type("stretch_body_robot", (), {"Robot": staticmethod(lambda: fake)})
    with pytest.raises(BackendUnavailable, match=expected):
        connect_stretch(robots.get_robot("stretch3"), (0, 0, 0), importer=lambda name: module)
    assert fake.stopped


# ---------------------------------------------------------------- Ridgeback + UR10
def ridgeback(odom: Odometry, start=(0.0, 0.0, 0.0)):
    robot = robots.get_robot("ridgeback_ur10")
    base = FakeRosBase(odom)
    rtde_c = FakeRtdeControl()
    rtde_r = FakeRtdeReceive(q=[0.1, -1.5, 1.5, -1.5, -1.5, 0.0], qd=[0.01, 0.02, 0.03, 0.04, 0.05, 0.06])
    return RidgebackUR10Backend(robot, base, rtde_c, rtde_r, start), base, rtde_c


def test_ridgeback_world_velocity_is_rotated_into_the_body_frame_of_cmd_vel():
    backend, base, rtde_c = ridgeback(odometry(yaw=0.0), start=(0.0, 0.0, math.pi / 2))
    backend.read_state()  # the base faces +y in the world
    backend.send_velocity([1.0, 0.0, 0.3, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    linear, angular = twist_of(base.payloads[-1])  # decoded by rosbags, not by our code
    np.testing.assert_allclose(linear, [0.0, -1.0, 0.0], atol=1e-12)  # world +x is the robot's right
    np.testing.assert_allclose(angular, [0.0, 0.0, 0.3])
    assert rtde_c.calls[-1] == ("speedJ", [0.1, 0.2, 0.3, 0.4, 0.5, 0.6], pytest.approx(2.16), 0.0)


def test_ridgeback_state_rotates_the_odometry_twist_into_the_world_frame():
    odom = odometry(x=5.0, y=5.0, yaw=0.0, linear=(0.5, 0.2, 0.0), angular=(0.0, 0.0, -0.1))
    backend, _, _ = ridgeback(odom, start=(1.0, -1.0, math.pi / 2))
    q, nu = backend.read_state()
    np.testing.assert_allclose(q[:3], [1.0, -1.0, math.pi / 2])
    np.testing.assert_allclose(q[3:], [0.1, -1.5, 1.5, -1.5, -1.5, 0.0])
    np.testing.assert_allclose(nu[:3], [-0.2, 0.5, -0.1], atol=1e-12)  # body (0.5, 0.2) at yaw 90 deg
    np.testing.assert_allclose(nu[3:], [0.01, 0.02, 0.03, 0.04, 0.05, 0.06])


def test_ridgeback_stop_zeroes_the_base_and_stops_the_arm():
    backend, base, rtde_c = ridgeback(odometry())
    backend.close()
    linear, angular = twist_of(base.payloads[-1])
    assert linear == (0.0, 0.0, 0.0) and angular == (0.0, 0.0, 0.0)
    names = [c[0] for c in rtde_c.calls]
    assert names[:2] == ["speedStop", "stopScript"] and "disconnect" in names


def test_ridgeback_missing_ur_rtde_fails_with_how_to_install():
    def no_rtde(name):
        raise ModuleNotFoundError(f"No module named '{name}'")

    with pytest.raises(BackendUnavailable) as exc:
        connect_ridgeback_ur10(robots.get_robot("ridgeback_ur10"), (0, 0, 0), session=None, ur_ip="10.0.0.1",
                               importer=no_rtde)  # fmt: skip
    assert "ur-rtde" in str(exc.value) and "pip install ur-rtde" in str(exc.value)


def peer_session() -> zenoh.Session:
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("connect/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


def test_ridgeback_without_odometry_fails_clearly_and_the_zenoh_base_speaks_cdr():
    session = peer_session()
    try:
        fake_rtde = type("m", (), {})
        with pytest.raises(BackendUnavailable, match="no Ridgeback odometry on Zenoh key 'odom'"):
            connect_ridgeback_ur10(robots.get_robot("ridgeback_ur10"), (0, 0, 0), session, ur_ip="10.0.0.1",
                                   odom_timeout_s=0.2, importer=lambda name: fake_rtde)  # fmt: skip

        base = ZenohRosBase(session, "test/cmd_vel", "test/odom")
        got: list[bytes] = []
        arrived = threading.Event()
        sub = session.declare_subscriber("test/cmd_vel", lambda s: (got.append(s.payload.to_bytes()), arrived.set()))
        session.put("test/odom", b"\x00\x01\x00\x00garbage")  # counted, not fatal
        session.put("test/odom", odometry_payload(1.5, -2.0, 0.7, 0.3, 0.1, 0.2))
        assert base.wait_for_odometry(2.0)
        odom = base.latest_odometry()
        assert (odom.x, odom.y, odom.frame_id) == (1.5, -2.0, "odom")
        assert odom.yaw == pytest.approx(0.7) and odom.linear == (0.3, 0.1, 0.0) and odom.angular[2] == 0.2
        assert odom.stamp_ns == 12_000_000_345 and base.bad_odometry == 1
        base.send_twist(encode_twist((0.1, 0.2, 0.0), (0.0, 0.0, -0.3)))
        assert arrived.wait(2.0)
        assert twist_of(got[0]) == ((0.1, 0.2, 0.0), (0.0, 0.0, -0.3))
        sub.undeclare()
        base.close()
    finally:
        session.close()


def test_cdr_codec_matches_rosbags_and_rejects_garbage():
    for yaw in (-3.0, -0.5, 0.0, 1.2, 3.1):
        odom = decode_odometry(odometry_payload(0.1, 0.2, yaw, -0.4, 0.0, 0.9, frame="a_longer_frame_name"))
        assert odom.yaw == pytest.approx(yaw) and odom.linear[0] == -0.4 and odom.frame_id == "a_longer_frame_name"
    assert bytes(TYPES.serialize_cdr(TYPES.deserialize_cdr(encode_twist((1, 2, 3), (4, 5, 6)), TWIST), TWIST)) == \
        encode_twist((1, 2, 3), (4, 5, 6))  # fmt: skip
    with pytest.raises(CdrError):
        decode_odometry(b"\x00\x01\x00\x00" + b"\x01" * 10)
    with pytest.raises(CdrError):
        decode_odometry(b"\x01\x00\x00\x00" + bytes(400))  # big endian: not what the bridge sends
    with pytest.raises(ValueError):
        encode_twist((float("nan"), 0, 0), (0, 0, 0))


def test_odometry_anchor_keeps_the_odometry_shape():
    anchor = OdometryAnchor((2.0, 1.0, 0.0))
    assert anchor.to_world(10.0, 10.0, math.pi) == pytest.approx((2.0, 1.0, 0.0))
    # the odometry base drove 1 m along its heading (pi): in the world that is 1 m along +x
    assert anchor.to_world(9.0, 10.0, math.pi) == pytest.approx((3.0, 1.0, 0.0))


# ---------------------------------------------------------------- the service fails cleanly
@pytest.mark.parametrize("backend, robot, needs", [("stretch", "stretch3", "hello-robot-stretch-body"),
                                                   ("ridgeback_ur10", "ridgeback_ur10", "ur-rtde")])  # fmt: skip
def test_driver_service_without_its_hardware_package_exits_3_with_a_message(backend, robot, needs, free_port):
    env = {k: v for k, v in os.environ.items() if not k.startswith("SM2ITH_")}
    cmd = [sys.executable, "-m", "services.driver", "--robot", robot, "--backend", backend, "--mode", "peer",
           "--listen", f"tcp/127.0.0.1:{free_port()}", "--odom-timeout-s", "0.2"]  # fmt: skip
    started = time.monotonic()
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3, proc.stderr
    assert needs in proc.stderr and "cannot start" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    print(f"{backend}: failed cleanly in {time.monotonic() - started:.1f} s")


def test_driver_service_rejects_a_robot_the_backend_cannot_drive(free_port):
    cmd = [sys.executable, "-m", "services.driver", "--robot", "ridgeback_ur10", "--backend", "stretch",
           "--mode", "peer", "--listen", f"tcp/127.0.0.1:{free_port()}"]  # fmt: skip
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "--backend stretch drives stretch3, not ridgeback_ur10" in proc.stderr
    assert "Traceback" not in proc.stderr
