"""Wire schemas <-> controller core: conversions, the checks that keep bad input from the core, the
braking rows, and the messages built from a core output."""

from __future__ import annotations

import ast
import inspect

import numpy as np
import pytest

import robots
import sm2ith.controller
from schemas import HumanPredictions, HumanTracks, RobotState, StaticObstacles, TaskHierarchy, decode, encode
from schemas import Plan as PlanMessage
from schemas.plan import STEP_KINDS
from schemas.humans import HumanPrediction, Track
from schemas.world import StaticObstacle
from services.controller.convert import (
    STEP_KIND, InputRejected, at_time, braking_rows, command_message, humans_input, obstacles_input, plan_message,
    robot_state_input, tasks_input,
)  # fmt: skip
from services.controller.planner import Planner, StepInputs
from services.evaluator.metrics import RunMetrics
from sm2ith.config import ControllerConfig
from sm2ith.state import Command, ControllerOutput, LevelStats, Plan, StepStats
from sm2ith.tasks import ArmPostureTask, BasePathTask, BasePositionTask, EEPositionTask

RIDGEBACK = robots.get_robot("ridgeback_ur10")
STRETCH = robots.get_robot("stretch3")
COV = [[0.01 if i == j else 0.0 for j in range(4)] for i in range(4)]


def state_msg(robot=RIDGEBACK, **changes) -> RobotState:
    q = robot.home_q.copy()
    q[:3] = [1.0, -0.5, 0.3]
    fields = dict(stamp_ns=100, robot_name=robot.name, q=q.tolist(), nu=[0.1] * robot.nv,
                  joint_names=list(robot.joint_names), ee_position=[0.0, 0.0, 1.0], base_pose=q[:3].tolist(),
                  mode="running")  # fmt: skip
    fields.update(changes)
    return RobotState(**fields)


def track(tid, position, velocity=(0.0, 0.0), status="confirmed") -> Track:
    return Track(track_id=tid, status=status, position=list(position), velocity=list(velocity), covariance=COV,
                 radius=0.3, last_seen_ns=0)  # fmt: skip


def predictions_for(tracks: HumanTracks, desired: dict[int, tuple[float, float]], model="orca", stamp=None):
    preds = [HumanPrediction(track_id=t, desired_velocity=list(v), trajectory=[[0.0, 0.0]] * 11)
             for t, v in desired.items()]  # fmt: skip
    return HumanPredictions(stamp_ns=tracks.stamp_ns if stamp is None else stamp, model=model, dt=0.1, horizon=10,
                            predictions=preds)  # fmt: skip


# ----------------------------------------------------------------------------------- robot state
def test_robot_state_becomes_the_cores_q_and_nu():
    msg = state_msg()
    state = robot_state_input(msg, RIDGEBACK)
    np.testing.assert_array_equal(state.q, msg.q)
    np.testing.assert_array_equal(state.nu, msg.nu)


@pytest.mark.parametrize("changes, field", [
    ({"robot_name": "stretch3"}, "robot_state.robot_name"),
    ({"joint_names": ["a"] * RIDGEBACK.nq}, "robot_state.joint_names"),
    ({"nu": [0.0] * (RIDGEBACK.nv - 1)}, "robot_state.nu"),
])  # fmt: skip
def test_a_state_of_another_robot_or_shape_is_rejected(changes, field):
    with pytest.raises(InputRejected) as err:
        robot_state_input(state_msg(**changes), RIDGEBACK)
    assert err.value.field == field


def test_a_joint_far_beyond_its_limit_is_rejected_by_the_cores_validator():
    q = state_msg().q
    q[4] = float(RIDGEBACK.q_max[4]) + 1.0
    with pytest.raises(InputRejected) as err:
        robot_state_input(state_msg(q=q), RIDGEBACK)
    assert "q[4]" in err.value.field and RIDGEBACK.joint_names[4] in err.value.field


# ----------------------------------------------------------------------------------- humans
def test_humans_nearest_first_with_desired_velocities_from_same_stamp_predictions():
    tracks = HumanTracks(stamp_ns=5, tracks=[track(1, (4.0, 0.0), (0.5, 0.0)), track(2, (1.0, 0.0), (0.0, 0.2)),
                                             track(3, (2.0, 0.0)), track(4, (0.5, 0.0), status="tentative")])
    preds = predictions_for(tracks, {1: (0.4, 0.1), 2: (-0.3, 0.0)})
    humans = humans_input(tracks, preds, base_xy=(0.0, 0.0), max_humans=2)
    assert humans.track_ids == [2, 3]  # the tentative track 4 is ignored, track 1 is the farthest
    assert humans.dropped == 1 and humans.source == "orca"
    np.testing.assert_allclose(humans.states[0].desired_velocity, (-0.3, 0.0))
    np.testing.assert_allclose(humans.states[0].velocity, (0.0, 0.2))
    np.testing.assert_allclose(humans.states[1].desired_velocity, (0.0, 0.0))  # no prediction: its velocity
    assert humans.states[0].radius == 0.3


