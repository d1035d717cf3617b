"""The simulated plant: the robot model integrated with its own discrete dynamics.

The plant is velocity-controlled, like the real robots: it tracks the velocity it is asked for with
the acceleration ``u = (ν_target - ν) / h`` over each substep of ``h`` seconds, clipped to the input
limits ``[u_min, u_max]`` and so that ``ν`` stays within ``[v_min, v_max]``. Given the velocity
reference of a consistent plan, ``u`` is exactly the plan's acceleration. The state then advances with
``robot.dynamics(h)`` (the same discrete model the controller plans with). A joint that reaches a
position limit stops there.
"""

from __future__ import annotations

import numpy as np

from services.driver.backends.base import require_width


class SimBackend:
    """A simulated robot at ``q0`` (at rest); see the module docstring."""

    simulated = True

    def __init__(self, robot, q0) -> None:
        self.robot = robot
        q = require_width(q0, robot.nq, f"{robot.name} start configuration")
        self.x = np.concatenate([q, np.zeros(robot.nv)])
        self.target = np.zeros(robot.nv)
        self.last_u = np.zeros(robot.nv)

    @property
    def q(self) -> np.ndarray:
        return self.x[: self.robot.nq].copy()

    @property
    def nu(self) -> np.ndarray:
        return self.x[self.robot.nq :].copy()

    def place(self, q) -> None:
        """Put the plant at ``q``, at rest (a restarted driver resuming where the world has the robot)."""
        q = require_width(q, self.robot.nq, f"{self.robot.name} configuration")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{self.robot.name} configuration: non-finite value in {q.tolist()}")
        self.x = np.concatenate([q, np.zeros(self.robot.nv)])
        self.target = np.zeros(self.robot.nv)
        self.last_u = np.zeros(self.robot.nv)

    def read_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q, self.nu

    def send_velocity(self, nu) -> None:
        self.target = require_width(nu, self.robot.nv, "velocity")

    def acceleration(self, h: float) -> np.ndarray:
        """The input the plant applies over the next ``h`` seconds to track :attr:`target`."""
        r = self.robot
        nu = self.x[r.nq :]
        u = np.clip((self.target - nu) / h, r.u_min, r.u_max)
        return np.clip(u, (r.v_min - nu) / h, (r.v_max - nu) / h)

    def advance(self, dt_s: float) -> None:
        r = self.robot
        u = self.acceleration(dt_s)
        x = np.asarray(r.dynamics(dt_s)(self.x, u), dtype=float).ravel()
        q, nu = x[: r.nq], x[r.nq :]
        nu = np.clip(nu, r.v_min, r.v_max)  # rounding only: u already keeps ν within its limits
        # arm joints at a position limit stop there (their pseudo-velocity is the joint rate)
        n_base_v = r.nv - (r.nq - 3)
        below, above = q < r.q_min, q > r.q_max
        q = np.clip(q, r.q_min, r.q_max)
        arm_blocked = (below | above)[3:]
        nu[n_base_v:][arm_blocked] = 0.0
        self.x = np.concatenate([q, nu])
        self.last_u = u

    def stop(self) -> None:
        self.target = np.zeros(self.robot.nv)

    def close(self) -> None:
        self.stop()
