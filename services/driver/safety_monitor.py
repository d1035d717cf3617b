"""Speed-and-separation monitoring (SSM) in the driver, independent of the solver (pure logic, no I/O).

Every control substep, after the command has passed validation and the watchdog, the monitor checks
the velocity the robot is about to be asked for against the protective separation distance of
ISO/TS 15066:2016, 5.5.4.2.3, formula (1)::

    S_p(t0) = S_h + S_r + S_s + C + Z_d + Z_r
    S_h = ∫ v_h dt over [t0, t0 + T_r + T_s],  S_r = ∫ v_r dt over [t0, t0 + T_r],
    S_s = ∫ v_s dt over [t0 + T_r, t0 + T_r + T_s]

(Marvel & Norcross, Robotics and Computer-Integrated Manufacturing 44 (2017) 144-155, derive it term
by term). With the speeds held over the horizon (the "constant-speed" form) and a linear stop, for
every pair (human j, robot collision sphere i, base and arm) whose sphere the command moves
**toward** the human::

    S_p,ij = v_h,ij (T_r + τ_j + T_s,i)  +  v_r,ij T_r  +  B_ij  +  Z_d,j + Z_r + C

and the command passes if ``d_ij >= S_p,ij`` for every such pair, with

- ``d_ij``: the separation, the planar distance from the sphere's surface to the human's cylinder,
  ``‖c_i,xy − p_j‖ − r_j − ρ_i`` (humans are infinitely tall cylinders: height is ignored, which
  can only over-estimate the danger);
- ``u_ij``: the unit vector from the human to the sphere, ``(c_i,xy − p_j) / ‖c_i,xy − p_j‖``;
- ``v_r,ij``: the sphere's speed toward the human (ISO: "directed speed of the robot toward the
  operator"), ``−u_ij · ċ_i,xy`` with ``ċ_i = ∂c_i/∂q · G(q) ν`` the sphere's velocity under the
  commanded pseudo-velocity ``ν`` through the robot model (an exact directional derivative of the
  CasADi sphere kinematics at the measured ``q``). It is the sum of the part the base's
  pseudo-velocities cause, ``v_r,ij^base``, and the part the arm's joint rates cause, ``v_r,ij^arm``;
- ``v_h,ij``: the human's **directed speed toward the robot part** (ISO: "directed speed of the
  operator toward the robot"), by what is known of the human:

  * a track that is ``confirmed`` and **fresh** — its last detection at most ``track_fresh_s`` before
    the substep — carries a monitored velocity ``v_j`` (the tracker's Kalman filter, 50 Hz) and its
    covariance ``Σ_v,j`` (the (vx, vy) block of the track's 4 x 4 covariance)::

        v_h,ij = max(0, u_ij · v_j)  +  k √(u_ijᵀ Σ_v,j u_ij)          (k = uncertainty_sigmas)

    the velocity component along the line from the person to the part, never negative (a person
    walking away is taken as standing), plus ``k`` standard deviations of the velocity estimate in
    that direction (the filter's white-acceleration process noise puts a starting or turning walker
    in that covariance). A standing person gets ``k σ`` alone; a person walking past the part
    (tangentially) ``≈ k σ`` as well; a person walking at it its speed plus ``k σ``;
  * a track that is ``tentative``, ``lost`` or not fresh (the tracker coasts it, or the tracker has
    stopped), and a raw detection (positions only): the speed is **not monitored**, so ISO/TS 15066
    takes it from ISO 13855: ``v_h = human_speed`` = K = 1.6 m/s, toward every part. A detection
    that a confirmed fresh track explains — within ``Z_d,trk + k·detection_std_m`` of the track's
    position predicted to the detection's stamp, ``p_trk + v_trk (t_det − t_trk)`` — is the same
    person: it takes that track's velocity and covariance (and freshness), so the person is not
    held back at 1.6 m/s through its raw detection while its track shows it standing;
- ``T_s,i``: the stopping time **of the body part** (the sphere), under the stop the monitor
  executes (:func:`~services.driver.supervisor.chain_brake_step`, synchronized per chain): the base's
  pseudo-velocities brake together at the base's deceleration limits and are at rest after
  ``T_base = max_{k in base} |ν_k| / a_k``; the arm's joint rates brake together and are at rest
  after ``T_robot = max_k |ν_k| / a_k`` over **all** axes (base and arm: the base carries the arm, so
  an arm part is at rest only when both are). Choice: a sphere the arm's joint rates do not move in
  the plane (the base spheres always; e.g. the Stretch's mast, or any sphere during a pure lift) has
  ``T_s,i = T_base``; every other sphere ``T_s,i = T_robot``. (``a_k``: ``-u_min`` moving forward,
  ``u_max`` backward.) When the base is the slowest axis the stop is the driver's path-keeping
  synchronized stop and both are ``T_robot``;
- ``B_ij``: the braking distance ``S_s`` toward the human: each chain's share of the approach falls
  linearly to zero over its chain's stop (the sphere's Jacobian taken constant over the stop), so
  ``B_ij = (max(0, v_r,ij^base) T_base + max(0, v_r,ij^arm) T_robot) / 2`` — exactly ``v_r T_s / 2``
  when only one chain moves the sphere or both move it toward the human, an upper bound when they
  oppose (their shares stop at different times);
- ``T_r``: the reaction time of the monitor, ``reaction_time_s``, plus ``τ_j``, the age of the human
  data at the substep (its stamp to now, on the node's clock; counted for the human only: the
  robot's own state is the one measured now);
- ``Z_d,j``: the human position uncertainty: ``k σ``, ``σ`` the largest standard deviation of the
  track's position covariance (it grows while a track coasts) or ``detection_std_m`` for a raw
  detection; ``Z_r`` the robot's (``robot_uncertainty_m``); ``C`` the intrusion distance
  (``intrusion_m``).

Decision (``s`` scales the whole commanded ``ν``; ``v_r``, ``T_base``, ``T_robot`` are linear in ``s``
and ``B`` quadratic, ``v_h`` does not depend on ``s``, so ``S_p(s) = S_p(0) + (v_h T_s + v_r T_r) s
+ B s²`` is a quadratic, increasing in ``s``, solved in closed form):

- ``ok``: ``d ≥ S_p`` for every approaching pair: the command passes, unchanged (bitwise);
- ``slowing``: some pair violates: ``ν`` is scaled by the largest ``s`` in ``(0, 1)`` with
  ``d ≥ S_p(s)`` for every approaching pair — the robot keeps its path, only slower;
- ``stopping``: ``d < S_p(0)`` for an approaching pair (even zero approach speed is too close):
  the approaching command is stopped (``s = 0``) by the per-chain stop above; ``stopped`` once at rest.

Motion away from every human (no sphere approaching one) is never blocked, whatever the distance.
While slowing, the velocity asked for moves toward ``s ν`` at the acceleration limits, every axis
arriving at the same time (a synchronized ramp), so the robot stays on its path and within its
limits; once the command passes again, the velocity ramps back up to it the same way (still
``slowing``, "resuming") before the monitor reports ``ok``. This also keeps the monitor from
chattering between ``ok`` and ``slowing`` as the data's age (hence ``S_p``) rises and falls between
frames.

Counters: ``interventions`` counts the times the monitor started overriding commands (an ``ok`` →
``slowing``/``stopping`` transition: one however long it lasts); ``substeps`` counts the substeps the
monitor was consulted or bypassed (every driver substep), ``intervened_substeps`` those in which the
velocity it returned differs from the command (slowed, stopped or ramping back), so that
``intervened_substeps / substeps`` is the share of time the monitor changed the command.

Which humans count (conservative; ``stale_s`` = 1 s):

- the newest ``HumanTracks`` and ``HumanDetections`` stamped at or before the start of the driver's
  tick (so in lockstep the result does not depend on message arrival order);
- every track (confirmed, lost, tentative alike), unless it is *stale* — last seen more than
  ``stale_s`` ago — **and** fresh detections (at most ``stale_s`` old, newer than its last sighting)
  say nobody is there: no detection within ``r_j + Z_d,j + k·detection_std_m`` of it. A track lost
  recently (occlusion) is always kept; with no fresh detections a stale track is kept (at 1.6 m/s),
  its zone growing with ``v_h τ``;
- every detection of the newest frame, unless that frame is stale and newer tracks exist (the
  tracker then sees what the driver does not). A tracked person usually appears twice (track and
  detection, with the same ``v_h`` when the track explains the detection, see above): harmless, the
  stricter of the two constraints counts.

Parameters (:class:`SeparationParameters`), their defaults and where they come from:

==========================  =======  ==========================================================
``human_speed``             1.6 m/s  v_h where the speed is not monitored: ISO 13855's walking
                                     speed K of an approaching person (ISO/TS 15066 5.5.4.2.3)
``reaction_time_s``         0.1 s    T_r: mocap processing before the stamp (≤ 20 ms), the
                                     monitor's 10 ms substep, a velocity-controlled base or
                                     arm responding to a new set-point (≤ 50 ms), rounded up;
                                     the data's age τ is added on top, measured
``intrusion_m``             0.1 m    C: a hand or forearm reaching ahead of the tracked body
                                     cylinder. ISO 13855's 850 mm is for presence-sensing fields
                                     that detect an unknown body part; here the body is tracked
                                     and already a 0.3 m cylinder
``robot_uncertainty_m``     0.02 m   Z_r: base localization and arm joint-encoder error
``detection_std_m``         0.03 m   σ of a raw detection (the tracker's ``measurement_std``)
``uncertainty_sigmas``      3.03     k = √9.21, the 99 % χ² quantile in 2-D (the tracker's gate);
                                     for Z_d and for the velocity bound of v_h
``human_radius_m``          0.3 m    cylinder radius of a raw detection (the tracker's and the
                                     controller's ``human_radius``)
``stale_s``                 1.0 s    a track unseen this long may be dismissed (see above)
``track_fresh_s``           0.3 s    a confirmed track's velocity counts as monitored while its
                                     last detection is at most this old: the tracker's own
                                     ``lost_after_s`` (it calls the track lost beyond that); three
                                     10 Hz lockstep frames, fifteen 50 Hz mocap frames
==========================  =======  ==========================================================

Between data frames ``τ`` grows, so ``S_p`` rises by ``v_h`` times the frame interval (0.16 m for
an unmonitored human and the 10 Hz lockstep ticks, 0.03 m for 50 Hz mocap) and drops when a frame
arrives: held back by a human, a robot commanded toward it inches forward after each fresh frame
until ``d ≈ S_p(0)`` at the smallest age, and stays there.

Examples (hand-checkable; fresh data, ``Z_r + C = 0.12`` m, ``k = 3.0348``):

- Ridgeback at ``vx = 0.5`` m/s toward a raw detection straight ahead: ``T_s = 0.5 / 2.5 = 0.2`` s
  (base only: the arm is at rest), ``S_p = 1.6 (0.1 + 0.2) + 0.5·0.1 + 0.5·0.2/2 + 0.091 + 0.12
  = 0.791`` m; at rest ``S_p(0) = 1.6·0.1 + 0.211 = 0.371`` m;
- the same toward a confirmed track standing there (velocity 0, velocity std 0.1 m/s, position std
  0.04 m): ``v_h = 3.0348·0.1 = 0.303`` m/s, ``S_p = 0.303·0.3 + 0.05 + 0.05 + 0.121 + 0.12 = 0.432``
  m; at rest ``0.303·0.1 + 0.241 = 0.272`` m.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from schemas import HumanDetections, HumanTracks
from services.driver.supervisor import chain_brake_step
from services.runtime.clock import NS_PER_S

#: ISO 13855 walking speed of an approaching person, m/s.
ISO_13855_WALKING_SPEED = 1.6
#: χ² quantile, 2 degrees of freedom, 99 %.
CHI2_2D_99 = 9.21
#: A sphere approaching a human slower than this (m/s) is not approaching (rounding of pure lifts, turns);
#: a sphere the arm moves slower than this in the plane is not moved by the arm.
APPROACH_TOLERANCE = 1e-6
#: Pseudo-velocities below this (each axis) count as at rest (as the supervisor's).
REST_TOLERANCE = 1e-3
#: Messages of each kind kept to pick the newest one stamped before a tick.
HISTORY = 64
MONITOR_STATES = ("ok", "slowing", "stopping", "stopped")


@dataclass(frozen=True)
class SeparationParameters:
    """The parameters of the protective separation distance (see the module docstring for each)."""

    human_speed: float = ISO_13855_WALKING_SPEED
    reaction_time_s: float = 0.1
    intrusion_m: float = 0.1
    robot_uncertainty_m: float = 0.02
    detection_std_m: float = 0.03
    uncertainty_sigmas: float = math.sqrt(CHI2_2D_99)
    human_radius_m: float = 0.3
    stale_s: float = 1.0
    track_fresh_s: float = 0.3

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"safety monitor: {f.name} must be a finite number >= 0, got {value!r}")
        for name in ("human_radius_m", "stale_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"safety monitor: {name} must be > 0, got {getattr(self, name)!r}")

    @property
    def fixed_margin(self) -> float:
        """``Z_r + C``: the part of every ``S_p`` that depends on neither human nor robot speed."""
        return self.robot_uncertainty_m + self.intrusion_m

    def standstill_distance(self, data_age_s: float) -> float:
        """``S_p`` of a robot at rest next to a person whose speed is not monitored (a raw detection, or a
        track not confirmed and fresh) and whose data is ``data_age_s`` old: ``v_h (T_r + τ) + Z_d + Z_r + C``
        with ``v_h = human_speed`` and a raw detection's ``Z_d`` — the largest standstill distance the
        monitor applies to a freshly seen person. The monitor stops any approach closer than this, so the
        controller's plans keep at least this clearance (its ``--human-margin`` default) — otherwise plan
        and monitor fight at the margin."""
        z_d = self.uncertainty_sigmas * self.detection_std_m
        return self.human_speed * (self.reaction_time_s + data_age_s) + z_d + self.fixed_margin


def protective_separation_distance(v_h: float, v_r: float, t_r: float, t_s: float, b: float, z_d: float,
                                   z_r: float, c: float) -> float:  # fmt: skip
    """ISO/TS 15066 ``S_p = v_h (T_r + T_s) + v_r T_r + B + Z_d + Z_r + C`` (SI units)."""
    return v_h * (t_r + t_s) + v_r * t_r + b + z_d + z_r + c


def _decel_times(nu: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    nu = np.asarray(nu, dtype=float)
    decel = np.where(nu > 0, -np.asarray(u_min, dtype=float), np.asarray(u_max, dtype=float))
    return np.abs(nu) / decel


def stopping_time(nu: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> float:
    """``max_k |ν_k| / a_k``: the stopping time of all axes from ``nu`` (``a_k`` the deceleration limit)."""
    times = _decel_times(nu, u_min, u_max)
    return float(np.max(times)) if times.size else 0.0


def chain_stopping_times(nu: np.ndarray, u_min: np.ndarray, u_max: np.ndarray, n_base: int) -> tuple[float, float]:
    """``(T_base, T_robot)`` of the per-chain stop from ``nu``: the first ``n_base`` axes (the base) at
    their own limits, and all axes (the arm, which the base carries, is at rest only after both)."""
    times = _decel_times(nu, u_min, u_max)
    t_base = float(np.max(times[:n_base])) if n_base and times.size else 0.0
    return t_base, (float(np.max(times)) if times.size else 0.0)


def ramp_toward(current: np.ndarray, target: np.ndarray, h: float, u_min: np.ndarray,
                u_max: np.ndarray) -> np.ndarray:  # fmt: skip
    """The velocity ``h`` s along a synchronized ramp from ``current`` to ``target`` at the acceleration limits."""
    delta = np.asarray(target, dtype=float) - np.asarray(current, dtype=float)
    rate = np.where(delta > 0, np.asarray(u_max, dtype=float), -np.asarray(u_min, dtype=float))
    needed = float(np.max(np.abs(delta) / rate)) if delta.size else 0.0
    if needed <= h:
        return np.array(target, dtype=float)
    return current + delta * (h / needed)


def base_axes(robot) -> int:
    """How many of the robot's pseudo-velocities are the base's (they come first)."""
    return len(robot.config.base.pseudo_velocities)


def sphere_motion_function(robot) -> ca.Function:
    """``(q, ν) -> (centres 3 x ns, base velocities 3 x ns, arm velocities 3 x ns)``: sphere centres and
    ``∂c/∂q · G(q) ν`` split into what the base's pseudo-velocities and the arm's joint rates cause."""
    q = ca.SX.sym("q", robot.nq)
    nu = ca.SX.sym("nu", robot.nv)
    nb = base_axes(robot)
    centers = robot.sphere_centers(q)
    mask = ca.DM([1.0] * nb + [0.0] * (robot.nv - nb))

    def velocity(part):
        qdot = ca.mtimes(robot.G(q), part)
        return ca.reshape(ca.jtimes(ca.vec(centers), q, qdot), centers.shape[0], centers.shape[1])

    return ca.Function("sphere_motion", [q, nu], [centers, velocity(mask * nu), velocity((1 - mask) * nu)],
                       ["q", "nu"], ["centers", "base_velocities", "arm_velocities"], {"cse": True})  # fmt: skip


@dataclass(frozen=True)
class Human:
    """One human the monitor guards: a cylinder at ``position`` (at ``stamp_ns``), speed and uncertainty.

    ``velocity`` (with its 2 x 2 ``velocity_covariance``) is set for a confirmed track (and a detection
    such a track explains); it is the monitored speed while ``last_seen_ns`` is at most ``track_fresh_s``
    old. Otherwise ``v_h`` is ``speed`` (ISO 13855), toward every part; ``source`` says which and why."""

    label: str
    position: np.ndarray
    radius: float
    speed: float  # v_h where the speed is not monitored
    uncertainty: float  # Z_d
    stamp_ns: int
    source: str = "detection"
    velocity: np.ndarray | None = None
    velocity_covariance: np.ndarray | None = None
    last_seen_ns: int | None = None

    def monitored(self, t_ns: int, fresh_s: float) -> bool:
        """Whether the tracked velocity counts at ``t_ns`` (confirmed and last seen at most ``fresh_s`` ago)."""
        return self.velocity is not None and (t_ns - self.last_seen_ns) <= fresh_s * NS_PER_S

    def describe(self, t_ns: int, fresh_s: float) -> str:
        """Where the ``v_h`` of this human comes from at ``t_ns``."""
        if self.monitored(t_ns, fresh_s):
            return "tracked speed"
        if self.velocity is not None:
            return f"ISO 13855 speed: track last seen {(t_ns - self.last_seen_ns) / NS_PER_S:.2f} s ago"
        return f"ISO 13855 speed: {self.source}"

    def directed_speeds(self, normals: np.ndarray, t_ns: int, p: SeparationParameters) -> np.ndarray:
        """``v_h`` toward each part, ``normals`` (ns, 2) the unit vectors from the human to the parts."""
        ns = normals.shape[0]
        if not self.monitored(t_ns, p.track_fresh_s):
            return np.full(ns, self.speed)
        directed = normals @ self.velocity
        sigma = np.sqrt(np.maximum(0.0, np.einsum("sk,kl,sl->s", normals, self.velocity_covariance, normals)))
        speed = np.maximum(0.0, directed) + p.uncertainty_sigmas * sigma
        defined = np.any(normals != 0.0, axis=1)  # a part at the human's centre: no direction, the ISO speed
        return np.where(defined, speed, self.speed)


def track_uncertainty(covariance, sigmas: float) -> float:
    """``k σ_max`` of a track's position covariance (the (x, y) block of its 4 x 4 covariance)."""
    block = np.asarray(covariance, dtype=float)[:2, :2]
    return sigmas * math.sqrt(max(0.0, float(np.linalg.eigvalsh(0.5 * (block + block.T))[-1])))


