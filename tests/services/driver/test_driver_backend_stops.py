"""Robot-side stops: what stops each real robot when the driver process hangs (issue 15). The SDKs are
faked at the hardware boundary (tests/services/driver/hardware_fakes.py) with the robot's own watchdog
modelled on a manual clock; the backends must arm it on connect, feed it only from the command path
(never a keep-alive thread, which would keep a hung driver's last command alive) and say clearly when
it fired."""

from __future__ import annotations

import threading

import pytest

import robots
from services.driver.backends.base import BackendUnavailable
from services.driver.backends.ridgeback_ur10 import RidgebackUR10Backend, connect_ridgeback_ur10
from services.driver.backends.stretch import StretchBackend, connect_stretch, enable_velocity_watchdogs
from services.driver.backends.ur_arm import ArmRefused, rtde_watchdog_hz
from services.driver.driver import Driver
from tests.services.driver.test_driver_backends import odometry_payload, peer_session
from tests.services.driver.hardware_fakes import (
    FIRMWARE_WATCHDOG_S, Clock, FakeBase, FakeStretchRobot, FakeURControl, FakeURReceive, stretch_body_module,
)  # fmt: skip

MS = 1_000_000
ARM_NU = [0.0, 0.0, 0.0, 0.1, -0.2, 0.3, 0.0, 0.0, 0.1]


def ur_backend(clock: Clock, **kwargs):
    rtde_c, rtde_r, base = FakeURControl(clock, **kwargs), FakeURReceive(), FakeBase()
    backend = RidgebackUR10Backend(robots.get_robot("ridgeback_ur10"), base, rtde_c, rtde_r, (0.0, 0.0, 0.0))
    return backend, rtde_c, rtde_r, base


# ---------------------------------------------------------------- UR10: the controller's RTDE watchdog
def test_rtde_watchdog_window_is_ten_ticks_and_never_under_the_monitor_reaction_time():
    assert rtde_watchdog_hz(100.0) == pytest.approx(10.0)  # the driver's default tick: 0.1 s
    assert rtde_watchdog_hz(500.0) == pytest.approx(10.0)  # never a window under 0.1 s
    assert rtde_watchdog_hz(20.0) == pytest.approx(2.0)  # a slow driver: ten of its periods
    with pytest.raises(ValueError, match="positive"):
        rtde_watchdog_hz(0.0)


def test_the_watchdog_is_armed_once_before_any_motion_and_kicked_with_every_command():
    clock = Clock()
    backend, rtde_c, _, _ = ur_backend(clock)
    assert rtde_c.log == [("setWatchdog", pytest.approx(10.0))]
    for _ in range(5):
        clock.t += 0.01
        backend.send_velocity(ARM_NU)
    backend.stop()
    names = [entry[0] for entry in rtde_c.log]
    assert names == ["setWatchdog"] + ["speedJ", "kickWatchdog"] * 5 + ["speedStop", "kickWatchdog"]
    assert rtde_c.log[-2] == ("speedStop", pytest.approx(2.16))  # the deceleration: the smallest arm limit
    assert rtde_c.program_running and not rtde_c.watchdog_fired


def test_a_hung_driver_is_stopped_by_the_controller_and_the_backend_then_says_so():
    clock = Clock()
    threads_before = set(threading.enumerate())
    backend, rtde_c, _, _ = ur_backend(clock)
    for _ in range(10):
        rtde_c.advance(0.01)
        backend.send_velocity(ARM_NU)
    assert set(threading.enumerate()) == threads_before  # no keep-alive thread could feed the watchdog
    assert rtde_c.input_threads == {threading.get_ident()}  # every input came from the command path
    rtde_c.advance(0.09)  # a stall shorter than the window: the arm keeps going
    backend.send_velocity(ARM_NU)
    assert rtde_c.program_running
    rtde_c.advance(0.11)  # the driver hangs: nothing is sent, the controller stops the program itself
    assert rtde_c.watchdog_fired and not rtde_c.program_running
    with pytest.raises(ArmRefused, match="RTDE watchdog fired"):
        backend.send_velocity(ARM_NU)


