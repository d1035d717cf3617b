"""The planner's input gate: tracks too old to plan with hold the robot (the tracker is down or frozen)."""

from __future__ import annotations

import numpy as np
import pytest

import robots
from schemas import HumanTracks, RobotState
from schemas.humans import Track
from services.controller.planner import DEFAULT_TRACKS_MAX_AGE_S, Planner, StepInputs
from sm2ith.config import ControllerConfig

ROBOT = robots.get_robot("ridgeback_ur10")
NS = 1_000_000_000
COV = [[0.01 if i == j else 0.0 for j in range(4)] for i in range(4)]


def state_at(t_ns: int) -> RobotState:
    q = ROBOT.home_q.copy()
    nu = np.zeros(ROBOT.nv)
    nu[0] = 0.3  # moving: a hold must brake from here
    return RobotState(stamp_ns=t_ns, robot_name=ROBOT.name, q=q.tolist(), nu=nu.tolist(),
                      joint_names=list(ROBOT.joint_names), ee_position=[0.0, 0.0, 1.0], base_pose=q[:3].tolist(),
                      mode="running")  # fmt: skip


def tracks_at(t_ns: int) -> HumanTracks:
    track = Track(track_id=1, status="confirmed", position=[1.5, 0.0], velocity=[0.0, 0.0], covariance=COV,
                  radius=0.3, last_seen_ns=t_ns)  # fmt: skip
    return HumanTracks(stamp_ns=t_ns, tracks=[track])


@pytest.fixture(scope="module")
def planner() -> Planner:
    return Planner(ControllerConfig(robot=ROBOT.name, max_obstacles=0))


def test_stale_tracks_hold_the_robot_with_the_reason(planner):
    t = 20 * NS
    stale = planner.step(StepInputs(state_at(t), tracks_at(t - 2 * NS)), stamp_ns=t)
    assert stale.command is not None and stale.command.source == "hold"
    assert "human tracks are 2.00 s older" in stale.held, stale.held
    assert stale.command.nu[0][0] == pytest.approx(0.3) and stale.command.nu[-1][0] == pytest.approx(0.0)


def test_fresh_tracks_pass_the_gate(planner):
    t = 20 * NS
    fresh = planner.step(StepInputs(state_at(t), tracks_at(t - NS // 10)), stamp_ns=t)
    # it gets past the tracks check: the next reason to hold is the missing task hierarchy
    assert fresh.held == "no task hierarchy yet", fresh.held


def test_the_limit_must_be_positive():
    assert DEFAULT_TRACKS_MAX_AGE_S > 0
    with pytest.raises(ValueError, match="tracks_max_age_s"):
        Planner(ControllerConfig(robot=ROBOT.name), tracks_max_age_s=0.0)


def test_the_default_margin_is_the_methods_and_the_cv_guard_is_off():
    from services.controller.service import build_parser, controller_config

    args = build_parser().parse_args(["--robot", ROBOT.name, "--lockstep"])
    cfg = controller_config(args, ROBOT.name)
    assert cfg.safety.human_margin == pytest.approx(0.1)  # the tracker's 99 % bound, not the monitor's distance
    assert cfg.safety.reaction_steps == 0 and "cv_guard" not in " ".join(cfg.method_options())
    args = build_parser().parse_args(["--robot", ROBOT.name, "--lockstep", "--human-margin", "0.2",
                                      "--cv-guard", "auto"])
    cfg = controller_config(args, ROBOT.name)
    assert cfg.safety.human_margin == 0.2 and cfg.safety.reaction_steps is None
    assert "cv_guard=auto" in cfg.method_options()
    args = build_parser().parse_args(["--robot", ROBOT.name, "--cv-guard", "4"])
    assert controller_config(args, ROBOT.name).method_options()[0] == "cv_guard=4"


def test_kkt_stages_reach_the_core_config():
    from services.controller.service import build_parser, controller_config

    args = build_parser().parse_args(["--robot", ROBOT.name, "--kkt-stages", "4"])
    assert controller_config(args, ROBOT.name).kkt_stages() == 4
    args = build_parser().parse_args(["--robot", ROBOT.name])
    assert controller_config(args, ROBOT.name).kkt_stages() == 10  # the whole horizon


def test_a_wall_time_step_budget_only_in_real_time():
    from services.controller.service import build_parser, controller_config
    from sm2ith.config import REALTIME_STEP_BUDGET_S

    lockstep = build_parser().parse_args(["--robot", ROBOT.name, "--lockstep", "--backend", "sqp"])
    assert controller_config(lockstep, ROBOT.name).step_budget is None  # deterministic, whatever the load
    realtime = build_parser().parse_args(["--robot", ROBOT.name, "--backend", "sqp"])
    assert controller_config(realtime, ROBOT.name).step_budget == REALTIME_STEP_BUDGET_S
