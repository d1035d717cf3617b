"""Stand-ins for the robot SDKs at the hardware boundary, each with the robot-side stop modelled on a manual
clock (no wall time): ur_rtde's ``RTDEControlInterface`` with the controller's RTDE watchdog, and
stretch_body's ``Robot`` with the hello-stepper boards' firmware velocity watchdog. Only the SDK surface
the backends use; the behaviour follows the vendors' sources cited in the backends' docstrings."""

from __future__ import annotations

import threading

from services.driver.backends.ros2_cdr import Odometry


class Clock:
    def __init__(self) -> None:
        self.t = 0.0


# ---------------------------------------------------------------- ur_rtde
class FakeURControl:
    """``rtde_control.RTDEControlInterface``: every call is an RTDE input package; with the watchdog armed, a
    gap longer than ``1 / min_frequency`` stops the program, after which commands return False."""

    def __init__(self, clock: Clock, accept_watchdog: bool = True) -> None:
        self.clock, self.accept_watchdog = clock, accept_watchdog
        self.log: list[tuple] = []
        self.input_threads: set[int] = set()
        self.watchdog_hz: float | None = None
        self.program_running, self.watchdog_fired = True, False
        self._last_input = clock.t

    def advance(self, dt_s: float) -> None:
        self.clock.t += dt_s
        self._check()

    def _check(self) -> None:
        if self.watchdog_hz and self.program_running and self.clock.t - self._last_input > 1.0 / self.watchdog_hz:
            self.program_running, self.watchdog_fired = False, True

    def _input(self, *entry) -> bool:
        self._check()
        self._last_input = self.clock.t
        self.input_threads.add(threading.get_ident())
        self.log.append(entry)
        return self.program_running

    def setWatchdog(self, min_frequency):
        self._input("setWatchdog", min_frequency)
        if self.accept_watchdog:
            self.watchdog_hz = min_frequency
        return self.accept_watchdog

    def kickWatchdog(self):
        return self._input("kickWatchdog")

    def speedJ(self, qd, acceleration, time):
        return self._input("speedJ", list(qd), acceleration, time)

    def speedStop(self, a=10.0):
        return self._input("speedStop", a)

    def stopScript(self):
        self._input("stopScript")
        self.program_running, self.watchdog_hz = False, None  # watchdogs go with the program

    def disconnect(self):
        self.log.append(("disconnect",))


class FakeURReceive:
    def __init__(self) -> None:
        self.q, self.qd = [0.1, -1.5, 1.5, -1.5, -1.5, 0.0], [0.0] * 6
        self.disconnected = False

    def getActualQ(self):
        return list(self.q)

    def getActualQd(self):
        return list(self.qd)

    def disconnect(self):
        self.disconnected = True


