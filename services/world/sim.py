"""The simulated world, without I/O: people (RVO2), mocap, static obstacles, pick-and-place objects.

:class:`WorldSim` keeps time as an integer count of physics steps, so that stamps are exact
multiples of the physics step and one control period is exactly ``physics_steps_per_period`` steps.
It measures a mocap frame every ``physics_steps_per_frame`` steps. The robot is what the last
:meth:`WorldSim.set_robot` said: its base disc and its arm's floor footprint (the people avoid both)
move on at the reported velocities until the next state.
Everything random is drawn from generators seeded by ``seed``: the same seed and the same robot
states and mission events give the same frames.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from schemas import (
    Detection,
    GroundTruthHuman,
    HumanDetections,
    MissionEvent,
    RobotState,
    StaticObstacle,
    StaticObstacles,
    WorldGroundTruth,
    WorldObject,
    WorldObjects,
)
from services.world.config import RobotStart, WorldSection
from services.world.crowd import Crowd, Mocap
from services.world.robot_base import BaseMotion, FootprintMotion, RobotBaseReader

log = logging.getLogger("sm2ith.world")

#: Mission events that move on_event walkers (when listed in their ``release_on``).
RELEASE_EVENTS = ("started", "task_switched")


@dataclass(frozen=True)
class Frame:
    """One mocap frame: noisy, unlabelled, shuffled positions (n×2) measured at ``stamp_ns``."""

    stamp_ns: int
    positions: np.ndarray

    def message(self) -> HumanDetections:
        return HumanDetections(
            stamp_ns=self.stamp_ns, detections=[Detection(position=[float(x), float(y)]) for x, y in self.positions]
        )


@dataclass
class SimObject:
    position: np.ndarray
    held: bool = False


def seeds(seed: int) -> tuple[int, int]:
    """Independent seeds for the crowd and the mocap, from one ``seed``."""
    crowd, mocap = (int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(2))
    return crowd, mocap


class WorldSim:
    """People, mocap and objects of one scene; the robot is fed in with :meth:`set_robot`."""

    def __init__(self, section: WorldSection, robot_start: RobotStart, seed: int = 0,
                 robot: RobotBaseReader | None = None) -> None:  # fmt: skip
        self.section = section
        self.robot = robot or RobotBaseReader(robot_start.name)
        self.tick = 0
        self.dt_ns = section.physics_dt_ns
        crowd_seed, mocap_seed = seeds(seed)
        walkers = section.enabled_walkers()
        self._release_on = {name: set(w.release_on) for name, w in walkers if w.route == "on_event"}
        self.crowd = Crowd(
            section.walker_specs(), section.circle_obstacles(), robot_radius=self.robot.disc.radius,
            config=section.crowd.crowd_config(self.dt_ns * 1e-9, crowd_seed),
            footprint_radii=self.robot.footprint.radii,
        )  # fmt: skip
        self.mocap = Mocap(noise_std=section.mocap.noise_std, dropout=section.mocap.dropout, seed=mocap_seed)
        self.radii = [w.radius for _, w in walkers]
        self.base: BaseMotion = self.robot.motion_at_rest(robot_start.start)
        self.robot_q: list[float] = self.robot.start_q(robot_start.start)
        self.footprint: FootprintMotion = self.robot.footprint_at_rest(self.robot_q)
        self.ee_position: np.ndarray | None = None
        self.objects = {name: SimObject(np.array(o.position, dtype=float)) for name, o in section.objects.items()}

    @property
    def now_ns(self) -> int:
        return self.tick * self.dt_ns

    # ----------------------------------------------------------------- inputs
    def set_robot(self, state: RobotState) -> None:
        """Take the robot's state (``ValueError`` naming the field if it is not this robot's)."""
        self.base = self.robot.motion(state)
        self.footprint = self.robot.footprint_motion(state, self.footprint)
        self.robot_q = list(state.q)
        self.ee_position = np.array(state.ee_position, dtype=float)
        for obj in self.objects.values():
            if obj.held:
                obj.position = self.ee_position.copy()

    def apply_event(self, event: MissionEvent) -> str | None:
        """React to a mission event; a description of what changed (None: nothing)."""
        if event.event in RELEASE_EVENTS:
            names = [name for name, kinds in self._release_on.items() if event.event in kinds]
            released = self.crowd.release(names) if names else []
            return f"{event.event}: walkers {released} walk on" if released else None
        if event.event == "picked":
            return self._pick(event.detail)
        if event.event == "placed":
            return self._place()
        return None

    def _pick(self, detail: str) -> str | None:
        if self.ee_position is None:
            log.warning("'picked' event before any robot state: no end-effector position, nothing picked")
            return None
        free = {name: obj for name, obj in self.objects.items() if not obj.held}
        if not free:
            log.warning("'picked' event but no free object in the scene (objects: %s)", sorted(self.objects))
            return None
        named = [name for name in free if name == detail.strip() or name in detail.split()]
        name = named[0] if named else min(free, key=lambda n: np.linalg.norm(free[n].position - self.ee_position))
        obj = free[name]
        obj.held, obj.position = True, self.ee_position.copy()
        return f"picked {name}"

    def _place(self) -> str | None:
        held = [name for name, obj in self.objects.items() if obj.held]
        if not held:
            log.warning("'placed' event but the robot holds no object")
            return None
        for name in held:
            self.objects[name].held = False
        return f"placed {', '.join(held)} at {np.round(self.objects[held[0]].position, 3).tolist()}"

    # ------------------------------------------------------------------ physics
    def measure(self) -> Frame:
        """A mocap frame of the people as they are now."""
        return Frame(self.now_ns, self.mocap.measure(self.crowd.positions()))

    def advance(self, steps: int) -> list[Frame]:
        """Integrate ``steps`` physics steps; the mocap frames measured on the way (on frame ticks)."""
        frames = []
        per_frame = self.section.physics_steps_per_frame
        for _ in range(steps):
            robot_xy = self.base.position_at(self.now_ns)
            self.crowd.step(robot_xy, self.base.velocity, self.footprint.at(self.now_ns))
            self.tick += 1
            if self.tick % per_frame == 0:
                frames.append(self.measure())
        return frames

    # ----------------------------------------------------------------- outputs
    def ground_truth(self) -> WorldGroundTruth:
        pos, vel = self.crowd.positions(), self.crowd.velocities()
        humans = [
            GroundTruthHuman(human_id=i, position=p.tolist(), velocity=v.tolist(), radius=r)
            for i, (p, v, r) in enumerate(zip(pos, vel, self.radii))
        ]
        return WorldGroundTruth(stamp_ns=self.now_ns, sim_time_ns=self.now_ns, humans=humans, robot_q=self.robot_q)

    def obstacles_message(self) -> StaticObstacles:
        return StaticObstacles(
            stamp_ns=self.now_ns,
            obstacles=[
                StaticObstacle(obstacle_id=name, center=list(o.center), radius=o.radius)
                for name, o in self.section.obstacles.items()
            ],
        )

    def objects_message(self) -> WorldObjects:
        return WorldObjects(
            stamp_ns=self.now_ns,
            objects=[
                WorldObject(object_id=name, position=obj.position.tolist(), held=obj.held)
                for name, obj in self.objects.items()
            ],
        )
