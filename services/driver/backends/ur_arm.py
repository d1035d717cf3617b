"""The UR10 arm through ur-rtde (``rtde_control`` / ``rtde_receive``), with a robot-side stop.

The driver's 0.3 s command watchdog runs inside the driver process: if that process hangs, nothing in
it stops ``speedJ``, and the controller keeps the last joint speeds. So on connect the arm arms the
controller's own RTDE watchdog (``RTDEControlInterface.setWatchdog(min_frequency)``) and kicks it
(``kickWatchdog()``) with every command. ur_rtde's control script installs it as
``rtde_set_watchdog("input_int_register_0", min_frequency, "stop")``; the URScript manual's
``rtde_set_watchdog``: when no input update arrives within ``1 / min_frequency`` seconds the
controller takes the action, here **stop the program**, which ends the ``speedj`` motion on the
controller with no help from this process. The watchdog goes away with the program
(``stopScript``, or the watchdog itself firing); after it fired, ur_rtde refuses every command
(``speedJ`` returns False) and :meth:`URArm.speed` raises, so the driver reports a fault instead of
believing the arm moves.

Window: :func:`rtde_watchdog_hz` — at the driver's 100 Hz tick the kicks come every 10 ms and the
controller stops the program after 0.1 s without one, i.e. ten missed ticks in a row (room for a
loaded machine's scheduling stalls), the same 0.1 s the safety monitor budgets for its own reaction
(``SeparationParameters.reaction_time_s``), and well inside the driver's 0.3 s command watchdog,
which keeps the kicks coming while it brakes. Slower ticks get a proportionally longer window (ten
periods), so a slow but healthy driver is not stopped.

The planned stop is explicit: ``speedStop(a)`` decelerates at ``a`` (rad/s², the smallest joint
acceleration limit), then ``stopScript()`` ends the program (and the watchdog) and the interfaces
disconnect. ``speedStop`` waits for the controller; the driver calls it at rest, but from speed the
deceleration can outlast the watchdog window, and then the controller's program stop ends it sooner
(the arm stops either way; the next command is refused and reported).
"""

from __future__ import annotations

import logging
import threading

import numpy as np

from services.driver.backends.base import BackendUnavailable, require_width

log = logging.getLogger("sm2ith.driver.ur10")

RTDE_HINT = (
    "install it with `pip install .[ur]` (the ur extra, i.e. `pip install ur-rtde`) and run the driver on a "
    "computer on the UR10's network (the Ridgeback's own PC), with the arm powered on and in remote control; "
    "use --backend sim elsewhere"
)
NOT_RUNNING = (
    "its program is not running (the RTDE watchdog fired, or a protective/emergency stop, or the program was "
    "stopped on the pendant); check the arm, then restart the driver"
)
#: Consecutive driver ticks the controller may miss before it stops the program.
MISSED_TICKS = 10
#: Shortest watchdog window, s (the safety monitor's reaction-time budget, 0.1 s).
MIN_WINDOW_S = 0.1


def rtde_watchdog_hz(control_rate_hz: float) -> float:
    """The RTDE watchdog's minimum input frequency for a driver ticking at ``control_rate_hz``.

    The window is ``max(MIN_WINDOW_S, MISSED_TICKS / control_rate_hz)``: 10 Hz (0.1 s) at 100 Hz.
    """
    if not control_rate_hz > 0:
        raise ValueError(f"control rate must be positive, got {control_rate_hz!r} Hz")
    return 1.0 / max(MIN_WINDOW_S, MISSED_TICKS / control_rate_hz)


class ArmRefused(RuntimeError):
    """The UR controller did not take a command (its program is not running)."""


class URArm:
    """Joint-speed control of the UR10 with the controller's RTDE watchdog armed (see the module docstring)."""

    def __init__(self, rtde_c, rtde_r, acceleration: float, watchdog_hz: float) -> None:
        self.rtde_c, self.rtde_r = rtde_c, rtde_r
        self.acceleration = float(acceleration)
        self.watchdog_hz = float(watchdog_hz)
        self._closed = False
        self._lock = threading.Lock()  # close() may come from another thread than the ticks
        if not rtde_c.setWatchdog(self.watchdog_hz):
            raise BackendUnavailable(
                f"the UR10 controller did not accept the RTDE watchdog ({self.watchdog_hz:g} Hz): is the ur_rtde "
                "control script running (arm powered on, brakes released, remote control)?"
            )
        log.info("UR10 RTDE watchdog armed: the controller stops the program after %.2f s without a command",
                 1.0 / self.watchdog_hz)  # fmt: skip

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        q = require_width(self.rtde_r.getActualQ(), 6, "UR10 getActualQ")
        qd = require_width(self.rtde_r.getActualQd(), 6, "UR10 getActualQd")
        return q, qd

    def speed(self, qd) -> None:
        """``speedJ(qd, a, 0)`` and a watchdog kick; :class:`ArmRefused` if the controller did not take it."""
        rates = require_width(qd, 6, "UR10 joint speeds").tolist()
        with self._lock:
            if self._closed:
                raise ArmRefused("the UR10 arm is closed")
            taken = self.rtde_c.speedJ(rates, self.acceleration, 0.0)
            self.rtde_c.kickWatchdog()
        if not taken:
            raise ArmRefused(f"the UR10 controller refused speedJ: {NOT_RUNNING}")

    def stop(self) -> None:
        """Decelerate to rest at :attr:`acceleration` (``speedStop``), keeping the watchdog fed."""
        with self._lock:
            if self._closed:
                return
            taken = self.rtde_c.speedStop(self.acceleration)
            self.rtde_c.kickWatchdog()
        if not taken:
            raise ArmRefused(f"the UR10 controller refused speedStop: {NOT_RUNNING}")

    def close(self) -> None:
        """The planned stop: ``speedStop(a)``, then ``stopScript`` (ends the watchdog), then disconnect."""
        try:
            self.stop()
        except ArmRefused as exc:  # the controller already stopped the program, and with it the arm
            log.warning("%s", exc)
        finally:
            with self._lock:
                self._closed = True
            for call in (self.rtde_c.stopScript, self.rtde_c.disconnect, self.rtde_r.disconnect):
                try:
                    call()
                except Exception as exc:  # keep releasing the rest
                    log.warning("UR10 %s failed during close: %r", getattr(call, "__name__", call), exc)