def test_without_predictions_the_desired_velocity_is_the_tracked_one():
    tracks = HumanTracks(stamp_ns=5, tracks=[track(7, (1.0, 1.0), (0.3, -0.2), status="lost")])
    humans = humans_input(tracks, None, (0.0, 0.0), 3)
    assert humans.source == "tracks" and humans.track_ids == [7]
    np.testing.assert_allclose(humans.states[0].desired_velocity, (0.3, -0.2))
    assert humans_input(None, None, (0.0, 0.0), 3).states == []


def test_predictions_of_another_stamp_and_implausible_tracks_are_rejected():
    tracks = HumanTracks(stamp_ns=5, tracks=[track(1, (1.0, 0.0))])
    with pytest.raises(InputRejected) as err:
        humans_input(tracks, predictions_for(tracks, {1: (0.0, 0.0)}, stamp=4), (0.0, 0.0), 3)
    assert err.value.field == "predictions.stamp_ns"
    fast = HumanTracks(stamp_ns=5, tracks=[track(9, (1.0, 0.0), (7.0, 0.0))])
    with pytest.raises(InputRejected) as err:
        humans_input(fast, None, (0.0, 0.0), 3)
    assert "track 9" in err.value.field and "velocity" in err.value.field


def test_obstacles_become_rows_and_bad_ones_are_rejected():
    msg = StaticObstacles(stamp_ns=0, obstacles=[StaticObstacle(obstacle_id="p", center=[1.0, 2.0], radius=0.25)])
    assert obstacles_input(msg) == [(1.0, 2.0, 0.25)]
    assert obstacles_input(None) == []
    far = StaticObstacles(stamp_ns=0, obstacles=[StaticObstacle(obstacle_id="p", center=[1e4, 0.0], radius=0.2)])
    with pytest.raises(InputRejected) as err:
        obstacles_input(far)
    assert err.value.field.startswith("obstacles.obstacles[0]")


# ----------------------------------------------------------------------------------- tasks
def hierarchy(*levels) -> TaskHierarchy:
    return TaskHierarchy(stamp_ns=0, mission_id="m", levels=list(levels))


def test_every_task_kind_maps_to_its_core_task():
    home = [float(v) for v in RIDGEBACK.home_q[3:]]
    tasks = tasks_input(hierarchy(
        {"kind": "ee_position", "target": [1.0, 0.5, 0.9], "weight": 2.0, "tolerance": 0.02},
        {"kind": "ee_position", "target": [0.8, 0.0, 1.0], "frame": "base"},
        {"kind": "base_position", "target": [-1.0, 2.0]},
        {"kind": "base_line", "start": [0.0, 0.0], "goal": [3.0, 0.0], "cruise_speed": 0.5},
        {"kind": "arm_posture", "target": home},
    ), RIDGEBACK)  # fmt: skip
    ee, ee_base, base, line, posture = tasks
    assert isinstance(ee, EEPositionTask) and ee.frame == "world" and ee.target == (1.0, 0.5, 0.9)
    assert ee.weight == 2.0 and ee.lex_tolerance == 0.02
    assert isinstance(ee_base, EEPositionTask) and ee_base.frame == "base"
    assert isinstance(base, BasePositionTask) and base.target == (-1.0, 2.0)
    assert isinstance(line, BasePathTask) and line.goal == (3.0, 0.0) and line.cruise_speed == 0.5
    assert line.heading_weight == 0.0  # holonomic base: no heading term
    assert isinstance(posture, ArmPostureTask) and list(posture.posture) == home


def test_a_timed_base_line_puts_its_reference_where_the_clock_says_each_step():
    msg = hierarchy({"kind": "base_line", "start": [0, 0], "goal": [2, 0], "cruise_speed": 0.2,
                     "timed_from_ns": 3_000_000_000},
                    {"kind": "base_line", "start": [0, 0], "goal": [2, 0], "cruise_speed": 0.2})  # fmt: skip
    tasks = tasks_input(msg, RIDGEBACK)
    timed, projected = at_time(tasks, msg, 8_000_000_000)
    assert timed.reference_progress == pytest.approx(1.0)  # 5 s at 0.2 m/s
    assert projected.reference_progress is None
    assert at_time(tasks, msg, 1_000_000_000)[0].reference_progress == 0.0  # before its start: at the start
    with pytest.raises(ValueError, match="timed_from_ns"):
        hierarchy({"kind": "base_line", "start": [0, 0], "goal": [2, 0], "cruise_speed": 0.2, "timed_from_ns": -1})


