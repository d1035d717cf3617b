"""The sequencer's phase logic: tolerance held for hold_s switches, excursions reset the hold, timeouts
fail with a reason, references resolve (objects, start, here, home), hierarchies publish on change."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from schemas import RobotState
from schemas.tasks import ArmPostureTask, BaseLineTask, BasePositionTask, EEPositionTask
from services.sequencer.mission import expand_mission
from services.sequencer.runner import MissionRunner, level_error

NS = 1_000_000_000
STRETCH = robots.get_robot("stretch3")


def state_at(q, t_s: float = 0.0, robot=STRETCH) -> RobotState:
    q = np.asarray(q, dtype=float)
    return RobotState(stamp_ns=int(round(t_s * NS)), robot_name=robot.name, q=q.tolist(), nu=[0.0] * robot.nv,
                      joint_names=list(robot.joint_names), ee_position=np.asarray(robot.ee_position(q)).ravel().tolist(),
                      base_pose=q[:3].tolist(), mode="running")  # fmt: skip


def base_q(x: float, y: float, yaw: float = 0.0) -> np.ndarray:
    q = STRETCH.home_q.copy()
    q[:3] = [x, y, yaw]
    return q


def two_phase_mission(hold_s: float = 0.5, timeout_s: float = 10.0):
    return expand_mission({
        "robot": "stretch3", "kind": "phases", "id": "test",
        "phases": [
            {"name": "go", "levels": [{"kind": "base_position", "name": "go", "target": [1.0, 0.0]}],
             "complete_when": {"go": 0.05}, "hold_s": hold_s, "timeout_s": timeout_s},
            {"name": "back", "levels": [{"kind": "base_line", "name": "back", "goal": "start", "cruise_speed": 0.2},
                                        {"kind": "arm_posture", "name": "stow", "target": "home"}],
             "complete_when": {"back": 0.05}, "hold_s": hold_s, "event": "done", "timeout_s": timeout_s},
        ],
    }, source="test")  # fmt: skip


def kinds(out) -> list[str]:
    return [e.kind for e in out.events]


def test_start_publishes_the_first_hierarchy_and_the_started_event():
    runner = MissionRunner(two_phase_mission())
    assert runner.update(0, objects={}).events == []  # no robot state yet: nothing to do
    out = runner.update(0, state=state_at(base_q(0.0, 0.0)))
    assert kinds(out) == ["started"] and out.events[0].levels == ["go"]
    assert out.hierarchy == [BasePositionTask(name="go", target=[1.0, 0.0])]


@pytest.mark.parametrize("time_indexed", [True, False])
def test_a_time_indexed_carry_line_is_timed_from_its_phase_start(time_indexed):
    mission = expand_mission({"robot": "stretch3", "kind": "cup", "goal": [3.0, 0.0], "time_indexed": time_indexed},
                             source="test")  # fmt: skip
    runner = MissionRunner(mission)
    out = runner.update(int(2.5 * NS), state=state_at(base_q(-3.0, 0.0), 2.5))
    (line,) = [spec for spec in out.hierarchy if isinstance(spec, BaseLineTask)]
    assert line.timed_from_ns == (int(2.5 * NS) if time_indexed else None)
    assert line.start == [-3.0, 0.0]


def test_tolerance_held_for_hold_s_switches_to_the_next_phase():
    runner = MissionRunner(two_phase_mission(hold_s=0.5))
    runner.update(0, state=state_at(base_q(0.0, 0.0)))
    for t in (1.0, 1.2, 1.4):  # within 0.05 m from t = 1.0 s, but not yet for 0.5 s
        out = runner.update(int(t * NS), state=state_at(base_q(0.97, 0.01), t))
        assert out.events == [] and runner.index == 0
    out = runner.update(int(1.5 * NS), state=state_at(base_q(0.98, 0.0), 1.5))
    assert kinds(out) == ["task_switched"] and out.events[0].levels == ["back", "stow"]
    assert "phase 'go' complete after 1.5 s" in out.events[0].detail
    # the next phase's references: the line runs from where this phase started to the mission start
    back, stow = out.hierarchy
    assert isinstance(back, BaseLineTask) and back.start == [0.98, 0.0] and back.goal == [0.0, 0.0]
    assert isinstance(stow, ArmPostureTask) and stow.target == pytest.approx(list(STRETCH.home_q[3:]))


def test_leaving_the_tolerance_resets_the_hold_timer():
    runner = MissionRunner(two_phase_mission(hold_s=0.5))
    runner.update(0, state=state_at(base_q(0.0, 0.0)))
    runner.update(int(1.0 * NS), state=state_at(base_q(1.0, 0.0), 1.0))
    runner.update(int(1.3 * NS), state=state_at(base_q(1.2, 0.0), 1.3))  # out again
    out = runner.update(int(1.6 * NS), state=state_at(base_q(1.0, 0.0), 1.6))
    assert out.events == []  # 0.6 s after first entering, but only 0 s since re-entering
    out = runner.update(int(2.1 * NS), state=state_at(base_q(1.0, 0.0), 2.1))
    assert kinds(out) == ["task_switched"]


def test_the_last_phase_ends_the_mission_done():
    runner = MissionRunner(two_phase_mission(hold_s=0.0))
    runner.update(0, state=state_at(base_q(0.0, 0.0)))
    runner.update(int(1 * NS), state=state_at(base_q(1.0, 0.0), 1))
    out = runner.update(int(2 * NS), state=state_at(base_q(0.01, 0.0), 2))
    assert kinds(out) == ["done"] and runner.finished == "done"
    assert runner.update(int(3 * NS), state=state_at(base_q(5, 5), 3)).events == []  # finished: quiet


def test_a_timeout_fails_the_mission_with_a_reason():
    runner = MissionRunner(two_phase_mission(timeout_s=2.0))
    runner.update(0, state=state_at(base_q(0.0, 0.0)))
    assert runner.update(int(2.0 * NS), state=state_at(base_q(0.5, 0.0), 2.0)).events == []
    out = runner.update(int(2.1 * NS), state=state_at(base_q(0.5, 0.0), 2.1))
    assert kinds(out) == ["failed"] and runner.finished == "failed"
    reason = out.events[0].reason
    assert "phase 'go' timed out after 2 s" in reason and "go 0.500 (needs <= 0.05)" in reason
    # also when states stop advancing the phase, the periodic check fails it
    runner2 = MissionRunner(two_phase_mission(timeout_s=2.0))
    runner2.update(0, state=state_at(base_q(0.0, 0.0)))
    assert runner2.check_timeout(int(1.0 * NS)).events == []
    assert kinds(runner2.check_timeout(int(2.5 * NS))) == ["failed"]


def pick_place_mission():
    return expand_mission({"robot": "stretch3", "kind": "pick_and_place", "object": "hat", "place": [2.0, -1.0, 0.7],
                           "hold_s": 0.2, "timeout_s": 30}, source="pp")  # fmt: skip


def q_with_ee_at(target, start_q) -> np.ndarray:
    """A configuration whose EE is at ``target``: the arm's home pose, the base moved under it."""
    q = np.array(start_q, dtype=float)
    ee = np.asarray(STRETCH.ee_position(q)).ravel()
    q[:2] += np.asarray(target[:2]) - ee[:2]
    q[3] += target[2] - ee[2]  # lift
    return q


