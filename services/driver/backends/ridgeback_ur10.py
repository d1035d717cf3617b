"""Clearpath Ridgeback + UR10: the arm through ur-rtde, the base over ROS 2 through Zenoh.

- Arm: :class:`~services.driver.backends.ur_arm.URArm` — ``speedJ(qd, acceleration, 0.0)`` for the six
  joint rates with the controller's RTDE watchdog armed and kicked with each command, ``speedStop`` to
  stop; state from ``rtde_receive.RTDEReceiveInterface(ip)`` ``getActualQ()`` / ``getActualQd()``.
- Base: ``geometry_msgs/msg/Twist`` on ``cmd_vel`` in the **body** frame, odometry from
  ``nav_msgs/msg/Odometry`` on ``odom``, both as CDR on Zenoh (:mod:`services.runtime.ros2_link`): on the
  keys zenoh-bridge-ros2dds gives the ROS 2 topics (``--ros2-transport bridge``, the default: run the
  bridge on the Ridgeback, connected to the SM2ITH router), or as a ROS 2 node on rmw_zenoh
  (``--ros2-transport rmw_zenoh``: the Ridgeback's ROS 2 on ``rmw_zenoh_cpp``, its router connected to
  ours; keys with domain id, type name and hash, attachments, liveliness tokens). Our holonomic
  ``ν`` is world-frame ``(vx, vy, ω)``: the command is rotated by ``-yaw``, the odometry twist by
  ``+yaw``; the odometry pose is anchored at the start pose
  (:mod:`~services.driver.backends.odometry`).

If the driver hangs:

- the **arm** stops by itself within the RTDE watchdog window (0.1 s at 100 Hz, see
  :mod:`~services.driver.backends.ur_arm`);
- the **base** keeps the last ``cmd_vel`` until the Ridgeback's own timeout. On Clearpath's ROS 2 stack
  (``clearpath_control``, platform r100) ``cmd_vel`` goes through ``twist_mux`` (input timeout 0.5 s,
  but twist_mux only forwards messages, it publishes no zero on a timeout) to
  ``platform_velocity_controller`` (Clearpath's ``mecanum_drive_controller``), which zeroes the wheel
  speeds once no command came for ``command_timeout`` — **1.0 s** by default (the r100 file's
  ``cmd_vel_timeout: 0.5`` is not a parameter of that controller). That bound is looser than the
  driver's 0.3 s watchdog: on the robot, set it in ``/etc/clearpath/robot.yaml`` ::

      platform:
        extras:
          ros_parameters:
            platform_velocity_controller:
              command_timeout: 0.3

  (:data:`BASE_TIMEOUT_NOTE`, logged at connect). The driver cannot read that parameter over the
  bridge, so it cannot check it.
"""

from __future__ import annotations

import importlib
import logging
import threading
from collections.abc import Callable

import numpy as np

from services.driver.backends.base import BackendUnavailable, require_width
from services.driver.backends.odometry import OdometryAnchor, body_to_world, world_to_body
from services.driver.backends.ros2_cdr import ODOMETRY, TWIST, CdrError, Odometry, decode_odometry, encode_twist
from services.driver.backends.ur_arm import RTDE_HINT, URArm, rtde_watchdog_hz
from services.runtime.ros2_link import Ros2Link, Ros2Transport
from services.runtime.ros2_types import Ros2TypesUnavailable, typestore

log = logging.getLogger("sm2ith.driver.ridgeback")

#: What stops the base if the driver hangs (see the module docstring); logged at connect.
BASE_TIMEOUT_NOTE = (
    "if this driver hangs, the Ridgeback base keeps its last cmd_vel until its platform_velocity_controller "
    "command_timeout (Clearpath default 1.0 s); set platform.extras.ros_parameters.platform_velocity_controller."
    "command_timeout: 0.3 in /etc/clearpath/robot.yaml on the robot to match the driver's watchdog"
)
#: The driver's node name in the ROS 2 graph (rmw_zenoh).
ROS2_NODE = "sm2ith_driver"
#: The driver's default tick rate, Hz (``--rate-hz``), which sizes the RTDE watchdog by default.
DEFAULT_RATE_HZ = 100.0