def test_a_diff_drive_base_line_keeps_its_heading():
    (line,) = tasks_input(hierarchy({"kind": "base_line", "start": [0, 0], "goal": [2, 0], "cruise_speed": 0.2}),
                          STRETCH)  # fmt: skip
    assert line.heading_weight > 0


@pytest.mark.parametrize("level, field", [
    ({"kind": "arm_posture", "target": [0.0, 0.0]}, "tasks.levels.0.target"),
    ({"kind": "ee_position", "target": [1.0, 0.0, 9.0]}, "tasks.tasks[0] (EEPositionTask).target"),
    ({"kind": "base_position", "target": [1e3, 0.0]}, "tasks.tasks[0] (BasePositionTask).target"),
])  # fmt: skip
def test_hierarchies_the_robot_cannot_execute_are_rejected(level, field):
    with pytest.raises(InputRejected) as err:
        tasks_input(hierarchy(level), RIDGEBACK)
    assert err.value.field == field


# ----------------------------------------------------------------------------------- outputs
@pytest.mark.parametrize("robot", [RIDGEBACK, STRETCH], ids=lambda r: r.name)
def test_braking_rows_stop_every_axis_together_within_the_limits(robot):
    nu0 = 0.8 * np.where(np.arange(robot.nv) % 2 == 0, robot.v_max, robot.v_min)
    dt = 0.1
    nu, u = braking_rows(robot, nu0, dt, 30)
    np.testing.assert_allclose(nu[0], nu0)
    np.testing.assert_allclose(nu[1:], nu[:-1] + dt * u[:-1], atol=1e-12)  # rows are consistent
    assert np.all(u >= robot.u_min - 1e-12) and np.all(u <= robot.u_max + 1e-12)
    moving = np.abs(nu) > 1e-12
    assert np.all(moving == moving[:, :1]) or not np.any(nu[-1])  # all axes at rest from the same row on
    assert not np.any(nu[-1] + dt * u[-1])
    ratios = nu[moving.any(axis=1)] / nu0  # the same fraction of the start velocity on every axis
    np.testing.assert_allclose(ratios, ratios[:, :1] * np.ones_like(ratios), atol=1e-12)
    np.testing.assert_array_equal(braking_rows(robot, np.zeros(robot.nv), dt, 5)[0], np.zeros((5, robot.nv)))


def core_output(robot=RIDGEBACK, N=4, humans=1, fallback="none") -> ControllerOutput:
    rng = np.random.default_rng(0)
    q = np.tile(robot.home_q, (N + 1, 1))
    nu = rng.normal(size=(N + 1, robot.nv)) * 0.1
    u = np.diff(nu, axis=0) / 0.1
    plan = Plan(dt=0.1, q=q, nu=nu, u=u, base=q[:, :3].copy(), ee=np.ones((N + 1, 3)),
                humans=np.arange(humans * (N + 1) * 2, dtype=float).reshape(humans, N + 1, 2),
                human_velocities=np.zeros((humans, N, 2)))  # fmt: skip
    stats = StepStats(levels=[LevelStats(0, "ee_world", "Solve_Succeeded", True, 7, 12.5, float("nan"))],
                      total_ms=20.0, fallback=fallback)  # fmt: skip
    return ControllerOutput(command=Command(dt=0.1, nu=nu[1:], u=u), plan=plan, stats=stats)


def test_command_rows_are_the_plans_velocity_at_each_step_start_and_its_acceleration():
    out = core_output()
    cmd = command_message(out, 42, RIDGEBACK.name, "sm2ith/ipopt/pred:cvmm", plan_seq=3)
    np.testing.assert_allclose(cmd.nu, out.plan.nu[:4])  # row 0: the measured velocity
    np.testing.assert_allclose(cmd.u, out.plan.u)
    assert cmd.stamp_ns == 42 and cmd.valid_for_s == pytest.approx(0.4) and cmd.plan_seq == 3


#: Every kind the core executes (StepStats.fallback), what the wire says it executed, and its status.
EXECUTED = [("none", "solved", "ok"), ("partial", "partial", "fallback_partial"),
            ("unconverged", "unconverged", "fallback_unconverged"), ("rescue", "rescue", "fallback_rescue"),
            ("shifted", "shifted", "fallback_shifted"), ("braking", "brake", "fallback_brake")]  # fmt: skip


