"""The driver's core, without any I/O: commands in, substeps of the backend, state and safety out.

:meth:`Driver.tick` advances from the time of the previous tick to ``t`` in substeps of at most
:data:`SUBSTEP_NS` (10 ms, i.e. 100 Hz): at each the :class:`~services.driver.supervisor.SafetySupervisor`
picks the velocity (the command's reference, or a controlled stop), the optional
:class:`~services.driver.safety_monitor.SafetyMonitor` (speed and separation monitoring against the
latest human data) may slow or stop a command's approach to a human, the backend is asked for the
result and, if simulated, integrates. The reported ``SafetyStatus`` is the supervisor's while it
overrides the command (watchdog), else the monitor's (``ok``/``slowing``/``stopping``/``stopped``);
``interventions`` counts both (watchdog stops, and the monitor's ``ok`` → ``slowing``/``stopping``
transitions); ``substeps`` counts every substep executed and ``intervened_substeps`` those in which the
monitor changed the velocity the supervisor handed it, so ``intervened_substeps / substeps`` is the
share of time the monitor changed the command (:attr:`Driver.monitor_share`). ``RobotState.mode``
follows the supervisor only (a command held back by the monitor is still being executed). With a
monitor, the watchdog's stop is the per-chain synchronized stop the monitor's separation distance
assumes (:func:`~services.driver.supervisor.chain_brake_step`). Substeps are whole milliseconds (so
the plant's discrete dynamics are built for at most ten step lengths); a sub-millisecond rest is
carried to the next tick.
In lockstep one tick is one control period of 0.1 s: ten 10 ms substeps.
With a :class:`~services.driver.base_pose.MocapAnchor` (``--base-pose-source mocap``) the driver works in
the mocap world frame: the backend's base pose (its odometry; the sim's: the simulated truth) is mapped
through the anchor's correction wherever it is read (the supervisor, the monitor, ``RobotState``), and
for a holonomic base, whose pseudo-velocity is world-frame, ``(vx, vy)`` is rotated between the two frames.
"""

from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass

import numpy as np

from schemas import HumanDetections, HumanTracks, MocapBasePose, RobotCommand, RobotState, SafetyStatus
from services.driver.backends.base import Backend
from services.driver.base_pose import MocapAnchor
from services.driver.commands import AcceptedCommand, CommandCheck, CommandRejected
from services.driver.safety_monitor import SafetyMonitor
from services.driver.supervisor import SafetySupervisor
from services.runtime.clock import NS_PER_S

SUBSTEP_NS = 10_000_000
GRID_NS = 1_000_000
#: Longest interval one tick integrates; a longer gap (a paused world) is skipped, not replayed.
MAX_TICK_NS = 10 * NS_PER_S
MODE_OF_SAFETY = {"ok": "running", "stopping": "stopping", "stopped": "stopped"}


@dataclass(frozen=True)
class TickResult:
    """What one tick produced: the state to publish and the supervisor's status."""

    state: RobotState
    safety: SafetyStatus
    safety_changed: bool
    #: With a mocap anchor: why the base pose is not anchored to a fresh mocap pose (None: it is, or no anchor).
    base_pose_stale: str | None = None


