"""Hello Robot Stretch 3 through hello-robot-stretch-body (``stretch_body``), on the robot's own computer.

Conversions (``q = (x, y, yaw, lift, arm_extension, wrist_yaw, wrist_pitch, wrist_roll)``,
``ν = (v, ω, lift, arm, wrist rates)``):

- commands: ``robot.base.set_velocity(v, ω)``; ``robot.lift.set_velocity(·)`` and
  ``robot.arm.set_velocity(·)`` (m/s; the arm's value is the whole telescope's extension rate);
  ``robot.end_of_arm.get_joint(name).set_velocity(·)`` (rad/s) for the three DexWrist 3 joints;
  then one ``robot.push_command()``;
- state: base odometry ``robot.base.status`` ``x, y, theta`` (anchored in the world frame, see
  :mod:`~services.driver.backends.odometry`) and ``x_vel`` (forward), ``theta_vel``; each joint's
  ``status["pos"]`` and ``status["vel"]``.

If the driver hangs (the driver's own 0.3 s watchdog lives in its process):

- **base wheels, lift, arm** (hello-stepper boards): the firmware's velocity watchdog
  (``CONFIG_ENABLE_VEL_WATCHDOG``, the ``enable_vel_watchdog`` gain). In a velocity mode the board
  counts down 1 s (a firmware constant) from the last command it took; at zero it enters its safety
  mode: the wheels and the arm freewheel (drivers off, the base coasts), the lift holds its
  position. Stretch 3's stock parameters enable it on the wheels only, so on connect the backend
  turns it on for all four steppers (``Stepper.set_gains``) and pushes the gains: each joint keeps
  its last commanded rate for at most ~1 s after the last ``push_command`` (base ≤ 0.3 m/s, lift
  ≤ 0.15 m/s, arm ≤ 0.4 m/s in the stock limits). Besides that, the lift and the arm stop on
  contact (the boards' guarded mode, on in the stock parameters) and the runstop button stops every
  stepper in firmware.
- **wrist yaw / pitch / roll** (Dynamixel servos): no command timeout is armed. The servos' bus
  watchdog (``DynamixelXL430.enable_watchdog``) counts any bus traffic, and stretch_body's own
  status thread polls them while the process lives, so it would not notice a hung driver thread.
  A wrist joint keeps its last rate until its joint limit, where stretch_body's safe-velocity brake
  zone (its threads, ``set_safe_velocity``) stops it while the process runs, else the hard stop;
  the runstop stops the servos through stretch_body's sentry (also in-process).
"""

from __future__ import annotations

import importlib
import logging
import os
from collections.abc import Callable

import numpy as np

from services.driver.backends.base import BackendUnavailable, require_width
from services.driver.backends.odometry import OdometryAnchor

log = logging.getLogger("sm2ith.driver.stretch")

WRIST_JOINTS = ("wrist_yaw", "wrist_pitch", "wrist_roll")
#: The hello-stepper boards (part of the robot, attribute of its Stepper) whose velocity watchdog is turned on.
STEPPERS = (("base", "left_wheel"), ("base", "right_wheel"), ("lift", "motor"), ("arm", "motor"))
VEL_WATCHDOG_GAIN = "enable_vel_watchdog"
INSTALL_HINT = (
    "install it with `pip install .[stretch]` (the stretch extra, i.e. `pip install hello-robot-stretch-body`) "
    "and run the driver on the Stretch's own computer (stretch_body talks to the motors over the robot's USB "
    "bus); use --backend sim elsewhere"
)


def fleet_hint() -> str:
    """How to point stretch_body at the robot's parameter files, with what the environment has now."""
    path, fleet_id = os.environ.get("HELLO_FLEET_PATH"), os.environ.get("HELLO_FLEET_ID")
    return (
        "set HELLO_FLEET_PATH to the robot's stretch_user directory (e.g. ~/stretch_user) and HELLO_FLEET_ID to its "
        "fleet id (e.g. stretch-se3-3001), so that $HELLO_FLEET_PATH/$HELLO_FLEET_ID holds its calibration and "
        f"stretch_*_params.yaml files (now HELLO_FLEET_PATH={path!r}, HELLO_FLEET_ID={fleet_id!r})"
    )