def test_pick_and_place_runs_picked_placed_done_with_the_object_as_reference():
    runner = MissionRunner(pick_place_mission())
    start = base_q(-3.0, 0.0)
    out = runner.update(0, state=state_at(start))
    assert kinds(out) == [] and out.hierarchy is None  # waits for the object's position
    hat = [2.5, 2.0, 0.7]
    out = runner.update(0, objects={"hat": hat})
    assert kinds(out) == ["started"] and runner.index == 0
    assert runner.hierarchy == [EEPositionTask(name="reach", target=hat)]
    events, t = [], 0.0
    for target in (hat, [2.0, -1.0, 0.7], None):
        q = base_q(-3.0, 0.0) if target is None else q_with_ee_at(target, start)
        for _ in range(4):
            t += 0.1
            out = runner.update(int(t * NS), state=state_at(q, t))
            events += kinds(out)
    assert events == ["picked", "task_switched", "placed", "task_switched", "done"]
    assert runner.finished == "done"


def test_the_picked_event_names_the_object_for_the_world():
    runner = MissionRunner(pick_place_mission())
    hat = [2.5, 2.0, 0.7]
    runner.update(0, state=state_at(base_q(-3.0, 0.0)), objects={"hat": hat})
    q = q_with_ee_at(hat, base_q(-3.0, 0.0))
    runner.update(int(0.1 * NS), state=state_at(q, 0.1))
    picked = runner.update(int(0.4 * NS), state=state_at(q, 0.4)).events[0]
    assert picked.kind == "picked" and "hat" in picked.detail.split()  # how the world finds what was picked


