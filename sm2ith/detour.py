"""Going around a person who stands still (or a static obstacle) in the way of the base task.

The MPC's horizon is about a second. A base held at the DT-CBF boundary by a person standing on its way
sees no motion within that second that lowers the distance to its goal: it waits, for as long as the person
stands there (measured: the Stretch 3 stood 0.9 m from a person for 110 s in the two-person pick and place
scene). A differential-drive base is worse off still, since it must first turn.

:func:`detour_waypoint` is the local geometric answer. When the straight way from the base to the goal
passes within the DT-CBF's distance (plus half of ``extra_clearance``) of a *still* blocker ahead, the base is sent to a waypoint beside that
blocker first, on the side of the way it is already off to (which the detour reinforces, so it does not
flip). Once the way clears, the goal is the target again. People who move are left to the MPC and its
predictions; a goal inside a blocker's disc gets no detour (there is nothing to go around: the robot waits).

:func:`apply_detour` rewrites the base task of a hierarchy accordingly (same structure, so the built
solvers stay): a ``BasePositionTask`` targets the waypoint, a ``BasePathTask`` runs from the base to it.
No I/O here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from sm2ith.config import DetourConfig
from sm2ith.tasks import BasePathTask, BasePositionTask, Task


@dataclass(frozen=True)
class Blocker:
    """A disc the base's centre must keep out of: ``center`` (x, y), ``radius`` (m: the DT-CBF's distance, i.e.
    the blocker's own radius, the safety margin and the base's footprint)."""

    center: tuple[float, float]
    radius: float
    kind: str = "human"


@dataclass(frozen=True)
class Detour:
    """The base goes to ``waypoint`` first, around ``blocker``."""

    waypoint: np.ndarray
    blocker: Blocker

    def describe(self) -> str:
        c, w = np.round(self.blocker.center, 2).tolist(), np.round(self.waypoint, 2).tolist()
        return f"detour around the still {self.blocker.kind} at {c} via {w}"


def _inside_any(point: np.ndarray, blockers: Sequence[Blocker], extra: float) -> bool:
    return any(np.hypot(*(point - np.asarray(b.center))) < b.radius + extra for b in blockers)


def _first_in_the_way(base: np.ndarray, goal: np.ndarray, blockers: Sequence[Blocker], lookahead: float,
                      extra: float) -> tuple[Blocker, float, np.ndarray] | None:
    """The nearest blocker (along the way) whose disc, grown by ``extra``, the segment base -> goal crosses,
    with its lateral offset (> 0: left of the way) and the way's unit left normal."""
    way = goal - base
    length = float(np.hypot(*way))
    if length < 1e-6:
        return None
    u = way / length
    left = np.array([-u[1], u[0]])
    best: tuple[float, Blocker, float] | None = None
    for b in blockers:
        rel = np.asarray(b.center) - base
        along, offset, radius = float(rel @ u), float(rel @ left), b.radius + extra
        if along <= 0.0 or along > min(length, lookahead) + radius or abs(offset) >= radius:
            continue  # behind, beyond the goal or the lookahead, or beside the way
        if np.hypot(*(goal - np.asarray(b.center))) < b.radius:
            continue  # the goal itself is inside: nothing to go around
        if best is None or along < best[0]:
            best = (along, b, offset)
    return None if best is None else (best[1], best[2], left)


def detour_waypoint(base: np.ndarray, heading: float, goal: np.ndarray, blockers: Sequence[Blocker],
                    config: DetourConfig) -> Detour | None:
    """The waypoint beside the first blocker on the way base -> goal, or None (the way is clear, or no side
    of the blocker is free of the other blockers)."""
    base, goal = np.asarray(base, float)[:2], np.asarray(goal, float)[:2]
    hit = _first_in_the_way(base, goal, blockers, config.lookahead, 0.5 * config.extra_clearance)
    if hit is None:
        return None
    blocker, offset, left = hit
    if abs(offset) > 1e-3:
        side = -np.sign(offset)  # pass on the side the blocker is not on (the shorter way round)
    else:
        side = 1.0 if np.array([np.cos(heading), np.sin(heading)]) @ left >= 0.0 else -1.0
    center = np.asarray(blocker.center, float)
    others = [b for b in blockers if b is not blocker]
    for s in (side, -side):
        waypoint = center + s * left * (blocker.radius + config.extra_clearance) * config.waypoint_factor
        if not _inside_any(waypoint, others, 0.0):
            return Detour(waypoint=waypoint, blocker=blocker)
    return None


def blockers_from(humans: Sequence, obstacles: np.ndarray, human_radius: float, footprint_radius: float,
                  human_margin: float, obstacle_margin: float, config: DetourConfig) -> list[Blocker]:
    """Still humans (``HumanState``-like: position, velocity) and static obstacles (rows x, y, r) as discs
    inflated by the base's footprint and the safety margins."""
    out = []
    for h in humans:
        if float(np.hypot(*np.asarray(h.velocity, float)[:2])) < config.still_speed:
            p = np.asarray(h.position, float)
            out.append(Blocker((float(p[0]), float(p[1])), human_radius + human_margin + footprint_radius, "human"))
    for x, y, r in np.asarray(obstacles, float).reshape(-1, 3):
        out.append(Blocker((float(x), float(y)), r + obstacle_margin + footprint_radius, "obstacle"))
    return out


def base_goal(task: Task) -> np.ndarray | None:
    """Where a base task wants the base (None: not a base task)."""
    if isinstance(task, BasePositionTask):
        return np.asarray(task.target, float)
    if isinstance(task, BasePathTask):
        return np.asarray(task.goal, float)
    return None


def apply_detour(tasks: Sequence[Task], base: np.ndarray, detour: Detour) -> list[Task]:
    """``tasks`` with their base tasks sent to ``detour.waypoint`` (structures unchanged)."""
    w = tuple(float(v) for v in detour.waypoint)
    out: list[Task] = []
    for t in tasks:
        if isinstance(t, BasePositionTask):
            t = dataclasses.replace(t, target=w)
        elif isinstance(t, BasePathTask):
            t = dataclasses.replace(t, start=tuple(float(v) for v in np.asarray(base, float)[:2]), goal=w,
                                    reference_progress=None)  # the detour leg is no timed path
        out.append(t)
    return out


def plan_detour(tasks: Sequence[Task], base_pose: np.ndarray, blockers: Sequence[Blocker],
                config: DetourConfig) -> tuple[list[Task], Detour | None]:
    """The hierarchy to solve this step: ``tasks``, or with the highest-priority base task's way blocked, the
    same tasks detoured (every base task to the waypoint)."""
    if not config.enabled or not blockers:
        return list(tasks), None
    goal = next((g for g in map(base_goal, tasks) if g is not None), None)
    if goal is None:
        return list(tasks), None
    detour = detour_waypoint(base_pose[:2], float(base_pose[2]), goal, blockers, config)
    if detour is None:
        return list(tasks), None
    return apply_detour(tasks, base_pose[:2], detour), detour
