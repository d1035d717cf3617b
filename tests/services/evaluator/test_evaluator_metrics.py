"""The evaluator's metrics from ground truth and the stack's messages, and the printed summary."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

import robots
from schemas import MissionEvent, Plan, RobotCommand, RobotState, SafetyStatus, StaticObstacles, WorldGroundTruth
from schemas.plan import STATUS_OF_STEP_KIND, STEP_KINDS, SolverStats
from schemas.world import GroundTruthHuman, StaticObstacle
from services.evaluator.metrics import INTIMATE_SPACE_M, MonitorLog, RunMetrics, SafetyLog, monitor_substeps
from services.evaluator.session import format_summary, session_dir

ROBOT = robots.get_robot("ridgeback_ur10")
Q = ROBOT.home_q.copy()
NS = 1_000_000_000


def truth(t_s: float, *people: tuple[float, float]) -> WorldGroundTruth:
    humans = [GroundTruthHuman(human_id=i, position=list(p), velocity=[0.0, 0.0], radius=0.3)
              for i, p in enumerate(people)]  # fmt: skip
    return WorldGroundTruth(stamp_ns=int(t_s * NS), sim_time_ns=int(t_s * NS), humans=humans, robot_q=Q.tolist())


def position_at_clearance(log: SafetyLog, clearance: float) -> tuple[float, float]:
    """A point along +y from the base where a person's cylinder is ``clearance`` from the robot body."""
    lo, hi = 0.0, 5.0
    for _ in range(60):
        mid = (lo + hi) / 2
        c, _, _ = log.clearances(Q, np.array([[Q[0], Q[1] + mid]]), np.array([0.3]))
        lo, hi = (mid, hi) if c[0] < clearance else (lo, mid)
    return float(Q[0]), float(Q[1] + hi)


def test_clearance_is_the_distance_between_the_spheres_and_the_cylinder():
    log = SafetyLog(ROBOT.name)
    centers = ROBOT.sphere_centers_numeric(Q)
    person = np.array([[3.0, -1.0]])
    clear, centre, _ = log.clearances(Q, person, np.array([0.3]))
    expected = np.min(np.hypot(centers[0] - 3.0, centers[1] + 1.0) - ROBOT.sphere_radii)
    assert centre[0] == pytest.approx(expected) and clear[0] == pytest.approx(expected - 0.3)


def test_contact_episodes_contact_time_and_intimate_time_from_ground_truth():
    log = SafetyLog(ROBOT.name)
    far, touching = (Q[0] + 5.0, Q[1]), position_at_clearance(log, -0.05)
    intimate = position_at_clearance(log, INTIMATE_SPACE_M - 0.3 - 0.1)  # centre 0.35 m from the body
    for k, p in enumerate([far, touching, touching, far, intimate, intimate, touching, far]):
        log.on_ground_truth(truth(0.1 * k, p))
    log.on_ground_truth(truth(0.3, far))  # a repeated / older stamp is ignored
    assert log.collisions == 2  # two separate contacts
    assert log.collision_time_s == pytest.approx(0.3)  # samples 1, 2 and 6, 0.1 s each
    assert log.intimate_time_s == pytest.approx(0.5)  # in contact counts as intimate too
    assert log.min_human == pytest.approx(-0.05, abs=1e-6)
    assert log.samples == 8


def test_obstacle_clearance_and_collisions():
    log = SafetyLog(ROBOT.name)
    log.on_obstacles(StaticObstacles(stamp_ns=0, obstacles=[
        StaticObstacle(obstacle_id="in", center=[float(Q[0]), float(Q[1])], radius=0.2)]))
    log.on_ground_truth(truth(0.0))
    log.on_ground_truth(truth(0.1))
    assert log.obstacle_collisions == 1 and log.min_obstacle < 0 and math.isinf(log.min_human)