def test_a_missing_object_fails_with_its_name_at_the_timeout():
    runner = MissionRunner(pick_place_mission())
    runner.update(0, state=state_at(base_q(0, 0)), objects={"cap": [1, 1, 0.7]})
    assert runner.update(int(29 * NS), state=state_at(base_q(0, 0), 29)).events == []
    out = runner.update(int(31 * NS), state=state_at(base_q(0, 0), 31))
    assert kinds(out) == ["failed"]
    assert "did not start within 30 s" in out.events[0].reason
    assert "object 'hat' is not on world/objects (known: cap)" in out.events[0].reason
    # an object that disappears mid-mission fails the phase at its timeout, naming it
    runner = MissionRunner(expand_mission({"robot": "stretch3", "kind": "phases", "phases": [
        {"name": "a", "levels": [{"kind": "base_position", "name": "a", "target": [0, 0]}], "complete_when": {"a": 0.1}},
        {"name": "b", "levels": [{"kind": "ee_position", "name": "b", "target": {"object": "hat"}}],
         "complete_when": {"b": 0.1}, "event": "done", "timeout_s": 5}]}, source="x"))  # fmt: skip
    runner.update(0, state=state_at(base_q(0, 0)), objects={})
    runner.update(int(1 * NS), state=state_at(base_q(0, 0), 1))
    assert runner.index == 1
    out = runner.update(int(6.1 * NS), state=state_at(base_q(0, 0), 6.1))
    assert "phase 'b' timed out after 5 s: object 'hat' is not on world/objects" in out.events[0].reason


def test_the_hierarchy_is_republished_only_when_a_target_moves():
    runner = MissionRunner(pick_place_mission())
    runner.update(0, state=state_at(base_q(0, 0)), objects={"hat": [2.5, 2.0, 0.7]})
    assert runner.update(int(0.1 * NS), objects={"hat": [2.5003, 2.0, 0.7]}).hierarchy is None
    moved = runner.update(int(0.2 * NS), objects={"hat": [2.6, 2.0, 0.7]}).hierarchy
    assert moved == [EEPositionTask(name="reach", target=[2.6, 2.0, 0.7])]


def test_errors_use_the_robots_kinematics():
    q = base_q(1.0, 2.0, np.pi / 2)
    state = state_at(q)
    ee_base = np.asarray(STRETCH.ee_position_base(q)).ravel()
    assert level_error(EEPositionTask(target=ee_base.tolist(), frame="base"), state, STRETCH) == pytest.approx(0, abs=1e-9)
    # the same point in the world frame is elsewhere: the base turned and moved
    assert level_error(EEPositionTask(target=ee_base.tolist(), frame="world"), state, STRETCH) > 1.0
    assert level_error(BaseLineTask(start=[0, 0], goal=[1.0, 2.5], cruise_speed=0.2), state, STRETCH) == pytest.approx(0.5)
    posture = list(STRETCH.home_q[3:])
    posture[1] += 0.2
    assert level_error(ArmPostureTask(target=posture), state, STRETCH) == pytest.approx(0.2)


def test_a_state_of_another_robot_is_ignored():
    runner = MissionRunner(two_phase_mission())
    ur10 = robots.get_robot("ridgeback_ur10")
    assert runner.update(0, state=state_at(ur10.home_q, robot=ur10)).events == []
    assert runner.index == -1
