"""The driver's safety supervisor: the command watchdog and the controlled stop.

Every control substep the supervisor decides the velocity the robot is asked for:

- ``ok``: the command in use is fresh (stamped at most ``watchdog_s`` ago on the node's clock) and
  still valid: its velocity reference, clipped to the velocity limits;
- ``stopping``: no fresh command (or it expired): a **synchronized stop** from the last velocity
  asked for. Every pseudo-velocity decelerates at the rate that brings all of them to zero at the
  same time ``T = max_i |ν_i| / a_i``, where ``a_i`` is the deceleration limit of axis ``i``
  (``-u_min`` when moving forward, ``u_max`` when moving backward). So no axis exceeds its limit and
  the robot keeps its path while it brakes (a diff-drive base stays on its arc, a holonomic base on
  its line);
- ``stopped``: at rest after a stop (or before the first command).

With the speed-and-separation monitor on, the driver builds the supervisor with ``n_base`` and the
stop is synchronized **per chain** instead (:func:`chain_brake_step`): the base's pseudo-velocities
brake together at the base's own deceleration limits (the base still keeps its line or arc and is at
rest after ``T_base = max_{k in base} |ν_k| / a_k``), the arm's joint rates brake together and reach
zero at ``T_robot = max_k |ν_k| / a_k`` over all axes (never before the base, which carries the arm).
That is the stop the monitor's protective separation distance assumes for each body part (see
:mod:`services.driver.safety_monitor`); when the base is the slowest axis it is the synchronized
stop above.

A fresh, valid command brings the state back to ``ok``. ``interventions`` counts the stops.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.driver.commands import AcceptedCommand
from services.runtime.clock import NS_PER_S

#: Pseudo-velocities below this (m/s or rad/s, each axis) count as at rest.
REST_TOLERANCE = 1e-3


@dataclass(frozen=True)
class Decision:
    """The supervisor's output for one substep."""

    velocity: np.ndarray
    state: str  # "ok" | "stopping" | "stopped"
    reason: str


def brake_step(nu: np.ndarray, h: float, u_min: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """The velocity ``h`` seconds into a synchronized stop from ``nu`` (zero once reachable in ``h``)."""
    nu = np.asarray(nu, dtype=float)
    decel = np.where(nu > 0, -np.asarray(u_min), np.asarray(u_max))
    time_to_rest = float(np.max(np.abs(nu) / decel)) if nu.size else 0.0
    if time_to_rest <= h:
        return np.zeros_like(nu)
    return nu * (1.0 - h / time_to_rest)


def chain_brake_step(nu: np.ndarray, h: float, u_min: np.ndarray, u_max: np.ndarray, n_base: int) -> np.ndarray:
    """The velocity ``h`` seconds into a per-chain synchronized stop from ``nu``: the first ``n_base``
    axes (the base) reach zero together at ``T_base``, the others (the arm) together at ``T_robot``,
    the stopping time of all axes (see the module docstring); each axis within its limit."""
    nu = np.asarray(nu, dtype=float)
    decel = np.where(nu > 0, -np.asarray(u_min, dtype=float), np.asarray(u_max, dtype=float))
    times = np.abs(nu) / decel
    t_base = float(np.max(times[:n_base])) if n_base else 0.0
    t_robot = float(np.max(times)) if nu.size else 0.0
    out = np.empty_like(nu)
    for chain, t_stop in ((slice(0, n_base), t_base), (slice(n_base, nu.size), t_robot)):
        out[chain] = 0.0 if t_stop <= h else nu[chain] * (1.0 - h / t_stop)
    return out


class SafetySupervisor:
    """Watchdog and controlled stop for one robot (see the module docstring)."""

    def __init__(self, v_min, v_max, u_min, u_max, watchdog_s: float, n_base: int | None = None) -> None:
        self.v_min = np.asarray(v_min, dtype=float)
        self.v_max = np.asarray(v_max, dtype=float)
        self.u_min = np.asarray(u_min, dtype=float)
        self.u_max = np.asarray(u_max, dtype=float)
        if np.any(self.u_min >= 0) or np.any(self.u_max <= 0):
            raise ValueError("acceleration limits must satisfy u_min < 0 < u_max on every axis")
        self.watchdog_ns = int(watchdog_s * NS_PER_S)
        self.n_base = n_base  # None: the all-axes synchronized stop; else the per-chain one
        self.command: AcceptedCommand | None = None
        self.state = "stopped"
        self.reason = "no command received yet"
        self.interventions = 0

    def accept(self, command: AcceptedCommand) -> None:
        """Use ``command`` from now on (it has passed :class:`~services.driver.commands.CommandCheck`)."""
        self.command = command

    def drop_command(self, reason: str) -> None:
        """Forget the command in use (e.g. the clock jumped back): the next substeps brake."""
        self.command = None
        self.reason = reason

    def command_age_s(self, t_ns: int) -> float | None:
        return None if self.command is None else max(0.0, self.command.age_s(t_ns))

    def _why_not_fresh(self, t_ns: int) -> str | None:
        command = self.command
        if command is None:
            return self.reason if self.state != "ok" else "command dropped"
        if t_ns - command.stamp_ns > self.watchdog_ns:
            return (f"no fresh command for {command.age_s(t_ns):.2f} s "
                    f"(watchdog {self.watchdog_ns / NS_PER_S:.2f} s)")  # fmt: skip
        if t_ns > command.end_ns:
            return f"command expired {(t_ns - command.end_ns) / NS_PER_S:.2f} s ago"
        return None

    def decide(self, t_ns: int, h: float, last_velocity: np.ndarray, measured_velocity: np.ndarray) -> Decision:
        """The velocity to ask for at the end of the substep ``(t - h, t]``.

        ``last_velocity`` is the velocity asked for in the previous substep (the stop starts from it),
        ``measured_velocity`` the robot's (the stop is complete when it is at rest too).
        """
        why = self._why_not_fresh(t_ns)
        if why is None:
            velocity = np.clip(self.command.velocity_at(t_ns), self.v_min, self.v_max)
            self.state, self.reason = "ok", ""
            return Decision(velocity, self.state, self.reason)
        if self.state == "ok":
            self.interventions += 1
            self.state = "stopping"
        self.reason = why
        if self.n_base is None:
            velocity = brake_step(last_velocity, h, self.u_min, self.u_max)
        else:
            velocity = chain_brake_step(last_velocity, h, self.u_min, self.u_max, self.n_base)
        self.state = "stopping"
        self.settle(velocity, measured_velocity)
        return Decision(velocity, self.state, self.reason)

    def settle(self, asked_velocity: np.ndarray, measured_velocity: np.ndarray) -> None:
        """A stop is complete (``stopped``) once zero is asked for and the robot is at rest."""
        if self.state == "stopping" and not np.any(asked_velocity) and bool(
            np.all(np.abs(measured_velocity) <= REST_TOLERANCE)
        ):
            self.state = "stopped"