def plan(total_ms: float, status: str = "ok", t_s: float = 0.0, kind: str | None = None) -> Plan:
    """A plan stamped ``t_s``; its stats say ``status`` (and ``kind``, else the kind inferred from the status)."""
    kind_field = {} if kind is None else {"step_kind": kind}
    stats = SolverStats(backend="ipopt", status=status, levels=[], total_ms=total_ms, step=0, **kind_field)
    return Plan(stamp_ns=int(round(t_s * NS)), robot_name=ROBOT.name, method="sm2ith", dt=0.1, horizon=1,
                times=[0.0, 0.1], base_trajectory=[[0.0] * 3] * 2, ee_trajectory=[[0.0] * 3] * 2,
                q_trajectory=[[0.0]] * 2, human_trajectories=[], stats=stats)  # fmt: skip


def kind_plan(kind: str, t_s: float = 0.0) -> Plan:
    return plan(10.0, STATUS_OF_STEP_KIND[kind], t_s, kind)


def safety(t_s: float, state: str = "ok", **counts) -> SafetyStatus:
    return SafetyStatus(stamp_ns=int(round(t_s * NS)), state=state, **counts)


def robot_state(t_s: float, mode: str = "running") -> RobotState:
    return RobotState(stamp_ns=int(round(t_s * NS)), robot_name=ROBOT.name, q=Q.tolist(), nu=[0.0] * ROBOT.nv,
                      joint_names=list(ROBOT.joint_names), ee_position=[0.0, 0.0, 1.0], base_pose=Q[:3].tolist(),
                      mode=mode)  # fmt: skip


def command(t_s: float, source: str = "sm2ith/ipopt/pred:cvmm") -> RobotCommand:
    return RobotCommand(stamp_ns=int(t_s * NS), robot_name=ROBOT.name, dt=0.1, nu=[[0.0]], u=[[0.0]],
                        valid_for_s=0.1, source=source, plan_seq=0)  # fmt: skip


def event(t_s: float, kind: str, reason: str | None = None) -> MissionEvent:
    return MissionEvent(stamp_ns=int(t_s * NS), mission_id="m", event=kind, active_level_names=[], reason=reason)


def test_summary_of_a_run():
    metrics = RunMetrics(ROBOT.name, {"scene": "s", "method": "sm2ith"})
    for ms in range(1, 101):
        metrics.solver.on_plan(plan(float(ms), "fallback_shifted" if ms == 50 else "ok"))
    for t in (0.0, 0.1, 0.2, 0.6, 0.7):
        metrics.solver.on_command(command(t))
    metrics.solver.on_command(command(0.8, "hold"))
    metrics.on_event(event(1.0, "started"))
    metrics.on_event(event(31.5, "done"))
    metrics.safety.on_ground_truth(truth(0.0, (Q[0] + 2.0, Q[1])))
    s = metrics.summary()
    assert s["scene"] == "s" and s["robot"] == ROBOT.name
    assert s["mission_status"] == "done" and s["mission_time_s"] == pytest.approx(30.5)
    assert s["solver_p50_ms"] == pytest.approx(50.5) and s["solver_p95_ms"] == pytest.approx(95.05, abs=0.1)
    assert s["solver_statuses"] == {"ok": 99, "fallback_shifted": 1}
    assert s["steps"] == {"solved": 99, "partial": 0, "unconverged": 0, "rescue": 0, "shifted": 1, "brake": 0,
                          "hold": 1}  # fmt: skip
    assert s["fallback_steps"] == 2 and s["steps_held_by_monitor"] == 0 and s["monitor_time_share"] is None
    assert s["commands"] == 6 and s["holds"] == 1 and s["max_command_gap_s"] == pytest.approx(0.4)
    assert s["collisions"] == 0 and 0.3 < s["min_human_distance_m"] < 2.0
    text = format_summary(s, "runs/x")
    for piece in ("done in 30.50 s", "p50 50 ms", "p95 95 ms", "0 with people", "runs/x", "(1 holds)",
                  "over 100 solves; steps 101: solved 99, shifted 1, hold 1 (2 fallbacks); 0 held back by the "
                  "separation monitor"):
        assert piece in text, text


