"""The base pose anchored to motion capture and carried forward by odometry (``--base-pose-source mocap``).

Poses are SE(2) ``(x, y, yaw)``; ``a ⊕ b`` composes them (:func:`compose`). With the newest accepted mocap
pose ``m``, stamped ``s``, the reported pose at ``t`` is ``m ⊕ (odom(s)⁻¹ ⊕ odom(t))``: the mocap pose
moved by the odometry increment since its stamp, i.e. ``C ⊕ odom(t)`` with the correction
``C = m ⊕ odom(s)⁻¹``. ``odom(s)`` is interpolated in the odometry history the driver records each tick
(:meth:`MocapAnchor.on_odometry`); a pose stamped after the newest odometry sample waits for the tick
that reaches its stamp. The mocap yaw is unwrapped against the yaw reported at ``s``, so the reported
yaw stays continuous (the model's yaw is unbounded). Before the first mocap pose ``C`` is the identity.

A mocap pose is rejected (:class:`MocapRejected`, reasons :data:`MOCAP_REJECT_REASONS`) if it is not
finite, in another frame than the configured one, older than ``max_age_s`` or more than
``max_future_s`` ahead of the driver's clock, not newer than the newest accepted one, or older than
the odometry history. The anchor is *stale* when no accepted mocap pose is at most ``max_age_s`` old:
the pose is then still ``C ⊕ odom(t)`` (the last anchoring carried by odometry) and
:meth:`MocapAnchor.stale_reason` says why. A clock going back (a restarted world) forgets the history
and the newest stamp, and keeps ``C``.
"""

from __future__ import annotations

import math
from collections import Counter, deque

from services.driver.backends.odometry import body_to_world, world_to_body, wrap_angle
from services.runtime.clock import NS_PER_S

Pose = tuple[float, float, float]
IDENTITY: Pose = (0.0, 0.0, 0.0)
#: Why a mocap pose was rejected (the keys of :attr:`MocapAnchor.rejected`).
MOCAP_REJECT_REASONS = ("non_finite", "wrong_frame", "stale", "future", "out_of_order", "no_odometry")
#: Most odometry samples kept (a bound for a very long ``max_age_s``).
MAX_HISTORY = 10_000


def compose(a: Pose, b: Pose) -> Pose:
    """``a ⊕ b``: pose ``b``, given in the frame of ``a``, in the frame ``a`` is given in."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]


def inverse(a: Pose) -> Pose:
    """``a⁻¹``, so that ``a ⊕ a⁻¹`` is the identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return -c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]


class MocapRejected(ValueError):
    """A mocap pose that must not be used; ``reason`` is one of :data:`MOCAP_REJECT_REASONS`."""

    def __init__(self, reason: str, message: str) -> None:
        assert reason in MOCAP_REJECT_REASONS, reason
        super().__init__(message)
        self.reason = reason


