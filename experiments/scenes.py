"""The scene variants the studies need, as YAML-ready dicts that ``extends:`` a stock scene.

- :func:`short_variant`: a carry / reach-the-goal scene with a nearer goal and a shorter timeout;
- :func:`pick_place_scene`, :func:`random_targets_scene`: Study B's Fig. 6 scenes, for the Stretch 3
  with a base-approach mission (:func:`stretch_approach_mission`), and the randomized targets
  drawn per seed;
- :func:`crossing_scene`: the sweep's Fig. 3 room with people crossing it at random (:func:`random_crossers`).

An inline ``mission`` (one with a ``kind``) replaces the stock scene's; see :func:`experiments.runner.prepare`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml

from services.scene import SCENES_DIR
from services.sequencer.mission import RandomPickPlacePreset, resolve_mission_file

#: Goal of the shortened carry missions of the smoke preset (the room spans x in [-4, 4]) and their
#: timeout (3.5 m at 0.2 m/s is 17.5 s unhindered).
SHORT_GOAL = (0.5, 0.0)
SHORT_TIMEOUT_S = 45.0
#: The goal of deploy/missions/reach_goal_stretch3.yaml (paper Fig. 8).
FIG8_GOAL = (3.0, 0.0)

#: How the stock Fig. 6 scene names spell each robot.
ROBOT_SCENE = {"stretch3": "stretch", "ridgeback_ur10": "ridgeback"}


def stock(name: str) -> str:
    """The absolute path of a stock scene (for ``extends:``)."""
    return str(SCENES_DIR / f"{name}.yaml")


def short_variant(base: str, goal: Sequence[float] = SHORT_GOAL, timeout_s: float = SHORT_TIMEOUT_S) -> dict[str, Any]:
    """``base`` (a carry or reach-the-goal scene) with its goal moved to ``goal`` and its mission
    timeout set to ``timeout_s``: a shorter mission."""
    if base.startswith("fig8"):
        levels = [{"kind": "base_line", "name": "to_goal", "start": "here", "goal": list(goal), "cruise_speed": 0.2},
                  {"kind": "arm_posture", "name": "stow", "target": "home"}]  # fmt: skip
        phase = {"name": "to_goal", "levels": levels, "complete_when": {"to_goal": 0.1}, "hold_s": 0.5,
                 "event": "done", "timeout_s": timeout_s}  # fmt: skip
        return {"extends": stock(base), "mission": {"robot": "stretch3", "kind": "phases", "phases": [phase]}}
    return {"extends": stock(base), "mission": {"goal": list(goal), "timeout_s": timeout_s}}


#: Where the Fig. 8 person of the passing variant walks after blocking the robot: past it on its left
#: (the arm reaches out to the right), to the corner behind it. (A point just beside where the robot
#: was pushed back to, e.g. (-3.6, 0.6), leaves the person standing in front of it for good.)
PASSING_WAYPOINT = (-3.8, 2.6)


def adversary_passing_scene() -> dict[str, Any]:
    """Fig. 8 with a person who, after blocking the robot, walks on *past* it to the far side of the room
    (the paper's "both agents proceed while avoiding each other") instead of off to the wall."""
    walker = {"waypoints": [list(PASSING_WAYPOINT)], "route": "once"}
    return {"extends": stock("fig8_adversarial"), "world": {"walkers": {"adversary": walker}}}


#: Stretch 3: how far to the side of its base (the arm reaches out to the right) the EE is picked and placed, m.
STRETCH_SIDE_REACH_M = 0.6
#: The Fig. 6 hat and place point (deploy/scenes/fig6_base.yaml, deploy/missions/pick_place_stretch3.yaml).
FIG6_HAT = (2.5, 2.0, 0.7)
FIG6_PLACE = (2.5, -2.0, 0.7)


def centre_standoff(target: Sequence[float], reach: float = STRETCH_SIDE_REACH_M) -> list[float]:
    """The point ``reach`` from ``target`` towards the room's long axis (y = 0): where the Stretch 3
    stands to pick or place at ``target`` near a long wall, turning on the spot to bring its arm round."""
    x, y = float(target[0]), float(target[1])
    return [round(x, 3), round(y - math.copysign(reach, y) if y else y + reach, 3)]


def stretch_approach_mission(reaches: Sequence[tuple[str, str, Sequence[float], Any]]) -> dict[str, Any]:
    """A Stretch 3 mission: for each ``(name, event, point, ee_target)`` a phase bringing the base to
    the :func:`centre_standoff` of ``point`` (top priority) while the EE reaches ``ee_target`` (the
    base turns on the spot to bring the arm round); then back to the start with the arm stowed.

    The stock ``pick_place_stretch3`` mission has EE levels only; with them the Stretch's
    short-horizon MPC takes minutes to bring its sideways arm to the hat (a probe run: picked after
    130 s, the place phase timed out). Standoffs beside the straight line from the start to the hat
    do not work either: the Fig. 6 person waits at (0.5, 2.5), next to that line, and the robot stops
    in front of them (base-line or base-position approach alike) until the phase times out; standoffs
    towards the room's axis keep the approach away from the walls where the people wait.
    """
    phases = []
    for name, event, point, target in reaches:
        standoff = centre_standoff(point)
        phases.append({"name": name, "event": event, "timeout_s": 120, "hold_s": 0.5,
                       "levels": [{"kind": "base_position", "name": "approach", "target": standoff},
                                  {"kind": "ee_position", "name": "reach", "target": target}],
                       "complete_when": {"reach": 0.05}})  # fmt: skip
    phases.append({"name": "return", "event": "done", "timeout_s": 120, "hold_s": 0.5,
                   "levels": [{"kind": "base_position", "name": "return", "target": "start"},
                              {"kind": "arm_posture", "name": "stow", "target": "home"}],
                   "complete_when": {"return": 0.15}})  # fmt: skip
    return {"robot": "stretch3", "kind": "phases", "phases": phases}


#: Study B's people start to yield once a collision is this close in time (RVO2's time horizon, s; the stock
#: scenes' 2 s). A person who yields before a collision enters the robot's 1 s plan (N dt) leaves no interaction
#: to predict: with 2 s, 2 of 5 paired SM²ITH/CVMM runs of the Stretch with two people were the same run and the
#: methods' medians were 75.7/75.9 s (docs/results/studies-2026-12-20/B); with 1 s, none of 5 was, 75.7/84.9 s
#: (docs/results/studies-2026-12-20/B-late-yield). In process: ``python -m bench.fidelity --walker-horizon S``.
B_YIELD_HORIZON_S = 1.0


def late_yielding(scene: dict[str, Any]) -> dict[str, Any]:
    """``scene`` with Study B's people yielding within the robot's horizon (:data:`B_YIELD_HORIZON_S`)."""
    world = dict(scene.get("world", {}))
    world["crowd"] = dict(world.get("crowd", {}), time_horizon=B_YIELD_HORIZON_S)
    return dict(scene, world=world)


def pick_place_scene(robot: str, n: int) -> dict[str, Any]:
    """The Fig. 6 scene with ``n`` people yielding late; for the Stretch 3 with a base-approach mission."""
    scene = {"extends": stock(f"fig6_{ROBOT_SCENE[robot]}_{n}h")}
    if robot == "stretch3":
        reaches = [("pick", "picked", FIG6_HAT, {"object": "hat"}), ("place", "placed", FIG6_PLACE, list(FIG6_PLACE))]
        scene["mission"] = stretch_approach_mission(reaches)
    return late_yielding(scene)


def random_targets_scene(robot: str, seed: int) -> dict[str, Any]:
    """The randomized pick-and-place scene of ``robot``, its targets drawn from ``seed`` (the stock
    mission's regions and cycles); for the Stretch 3 the drawn points in a base-approach mission."""
    scene = f"fig6_{ROBOT_SCENE[robot]}_random"
    draw_seed = 1000 + seed
    if robot != "stretch3":
        return late_yielding({"extends": stock(scene), "mission": {"seed": draw_seed}})
    data = yaml.safe_load(resolve_mission_file(f"random_pick_place_{robot}").read_text())
    preset = RandomPickPlacePreset.model_validate(data | {"seed": draw_seed})
    reaches = []
    for i, (pick, place) in enumerate(preset.draw(), start=1):
        reaches += [(f"pick_{i}", "picked", pick, pick), (f"place_{i}", "placed", place, place)]
    return late_yielding({"extends": stock(scene), "mission": stretch_approach_mission(reaches)})


#: The sweep's room (the Fig. 3 one): walkers start and end on its long walls (y = ±WALL_Y), so that
#: every crossing cuts the robot's path (y = 0) and nobody ends up standing in it.
WALL_Y = 2.6
CROSS_X = 3.2
MIN_START_GAP_M = 0.9


def random_crossers(n: int, seed: int) -> dict[str, dict[str, Any]]:
    """``n`` reactive walkers, each crossing the room once from a random point on one long wall to a
    random point on the opposite one; random speeds (0.4-0.7 m/s) and start delays (0-8 s), seeded."""
    rng = np.random.default_rng(seed)
    walkers: dict[str, dict[str, Any]] = {}
    starts: list[np.ndarray] = []
    for _ in range(10_000):
        if len(walkers) == n:
            break
        side = rng.choice([-1.0, 1.0])
        start = np.array([rng.uniform(-CROSS_X, CROSS_X), side * WALL_Y])
        end = np.array([rng.uniform(-CROSS_X, CROSS_X), -side * WALL_Y])
        if any(np.linalg.norm(start - s) < MIN_START_GAP_M for s in starts):
            continue
        starts.append(start)
        walkers[f"h{len(walkers) + 1}"] = {
            "kind": "reactive", "start": [round(float(v), 3) for v in start],
            "waypoints": [[round(float(v), 3) for v in end]], "route": "once",
            "speed": round(float(rng.uniform(0.4, 0.7)), 3), "start_delay_s": round(float(rng.uniform(0.0, 8.0)), 2),
            "enabled": True,
        }  # fmt: skip
    if len(walkers) < n:
        raise RuntimeError(f"cannot place {n} walkers {MIN_START_GAP_M} m apart on the walls")
    return walkers


def crossing_scene(n: int, seed: int, mission: dict[str, Any] | None = None) -> dict[str, Any]:
    """The Fig. 3 cup task (Stretch 3, B >= E) among ``n`` random crossers (their routes from ``seed``);
    ``mission``: overrides of the cup mission (e.g. a nearer goal, a shorter timeout)."""
    scene: dict[str, Any] = {"extends": stock("fig3_cup_1h"), "world": {"walkers": random_crossers(n, seed)}}
    return scene | ({"mission": mission} if mission else {})


