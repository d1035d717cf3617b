"""Speed-and-separation monitoring (SSM) in the driver, independent of the solver (pure logic, no I/O).

Every control substep, after the command has passed validation and the watchdog, the monitor checks
the velocity the robot is about to be asked for against the protective separation distance of
ISO/TS 15066:2016, 5.5.4 (speed and separation monitoring), in its constant-speed form::

    S_p = v_h (T_r + τ + T_s)  +  v_r T_r  +  B  +  Z_d + Z_r + C        B = v_r T_s / 2

for every pair (human j, robot collision sphere i, base and arm) whose sphere the command moves
**toward** the human, with

- ``d``: the separation, the planar distance from the sphere's surface to the human's cylinder,
  ``‖c_i,xy − p_j‖ − r_j − ρ_i`` (humans are infinitely tall cylinders: height is ignored, which
  can only over-estimate the danger);
- ``v_r``: the sphere's speed toward the human, ``−n_ij · ċ_i,xy`` with ``n_ij`` the unit vector
  from the human to the sphere and ``ċ_i = ∂c_i/∂q · G(q) ν`` the sphere's velocity under the
  commanded pseudo-velocity ``ν`` through the robot model (an exact directional derivative of the
  CasADi sphere kinematics at the measured ``q``);
- ``T_s``: the robot's stopping time from ``ν`` at its deceleration limits, ``max_k |ν_k| / a_k``:
  the synchronized stop the driver executes (:func:`~services.driver.supervisor.brake_step`), in
  which every pseudo-velocity falls linearly to zero at the same time; so (for the sphere's
  Jacobian constant over the stop) its approach speed falls linearly too and it covers
  ``B = v_r T_s / 2`` toward the human while braking;
- ``v_h``: the human's speed, ``max(human_speed, ‖v_track‖)``. ISO/TS 15066 takes v_h from
  ISO 13855 when it is not monitored: K = 1.6 m/s, the walking speed of an approaching person. The
  tracked speed alone is not enough: the tracker's constant-velocity filter lags a person who starts
  or turns (a standing person reaches ~1 m/s within the ~0.5 s that T_r + T_s last), so 1.6 m/s is a
  floor, and a faster tracked speed (running) is used when there is one. The full speed is used, not
  its component toward the robot: the person may turn within T_r + T_s. Detections carry no velocity
  and get the floor;
- ``T_r``: the reaction time of the monitor, ``reaction_time_s``, plus ``τ``, the age of the human
  data at the substep (its stamp to now, on the node's clock; counted for the human only: the
  robot's own state is the one measured now);
- ``Z_d``: the human position uncertainty: ``k σ``, ``σ`` the largest standard deviation of the
  track's position covariance (it grows while a track coasts) or ``detection_std_m`` for a raw
  detection, ``k = uncertainty_sigmas``; ``Z_r`` the robot's (``robot_uncertainty_m``);
  ``C`` the intrusion distance (``intrusion_m``).

Decision (``s`` scales the whole commanded ``ν``; ``v_r``, ``T_s`` and ``B`` are linear or quadratic
in ``s``, so ``S_p(s)`` is a quadratic, increasing in ``s``, solved in closed form):

- ``ok``: ``d ≥ S_p`` for every approaching pair: the command passes, unchanged (bitwise);
- ``slowing``: some pair violates: ``ν`` is scaled by the largest ``s`` in ``(0, 1)`` with
  ``d ≥ S_p(s)`` for every approaching pair — the robot keeps its path, only slower;
- ``stopping``: ``d < S_p(0)`` for an approaching pair (even zero approach speed is too close):
  the approaching command is stopped (``s = 0``); ``stopped`` once at rest.

Motion away from every human (no sphere approaching one) is never blocked, whatever the distance.
While intervening, the velocity asked for moves toward ``s ν`` at the acceleration limits, every
axis arriving at the same time (a synchronized ramp, like the watchdog's controlled stop), so the
robot stays on its path and within its limits; once the command passes again, the velocity ramps
back up to it the same way (still ``slowing``, "resuming") before the monitor reports ``ok``. This
also keeps the monitor from chattering between ``ok`` and ``slowing`` as the data's age (hence
``S_p``) rises and falls between frames. ``interventions`` counts the times the monitor started
overriding commands (an ``ok`` → ``slowing``/``stopping`` transition).

Which humans count (conservative; ``stale_s`` = 1 s):

- the newest ``HumanTracks`` and ``HumanDetections`` stamped at or before the start of the driver's
  tick (so in lockstep the result does not depend on message arrival order);
- every track (confirmed, lost, tentative alike), unless it is *stale* — last seen more than
  ``stale_s`` ago — **and** fresh detections (at most ``stale_s`` old, newer than its last sighting)
  say nobody is there: no detection within ``r_j + Z_d,j + k·detection_std_m`` of it. A track lost
  recently (occlusion) is always kept; with no fresh detections a stale track is kept, its zone
  growing with ``v_h τ``;
- every detection of the newest frame, unless that frame is stale and newer tracks exist (the
  tracker then sees what the driver does not). A tracked person usually appears twice (track and
  detection): harmless, the stricter of the two constraints counts.

Parameters (:class:`SeparationParameters`), their defaults and where they come from:

==========================  =======  ==========================================================
``human_speed``             1.6 m/s  ISO 13855 walking speed K (floor of v_h, see above)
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
``uncertainty_sigmas``      3.03     k = √9.21, the 99 % χ² quantile in 2-D (the tracker's gate)
``human_radius_m``          0.3 m    cylinder radius of a raw detection (the tracker's and the
                                     controller's ``human_radius``)
``stale_s``                 1.0 s    a track unseen this long may be dismissed (see above)
==========================  =======  ==========================================================

Between data frames ``τ`` grows, so ``S_p`` rises by ``v_h`` times the frame interval (0.16 m for
the 10 Hz lockstep ticks, 0.03 m for 50 Hz mocap) and drops when a frame arrives: held back by a
standing human, a robot commanded toward it inches forward after each fresh frame until
``d ≈ S_p(0)`` at the smallest age, and stays there.

Example (hand-checkable): Ridgeback at ``vx = 0.5`` m/s toward a detection straight ahead, fresh
data: ``T_s = 0.5 / 2.5 = 0.2`` s, ``S_p = 1.6 (0.1 + 0.2) + 0.5·0.1 + 0.5·0.2/2 + 0.091 + 0.02 + 0.1
= 0.791`` m; at rest ``S_p(0) = 1.6·0.1 + 0.211 = 0.371`` m.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from schemas import HumanDetections, HumanTracks
from services.runtime.clock import NS_PER_S

#: ISO 13855 walking speed of an approaching person, m/s.
ISO_13855_WALKING_SPEED = 1.6
#: χ² quantile, 2 degrees of freedom, 99 %.
CHI2_2D_99 = 9.21
#: A sphere approaching a human slower than this (m/s) is not approaching (rounding of pure lifts, turns).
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
        """``S_p`` of a robot at rest next to a tracked person whose data is ``data_age_s`` old:
        ``v_h (T_r + τ) + Z_d + Z_r + C`` with ``Z_d`` a raw detection's. The monitor stops any approach
        closer than this, so the controller's plans keep at least this clearance (its ``--human-margin``
        default) — otherwise plan and monitor fight at the margin."""
        z_d = self.uncertainty_sigmas * self.detection_std_m
        return self.human_speed * (self.reaction_time_s + data_age_s) + z_d + self.fixed_margin


def protective_separation_distance(v_h: float, v_r: float, t_r: float, t_s: float, b: float, z_d: float,
                                   z_r: float, c: float) -> float:  # fmt: skip
    """ISO/TS 15066 ``S_p = v_h (T_r + T_s) + v_r T_r + B + Z_d + Z_r + C`` (SI units)."""
    return v_h * (t_r + t_s) + v_r * t_r + b + z_d + z_r + c


def stopping_time(nu: np.ndarray, u_min: np.ndarray, u_max: np.ndarray) -> float:
    """``T_s = max_k |ν_k| / a_k`` of the synchronized stop from ``nu`` (``a_k`` the deceleration limit)."""
    nu = np.asarray(nu, dtype=float)
    decel = np.where(nu > 0, -np.asarray(u_min, dtype=float), np.asarray(u_max, dtype=float))
    return float(np.max(np.abs(nu) / decel)) if nu.size else 0.0


def ramp_toward(current: np.ndarray, target: np.ndarray, h: float, u_min: np.ndarray,
                u_max: np.ndarray) -> np.ndarray:  # fmt: skip
    """The velocity ``h`` s along a synchronized ramp from ``current`` to ``target`` at the acceleration limits."""
    delta = np.asarray(target, dtype=float) - np.asarray(current, dtype=float)
    rate = np.where(delta > 0, np.asarray(u_max, dtype=float), -np.asarray(u_min, dtype=float))
    needed = float(np.max(np.abs(delta) / rate)) if delta.size else 0.0
    if needed <= h:
        return np.array(target, dtype=float)
    return current + delta * (h / needed)


def sphere_motion_function(robot) -> ca.Function:
    """``(q, ν) -> (centres 3 x ns, velocities 3 x ns)``: sphere centres and ``∂c/∂q · G(q) ν``."""
    q = ca.SX.sym("q", robot.nq)
    nu = ca.SX.sym("nu", robot.nv)
    centers = robot.sphere_centers(q)
    qdot = ca.mtimes(robot.G(q), nu)
    velocity = ca.reshape(ca.jtimes(ca.vec(centers), q, qdot), centers.shape[0], centers.shape[1])
    return ca.Function("sphere_motion", [q, nu], [centers, velocity], ["q", "nu"], ["centers", "velocities"],
                       {"cse": True})  # fmt: skip


@dataclass(frozen=True)
class Human:
    """One human the monitor guards: a cylinder at ``position`` (at ``stamp_ns``), speed and uncertainty."""

    label: str
    position: np.ndarray
    radius: float
    speed: float  # v_h
    uncertainty: float  # Z_d
    stamp_ns: int


def track_uncertainty(covariance, sigmas: float) -> float:
    """``k σ_max`` of a track's position covariance (the (x, y) block of its 4 x 4 covariance)."""
    block = np.asarray(covariance, dtype=float)[:2, :2]
    return sigmas * math.sqrt(max(0.0, float(np.linalg.eigvalsh(0.5 * (block + block.T))[-1])))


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
            speed = max(p.human_speed, float(np.hypot(*trk.velocity)))
            humans.append(Human(f"track {trk.track_id}", position, trk.radius, speed, z_d, tracks.stamp_ns))
        if t_ns - tracks.stamp_ns > stale_ns:
            notes.append(f"tracks {(t_ns - tracks.stamp_ns) / NS_PER_S:.1f} s old")
        if dismissed:
            notes.append(f"{dismissed} stale track(s) dismissed: fresh detections show nobody there")
    if detections is not None:
        if fresh_detections or tracks is None or tracks.stamp_ns <= detections.stamp_ns:
            for i, xy in enumerate(det_xy):
                humans.append(Human(f"detection {i}", xy, p.human_radius_m, p.human_speed, det_z, detections.stamp_ns))
            if not fresh_detections:
                notes.append(f"detections {(t_ns - detections.stamp_ns) / NS_PER_S:.1f} s old")
    return humans, "; ".join(notes)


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
    """Per (human, sphere) pair, for one velocity ``ν``: separation, approach speed and ``S_p``."""

    separation: np.ndarray  # (nh, ns), m
    approach: np.ndarray  # (nh, ns), m/s, > 0 toward the human
    stopping_time: float  # T_s of ν, s
    rest_distance: np.ndarray  # (nh, 1): S_p at zero robot speed, v_h (T_r + τ) + Z_d + Z_r + C
    human_speed: np.ndarray  # (nh, 1)
    reaction_time_s: float  # T_r (without the data's age, which is in rest_distance)

    @property
    def approaching(self) -> np.ndarray:
        return self.approach > APPROACH_TOLERANCE

    def protective_distance(self, scale: float = 1.0) -> np.ndarray:
        """``S_p`` (nh, ns) of every pair at ``scale · ν`` (robot terms with ``v_r = max(0, approach)``)."""
        v_r = scale * np.maximum(self.approach, 0.0)
        t_s = scale * self.stopping_time
        return self.rest_distance + self.human_speed * t_s + v_r * self.reaction_time_s + v_r * t_s / 2

    def allowed_scale(self) -> tuple[float, tuple[int, int] | None]:
        """The largest ``s`` in ``[0, 1]`` with ``d >= S_p(s)`` for every approaching pair, and the pair
        that limits it (None if the command passes)."""
        mask = self.approaching
        if not np.any(mask) or np.all(self.separation[mask] >= self.protective_distance(1.0)[mask]):
            return 1.0, None
        margin = self.separation - self.rest_distance
        a = np.maximum(self.approach, 0.0)
        lin = self.human_speed * self.stopping_time + a * self.reaction_time_s
        quad = a * self.stopping_time / 2
        with np.errstate(divide="ignore", invalid="ignore"):
            root = 2 * margin / (lin + np.sqrt(lin**2 + 4 * quad * np.maximum(margin, 0.0)))
        scale = np.where(margin > 0, root, 0.0)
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
        self.sphere_radii = np.asarray(robot.sphere_radii, dtype=float)
        self.sphere_names = list(robot.sphere_names)
        self._motion = sphere_motion_function(robot)
        self._tracks = _History()
        self._detections = _History()
        self.humans: list[Human] = []
        self.data_note = ""
        self.state = "ok"
        self.reason = ""
        self.interventions = 0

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
        """Separations, approach speeds and ``S_p`` of every (guarded human, sphere) pair for ``ν`` at ``q``."""
        p = self.params
        centers, velocities = (np.asarray(m, dtype=float) for m in self._motion(q, nu))
        xy = np.array([h.position for h in self.humans], dtype=float).reshape(-1, 2)
        offset = centers[:2].T[None, :, :] - xy[:, None, :]  # (nh, ns, 2): human -> sphere
        dist = np.linalg.norm(offset, axis=2)
        with np.errstate(divide="ignore", invalid="ignore"):
            normal = np.where(dist[..., None] > 1e-9, offset / dist[..., None], 0.0)
        approach = -np.einsum("hsk,ks->hs", normal, velocities[:2])
        radii = np.array([h.radius for h in self.humans], dtype=float)[:, None]
        separation = dist - radii - self.sphere_radii[None, :]
        age = np.array([max(0, t_ns - h.stamp_ns) / NS_PER_S for h in self.humans], dtype=float)[:, None]
        speed = np.array([h.speed for h in self.humans], dtype=float)[:, None]
        z_d = np.array([h.uncertainty for h in self.humans], dtype=float)[:, None]
        rest = speed * (p.reaction_time_s + age) + z_d + p.fixed_margin
        return PairTable(separation, approach, stopping_time(nu, self.u_min, self.u_max), rest, speed,
                         p.reaction_time_s)  # fmt: skip

    def filter(self, t_ns: int, h: float, q: np.ndarray, nu: np.ndarray, last_velocity: np.ndarray,
               measured_velocity: np.ndarray) -> MonitorDecision:  # fmt: skip
        """The velocity to ask for in the substep ending at ``t_ns`` instead of the command's ``nu``.

        ``q`` is the measured configuration, ``last_velocity`` the velocity asked for in the previous
        substep (a ramp starts from it), ``measured_velocity`` the robot's (``stopped`` once at rest)."""
        if not self.humans:
            return self._pass(nu)
        table = self.pair_table(t_ns, q, nu)
        scale, pair = table.allowed_scale()
        if pair is None:
            return self._pass(nu) if self.state == "ok" else self._resume(h, nu, last_velocity)
        target = scale * np.asarray(nu, dtype=float) if scale > 0 else np.zeros_like(nu, dtype=float)
        velocity = ramp_toward(last_velocity, target, h, self.u_min, self.u_max)
        if self.state == "ok":
            self.interventions += 1
        self.state = "slowing" if scale > 0 else "stopping"
        self.reason = self._explain(table, scale, pair)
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

    def _explain(self, table: PairTable, scale: float, pair: tuple[int, int]) -> str:
        j, i = pair
        human = self.humans[j]
        what = f"command scaled to {scale:.0%}" if scale > 0 else "approach stopped"
        text = (f"{what}: {human.label} {table.separation[j, i]:.2f} m from sphere {self.sphere_names[i]}, "
                f"protective distance {table.protective_distance(1.0)[j, i]:.2f} m at the commanded "
                f"{table.approach[j, i]:.2f} m/s approach (S_p at rest {table.rest_distance[j, 0]:.2f} m)")  # fmt: skip
        return text + (f"; {self.data_note}" if self.data_note else "")

    def bypass(self) -> None:
        """The monitor was not consulted (the watchdog is braking): back to ``ok``."""
        self.state, self.reason = "ok", ""

    def settle(self, asked_velocity: np.ndarray, measured_velocity: np.ndarray) -> None:
        """A monitor stop is complete (``stopped``) once zero is asked for and the robot is at rest."""
        if self.state == "stopping" and not np.any(asked_velocity) and bool(
            np.all(np.abs(measured_velocity) <= REST_TOLERANCE)
        ):
            self.state = "stopped"

    def summary(self) -> str:
        return (f"separation monitor {self.state} ({len(self.humans)} humans guarded, "
                f"{self.interventions} interventions)")  # fmt: skip