@pytest.mark.parametrize("fallback, kind, status", EXECUTED, ids=[e[0] for e in EXECUTED])
def test_plan_message_carries_the_plan_the_humans_and_sane_stats(fallback, kind, status):
    out = core_output(humans=2, fallback=fallback)
    msg = plan_message(out, 42, RIDGEBACK.name, "sm2ith", [11, 5], "ipopt", step=9)
    assert msg.horizon == 4 and len(msg.q_trajectory) == 5 and msg.times[-1] == pytest.approx(0.4)
    assert [h.track_id for h in msg.human_trajectories] == [11, 5]
    np.testing.assert_allclose(msg.human_trajectories[1].trajectory, out.plan.humans[1])
    assert msg.stats.step_kind == kind and msg.stats.status == status and msg.stats.step == 9
    assert (msg.stats.status == "ok") == (kind == "solved")  # only a solved step is "ok"
    assert msg.stats.levels[0].cost == 0.0 and msg.stats.levels[0].iterations == 7  # NaN cost made finite
    assert decode(PlanMessage, encode(msg)).stats.step_kind == kind  # as the recorder and evaluator read it


def test_a_kind_the_wire_does_not_know_is_refused_not_reported_as_ok():
    with pytest.raises(ValueError, match="'weird'"):
        plan_message(core_output(fallback="weird"), 42, RIDGEBACK.name, "sm2ith", [0], "ipopt", step=1)


def _kinds_the_core_sets() -> set[str]:
    """The string values ``Controller.step`` assigns to ``stats.fallback`` and ``Controller._fallback``
    returns as its kind, read from the core's source."""
    tree = ast.parse(inspect.getsource(sm2ith.controller))
    found: set[str] = set()

    def strings(node) -> set[str]:
        return {n.value for n in ast.walk(node) if isinstance(n, ast.Constant) and isinstance(n.value, str)}

    for fn in ast.walk(tree):
        if not isinstance(fn, ast.FunctionDef):
            continue
        for node in ast.walk(fn):
            if fn.name == "step" and isinstance(node, ast.Assign) and any(
                    isinstance(t, ast.Attribute) and t.attr == "fallback" for t in node.targets):
                found |= strings(node.value)
            if fn.name == "_fallback" and isinstance(node, ast.Return) and isinstance(node.value, ast.Tuple):
                found |= strings(node.value.elts[-1])
    return found


def test_every_kind_the_core_executes_has_a_wire_step_kind():
    assert _kinds_the_core_sets() == set(STEP_KIND) == {e[0] for e in EXECUTED}
    assert set(STEP_KIND.values()) == set(STEP_KINDS) - {"hold"}  # a hold is the planner's, not the core's


class RescuingCore:
    """A stand-in for the core whose every step executes a rescue plan (its interactive solve failed)."""

    def step(self, state, humans, obstacles, tasks) -> ControllerOutput:
        return core_output(humans=0, fallback="rescue")

    def reset(self) -> None:
        pass


def test_a_step_that_executes_a_rescue_plan_is_counted_as_rescue_not_ok():
    planner = Planner(ControllerConfig(robot=RIDGEBACK.name, max_obstacles=0))
    planner.core = RescuingCore()
    task = hierarchy({"kind": "base_position", "target": [1.0, -0.5]})
    result = planner.step(StepInputs(state_msg(), hierarchy=task), stamp_ns=100)
    assert result.plan is not None and result.command is not None and not result.held
    stats = result.plan.stats
    assert stats.step_kind == "rescue" and stats.status == "fallback_rescue" != "ok"
    metrics = RunMetrics(RIDGEBACK.name)  # the evaluator, fed the plan as recorded
    metrics.solver.on_plan(decode(PlanMessage, encode(result.plan)))
    metrics.solver.on_command(result.command)
    summary = metrics.summary()
    assert summary["steps"]["rescue"] == 1 and summary["steps"]["solved"] == 0 and summary["fallback_steps"] == 1
    assert summary["solver_statuses"] == {"fallback_rescue": 1}


def test_a_hold_sends_no_plan_and_is_counted_as_hold_from_its_command():
    planner = Planner(ControllerConfig(robot=RIDGEBACK.name, max_obstacles=0))
    planner.core = RescuingCore()  # never reached: without a task hierarchy the robot is held
    result = planner.step(StepInputs(state_msg()), stamp_ns=100)
    assert result.held == "no task hierarchy yet" and result.plan is None and result.command.source == "hold"
    metrics = RunMetrics(RIDGEBACK.name)
    metrics.solver.on_command(result.command)
    metrics.solver.on_command(result.command)  # the same answer again (a repeated lockstep tick): one step
    summary = metrics.summary()
    assert summary["steps"]["hold"] == 1 and summary["fallback_steps"] == 1 and summary["solver_steps"] == 0