def velocity_covariance(covariance) -> np.ndarray:
    """The (vx, vy) block of a track's 4 x 4 covariance, symmetrized."""
    block = np.asarray(covariance, dtype=float)[2:, 2:]
    return 0.5 * (block + block.T)


def select_humans(tracks: HumanTracks | None, detections: HumanDetections | None, t_ns: int,
                  p: SeparationParameters) -> tuple[list[Human], str]:  # fmt: skip
    """The humans to guard at ``t_ns`` from the newest tracks and detections, and a note on stale data
    (the rules are in the module docstring)."""
    stale_ns = int(p.stale_s * NS_PER_S)
    fresh_detections = detections is not None and t_ns - detections.stamp_ns <= stale_ns
    det_z = p.uncertainty_sigmas * p.detection_std_m
    det_xy = np.array([d.position for d in detections.detections], dtype=float).reshape(-1, 2) if detections else None
    humans: list[Human] = []
    notes: list[str] = []
    trackers: list[tuple[Human, float]] = []  # confirmed fresh tracks, with their Z_d: they may explain detections
    if tracks is not None:
        dismissed = 0
        for trk in tracks.tracks:
            position = np.array(trk.position, dtype=float)
            z_d = track_uncertainty(trk.covariance, p.uncertainty_sigmas)
            if (t_ns - trk.last_seen_ns > stale_ns and fresh_detections
                    and detections.stamp_ns > trk.last_seen_ns
                    and not np.any(np.hypot(*(det_xy - position).T) <= trk.radius + z_d + det_z)):  # fmt: skip
                dismissed += 1
                continue
            label = f"track {trk.track_id}"
            if trk.status == "confirmed":
                human = Human(label, position, trk.radius, p.human_speed, z_d, tracks.stamp_ns, "confirmed track",
                              np.array(trk.velocity, dtype=float), velocity_covariance(trk.covariance),
                              trk.last_seen_ns)  # fmt: skip
                if human.monitored(t_ns, p.track_fresh_s):
                    trackers.append((human, z_d))
            else:
                human = Human(label, position, trk.radius, p.human_speed, z_d, tracks.stamp_ns, f"{trk.status} track")
            humans.append(human)
        if t_ns - tracks.stamp_ns > stale_ns:
            notes.append(f"tracks {(t_ns - tracks.stamp_ns) / NS_PER_S:.1f} s old")
        if dismissed:
            notes.append(f"{dismissed} stale track(s) dismissed: fresh detections show nobody there")
    if detections is not None:
        if fresh_detections or tracks is None or tracks.stamp_ns <= detections.stamp_ns:
            for i, xy in enumerate(det_xy):
                humans.append(_detection(i, xy, detections.stamp_ns, trackers, det_z, p))
            if not fresh_detections:
                notes.append(f"detections {(t_ns - detections.stamp_ns) / NS_PER_S:.1f} s old")
    return humans, "; ".join(notes)


