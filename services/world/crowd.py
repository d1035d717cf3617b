"""Simulated people for the world service, driven by RVO2 (the ``pyrvo`` bindings).

The humans are deliberately *not* simulated with the controller's own ORCA code: a prediction model
must not be judged against itself. Three presets, built from two independent choices per walker:

- ``scripted``: follows its waypoint route at its speed and ignores everyone (the paper's instructed
  walkers of Figs. 3 and 6);
- ``reactive``: follows its route and avoids the other people and the robot (RVO2);
- ``adversarial``: walks straight at the robot's base and, while blocking it, holds its ground: it
  does not step aside for the robot (its RVO2 avoidance is overridden, as a scripted walker's). It
  stops ``CrowdConfig.adversary_standoff`` short of the robot's footprint (walking on when the robot
  backs away). With ``leave_when_unyielding_s`` it stays as long as the robot keeps backing away and
  gives up once the robot has not backed away (faster than :data:`YIELDING_SPEED`) for that long;
  after ``block_s`` (counted from when it first got there: the cap) it gives up anyway. Giving up, it
  walks its waypoints like a reactive walker (no waypoints: it stands where it is).

Routes: ``once``, ``loop`` and ``pingpong`` walk the waypoints on their own; ``on_event`` walks to
the next waypoint (cyclically) each time :meth:`Crowd.release` is called and then stands there, so
the world can send people across the room each time the robot starts a new leg (the paper's Fig. 6).

Static circular obstacles are given to RVO2 as polygons. The robot is a set of RVO2 agents whose
positions and velocities are overwritten with the real robot's at every step: its base disc, and its
*footprint* - the arm's collision spheres projected onto the floor (a circle per ``footprint_radii``
entry, see :meth:`Crowd.step`), so that people walk round an arm reaching out, not into it. Pure
logic, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pyrvo

WalkerKind = Literal["scripted", "reactive", "adversarial"]
#: What a reacting walker keeps clear of others beyond its 0.3 m body, m: up to Hall's intimate distance, 0.45 m from
#: the centre (E. T. Hall, The Hidden Dimension, 1966). RVO2 agents of the body radius alone walk into contact with a
#: robot that does not take its half of the avoidance (its agents' velocities are overwritten), which no person does:
#: ``make run`` touched people 5 times (-0.011 m) with the plan's 0.1 m margin. Contacts are still measured against
#: the body (the world's ground truth).
PERSONAL_SPACE_M = 0.15
#: An adversary within this of its standoff counts as having reached the robot (its block timer starts), m.
ADVERSARY_REACHED_M = 0.05
#: The robot backs away from an adversary (yields) while its base moves away from them faster than this, m/s.
YIELDING_SPEED = 0.02


@dataclass(frozen=True)
class WalkerSpec:
    """One simulated person."""

    name: str
    start: tuple[float, float]
    waypoints: tuple[tuple[float, float], ...] = ()
    kind: WalkerKind = "scripted"
    speed: float = 1.0  # m/s, preferred walking speed
    radius: float = 0.3  # m
    route: Literal["once", "loop", "pingpong", "on_event"] = "pingpong"
    start_delay_s: float = 0.0  # stand still this long first
    dwell_s: float = 0.0  # stand still this long at each waypoint
    release_delay_s: float = 0.0  # on_event: wait this long after each release before walking
    arrive_tol: float = 0.1  # m: a waypoint counts as reached within this distance
    block_s: float | None = None  # adversarial: give up this long after first reaching the robot (None: never)
    leave_when_unyielding_s: float | None = None  # adversarial: give up once the robot stopped yielding this long

    def __post_init__(self) -> None:
        if not (self.speed > 0 and self.radius > 0 and math.isfinite(self.speed)):
            raise ValueError(f"walker {self.name!r}: speed and radius must be positive, got {self.speed}, {self.radius}")
        for what in ("start_delay_s", "dwell_s", "release_delay_s"):
            value = getattr(self, what)
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"walker {self.name!r}: {what} must be >= 0, got {value}")
        if self.kind != "adversarial" and not self.waypoints:
            raise ValueError(f"walker {self.name!r}: a {self.kind} walker needs waypoints")
        if self.block_s is not None and not (self.block_s >= 0 and math.isfinite(self.block_s)):
            raise ValueError(f"walker {self.name!r}: block_s must be >= 0 (or None), got {self.block_s}")
        unyielding = self.leave_when_unyielding_s
        if unyielding is not None and not (unyielding > 0 and math.isfinite(unyielding)):
            raise ValueError(f"walker {self.name!r}: leave_when_unyielding_s must be > 0 (or None), got {unyielding}")

    @property
    def reacts(self) -> bool:
        return self.kind != "scripted"


@dataclass(frozen=True)
class CircleObstacle:
    name: str
    center: tuple[float, float]
    radius: float

    def polygon(self, sides: int = 12) -> list[tuple[float, float]]:
        """A circumscribed polygon, counter-clockwise (RVO2's convention for an obstacle)."""
        r = self.radius / math.cos(math.pi / sides)
        cx, cy = self.center
        return [(cx + r * math.cos(2 * math.pi * i / sides), cy + r * math.sin(2 * math.pi * i / sides)) for i in range(sides)]


@dataclass(frozen=True)
class CrowdConfig:
    dt: float = 0.01  # s, integration step
    neighbor_dist: float = 5.0
    max_neighbors: int = 10
    time_horizon: float = 2.0
    time_horizon_obst: float = 1.0
    adversary_standoff: float = 0.0  # m: an adversary stops pushing this close to the robot's footprint
    perturbation: float = 0.05  # m/s: random nudge of a reacting walker's preferred velocity (breaks
    #                              the symmetric deadlocks of pure ORCA, as people do)
    personal_space: float = PERSONAL_SPACE_M  # m kept clear beyond a reacting walker's body (see the constant)
    seed: int = 0


@dataclass
class _Walker:
    spec: WalkerSpec
    agent: int
    target: int = 0  # index of the waypoint being walked to
    direction: int = 1  # +1 forward along the route, −1 back (pingpong)
    wait_s: float = 0.0
    finished: bool = False
    blocking_since: float | None = None  # adversarial: when it first reached the robot, s
    yielded_at: float | None = None  # adversarial: when the robot last backed away from it while blocked, s
    gave_up: bool = False  # adversarial: stopped blocking, walks its waypoints now


@dataclass
class Crowd:
    """People walking among static obstacles and one robot; call :meth:`step` at ``config.dt``."""

    walkers: list[WalkerSpec]
    obstacles: list[CircleObstacle] = field(default_factory=list)
    robot_radius: float = 0.5
    config: CrowdConfig = field(default_factory=CrowdConfig)
    time_s: float = 0.0
    #: Radii of the robot's footprint circles (the arm's spheres), one RVO2 agent each; see :meth:`step`.
    footprint_radii: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        c = self.config
        self._sim = pyrvo.RVOSimulator()
        self._sim.set_time_step(c.dt)
        self._rng = np.random.default_rng(c.seed)
        self._walkers: list[_Walker] = []
        # the robot's footprint agents must not crowd the other people out of a walker's neighbours
        neighbours = c.max_neighbors + len(self.footprint_radii)
        for spec in self.walkers:
            agent = self._sim.add_agent(
                tuple(map(float, spec.start)), c.neighbor_dist, neighbours, c.time_horizon, c.time_horizon_obst,
                spec.radius + (c.personal_space if spec.reacts else 0.0), 1.5 * spec.speed, (0.0, 0.0),
            )
            holding = spec.route == "on_event"  # stands at its start until the first release
            self._walkers.append(_Walker(spec, agent, target=-1 if holding else 0, wait_s=spec.start_delay_s,
                                         finished=holding))
        self._robot = self._sim.add_agent(
            (1e3, 1e3), c.neighbor_dist, c.max_neighbors, c.time_horizon, c.time_horizon_obst,
            self.robot_radius, 10.0, (0.0, 0.0),
        )
        self._footprint = [
            self._sim.add_agent(self._parked(i), c.neighbor_dist, c.max_neighbors, c.time_horizon,
                                c.time_horizon_obst, float(r), 10.0, (0.0, 0.0))
            for i, r in enumerate(self.footprint_radii)
        ]  # fmt: skip
        self._robot_circles = np.zeros((0, 3))  # (x, y, r) of the robot's parts now: base disc, footprint
        for obs in self.obstacles:
            self._sim.add_obstacle([(x, y) for x, y in obs.polygon()])
        if self.obstacles:
            self._sim.process_obstacles()

    # ----------------------------------------------------------------- state
    def positions(self) -> np.ndarray:
        """Ground-truth positions, one row per walker (n×2)."""
        return np.array([self._xy(w.agent) for w in self._walkers]).reshape(-1, 2)

    def velocities(self) -> np.ndarray:
        return np.array([self._vel(w.agent) for w in self._walkers]).reshape(-1, 2)

    def _xy(self, agent: int) -> tuple[float, float]:
        p = self._sim.get_agent_position(agent)
        return (p.x, p.y)

    def _vel(self, agent: int) -> tuple[float, float]:
        v = self._sim.get_agent_velocity(agent)
        return (v.x, v.y)

    @staticmethod
    def _parked(i: int) -> tuple[float, float]:
        """Where an unused footprint agent waits: far away, apart from the others."""
        return (-1e3 - 10.0 * i, -1e3)

    def robot_gap(self, xy, radius: float) -> float:
        """Distance from a person of ``radius`` at ``xy`` to the robot's base disc or footprint (< 0: overlap)."""
        if not len(self._robot_circles):
            return math.inf
        c = self._robot_circles
        return float(np.min(np.hypot(c[:, 0] - xy[0], c[:, 1] - xy[1]) - c[:, 2]) - radius)

    # ------------------------------------------------------------------ step
    def _robot_stopped_yielding(self, w: _Walker, here: np.ndarray, robot_xy: np.ndarray,
                                robot_velocity: np.ndarray) -> bool:
        """An adversary at the robot: has the robot not backed away from it for ``leave_when_unyielding_s``?"""
        patience = w.spec.leave_when_unyielding_s
        if patience is None or w.blocking_since is None:
            return False
        away = robot_xy - here
        if float(np.dot(robot_velocity, away / max(np.linalg.norm(away), 1e-9))) > YIELDING_SPEED:
            w.yielded_at = self.time_s
        return self.time_s - max(w.blocking_since, w.yielded_at or w.blocking_since) >= patience

    def _preferred_velocity(self, w: _Walker, robot_xy: np.ndarray,
                            robot_velocity: np.ndarray | None = None) -> np.ndarray:
        spec = w.spec
        here = np.array(self._xy(w.agent))
        if w.wait_s > 0 or w.finished:
            w.wait_s = max(0.0, w.wait_s - self.config.dt)
            return np.zeros(2)
        if spec.kind == "adversarial" and not w.gave_up:
            gap = self.robot_gap(here, spec.radius)
            if gap <= self.config.adversary_standoff + ADVERSARY_REACHED_M and w.blocking_since is None:
                w.blocking_since = self.time_s
            capped = spec.block_s is not None and w.blocking_since is not None and \
                self.time_s - w.blocking_since >= spec.block_s
            unyielding = self._robot_stopped_yielding(
                w, here, robot_xy, np.zeros(2) if robot_velocity is None else robot_velocity)
            if capped or unyielding:
                w.gave_up = True  # walks its waypoints from now on (none: stands where it is)
                w.finished = not spec.waypoints
                return np.zeros(2)
            if gap <= self.config.adversary_standoff:
                return np.zeros(2)
            to_robot = robot_xy - here
            return spec.speed * to_robot / max(np.linalg.norm(to_robot), 1e-9)
        goal = np.array(spec.waypoints[w.target])
        offset = goal - here
        dist = float(np.linalg.norm(offset))
        if dist <= spec.arrive_tol:
            self._advance_route(w)
            return np.zeros(2)
        return offset / dist * min(spec.speed, dist / self.config.dt)

    @staticmethod
    def _holds_ground(w: _Walker) -> bool:
        """An adversary that has not given up goes where it wants, whoever is in the way (the robot must do
        the avoiding: RVO2 would have it step aside)."""
        return w.spec.kind == "adversarial" and not w.gave_up

    def release(self, names: Iterable[str] | None = None) -> list[str]:
        """Send every ``on_event`` walker on to its next waypoint (cyclically; an ``on_event`` adversary
        starts chasing the robot); only those in ``names`` if given. The names of the walkers released."""
        wanted = None if names is None else set(names)
        released = []
        for w in self._walkers:
            if w.spec.route != "on_event" or (wanted is not None and w.spec.name not in wanted):
                continue
            if w.spec.waypoints:  # an adversary has none: its first release sets it going
                w.target = (w.target + 1) % len(w.spec.waypoints)
            w.finished = False
            w.wait_s = max(w.wait_s, w.spec.release_delay_s)
            released.append(w.spec.name)
        return released

    def _place(self, agent: int, xy: np.ndarray, velocity: np.ndarray) -> None:
        self._sim.set_agent_position(agent, tuple(map(float, xy)))
        self._sim.set_agent_velocity(agent, tuple(map(float, velocity)))
        self._sim.set_agent_pref_velocity(agent, tuple(map(float, velocity)))

    def _footprint_rows(self, footprint) -> tuple[np.ndarray, np.ndarray]:
        if footprint is None:
            return np.zeros((0, 2)), np.zeros((0, 2))
        centres, velocities = (np.asarray(a, dtype=float).reshape(-1, 2) for a in footprint)
        if len(centres) != len(velocities) or len(centres) > len(self._footprint):
            raise ValueError(f"footprint: {len(centres)} centres and {len(velocities)} velocities for "
                             f"{len(self._footprint)} footprint slots")  # fmt: skip
        if not (np.all(np.isfinite(centres)) and np.all(np.isfinite(velocities))):
            raise ValueError("footprint centres/velocities must be finite")
        return centres, velocities

    @staticmethod
    def _advance_route(w: _Walker) -> None:
        if w.spec.route == "on_event":  # arrived: stand here until the next release
            w.finished = True
            return
        n = len(w.spec.waypoints)
        w.wait_s = w.spec.dwell_s
        nxt = w.target + w.direction
        if 0 <= nxt < n:
            w.target = nxt
        elif w.spec.route == "loop":
            w.target = 0
        elif w.spec.route == "pingpong" and n > 1:
            w.direction = -w.direction
            w.target += w.direction
        else:
            w.finished = True

    def step(self, robot_xy, robot_velocity, footprint=None) -> None:
        """Advance everyone by ``config.dt`` with the robot base at ``robot_xy`` moving at ``robot_velocity``.

        ``footprint``: ``(centres, velocities)``, k x 2 each (k <= ``len(footprint_radii)``; slot i has
        radius ``footprint_radii[i]``), the robot's other floor circles now; None or fewer rows: the rest
        stay parked far away.
        """
        robot_xy = np.asarray(robot_xy, dtype=float)
        robot_velocity = np.asarray(robot_velocity, dtype=float)
        if not (np.all(np.isfinite(robot_xy)) and np.all(np.isfinite(robot_velocity))):
            raise ValueError("robot position/velocity must be finite")
        self._place(self._robot, robot_xy, robot_velocity)
        circles = [(robot_xy[0], robot_xy[1], self.robot_radius)]
        centres, velocities = self._footprint_rows(footprint)
        for i, agent in enumerate(self._footprint):
            if i < len(centres):
                self._place(agent, centres[i], velocities[i])
                circles.append((centres[i][0], centres[i][1], self.footprint_radii[i]))
            else:
                self._place(agent, np.array(self._parked(i)), np.zeros(2))
        self._robot_circles = np.array(circles, dtype=float).reshape(-1, 3)
        prefs = []
        for w in self._walkers:
            pref = self._preferred_velocity(w, robot_xy, robot_velocity)
            if w.spec.reacts and np.any(pref):
                angle = self._rng.uniform(0.0, 2.0 * math.pi)
                pref = pref + self.config.perturbation * self._rng.random() * np.array([math.cos(angle), math.sin(angle)])
            prefs.append(pref)
            self._sim.set_agent_pref_velocity(w.agent, tuple(map(float, pref)))
        before = [np.array(self._xy(w.agent)) for w in self._walkers]
        self._sim.do_step()
        for w, pref, p0 in zip(self._walkers, prefs, before):
            if not w.spec.reacts or self._holds_ground(w):  # override RVO2's avoidance
                self._sim.set_agent_position(w.agent, tuple(map(float, (p0 + self.config.dt * pref))))
                self._sim.set_agent_velocity(w.agent, tuple(map(float, pref)))
        self.time_s += self.config.dt


@dataclass
class Mocap:
    """What a motion-capture system reports: noisy, unlabelled positions, sometimes missing one."""

    noise_std: float = 0.01  # m
    dropout: float = 0.0  # probability that a person is missed in one frame
    seed: int = 0

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)

    def measure(self, positions: np.ndarray) -> np.ndarray:
        pos = np.asarray(positions, dtype=float).reshape(-1, 2)
        seen = self._rng.random(len(pos)) >= self.dropout
        out = pos[seen] + self._rng.normal(0.0, self.noise_std, (int(seen.sum()), 2))
        return out[self._rng.permutation(len(out))]