def test_every_step_is_counted_by_what_it_executed():
    metrics = RunMetrics(ROBOT.name)
    executed = ["solved"] * 5 + ["partial", "unconverged", "rescue", "rescue", "shifted", "brake"]
    for k, kind in enumerate(executed):
        metrics.solver.on_plan(kind_plan(kind, 0.1 * k))
    for t in (2.0, 2.0, 2.1):  # a hold answered twice (a repeated tick) is one step
        metrics.solver.on_command(command(t, "hold"))
    s = metrics.summary()
    assert list(s["steps"]) == list(STEP_KINDS)
    assert s["steps"] == {"solved": 5, "partial": 1, "unconverged": 1, "rescue": 2, "shifted": 1, "brake": 1,
                          "hold": 2}  # fmt: skip
    assert s["fallback_steps"] == 8 == sum(s["steps"].values()) - s["steps"]["solved"]
    assert s["holds"] == 3 and s["solver_steps"] == 11
    assert s["solver_statuses"]["fallback_rescue"] == 2 and s["solver_statuses"]["ok"] == 5  # a rescue is not ok
    text = format_summary(s, "f")
    assert "steps 13: solved 5, partial 1, unconverged 1, rescue 2, shifted 1, brake 1, hold 2 (8 fallbacks)" in text


def test_a_summary_from_before_step_kinds_still_prints_its_fallback_statuses():
    old = {"solver_steps": 3, "solver_statuses": {"ok": 2, "fallback_brake": 1}}
    assert "over 3 solves; fallbacks: fallback_brake 1" in format_summary(old, "f")


def test_steps_the_separation_monitor_held_back_are_counted_not_the_watchdogs_stops():
    metrics = RunMetrics(ROBOT.name)
    for k in range(10):  # steps at 0.0 .. 0.9 s, each executed over (t, t + 0.1]
        metrics.solver.on_plan(kind_plan("solved", 0.1 * k))
    # the driver's tick ending at t: the monitor slows the steps at 0.1 and 0.2 s, stops the one at 0.3 s; the
    # watchdog (robot mode not running) stops the steps at 0.6 and 0.7 s
    reports = {0.1: "ok", 0.2: "slowing", 0.3: "slowing", 0.4: "stopping", 0.5: "ok", 0.6: "ok", 0.7: "stopping",
               0.8: "stopped", 0.9: "ok"}  # fmt: skip
    for t, state in reports.items():
        metrics.on_state(robot_state(t, "running" if t not in (0.7, 0.8) else state))
        metrics.on_safety(safety(t, state))
    assert metrics.summary()["steps_held_by_monitor"] == 3
    # no status during a step: the state of the last one before holds (the driver reports every change)
    metrics.solver.on_plan(kind_plan("solved", 1.5))
    assert metrics.summary()["steps_held_by_monitor"] == 3
    metrics.on_safety(safety(1.2, "stopped"))  # the monitor: robot states at 1.2 s said running
    metrics.on_state(robot_state(1.2))
    assert metrics.summary()["steps_held_by_monitor"] == 4  # the step at 1.5 s (the one at 0.9 s ended before)


def test_held_steps_with_statuses_inside_and_between_steps():
    log = MonitorLog()
    for t, state in ((5, "slowing"), (12, "ok"), (35, "stopping")):
        log.on_safety(SafetyStatus(stamp_ns=t, state=state))
    # (0, 10]: slowing at 5; (10, 20]: ok at 12; (20, 30]: none in it, ok before; (30, 40]: stopping at 35;
    # (40, 50]: none in it, stopping before; a step before any status: not held
    steps = [(0, 10), (10, 10), (20, 10), (30, 10), (40, 10), (-20, 10)]
    assert log.held_steps(steps) == 3
    assert MonitorLog().held_steps(steps) == 0 and log.held_steps([]) == 0