def _detection(i: int, xy: np.ndarray, stamp_ns: int, trackers: list[tuple[Human, float]], det_z: float,
               p: SeparationParameters) -> Human:  # fmt: skip
    """Detection ``i``; with the velocity of the nearest confirmed fresh track that explains it, if any."""
    best, best_gap = None, math.inf
    for trk, z_d in trackers:
        predicted = trk.position + trk.velocity * ((stamp_ns - trk.stamp_ns) / NS_PER_S)
        gap = float(np.hypot(*(xy - predicted)))
        if gap <= z_d + det_z and gap < best_gap:
            best, best_gap = trk, gap
    if best is None:
        return Human(f"detection {i}", xy, p.human_radius_m, p.human_speed, det_z, stamp_ns)
    return Human(f"detection {i} ({best.label})", xy, p.human_radius_m, p.human_speed, det_z, stamp_ns,
                 f"detection of {best.label}", best.velocity, best.velocity_covariance, best.last_seen_ns)  # fmt: skip

class _History:
    """The last :data:`HISTORY` messages of one kind, by stamp; the newest stamped at or before a time."""

    def __init__(self) -> None:
        self._stamps: list[int] = []
        self._msgs: list = []

    def add(self, msg) -> None:
        i = bisect.bisect_right(self._stamps, msg.stamp_ns)
        self._stamps.insert(i, msg.stamp_ns)
        self._msgs.insert(i, msg)
        if len(self._msgs) > HISTORY:
            del self._stamps[0], self._msgs[0]

    def at(self, t_ns: int):
        """The newest message stamped ``<= t_ns`` (if all are later — clock skew — the oldest)."""
        if not self._msgs:
            return None
        i = bisect.bisect_right(self._stamps, t_ns)
        return self._msgs[i - 1] if i else self._msgs[0]

    def clear(self) -> None:
        self._stamps.clear()
        self._msgs.clear()