class Driver:
    """Owns one robot through a :class:`~services.driver.backends.base.Backend` (see the module docstring)."""

    def __init__(self, robot, backend: Backend, *, watchdog_s: float = 0.3, max_future_s: float = 0.05,
                 monitor: SafetyMonitor | None = None, base_pose: MocapAnchor | None = None) -> None:  # fmt: skip
        self.robot = robot
        self.backend = backend
        self.monitor = monitor
        self.base_pose = base_pose
        self._world_frame_velocity = robot.base_kind == "holonomic"  # (vx, vy) in the world frame
        self.check = CommandCheck(robot.name, robot.nv, watchdog_s, max_future_s)
        self.supervisor = SafetySupervisor(robot.v_min, robot.v_max, robot.u_min, robot.u_max, watchdog_s,
                                           n_base=monitor.n_base if monitor is not None else None)  # fmt: skip
        self.rejected: Counter[str] = Counter()
        self.accepted = 0
        self.t_ns: int | None = None  # time the backend has been advanced to
        self.last_velocity = np.zeros(robot.nv)
        self.fault: str | None = None
        self.substeps = 0  # substeps executed (each at most SUBSTEP_NS)
        self._lock = threading.Lock()
        self._last_safety_key: tuple | None = None
        self._last_read = (np.asarray(robot.home_q, dtype=float), np.zeros(robot.nv))

    # ------------------------------------------------------------------ commands
    def on_command(self, msg: RobotCommand, now_ns: int | None = None) -> AcceptedCommand:
        """Validate and take ``msg``; raise :class:`CommandRejected` (counted) if it must not be applied.

        ``now_ns``: the time to judge its stamp against (default: the time of the last tick).
        """
        with self._lock:
            now = self.t_ns if now_ns is None else now_ns
            if now is None:
                self.rejected["stale"] += 1
                raise CommandRejected("stale", "no clock yet: the driver has not ticked")
            if self.fault:
                self.rejected["fault"] += 1
                raise CommandRejected("fault", f"the driver is in fault ({self.fault}); restart it")
            try:
                command = self.check.check(msg, now, self.supervisor.command)
            except CommandRejected as exc:
                self.rejected[exc.reason] += 1
                raise
            self.supervisor.accept(command)
            self.accepted += 1
            return command

    @property
    def intervened_substeps(self) -> int:
        """Substeps in which the safety monitor changed the command's velocity (0 without a monitor)."""
        return self.monitor.intervened_substeps if self.monitor is not None else 0

    @property
    def monitor_share(self) -> float:
        """``intervened_substeps / substeps``: the share of time the monitor changed the command (0 before any)."""
        return self.intervened_substeps / self.substeps if self.substeps else 0.0

    # ------------------------------------------------------------------ human data (safety monitor)
    def on_tracks(self, msg: HumanTracks) -> None:
        """Hand ``msg`` to the safety monitor (if any); used from the next tick on."""
        if self.monitor is not None:
            with self._lock:
                self.monitor.on_tracks(msg)

    def on_detections(self, msg: HumanDetections) -> None:
        """Hand ``msg`` to the safety monitor (if any); ``ValueError`` if it cannot be used (wrong frame)."""
        if self.monitor is not None:
            with self._lock:
                self.monitor.on_detections(msg)

    # ------------------------------------------------------------------ base pose (mocap)
    def on_mocap(self, msg: MocapBasePose, now_ns: int | None = None) -> None:
        """Hand ``msg`` to the base pose anchor; raise :class:`~services.driver.base_pose.MocapRejected` (counted).

        ``now_ns``: the time to judge its stamp against (default: the time of the last tick).
        """
        with self._lock:
            now = self.t_ns if now_ns is None else now_ns
            self.base_pose.on_mocap(msg.stamp_ns, msg.frame, *msg.pose, now_ns=now)

    def _read(self, record_odometry: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """The backend's ``(q, ν)``, in the mocap world frame with a base pose anchor.

        ``record_odometry``: first hand the backend's base pose, at the backend's time, to the anchor.
        """
        q, nu = self.backend.read_state()
        anchor = self.base_pose
        if anchor is None:
            return q, nu
        q, nu = np.array(q, dtype=float), np.array(nu, dtype=float)
        if record_odometry:
            anchor.on_odometry(self.t_ns, *q[:3])
        q[:3] = anchor.world_pose(*q[:3])
        if self._world_frame_velocity:
            nu[:2] = anchor.world_velocity(*nu[:2])
        return q, nu

    def _send(self, velocity: np.ndarray) -> None:
        """Ask the backend for ``velocity`` (given in the frame :meth:`_read` reports)."""
        if self.base_pose is not None and self._world_frame_velocity:
            velocity = velocity.copy()
            velocity[:2] = self.base_pose.odometry_velocity(*velocity[:2])
        self.backend.send_velocity(velocity)

    # ------------------------------------------------------------------ time
    def _substeps(self, t_ns: int) -> list[int]:
        """Substep lengths (ns, whole ms, each <= 10 ms) from the last tick towards ``t_ns``."""
        span = (t_ns - self.t_ns) // GRID_NS * GRID_NS
        full, rest = divmod(span, SUBSTEP_NS)
        return [SUBSTEP_NS] * full + ([rest] if rest else [])

    def tick(self, t_ns: int) -> TickResult:
        """Advance to ``t_ns`` and return the state (stamped ``t_ns``) and safety status."""
        with self._lock:
            if self.t_ns is None:
                self.t_ns = t_ns
            elif t_ns < self.t_ns:
                self.supervisor.drop_command(f"clock went back from {self.t_ns} to {t_ns} ns: command dropped")
                if self.monitor is not None:
                    self.monitor.forget_humans()
                self.t_ns = t_ns
            elif t_ns - self.t_ns > MAX_TICK_NS:
                self.supervisor.drop_command(
                    f"clock jumped {(t_ns - self.t_ns) / NS_PER_S:.1f} s ahead: command dropped"
                )
                self.t_ns = t_ns - SUBSTEP_NS
            if self.monitor is not None:  # human data stamped up to the tick's start: order-independent
                self.monitor.use_data_until(self.t_ns)
            for h_ns in self._substeps(t_ns):
                self._substep(h_ns)
            return self._result(t_ns)

    def _substep(self, h_ns: int) -> None:
        h = h_ns / NS_PER_S
        t_end = self.t_ns + h_ns
        self.substeps += 1
        try:
            q, measured = self._read()
            was = self.supervisor.state
            decision = self.supervisor.decide(t_end, h, self.last_velocity, measured)
            velocity = decision.velocity
            if self.monitor is not None:
                if decision.state == "ok":
                    velocity = self.monitor.filter(t_end, h, q, velocity, self.last_velocity, measured).velocity
                else:
                    self.monitor.bypass()
            if decision.state == "stopped" and was == "stopping":
                self.backend.stop()  # at rest: hold (hardware: engage its own stop)
            else:
                self._send(velocity)
            if self.backend.simulated:
                self.backend.advance(h)
                measured_after = self._read()[1]
                self.supervisor.settle(velocity, measured_after)
                if self.monitor is not None:
                    self.monitor.settle(velocity, measured_after)
            self.last_velocity = velocity
        except Exception as exc:  # a hardware error: stop and report, never crash
            self._fail(f"backend error: {exc!r}")
        self.t_ns = t_end

    def _fail(self, why: str) -> None:
        self.fault = why
        self.supervisor.drop_command(why)
        self.last_velocity = np.zeros(self.robot.nv)
        try:
            self.backend.stop()
        except Exception:
            pass

    # ------------------------------------------------------------------ outputs
    def _result(self, t_ns: int) -> TickResult:
        try:
            q, nu = self._read(record_odometry=True)
            self._last_read = (q, nu)
        except Exception as exc:  # report the last state read, in fault
            self._fail(f"backend error: {exc!r}")
            q, nu = self._last_read
        sup = self.supervisor
        mode = "fault" if self.fault else MODE_OF_SAFETY[sup.state]
        state = RobotState(
            stamp_ns=t_ns,
            robot_name=self.robot.name,
            q=[float(v) for v in q],
            nu=[float(v) for v in nu],
            joint_names=list(self.robot.joint_names),
            ee_position=[float(v) for v in np.asarray(self.robot.ee_position(q)).ravel()],
            base_pose=[float(v) for v in q[:3]],
            mode=mode,
        )
        safety_state, reason, interventions = sup.state, sup.reason, sup.interventions
        if self.monitor is not None:
            interventions += self.monitor.interventions
            if sup.state == "ok":
                safety_state, reason = self.monitor.state, self.monitor.reason
        reason = self.fault or reason
        safety = SafetyStatus(
            stamp_ns=t_ns,
            state=safety_state,
            reason=reason[:4096],
            last_command_age_s=sup.command_age_s(t_ns),
            interventions=interventions,
            substeps=self.substeps,
            intervened_substeps=self.intervened_substeps,
        )
        key = (safety_state, self.fault)  # not the reason: its text carries the command's age and distances
        changed = key != self._last_safety_key
        self._last_safety_key = key
        stale = self.base_pose.stale_reason(t_ns) if self.base_pose is not None else None
        return TickResult(state, safety, changed, stale)

    def summary(self) -> str:
        """One line for the heartbeat: safety state, accepted and rejected command counts."""
        rejected = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected.items())) or "none"
        monitor = self.monitor.summary() if self.monitor is not None else "separation monitor off"
        base_pose = f", {self.base_pose.summary(self.t_ns)}" if self.base_pose is not None else ""
        return (f"safety {self.supervisor.state}, commands accepted {self.accepted}, rejected: {rejected}, {monitor}"
                + base_pose + (f", FAULT {self.fault}" if self.fault else ""))  # fmt: skip