class ZenohRosBase:
    """The Ridgeback base as two ROS 2 topics on Zenoh: ``cmd_vel`` out, ``odom`` in, through
    zenoh-bridge-ros2dds or rmw_zenoh (``transport``, :mod:`services.runtime.ros2_link`)."""

    def __init__(self, session, cmd_vel_key: str = "cmd_vel", odom_key: str = "odom",
                 transport: Ros2Transport | None = None) -> None:  # fmt: skip
        typestore()  # Ros2TypesUnavailable now rather than in the first callback
        self.transport = transport or Ros2Transport()
        self.odom_topic = odom_key
        self.bad_odometry = 0
        self.rejected: list[str] = []  # the last reasons, for the connect error
        self._latest: Odometry | None = None
        self._have = threading.Event()
        self.link = Ros2Link(session, self.transport, node=ROS2_NODE)
        try:
            self._publisher = self.link.publisher(cmd_vel_key, TWIST)
            self.odom_key = self.link.subscribe(odom_key, ODOMETRY, self._on_odometry, self._on_reject)
        except Exception:
            self.link.close()
            raise
        self.cmd_vel_key = self._publisher.key

    def _on_reject(self, key: str, reason: str) -> None:
        self.bad_odometry += 1
        self.rejected = [*self.rejected[-2:], reason]

    def _on_odometry(self, payload: bytes, key: str) -> None:
        try:
            self._latest = decode_odometry(payload)
        except CdrError as exc:
            self._on_reject(key, str(exc))
            return
        self._have.set()

    def wait_for_odometry(self, timeout_s: float) -> bool:
        return self._have.wait(timeout_s)

    def latest_odometry(self) -> Odometry:
        if self._latest is None:
            raise RuntimeError(f"no odometry received on {self.odom_key!r}")
        return self._latest

    def send_twist(self, payload: bytes) -> None:
        self._publisher.put(payload)

    def close(self) -> None:
        self.link.close()