def test_the_driver_reports_a_fault_after_the_controller_stopped_the_arm():
    clock = Clock()
    backend, rtde_c, _, _ = ur_backend(clock)
    driver = Driver(robots.get_robot("ridgeback_ur10"), backend, watchdog_s=0.3)
    driver.tick(0)
    rtde_c.advance(0.01)
    assert driver.tick(10 * MS).state.mode != "fault"
    rtde_c.advance(0.2)  # the driver process stalls for 0.2 s
    result = driver.tick(20 * MS)
    assert result.state.mode == "fault"
    assert "RTDE watchdog fired" in result.safety.reason


def test_close_decelerates_then_ends_the_program_and_commands_nothing_after():
    clock = Clock()
    backend, rtde_c, rtde_r, base = ur_backend(clock)
    backend.send_velocity(ARM_NU)
    backend.close()
    names = [entry[0] for entry in rtde_c.log]
    assert names[-4:] == ["speedStop", "kickWatchdog", "stopScript", "disconnect"]
    assert rtde_c.log[-4] == ("speedStop", pytest.approx(backend.arm_acceleration))
    assert rtde_r.disconnected and base.closed
    logged = len(rtde_c.log)
    with pytest.raises(ArmRefused, match="closed"):
        backend.arm.speed([0.0] * 6)
    backend.arm.stop()
    assert len(rtde_c.log) == logged


def test_a_controller_refusing_the_watchdog_is_unavailable_not_driven():
    with pytest.raises(BackendUnavailable, match="did not accept the RTDE watchdog"):
        ur_backend(Clock(), accept_watchdog=False)


def test_connect_sizes_the_watchdog_from_the_tick_rate_and_releases_everything_on_refusal():
    payload = odometry_payload(0.0, 0.0, 0.2, 0.0, 0.0, 0.0)
    made: list[FakeURControl] = []
    receivers: list[FakeURReceive] = []

    def importer(name, accept=True):
        if name == "rtde_control":
            return type("m", (), {"RTDEControlInterface": staticmethod(
                lambda ip: made.append(FakeURControl(Clock(), accept_watchdog=accept)) or made[-1])})
        return type("m", (), {"RTDEReceiveInterface": staticmethod(
            lambda ip: receivers.append(FakeURReceive()) or receivers[-1])})  # fmt: skip

    session = peer_session()
    done = threading.Event()

    def publish_odometry():
        while not done.is_set():
            session.put("stops/odom", payload)
            done.wait(0.02)

    publisher = threading.Thread(target=publish_odometry, daemon=True)
    publisher.start()
    try:
        robot = robots.get_robot("ridgeback_ur10")
        backend = connect_ridgeback_ur10(robot, (0, 0, 0), session, ur_ip="10.0.0.1", cmd_vel_key="stops/cmd_vel",
                                         odom_key="stops/odom", control_rate_hz=20.0, importer=importer)  # fmt: skip
        assert made[-1].log[0] == ("setWatchdog", pytest.approx(2.0))
        backend.close()
        with pytest.raises(BackendUnavailable, match="did not accept the RTDE watchdog"):
            connect_ridgeback_ur10(robot, (0, 0, 0), session, ur_ip="10.0.0.1", cmd_vel_key="stops/cmd_vel",
                                   odom_key="stops/odom", importer=lambda n: importer(n, accept=False))  # fmt: skip
        assert ("disconnect",) in made[-1].log and receivers[-1].disconnected
    finally:
        done.set()
        publisher.join()
        session.close()