def enable_velocity_watchdogs(hw) -> list[str]:
    """Turn on the firmware velocity watchdog of the four steppers and push it; the names it was off on.

    Raises :class:`BackendUnavailable` if a stepper lacks stretch_body's ``gains`` / ``set_gains`` (an
    old or unexpected stretch_body): the backend does not drive the robot without this stop.
    """
    switched = []
    for part, attr in STEPPERS:
        motor = getattr(getattr(hw, part, None), attr, None)
        gains = getattr(motor, "gains", None)
        if not isinstance(gains, dict) or not callable(getattr(motor, "set_gains", None)):
            raise BackendUnavailable(
                f"stretch_body has no Stepper.set_gains for robot.{part}.{attr}, so the firmware velocity "
                f"watchdog cannot be turned on: upgrade it (`pip install .[stretch]`)"
            )
        if not gains.get(VEL_WATCHDOG_GAIN):
            switched.append(f"{part}.{attr}")
        motor.set_gains({**gains, VEL_WATCHDOG_GAIN: 1})
    hw.push_command()  # the gains go out with the next command push
    return switched


class StretchBackend:
    """A started ``stretch_body.robot.Robot`` (or an object with the same API) as a driver backend."""

    simulated = False

    def __init__(self, robot, hw, start_pose) -> None:
        self.robot = robot
        self.hw = hw
        self.anchor = OdometryAnchor(start_pose)
        self.wrist = [hw.end_of_arm.get_joint(name) for name in WRIST_JOINTS]

    def read_state(self) -> tuple[np.ndarray, np.ndarray]:
        base = self.hw.base.status
        x, y, yaw = self.anchor.to_world(float(base["x"]), float(base["y"]), float(base["theta"]))
        joints = [self.hw.lift, self.hw.arm, *self.wrist]
        q = np.array([x, y, yaw] + [float(j.status["pos"]) for j in joints])
        nu = np.array([float(base["x_vel"]), float(base["theta_vel"])] + [float(j.status["vel"]) for j in joints])
        return q, nu

    def send_velocity(self, nu) -> None:
        v, omega, lift, arm, *wrist = require_width(nu, self.robot.nv, "stretch3 velocity").tolist()
        self.hw.base.set_velocity(v, omega)
        self.hw.lift.set_velocity(lift)
        self.hw.arm.set_velocity(arm)
        for joint, rate in zip(self.wrist, wrist):
            joint.set_velocity(rate)
        self.hw.push_command()

    def advance(self, dt_s: float) -> None:  # real time passes by itself
        pass

    def stop(self) -> None:
        self.send_velocity(np.zeros(self.robot.nv))

    def close(self) -> None:
        try:
            self.stop()
        finally:
            self.hw.stop()


def connect_stretch(robot, start_pose, importer: Callable[[str], object] = importlib.import_module) -> StretchBackend:
    """Start the Stretch through stretch_body; :class:`BackendUnavailable` says why it cannot."""
    try:
        stretch_robot = importer("stretch_body.robot")
    except ImportError as exc:
        raise BackendUnavailable(f"the stretch backend needs hello-robot-stretch-body ({exc!r}): {INSTALL_HINT}") from None
    except (Exception, SystemExit) as exc:  # its import reads the fleet files: KeyError, or sys.exit(1) if absent
        raise BackendUnavailable(f"stretch_body cannot load this robot's parameters ({exc!r}): {fleet_hint()}") from None
    try:
        hw = stretch_robot.Robot()
        started = hw.startup()
    except (Exception, SystemExit) as exc:  # stretch_body raises (or exits) in assorted ways without its USB devices
        raise BackendUnavailable(f"stretch_body could not open the robot ({exc!r}): {INSTALL_HINT}") from None
    if not started:
        try:
            hw.stop()
        except Exception:
            pass
        raise BackendUnavailable(
            "stretch_body found no working Stretch hardware (startup() failed): run the driver on the robot, "
            "with no other process holding it (stretch_free_robot_process.py frees it)"
        )
    homed = getattr(hw, "is_homed", None) or getattr(hw, "is_calibrated", None)
    if homed is not None and not homed():
        hw.stop()
        raise BackendUnavailable("the Stretch is not homed: run stretch_robot_home.py on the robot first")
    try:
        switched = enable_velocity_watchdogs(hw)
    except BaseException:
        hw.stop()
        raise
    log.info("Stretch stepper velocity watchdogs on (firmware, 1 s; switched on for %s); the wrist servos have none",
             ", ".join(switched) or "none: already on")  # fmt: skip
    return StretchBackend(robot, hw, start_pose)