class RidgebackUR10Backend:
    """Base link + UR10 arm as a driver backend (see the module docstring)."""

    simulated = False

    def __init__(self, robot, base, rtde_c, rtde_r, start_pose, arm_acceleration: float | None = None,
                 watchdog_hz: float | None = None) -> None:  # fmt: skip
        self.robot = robot
        self.base = base
        self.anchor = OdometryAnchor(start_pose)
        # speedJ's acceleration (and speedStop's deceleration): the smallest arm limit, so that no joint
        # exceeds its own
        self.arm_acceleration = float(arm_acceleration or np.min(robot.u_max[3:]))
        self.arm = URArm(rtde_c, rtde_r, self.arm_acceleration, watchdog_hz or rtde_watchdog_hz(DEFAULT_RATE_HZ))
        self._yaw = float(start_pose[2])

    def _world_pose(self) -> tuple[float, float, float, Odometry]:
        odom = self.base.latest_odometry()
        x, y, yaw = self.anchor.to_world(odom.x, odom.y, odom.yaw)
        self._yaw = yaw
        return x, y, yaw, odom

    def read_state(self) -> tuple[np.ndarray, np.ndarray]:
        x, y, yaw, odom = self._world_pose()
        vx, vy = body_to_world(odom.linear[0], odom.linear[1], yaw)
        arm_q, arm_qd = self.arm.joint_state()
        q = np.concatenate([[x, y, yaw], arm_q])
        nu = np.concatenate([[vx, vy, odom.angular[2]], arm_qd])
        return q, nu

    def send_velocity(self, nu) -> None:
        vx, vy, omega, *arm = require_width(nu, self.robot.nv, "ridgeback_ur10 velocity").tolist()
        bx, by = world_to_body(vx, vy, self._yaw)
        self.base.send_twist(encode_twist((bx, by, 0.0), (0.0, 0.0, omega)))
        self.arm.speed(arm)

    def advance(self, dt_s: float) -> None:  # real time passes by itself
        pass

    def stop(self) -> None:
        self.base.send_twist(encode_twist((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        self.arm.stop()

    def close(self) -> None:
        try:
            self.base.send_twist(encode_twist((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        finally:
            try:
                self.arm.close()
            finally:
                self.base.close()


def no_odometry_message(base: ZenohRosBase, timeout_s: float) -> str:
    """Why no odometry arrived, and what to check, per transport."""
    text = f"no Ridgeback odometry on Zenoh key {base.odom_key!r} within {timeout_s:.1f} s ({base.bad_odometry} " \
           "samples refused" + (f", last: {base.rejected[-1]}" if base.rejected else "") + "): "  # fmt: skip
    if base.transport.kind == "bridge":
        return text + ("run zenoh-bridge-ros2dds on the Ridgeback, connected to this router, and check the key "
                       "names (--cmd-vel-key, --odom-key, --ros2-namespace)")  # fmt: skip
    name = "%" + base.transport.topic(base.odom_topic).rsplit("/", 1)[-1] + "/"  # the topic's last chunk, mangled
    odom = [k for k in base.link.publishers_seen() if name in k]
    seen = "; odometry publishers announced on this domain: " + ", ".join(odom) if odom else \
        f"; no odometry publisher is announced on ROS_DOMAIN_ID {base.transport.domain_id}"  # fmt: skip
    return text + ("run the Ridgeback's ROS 2 with RMW_IMPLEMENTATION=rmw_zenoh_cpp connected to this router, "
                   "and check --ros2-domain-id, --ros2-namespace, --odom-key and --ros2-distro / --ros2-type-hash "
                   "(the key's last chunk)" + seen)  # fmt: skip


def connect_ridgeback_ur10(
    robot,
    start_pose,
    session,
    *,
    ur_ip: str,
    cmd_vel_key: str = "cmd_vel",
    odom_key: str = "odom",
    odom_timeout_s: float = 3.0,
    control_rate_hz: float = DEFAULT_RATE_HZ,
    transport: Ros2Transport | None = None,
    importer: Callable[[str], object] = importlib.import_module,
) -> RidgebackUR10Backend:
    """Connect the arm and the base; :class:`BackendUnavailable` says what is missing.

    ``control_rate_hz`` is the driver's tick rate: it sizes the arm's RTDE watchdog
    (:func:`~services.driver.backends.ur_arm.rtde_watchdog_hz`). ``transport`` is how the base's ROS 2
    reaches Zenoh (default: zenoh-bridge-ros2dds, the keys ``cmd_vel_key`` and ``odom_key``); with
    rmw_zenoh those are topic names, relative to the transport's namespace.
    """
    try:
        rtde_control = importer("rtde_control")
        rtde_receive = importer("rtde_receive")
    except ImportError as exc:
        raise BackendUnavailable(f"the ridgeback_ur10 backend needs ur-rtde ({exc}): {RTDE_HINT}") from None
    watchdog_hz = rtde_watchdog_hz(control_rate_hz)
    try:
        base = ZenohRosBase(session, cmd_vel_key, odom_key, transport)
    except Ros2TypesUnavailable as exc:
        raise BackendUnavailable(f"the ridgeback_ur10 backend: {exc}") from None
    if not base.wait_for_odometry(odom_timeout_s):
        message = no_odometry_message(base, odom_timeout_s)
        base.close()
        raise BackendUnavailable(message)
    rtde_c = rtde_r = None
    try:
        rtde_c = rtde_control.RTDEControlInterface(ur_ip)
        rtde_r = rtde_receive.RTDEReceiveInterface(ur_ip)
        backend = RidgebackUR10Backend(robot, base, rtde_c, rtde_r, start_pose, watchdog_hz=watchdog_hz)
    except Exception as exc:  # ur-rtde raises RuntimeError when the controller is unreachable
        for iface in (rtde_c, rtde_r):
            if iface is not None:
                try:
                    iface.disconnect()
                except Exception:
                    pass
        base.close()
        if isinstance(exc, BackendUnavailable):
            raise
        raise BackendUnavailable(f"cannot reach the UR10 controller at {ur_ip} ({exc}): {RTDE_HINT}") from None
    log.warning(BASE_TIMEOUT_NOTE)
    return backend
