"""Going around still blockers (sm2ith.detour) and the braking-only widening of arm joint bounds."""

from __future__ import annotations

import numpy as np
import pytest

from sm2ith import sim
from sm2ith.config import ControllerConfig, DetourConfig, SafetyConfig
from sm2ith.controller import Controller
from sm2ith.detour import Blocker, apply_detour, blockers_from, detour_waypoint, plan_detour
from sm2ith.humans import HumanState
from sm2ith.state import RobotStateInput
from sm2ith.tasks import BasePathTask, BasePositionTask, EEPositionTask
from sm2ith.trajectories import TrajectoryTools

CFG = DetourConfig()
BASE, GOAL = np.array([0.0, 0.0]), np.array([5.0, 0.0])


def test_a_clear_way_needs_no_detour():
    assert detour_waypoint(BASE, 0.0, GOAL, [Blocker((2.0, 1.2), 1.0)], CFG) is None  # beside the way
    assert detour_waypoint(BASE, 0.0, GOAL, [Blocker((2.0, 1.1), 1.0)], CFG) is not None  # within half the extra
    assert detour_waypoint(BASE, 0.0, GOAL, [Blocker((-1.0, 0.0), 1.0)], CFG) is None  # behind
    assert detour_waypoint(BASE, 0.0, GOAL, [Blocker((4.5, 0.0), 1.0)], CFG) is None  # goal inside its disc
    assert detour_waypoint(BASE, 0.0, np.array([9.0, 0.0]), [Blocker((4.0, 0.0), 1.0)], CFG) is None  # too far


@pytest.mark.parametrize("offset, side", [(0.3, -1.0), (-0.3, 1.0)])
def test_the_waypoint_passes_on_the_side_the_blocker_is_not_on(offset, side):
    detour = detour_waypoint(BASE, 0.0, GOAL, [Blocker((2.0, offset), 1.0)], CFG)
    np.testing.assert_allclose(detour.waypoint, [2.0, offset + side * (1.0 + CFG.extra_clearance) * CFG.waypoint_factor])


def test_a_blocker_dead_ahead_is_passed_on_the_heading_side_unless_that_side_is_taken():
    ahead = Blocker((2.0, 0.0), 1.0)
    assert detour_waypoint(BASE, 0.5, GOAL, [ahead], CFG).waypoint[1] > 0  # turned left: pass left
    assert detour_waypoint(BASE, -0.5, GOAL, [ahead], CFG).waypoint[1] < 0
    left_taken = Blocker((2.0, 1.5), 0.5)
    assert detour_waypoint(BASE, 0.5, GOAL, [ahead, left_taken], CFG).waypoint[1] < 0
    right_taken = Blocker((2.0, -1.5), 0.5)
    assert detour_waypoint(BASE, 0.5, GOAL, [ahead, left_taken, right_taken], CFG) is None  # wait


def test_only_still_people_and_obstacles_block():
    walking = HumanState(position=np.array([2.0, 0.0]), velocity=np.array([0.0, 0.8]))
    standing = HumanState(position=np.array([3.0, 0.0]), velocity=np.array([0.05, 0.0]))
    blockers = blockers_from([walking, standing], np.array([[1.0, 3.0, 0.4]]), 0.3, 0.35, 0.5, 0.1, CFG)
    assert [(b.kind, b.center) for b in blockers] == [("human", (3.0, 0.0)), ("obstacle", (1.0, 3.0))]
    assert blockers[0].radius == pytest.approx(0.3 + 0.5 + 0.35)
    assert blockers[1].radius == pytest.approx(0.4 + 0.1 + 0.35)


def test_detoured_tasks_keep_their_structure_and_the_arm_task():
    reach = EEPositionTask(target=(5.0, 0.0, 0.8))
    tasks = [BasePositionTask(target=tuple(GOAL)), BasePathTask(start=(0.0, 0.0), goal=tuple(GOAL)), reach]
    out, detour = plan_detour(tasks, np.array([0.0, 0.0, 0.0]), [Blocker((2.0, 0.3), 1.0)], CFG)
    assert detour is not None and "still human at [2.0, 0.3]" in detour.describe()
    assert [t.structure() for t in out] == [t.structure() for t in tasks]
    np.testing.assert_allclose(out[0].target, detour.waypoint)
    np.testing.assert_allclose(out[1].goal, detour.waypoint)
    assert out[2] is reach
    assert apply_detour(tasks, BASE, detour)[1].start == (0.0, 0.0)
    off, none = plan_detour(tasks, np.zeros(3), [Blocker((2.0, 0.3), 1.0)], DetourConfig(enabled=False))
    assert none is None and off == tasks


def test_config_rejects_nonsense():
    with pytest.raises(ValueError, match="waypoint_factor"):
        DetourConfig(waypoint_factor=0.9)
    with pytest.raises(ValueError, match="still_speed"):
        DetourConfig(still_speed=float("nan"))


def test_arm_bounds_widen_only_along_the_braking_trajectory(stretch):
    cfg = ControllerConfig(robot="stretch3", max_humans=1, max_obstacles=1)
    tools = TrajectoryTools(stretch, cfg)
    q = np.asarray(stretch.home_q, float).copy()
    q[4] = 0.03  # arm extension 3 cm from its lower limit, retracting at 0.2 m/s: braking overshoots
    nu = np.zeros(stretch.nv)
    nu[3] = -0.2
    x0 = np.concatenate([q, nu])
    lo, hi = tools.state_bounds(x0)
    braking = tools.braking(x0)[0][:, 1:]
    assert np.all(braking[4] >= lo[4] - 1e-12) and braking[4].min() < 0.0  # braking stays admissible
    np.testing.assert_allclose(lo[4], np.minimum(0.0, braking[4]))  # and nothing beyond it
    assert lo[4, -1] == pytest.approx(braking[4].min())


def test_stretch_drives_around_a_person_standing_in_its_way(stretch):
    # the two-person pick-and-place scene of Study B: a person stands on the straight way to the goal. The
    # Stretch stood still 0.9 m from them for 110 s before the detour (and, with the old arm bounds, its arm
    # extension ratcheted past its limit here)
    margin = 0.5
    cfg = ControllerConfig(robot="stretch3", max_humans=1, max_obstacles=1, backend="sqp",
                           safety=SafetyConfig(human_margin=margin))
    q = np.asarray(stretch.home_q, float).copy()
    q[:3] = (-3.0, 0.0, 0.0)
    scenario = sim.Scenario(
        name="person standing in the way", robot="stretch3", state=RobotStateInput(q=q, nu=np.zeros(stretch.nv)),
        walkers=[sim.ScriptedWalker(waypoints=[[-1.4, 0.52]])], obstacles=[(3.0, -2.5, 0.2)],
        tasks=[BasePositionTask(target=(2.5, 1.4)), EEPositionTask(target=(2.5, 2.0, 0.7))], duration=40.0)
    res = sim.run(Controller(cfg, robot=stretch), scenario)
    assert res.goal_reached, res.summary()
    assert res.min_clearance_humans >= margin - 0.02, res.summary()
    assert any(out.stats.detour for out in res.outputs) and not res.outputs[-1].stats.detour