# ---------------------------------------------------------------- Stretch 3: the steppers' firmware watchdog
def test_connect_turns_on_every_stepper_velocity_watchdog_in_the_firmware():
    hw = FakeStretchRobot(Clock())
    assert {name: s.firmware_gains["enable_vel_watchdog"] for name, s in hw.steppers().items()} == \
        {"left_wheel": 1, "right_wheel": 1, "lift": 0, "arm": 0}  # fmt: skip
    backend = connect_stretch(robots.get_robot("stretch3"), (0, 0, 0), importer=lambda name: stretch_body_module(hw))
    assert isinstance(backend, StretchBackend)
    for name, stepper in hw.steppers().items():
        assert stepper.firmware_gains["enable_vel_watchdog"] == 1, name
        assert stepper.firmware_gains["pKp_d"] == 8.0, name  # the other gains are kept
    assert enable_velocity_watchdogs(hw) == []  # a second time: nothing left to switch on


def test_a_hung_driver_leaves_the_steppers_to_their_firmware_watchdog():
    clock = Clock()
    hw = FakeStretchRobot(clock)
    threads_before = set(threading.enumerate())
    backend = connect_stretch(robots.get_robot("stretch3"), (0, 0, 0), importer=lambda name: stretch_body_module(hw))
    for _ in range(10):
        hw.advance(0.01)
        backend.send_velocity([0.2, 0.1, 0.05, -0.1, 0.3, 0.0, 0.0])
    assert set(threading.enumerate()) == threads_before  # nothing pushes commands behind the driver's back
    assert {name: s.mode for name, s in hw.steppers().items()} == dict.fromkeys(hw.steppers(), "velocity")
    pushes = hw.pushes
    hw.advance(FIRMWARE_WATCHDOG_S - 0.05)  # a stall under 1 s: the joints keep their rates
    assert all(s.mode == "velocity" for s in hw.steppers().values())
    hw.advance(0.1)  # the driver hangs: after 1 s without a command every stepper is in its safety mode
    assert hw.pushes == pushes
    assert {name: (s.mode, s.v) for name, s in hw.steppers().items()} == \
        dict.fromkeys(hw.steppers(), ("safety", 0.0))  # fmt: skip
    assert hw.end_of_arm.joints["wrist_yaw"].rate == 0.3  # the wrist servos have no such timeout (documented)


def test_a_stretch_body_without_set_gains_is_not_driven():
    hw = FakeStretchRobot(Clock(), with_set_gains=False)
    with pytest.raises(BackendUnavailable, match=r"no Stepper.set_gains .*pip install \.\[stretch\]"):
        connect_stretch(robots.get_robot("stretch3"), (0, 0, 0), importer=lambda name: stretch_body_module(hw))
    assert hw.stopped


@pytest.mark.parametrize("failure", [KeyError("HELLO_FLEET_PATH"), SystemExit(1)])
def test_stretch_body_without_its_fleet_files_is_a_clear_unavailable(failure, monkeypatch):
    # stretch_body reads $HELLO_FLEET_PATH/$HELLO_FLEET_ID at import: a KeyError without the variables, and
    # sys.exit(1) ("Calibration directory missing") without the directory, which must not end the driver
    monkeypatch.setenv("HELLO_FLEET_PATH", "/nonexistent/stretch_user")
    monkeypatch.delenv("HELLO_FLEET_ID", raising=False)

    def importer(name):
        raise failure

    with pytest.raises(BackendUnavailable) as exc:
        connect_stretch(robots.get_robot("stretch3"), (0, 0, 0), importer=importer)
    text = str(exc.value)
    assert "HELLO_FLEET_PATH='/nonexistent/stretch_user'" in text and "HELLO_FLEET_ID=None" in text
    assert "calibration" in text


# ---------------------------------------------------------------- install hints name the extras
def test_missing_sdks_name_the_project_extras():
    def missing(name):
        raise ModuleNotFoundError(f"No module named '{name.split('.')[0]}'")

    with pytest.raises(BackendUnavailable, match=r"pip install \.\[stretch\]"):
        connect_stretch(robots.get_robot("stretch3"), (0, 0, 0), importer=missing)
    with pytest.raises(BackendUnavailable, match=r"pip install \.\[ur\]"):
        connect_ridgeback_ur10(robots.get_robot("ridgeback_ur10"), (0, 0, 0), None, ur_ip="10.0.0.1",
                               importer=missing)  # fmt: skip