class FakeBase:
    """Stands in for ``ZenohRosBase``."""

    def __init__(self) -> None:
        self.odom = Odometry(0, "odom", 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.payloads: list[bytes] = []
        self.closed = False

    def latest_odometry(self):
        return self.odom

    def send_twist(self, payload):
        self.payloads.append(payload)

    def close(self):
        self.closed = True


# ---------------------------------------------------------------- stretch_body
#: Stretch 3's stock ``enable_vel_watchdog`` gains (stretch_body robot_params_SE3): wheels on, arm and lift off.
STOCK_VEL_WATCHDOG = {"left_wheel": 1, "right_wheel": 1, "lift": 0, "arm": 0}
FIRMWARE_WATCHDOG_S = 1.0


class FakeStepper:
    """``stretch_body.stepper.Stepper`` with the board: gains reach the firmware on ``push_command``; in a
    velocity mode with the watchdog gain set, 1 s without a new command puts the board in safety mode."""

    def __init__(self, clock: Clock, watchdog_gain: int, with_set_gains: bool = True) -> None:
        self.clock = clock
        self.gains = {"pKp_d": 8.0, "enable_vel_watchdog": watchdog_gain}
        self.firmware_gains = dict(self.gains)
        self.mode, self.v = "safety", 0.0
        self._pending: float | None = None
        self._dirty_gains = False
        self._last_cmd = clock.t
        self.status = {"pos": 0.0, "vel": 0.0}
        if not with_set_gains:
            self.set_gains = None

    def set_gains(self, g):
        self.gains = dict(g)
        self._dirty_gains = True

    def command_velocity(self, v: float) -> None:
        self._pending = float(v)

    def push(self) -> None:
        if self._dirty_gains:
            self.firmware_gains, self._dirty_gains = dict(self.gains), False
        if self._pending is not None:
            self.mode, self.v, self._pending, self._last_cmd = "velocity", self._pending, None, self.clock.t

    def tick(self) -> None:
        late = self.clock.t - self._last_cmd > FIRMWARE_WATCHDOG_S
        if self.mode == "velocity" and self.firmware_gains["enable_vel_watchdog"] and late:
            self.mode, self.v = "safety", 0.0


class FakeJoint:
    """A stretch_body joint: a stepper one (``motor``) or a Dynamixel wrist joint (no robot-side timeout)."""

    def __init__(self, motor: FakeStepper | None = None) -> None:
        self.motor = motor
        self.status = {"pos": 0.0, "vel": 0.0}
        self.rate = 0.0

    def set_velocity(self, v, *args, **kwargs):
        self.rate = float(v)
        if self.motor is not None:
            self.motor.command_velocity(v)


class FakeStretchBase:
    def __init__(self, clock: Clock, with_set_gains: bool) -> None:
        self.left_wheel = FakeStepper(clock, STOCK_VEL_WATCHDOG["left_wheel"], with_set_gains)
        self.right_wheel = FakeStepper(clock, STOCK_VEL_WATCHDOG["right_wheel"], with_set_gains)
        self.status = {"x": 0.0, "y": 0.0, "theta": 0.0, "x_vel": 0.0, "theta_vel": 0.0}

    def set_velocity(self, v_m, w_r, *args, **kwargs):
        self.left_wheel.command_velocity(v_m - w_r)
        self.right_wheel.command_velocity(v_m + w_r)


class FakeEndOfArm:
    def __init__(self) -> None:
        self.joints = {name: FakeJoint() for name in ("wrist_yaw", "wrist_pitch", "wrist_roll")}

    def get_joint(self, name):
        return self.joints[name]


class FakeStretchRobot:
    """``stretch_body.robot.Robot``: started, homed, with the four steppers and the three wrist servos."""

    def __init__(self, clock: Clock, with_set_gains: bool = True) -> None:
        self.clock = clock
        self.base = FakeStretchBase(clock, with_set_gains)
        self.lift = FakeJoint(FakeStepper(clock, STOCK_VEL_WATCHDOG["lift"], with_set_gains))
        self.arm = FakeJoint(FakeStepper(clock, STOCK_VEL_WATCHDOG["arm"], with_set_gains))
        self.end_of_arm = FakeEndOfArm()
        self.pushes = 0
        self.stopped = False

    def steppers(self) -> dict[str, FakeStepper]:
        return {"left_wheel": self.base.left_wheel, "right_wheel": self.base.right_wheel,
                "lift": self.lift.motor, "arm": self.arm.motor}  # fmt: skip

    def startup(self):
        return True

    def is_homed(self):
        return True

    def push_command(self):
        self.pushes += 1
        for stepper in self.steppers().values():
            stepper.push()

    def advance(self, dt_s: float) -> None:
        self.clock.t += dt_s
        for stepper in self.steppers().values():
            stepper.tick()

    def stop(self):
        self.stopped = True


def stretch_body_module(hw: FakeStretchRobot):
    """What ``importlib.import_module("stretch_body.robot")`` gives, returning ``hw`` from ``Robot()``."""
    return type("stretch_body_robot", (), {"Robot": staticmethod(lambda: hw)})