def counted(t_s: float, state: str, intervened: int, substeps: int):
    """A SafetyStatus with the driver's substep counters (a stand-in while the schema has no such fields)."""
    fields = {"stamp_ns": int(round(t_s * NS)), "state": state, "intervened_substeps": intervened,
              "substeps": substeps}  # fmt: skip
    if {"intervened_substeps", "substeps"} <= set(SafetyStatus.model_fields):
        return SafetyStatus(**fields)
    return SimpleNamespace(**fields)


def test_the_monitors_time_share_when_the_driver_counts_its_substeps():
    assert monitor_substeps(SafetyStatus(stamp_ns=0, state="ok")) is None  # not counted (substeps 0)
    log = MonitorLog()
    assert log.time_share() is None
    assert monitor_substeps(counted(0.2, "slowing", 30, 400)) == (30, 400)
    log.on_safety(counted(0.2, "slowing", 30, 400))
    log.on_safety(counted(0.1, "ok", 20, 200))  # an older status, late: the newest counts stand
    assert log.time_share() == pytest.approx(0.075)
    metrics = RunMetrics(ROBOT.name)
    metrics.on_safety(counted(0.2, "slowing", 30, 400))
    assert metrics.summary()["monitor_time_share"] == pytest.approx(0.075)


def test_with_substep_counts_a_step_is_held_when_the_monitor_changed_the_velocity_during_it():
    metrics = RunMetrics(ROBOT.name)
    for k in range(8):  # lockstep: steps at 0.0 .. 0.7 s, a status at the end of each tick
        metrics.solver.on_plan(kind_plan("solved", 0.1 * k))
    # the monitor intervenes in ticks ending at 0.2 and 0.3 s; the watchdog stops ticks 0.5-0.6 s ("stopping"
    # but no intervened substeps); the tick ending at 0.8 s holds "stopped" without changing any velocity
    intervened = {0.0: 0, 0.1: 0, 0.2: 4, 0.3: 10, 0.4: 10, 0.5: 10, 0.6: 10, 0.7: 10, 0.8: 10}  # 0.0: no substep yet
    states = {0.2: "slowing", 0.3: "stopping", 0.5: "stopping", 0.6: "stopped", 0.8: "stopped"}
    for t, n in intervened.items():
        metrics.on_safety(counted(t, states.get(t, "ok"), n, round(t * 100)))
    s = metrics.summary()
    assert s["steps_held_by_monitor"] == 2 and s["monitor_time_share"] == pytest.approx(10 / 80)
    # real time: statuses far apart; a stretch between two of them in which the count grew overlaps the step
    log = MonitorLog()
    for t, n in ((0, 0), (25, 3), (60, 3), (70, 1)):  # the driver restarted before 70: it counts from 0 again
        log.on_safety(counted(t / 100, "ok", n, 100 + t))
    steps = [(int(t * NS / 100), NS // 10) for t in (0, 10, 20, 30, 40, 50, 60, 80)]
    # (0, .1], (.1, .2] and (.2, .3] overlap (0, .25] (grew); (.3, .4] .. (.5, .6] only (.25, .6] (did not grow);
    # (.6, .7] overlaps (.6, .7] (restarted, 1); (.8, .9]: no status after it yet
    assert log.held_steps(steps) == 4


def test_a_failed_mission_keeps_its_reason_and_nothing_measured_is_reported_as_such():
    metrics = RunMetrics(None)
    metrics.on_event(event(0.0, "started"))
    metrics.on_event(event(5.0, "failed", "phase 'pick' timed out"))
    s = metrics.summary()
    assert s["mission_status"] == "failed" and s["mission_reason"] == "phase 'pick' timed out"
    assert s["min_human_distance_m"] is None and s["solver_p50_ms"] is None and s["robot"] is None
    assert "n/a" in format_summary(s, "f")


def test_session_folders_are_new_and_dated(tmp_path):
    a = session_dir(tmp_path, now=0.0)
    b = session_dir(tmp_path, now=0.0)
    assert a != b and (a / "logs").is_dir() and (b / "logs").is_dir()
    assert a.name[:8].isdigit() and b.name.startswith(a.name)