@dataclass(frozen=True)
class PairTable:
    """Per (human, sphere) pair, for one velocity ``ν``: separation, approach speed and ``S_p`` terms."""

    separation: np.ndarray  # (nh, ns), m
    approach: np.ndarray  # (nh, ns), m/s, > 0 toward the human: v_r
    stopping_time: np.ndarray  # (1, ns): T_s of each sphere at ν, s (T_base or T_robot)
    braking: np.ndarray  # (nh, ns): B at ν, m
    rest_distance: np.ndarray  # (nh, ns): S_p at zero robot speed, v_h (T_r + τ) + Z_d + Z_r + C
    human_speed: np.ndarray  # (nh, ns): v_h toward each sphere
    reaction_time_s: float  # T_r (without the data's age, which is in rest_distance)
    base_stopping_time: float = 0.0  # T_base of ν, s
    robot_stopping_time: float = 0.0  # T_robot of ν, s

    @property
    def approaching(self) -> np.ndarray:
        return self.approach > APPROACH_TOLERANCE

    def protective_distance(self, scale: float = 1.0) -> np.ndarray:
        """``S_p`` (nh, ns) of every pair at ``scale · ν`` (robot terms with ``v_r = max(0, approach)``)."""
        v_r = scale * np.maximum(self.approach, 0.0)
        t_s = scale * self.stopping_time
        return self.rest_distance + self.human_speed * t_s + v_r * self.reaction_time_s + scale**2 * self.braking

    def allowed_scale(self) -> tuple[float, tuple[int, int] | None]:
        """The largest ``s`` in ``[0, 1]`` with ``d >= S_p(s)`` for every approaching pair, and the pair
        that limits it (None if the command passes)."""
        mask = self.approaching
        if not np.any(mask) or np.all(self.separation[mask] >= self.protective_distance(1.0)[mask]):
            return 1.0, None
        margin = self.separation - self.rest_distance
        a = np.maximum(self.approach, 0.0)
        lin = self.human_speed * self.stopping_time + a * self.reaction_time_s
        quad = self.braking
        with np.errstate(divide="ignore", invalid="ignore"):
            root = 2 * margin / (lin + np.sqrt(lin**2 + 4 * quad * np.maximum(margin, 0.0)))
        scale = np.where(margin > 0, np.nan_to_num(root, nan=np.inf, posinf=np.inf), 0.0)
        scale = np.where(mask, np.minimum(scale, 1.0), np.inf)
        flat = int(np.argmin(scale))
        pair = np.unravel_index(flat, scale.shape)
        return float(scale[pair]), (int(pair[0]), int(pair[1]))