class MocapAnchor:
    """The correction from odometry to the mocap world frame (see the module docstring)."""

    def __init__(self, frame: str = "world", max_age_s: float = 0.5, max_future_s: float = 0.05) -> None:
        self.frame = frame
        self.max_age_ns = int(max_age_s * NS_PER_S)
        self.max_future_ns = int(max_future_s * NS_PER_S)
        self.correction: Pose = IDENTITY
        self.accepted = 0
        self.rejected: Counter[str] = Counter()
        self.newest_stamp_ns: int | None = None  # of the newest accepted mocap pose
        self._odometry: deque[tuple[int, Pose]] = deque(maxlen=MAX_HISTORY)
        self._pending: tuple[int, Pose] | None = None  # accepted, stamped after the newest odometry sample

    # ------------------------------------------------------------------ inputs
    def on_mocap(self, stamp_ns: int, frame: str, x: float, y: float, yaw: float, now_ns: int | None) -> None:
        """Take a mocap pose stamped ``stamp_ns``, judged at ``now_ns`` (None: no clock yet); raise
        :class:`MocapRejected` if it cannot be used."""
        try:
            self._check(stamp_ns, frame, (x, y, yaw), now_ns)
        except MocapRejected as exc:
            self.rejected[exc.reason] += 1
            raise
        self.accepted += 1
        self.newest_stamp_ns = stamp_ns
        self._pending = (stamp_ns, (float(x), float(y), float(yaw)))
        self._resolve()

    def _check(self, stamp_ns: int, frame: str, pose: Pose, now_ns: int | None) -> None:
        if not all(math.isfinite(v) for v in pose):
            raise MocapRejected("non_finite", f"pose {list(pose)} has a non-finite value")
        if frame != self.frame:
            raise MocapRejected("wrong_frame", f"pose in frame {frame!r}, expected {self.frame!r}")
        if now_ns is None or not self._odometry:
            raise MocapRejected("no_odometry", "no odometry yet (the driver has not ticked)")
        age_ns = now_ns - stamp_ns
        if age_ns > self.max_age_ns:
            limit = self.max_age_ns / NS_PER_S
            raise MocapRejected("stale", f"stamp is {age_ns / NS_PER_S:.3f} s old (limit {limit:g} s)")
        if -age_ns > self.max_future_ns:
            raise MocapRejected("future", f"stamp is {-age_ns / NS_PER_S:.3f} s in the future "
                                          f"(limit {self.max_future_ns / NS_PER_S:g} s)")  # fmt: skip
        if self.newest_stamp_ns is not None and stamp_ns <= self.newest_stamp_ns:
            raise MocapRejected("out_of_order", f"stamp {stamp_ns} is not newer than the newest accepted "
                                                f"pose's ({self.newest_stamp_ns})")  # fmt: skip
        if stamp_ns < self._odometry[0][0]:
            raise MocapRejected("no_odometry", f"stamp {stamp_ns} is before the odometry history "
                                               "(the driver has not been running that long)")  # fmt: skip

    def on_odometry(self, stamp_ns: int, x: float, y: float, yaw: float) -> None:
        """Record the odometry pose at ``stamp_ns`` (non-decreasing; an earlier stamp restarts the history)."""
        history = self._odometry
        if history and stamp_ns < history[-1][0]:  # the clock went back: stamps before it mean nothing now
            history.clear()
            self.newest_stamp_ns = self._pending = None
        if history and stamp_ns == history[-1][0]:
            history.pop()
        history.append((stamp_ns, (float(x), float(y), float(yaw))))
        while len(history) > 1 and history[1][0] <= stamp_ns - self.max_age_ns:
            history.popleft()
        self._resolve()

    def _resolve(self) -> None:
        """Anchor on the pending mocap pose once the odometry history reaches its stamp."""
        if self._pending is None or self._odometry[-1][0] < self._pending[0]:
            return
        stamp_ns, (mx, my, myaw) = self._pending
        self._pending = None
        odom = self._odometry_at(stamp_ns)
        reported_yaw = compose(self.correction, odom)[2]
        mocap = (mx, my, reported_yaw + wrap_angle(myaw - reported_yaw))
        self.correction = compose(mocap, inverse(odom))

    def _odometry_at(self, stamp_ns: int) -> Pose:
        """The odometry pose at ``stamp_ns``, interpolated (the history spans it)."""
        later = next(i for i, (t, _) in enumerate(self._odometry) if t >= stamp_ns)
        t1, b = self._odometry[later]
        if t1 == stamp_ns or later == 0:
            return b
        t0, a = self._odometry[later - 1]
        f = (stamp_ns - t0) / (t1 - t0)
        return a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * wrap_angle(b[2] - a[2])

    # ------------------------------------------------------------------ outputs
    def world_pose(self, x: float, y: float, yaw: float) -> Pose:
        """The odometry pose ``(x, y, yaw)`` in the mocap world frame: ``C ⊕ odom``."""
        return compose(self.correction, (x, y, yaw))

    def world_velocity(self, vx: float, vy: float) -> tuple[float, float]:
        """A planar velocity in the odometry's frame, in the mocap world frame (rotated by ``C``'s angle)."""
        return body_to_world(vx, vy, self.correction[2])

    def odometry_velocity(self, vx: float, vy: float) -> tuple[float, float]:
        """A planar velocity in the mocap world frame, in the odometry's frame (inverse of :meth:`world_velocity`)."""
        return world_to_body(vx, vy, self.correction[2])

    def age_s(self, now_ns: int) -> float | None:
        """Age of the newest accepted mocap pose at ``now_ns`` (None: none yet)."""
        return None if self.newest_stamp_ns is None else (now_ns - self.newest_stamp_ns) / NS_PER_S

    def stale_reason(self, now_ns: int) -> str | None:
        """Why the pose is not anchored to a fresh mocap pose at ``now_ns``; None if it is."""
        age = self.age_s(now_ns)
        if age is None:
            return "no mocap pose yet" if self.accepted == 0 else "no mocap pose since the clock went back"
        if age * NS_PER_S > self.max_age_ns:
            return f"newest mocap pose {age:.2f} s old (limit {self.max_age_ns / NS_PER_S:g} s)"
        return None

    def summary(self, now_ns: int | None) -> str:
        """One line for the heartbeat: fresh or stale, accepted and rejected counts."""
        stale = "no clock yet" if now_ns is None else self.stale_reason(now_ns)
        state = f"STALE ({stale}), carried by odometry" if stale else f"fresh ({self.age_s(now_ns):.2f} s old)"
        rejected = ", ".join(f"{k} {v}" for k, v in sorted(self.rejected.items())) or "none"
        return f"base pose from mocap {state}, {self.accepted} accepted, rejected: {rejected}"
