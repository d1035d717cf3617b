"""Numeric trajectory tools of the controller: roll-outs, braking, widened state bounds, safety checks.

Used for warm starts and for the fallbacks (shifted plan, braking), independently of any solver.
"""

from __future__ import annotations

import numpy as np

from sm2ith.config import ControllerConfig
from sm2ith.safety import barrier_function


class TrajectoryTools:
    """Everything numeric about candidate robot trajectories for one robot and config."""

    def __init__(self, robot, config: ControllerConfig) -> None:
        self.robot, self.config = robot, config
        c = config
        self._step = robot.dynamics(c.dt)
        self._barrier = barrier_function(robot, c.max_humans, c.max_obstacles, c.safety.human_margin,
                                         c.safety.obstacle_margin, c.safety.distance_epsilon, c.safety.human_height)
        n_sc = int(robot.self_collision.size1_out(0))
        self._self_collision = robot.self_collision.map(c.N) if n_sc else None
        n_arm = robot.nq - 3
        self._arm_v_index = np.arange(robot.nv - n_arm, robot.nv)  # nu index of each arm joint
        self.n_spheres = len(np.asarray(robot.sphere_radii))

    def rollout(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States nx x (N+1) from ``x0`` under inputs ``u`` (nu x N)."""
        xs = [np.asarray(x0, dtype=float)]
        for k in range(u.shape[1]):
            xs.append(np.asarray(self._step(xs[-1], u[:, k])).ravel())
        return np.stack(xs, axis=1)

    def braking_input(self, x: np.ndarray) -> np.ndarray:
        """The input (nu) that brings every pseudo-velocity of ``x`` to rest as fast as the input limits allow."""
        r = self.robot
        return np.clip(-np.asarray(x, dtype=float)[r.nq:] / self.config.dt, r.u_min, r.u_max)

    def braking(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The braking trajectory from ``x``: states nx x (N+1) and inputs nu x N (:meth:`braking_input` at
        every stage; one roll-out computes both)."""
        xs, us = [np.asarray(x, dtype=float)], []
        for _ in range(self.config.N):
            us.append(self.braking_input(xs[-1]))
            xs.append(np.asarray(self._step(xs[-1], us[-1])).ravel())
        return np.stack(xs, axis=1), np.stack(us, axis=1)

    def state_bounds(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (nx x N) of x_1..x_N, widened where the measured state is past a limit, or will be
        past it while braking at full deceleration (so braking is always admissible).

        An arm joint's bound is widened stage by stage to where braking puts it at that stage, no further:
        a bound widened by the whole braking distance at every stage let plans use the room without
        braking, and the next step widened it again (measured: a Stretch arm extension ratcheted 5 cm
        past its limit, where the state is rejected)."""
        r, c = self.robot, self.config
        lo = np.tile(np.concatenate([r.q_min, r.v_min]).reshape(-1, 1), (1, c.N))
        hi = np.tile(np.concatenate([r.q_max, r.v_max]).reshape(-1, 1), (1, c.N))
        x0 = np.asarray(x0, dtype=float)
        nu0 = x0[r.nq:]
        lo[r.nq:] = np.minimum(lo[r.nq:], nu0[:, None])
        hi[r.nq:] = np.maximum(hi[r.nq:], nu0[:, None])
        arm_q = 3 + np.arange(self._arm_v_index.size)
        braking = self.braking(x0)[0][arm_q, 1:]
        lo[arm_q] = np.minimum(lo[arm_q], braking)
        hi[arm_q] = np.maximum(hi[arm_q], braking)
        return lo, hi

    def cvmm_positions(self, humans: list) -> np.ndarray:
        """Constant-velocity predictions (max_humans, 2, N+1); absent slots far away."""
        c = self.config
        out = np.full((c.max_humans, 2, c.N + 1), 1.0e4)
        t = c.dt * np.arange(c.N + 1)
        for j, hm in enumerate(humans):
            out[j] = np.asarray(hm.position, float)[:, None] + np.asarray(hm.velocity, float)[:, None] * t
        return out

    def human_radii(self, humans: list) -> np.ndarray:
        radii = np.full(self.config.max_humans, self.config.safety.human_radius)
        for j, hm in enumerate(humans):
            if getattr(hm, "radius", None) is not None:
                radii[j] = float(hm.radius)
        return radii

    def barrier_trajectory(self, Q: np.ndarray, humans_xy: np.ndarray, radii: np.ndarray,
                           obstacles: np.ndarray) -> np.ndarray:
        """h (n_pairs x stages) of configurations ``Q`` (nq x stages) against humans (H, 2, stages)."""
        c = self.config
        table = np.zeros((3, c.max_obstacles))
        table[:, : obstacles.shape[0]] = obstacles.T
        cols = [np.asarray(self._barrier(Q[:, k], humans_xy[:, :, k].T if c.max_humans else np.zeros((2, 0)),
                                         radii, table)).ravel() for k in range(Q.shape[1])]
        return np.stack(cols, axis=1)

    def admissible(self, X: np.ndarray, U: np.ndarray, h: np.ndarray, pair_active: np.ndarray) -> bool:
        """Limits, self-collision and DT-CBF decrease of a candidate trajectory starting at X[:, 0]."""
        r, c = self.robot, self.config
        tol = c.max_constraint_violation
        lo, hi = self.state_bounds(X[:, 0])
        if np.any(X[:, 1:] < lo - tol) or np.any(X[:, 1:] > hi + tol):
            return False
        if np.any(U < r.u_min[:, None] - tol) or np.any(U > r.u_max[:, None] + tol):
            return False
        if self._self_collision is not None:
            if np.any(np.asarray(self._self_collision(X[: r.nq, 1:])) < c.safety.self_collision_margin - tol):
                return False
        if np.any(pair_active):
            ha = h[pair_active]
            if np.any(ha[:, 1:] - (1 - c.safety.gamma) * ha[:, :-1] < -tol):
                return False
        return True