@dataclass(frozen=True)
class MonitorDecision:
    """The monitor's output for one substep."""

    velocity: np.ndarray  # to ask for: the command itself, or a ramp toward ``target``
    target: np.ndarray  # the largest safe velocity along the command, ``scale · ν``
    scale: float
    state: str  # one of MONITOR_STATES
    reason: str


class SafetyMonitor:
    """Speed-and-separation monitoring for one robot (see the module docstring)."""

    def __init__(self, robot, params: SeparationParameters | None = None) -> None:
        self.robot = robot
        self.params = params or SeparationParameters()
        self.u_min = np.asarray(robot.u_min, dtype=float)
        self.u_max = np.asarray(robot.u_max, dtype=float)
        self.n_base = base_axes(robot)
        self.sphere_radii = np.asarray(robot.sphere_radii, dtype=float)
        self.sphere_names = list(robot.sphere_names)
        self._motion = sphere_motion_function(robot)
        self._tracks = _History()
        self._detections = _History()
        self.humans: list[Human] = []
        self.data_note = ""
        self.state = "ok"
        self.reason = ""
        self.interventions = 0  # ok -> slowing/stopping transitions
        self.substeps = 0  # substeps the monitor was consulted (filter) or bypassed
        self.intervened_substeps = 0  # substeps in which the velocity asked for differs from the command

    # ------------------------------------------------------------------ human data
    def on_tracks(self, msg: HumanTracks) -> None:
        self._tracks.add(msg)

    def on_detections(self, msg: HumanDetections) -> None:
        """Keep a detection frame; ``ValueError`` if it is not in the world frame."""
        if msg.frame != "world":
            raise ValueError(f"HumanDetections in frame {msg.frame!r}: the safety monitor needs 'world'")
        self._detections.add(msg)

    def forget_humans(self) -> None:
        """Drop all human data (the clock went back: a restarted world)."""
        self._tracks.clear()
        self._detections.clear()
        self.humans, self.data_note = [], ""

    def use_data_until(self, t_ns: int) -> None:
        """Guard, from now on, the humans of the newest data stamped at or before ``t_ns``."""
        self.humans, self.data_note = select_humans(self._tracks.at(t_ns), self._detections.at(t_ns), t_ns,
                                                    self.params)  # fmt: skip

    # ------------------------------------------------------------------ assessment
    def pair_table(self, t_ns: int, q: np.ndarray, nu: np.ndarray) -> PairTable:
        """Separations, approach speeds and ``S_p`` terms of every (guarded human, sphere) pair for ``ν`` at ``q``."""
        p = self.params
        centers, v_base, v_arm = (np.asarray(m, dtype=float) for m in self._motion(q, nu))
        xy = np.array([h.position for h in self.humans], dtype=float).reshape(-1, 2)
        offset = centers[:2].T[None, :, :] - xy[:, None, :]  # (nh, ns, 2): human -> sphere
        dist = np.linalg.norm(offset, axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            normal = np.where(dist[..., None] > 1e-9, offset / dist[..., None], 0.0)
        approach_base = -np.einsum("hsk,ks->hs", normal, v_base[:2])
        approach_arm = -np.einsum("hsk,ks->hs", normal, v_arm[:2])
        approach = approach_base + approach_arm
        t_base, t_robot = chain_stopping_times(nu, self.u_min, self.u_max, self.n_base)
        arm_moved = np.linalg.norm(v_arm[:2], axis=0) > APPROACH_TOLERANCE
        stop = np.where(arm_moved, t_robot, t_base)[None, :]
        braking = (np.maximum(approach_base, 0.0) * t_base + np.maximum(approach_arm, 0.0) * t_robot) / 2
        radii = np.array([h.radius for h in self.humans], dtype=float)[:, None]
        separation = dist - radii - self.sphere_radii[None, :]
        age = np.array([max(0, t_ns - h.stamp_ns) / NS_PER_S for h in self.humans], dtype=float)[:, None]
        speed = np.array([h.directed_speeds(normal[j], t_ns, p) for j, h in enumerate(self.humans)],
                         dtype=float).reshape(dist.shape)  # fmt: skip
        z_d = np.array([h.uncertainty for h in self.humans], dtype=float)[:, None]
        rest = speed * (p.reaction_time_s + age) + z_d + p.fixed_margin
        return PairTable(separation, approach, stop, braking, rest, speed, p.reaction_time_s, t_base, t_robot)

    def filter(self, t_ns: int, h: float, q: np.ndarray, nu: np.ndarray, last_velocity: np.ndarray,
               measured_velocity: np.ndarray) -> MonitorDecision:  # fmt: skip
        """The velocity to ask for in the substep ending at ``t_ns`` instead of the command's ``nu``.

        ``q`` is the measured configuration, ``last_velocity`` the velocity asked for in the previous
        substep (a ramp starts from it), ``measured_velocity`` the robot's (``stopped`` once at rest).
        Counts the substep, and whether the velocity returned differs from ``nu``."""
        decision = self._decide(t_ns, h, q, nu, last_velocity, measured_velocity)
        self.substeps += 1
        if decision.velocity is not nu and not np.array_equal(decision.velocity, nu):
            self.intervened_substeps += 1
        return decision

    def _decide(self, t_ns: int, h: float, q: np.ndarray, nu: np.ndarray, last_velocity: np.ndarray,
                measured_velocity: np.ndarray) -> MonitorDecision:  # fmt: skip
        if not self.humans:
            return self._pass(nu)
        table = self.pair_table(t_ns, q, nu)
        scale, pair = table.allowed_scale()
        if pair is None:
            return self._pass(nu) if self.state == "ok" else self._resume(h, nu, last_velocity)
        if scale > 0:
            target = scale * np.asarray(nu, dtype=float)
            velocity = ramp_toward(last_velocity, target, h, self.u_min, self.u_max)
        else:  # the protective stop S_p assumes: synchronized per chain
            target = np.zeros_like(nu, dtype=float)
            velocity = chain_brake_step(last_velocity, h, self.u_min, self.u_max, self.n_base)
        if self.state == "ok":
            self.interventions += 1
        self.state = "slowing" if scale > 0 else "stopping"
        self.reason = self._explain(t_ns, table, scale, pair)
        self.settle(velocity, measured_velocity)
        return MonitorDecision(velocity, target, scale, self.state, self.reason)

    def _pass(self, nu: np.ndarray) -> MonitorDecision:
        self.state, self.reason = "ok", ""
        return MonitorDecision(nu, nu, 1.0, "ok", "")

    def _resume(self, h: float, nu: np.ndarray, last_velocity: np.ndarray) -> MonitorDecision:
        """After an intervention the command passes again: ramp back to it at the acceleration limits."""
        velocity = ramp_toward(last_velocity, nu, h, self.u_min, self.u_max)
        if np.array_equal(velocity, nu):
            return self._pass(nu)
        self.state = "slowing"
        note = f"; {self.data_note}" if self.data_note else ""
        self.reason = "resuming the command at the acceleration limits" + note
        return MonitorDecision(velocity, np.asarray(nu), 1.0, self.state, self.reason)

    def _explain(self, t_ns: int, table: PairTable, scale: float, pair: tuple[int, int]) -> str:
        j, i = pair
        human = self.humans[j]
        what = f"command scaled to {scale:.0%}" if scale > 0 else "approach stopped"
        text = (f"{what}: {human.label} {table.separation[j, i]:.2f} m from sphere {self.sphere_names[i]}, "
                f"protective distance {table.protective_distance(1.0)[j, i]:.2f} m at the commanded "
                f"{table.approach[j, i]:.2f} m/s approach (S_p at rest {table.rest_distance[j, i]:.2f} m; "
                f"v_h {table.human_speed[j, i]:.2f} m/s, {human.describe(t_ns, self.params.track_fresh_s)}; "
                f"T_s {table.stopping_time[0, i]:.2f} s)")  # fmt: skip
        return text + (f"; {self.data_note}" if self.data_note else "")

    def bypass(self) -> None:
        """The monitor was not consulted (the watchdog is braking): back to ``ok``; the substep is counted."""
        self.state, self.reason = "ok", ""
        self.substeps += 1

    def settle(self, asked_velocity: np.ndarray, measured_velocity: np.ndarray) -> None:
        """A monitor stop is complete (``stopped``) once zero is asked for and the robot is at rest."""
        if self.state == "stopping" and not np.any(asked_velocity) and bool(
            np.all(np.abs(measured_velocity) <= REST_TOLERANCE)
        ):
            self.state = "stopped"

    def summary(self) -> str:
        share = f"{self.intervened_substeps / self.substeps:.1%}" if self.substeps else "-"
        return (f"separation monitor {self.state} ({len(self.humans)} humans guarded, "
                f"{self.interventions} interventions, {self.intervened_substeps}/{self.substeps} substeps "
                f"changed ({share}))")  # fmt: skip
