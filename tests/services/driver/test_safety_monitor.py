"""The speed-and-separation monitor on its own: S_p against hand calculations, and the decisions
(pass, slow, stop, retreat) and human-data rules it applies."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

import robots
from schemas import Detection, HumanDetections, HumanTracks, SafetyStatus, Track
from services.driver.backends import SimBackend
from services.driver.driver import Driver
from services.driver.safety_monitor import (
    SafetyMonitor,
    SeparationParameters,
    chain_stopping_times,
    protective_separation_distance,
    ramp_toward,
    select_humans,
    stopping_time,
)
from services.driver.service import StartError, build_parser, make_monitor
from services.driver.supervisor import chain_brake_step
from tests.services.driver.driver_helpers import constant_command

NS = 1_000_000_000
H = 0.01  # one driver substep
RIDGEBACK = robots.get_robot("ridgeback_ur10")
STRETCH = robots.get_robot("stretch3")
K = math.sqrt(9.21)  # the default uncertainty multiplier
WRIST_3 = RIDGEBACK.sphere_names.index("wrist_3")  # the foremost sphere of the Ridgeback at home


def base_velocity(robot, forward: float) -> np.ndarray:
    """Forward base speed (Ridgeback: world vx; Stretch: v), everything else at rest."""
    nu = np.zeros(robot.nv)
    nu[0] = forward
    return nu


def detections(t_s: float, *positions) -> HumanDetections:
    return HumanDetections(stamp_ns=int(round(t_s * NS)), detections=[Detection(position=list(p)) for p in positions])


def track(track_id: int, position, velocity=(0.0, 0.0), std: float = 0.04, last_seen_s: float = 0.0,
          status: str = "confirmed", velocity_var=(0.1, 0.1)) -> Track:  # fmt: skip
    cov = np.diag([std**2, std**2, *velocity_var]).tolist()
    return Track(track_id=track_id, status=status, position=list(position), velocity=list(velocity), covariance=cov,
                 radius=0.3, last_seen_ns=int(round(last_seen_s * NS)))  # fmt: skip


def tracks(t_s: float, *items: Track) -> HumanTracks:
    return HumanTracks(stamp_ns=int(round(t_s * NS)), tracks=list(items))


def monitor_with(robot, *messages, t_s: float = 0.0, **params) -> SafetyMonitor:
    monitor = SafetyMonitor(robot, SeparationParameters(**params))
    for msg in messages:
        (monitor.on_tracks if isinstance(msg, HumanTracks) else monitor.on_detections)(msg)
    monitor.use_data_until(int(round(t_s * NS)))
    return monitor


def ahead_of(robot, separation: float, q=None) -> tuple[list[float], int]:
    """A point whose 0.3 m human cylinder is ``separation`` ahead (+x) of the robot's foremost sphere, and
    that sphere (Ridgeback: wrist_3, Stretch: base_front, at home)."""
    q = robot.home_q if q is None else q
    c = robot.sphere_centers_numeric(q)
    front = int(np.argmax(c[0] + robot.sphere_radii))
    return [c[0, front] + robot.sphere_radii[front] + 0.3 + separation, c[1, front]], front


def ahead_of_wrist(separation: float) -> list[float]:
    """A point whose 0.3 m human cylinder is ``separation`` ahead (+x) of the Ridgeback's wrist_3 sphere."""
    c = RIDGEBACK.sphere_centers_numeric(RIDGEBACK.home_q)[:, WRIST_3]
    return [c[0] + RIDGEBACK.sphere_radii[WRIST_3] + 0.3 + separation, c[1]]


# ---------------------------------------------------------------------------- S_p by hand


def test_protective_separation_distance_is_the_iso_ts_15066_sum():
    # v_h (T_r + T_s) + v_r T_r + B + Z_d + Z_r + C
    assert protective_separation_distance(1.6, 0.5, 0.1, 0.2, 0.05, 0.09, 0.02, 0.1) == pytest.approx(
        1.6 * 0.3 + 0.05 + 0.05 + 0.09 + 0.02 + 0.1, abs=1e-12)  # fmt: skip


def test_stopping_time_is_the_synchronized_stop_at_the_deceleration_limits():
    nu = np.zeros(RIDGEBACK.nv)
    nu[:3] = [0.5, -1.0, 0.3]  # decel 2.5, 2.5, 1.0 m/s^2 (rad/s^2): 0.2, 0.4, 0.3 s
    assert stopping_time(nu, RIDGEBACK.u_min, RIDGEBACK.u_max) == pytest.approx(0.4)
    assert stopping_time(base_velocity(STRETCH, 0.3), STRETCH.u_min, STRETCH.u_max) == pytest.approx(1.0)
    nu[4] = 1.0  # shoulder_lift: 1.0 / 2.16 s; the base alone still stops in 0.4 s
    assert chain_stopping_times(nu, RIDGEBACK.u_min, RIDGEBACK.u_max, 3) == pytest.approx((0.4, 1.0 / 2.16))


def test_sp_of_a_detection_ahead_matches_the_hand_calculation():
    monitor = monitor_with(RIDGEBACK, detections(0.0, ahead_of_wrist(2.0)))
    table = monitor.pair_table(0, RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5))
    # T_s = 0.5 / 2.5 = 0.2 s; v_r = 0.5 m/s straight at the human; Z_d = k * 0.03; Z_r + C = 0.12
    t_s, z_d = 0.2, K * 0.03
    hand = 1.6 * (0.1 + t_s) + 0.5 * 0.1 + 0.5 * t_s / 2 + z_d + 0.02 + 0.1
    assert hand == pytest.approx(0.791, abs=1e-3)
    np.testing.assert_allclose(table.stopping_time, t_s)  # every sphere: the arm is at rest
    assert table.approach[0, WRIST_3] == pytest.approx(0.5, abs=1e-9)
    assert table.separation[0, WRIST_3] == pytest.approx(2.0, abs=1e-9)
    assert table.protective_distance(1.0)[0, WRIST_3] == pytest.approx(hand, abs=1e-9)
    np.testing.assert_allclose(table.human_speed, 1.6)  # a raw detection: ISO 13855, toward every part
    np.testing.assert_allclose(table.rest_distance, 1.6 * 0.1 + z_d + 0.12, atol=1e-12)  # S_p(0) = 0.371 m


def test_sp_of_a_running_track_uses_its_directed_speed_covariance_and_the_data_age():
    t_track, t_now = 0.0, 0.05
    running = track(7, ahead_of_wrist(3.0), velocity=(-2.0, 0.0), std=0.04)  # straight at wrist_3
    monitor = monitor_with(RIDGEBACK, tracks(t_track, running), t_s=t_now)
    table = monitor.pair_table(int(t_now * NS), RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5))
    # v_h = 2.0 m/s directed + k * sqrt(0.1) (velocity variance); T_r + age = 0.1 + 0.05; Z_d = k * 0.04
    v_h = 2.0 + K * math.sqrt(0.1)
    hand = v_h * (0.15 + 0.2) + 0.5 * 0.1 + 0.5 * 0.2 / 2 + K * 0.04 + 0.12
    assert table.human_speed[0, WRIST_3] == pytest.approx(v_h, abs=1e-12)
    assert table.protective_distance(1.0)[0, WRIST_3] == pytest.approx(hand, abs=1e-9)
    slow = track(7, ahead_of_wrist(3.0), velocity=(-0.5, 0.0), std=0.04)  # slower than 1.6: no floor any more
    table = monitor_with(RIDGEBACK, tracks(0.0, slow)).pair_table(0, RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5))
    hand = (0.5 + K * math.sqrt(0.1)) * 0.3 + 0.5 * 0.1 + 0.5 * 0.2 / 2 + K * 0.04 + 0.12
    assert table.protective_distance(1.0)[0, WRIST_3] == pytest.approx(hand, abs=1e-9)


# ---------------------------------------------------------------------------- v_h: the directed speed (ISO/TS 15066)

#: Velocity std of a standing person's track in these tests, m/s: between the tracker's steady state at
#: 50 Hz (0.069) and at 10 Hz (0.141); k sigma = 0.303 m/s.
STANDING_VELOCITY_STD = 0.1
#: Forward deceleration limit of each base, m/s^2 (Ridgeback vx, Stretch v).
BASE_DECEL = {"ridgeback_ur10": 2.5, "stretch3": 0.3}


def allowed_speed_by_hand(separation: float, v_h: float, z_d: float, decel: float) -> float:
    """The largest base speed v toward a human straight ahead with d >= S_p, for a base-only command:
    d = v_h (T_r + T_s) + v T_r + v T_s / 2 + Z_d + Z_r + C with T_s = v / a, T_r = 0.1 s, Z_r + C = 0.12 m."""
    margin = separation - (v_h * 0.1 + z_d + 0.12)
    lin, quad = v_h / decel + 0.1, 1.0 / (2.0 * decel)
    return (-lin + math.sqrt(lin**2 + 4.0 * quad * margin)) / (2.0 * quad)


def speed_allowed_toward(monitor: SafetyMonitor, robot, t_ns: int = 0) -> float:
    """The base speed the monitor lets the robot drive forward (toward the person ahead) at: ``s`` times a
    command four times the top speed (so that ``s`` < 1 says where the limit is)."""
    command = 4.0 * robot.v_max[0]
    return monitor.pair_table(t_ns, robot.home_q, base_velocity(robot, command)).allowed_scale()[0] * command


@pytest.mark.parametrize("robot", [STRETCH, RIDGEBACK], ids=lambda r: r.name)
@pytest.mark.parametrize("separation", [0.8, 1.0])
def test_a_standing_confirmed_person_lets_the_robot_approach_much_faster_than_the_iso_13855_speed(robot, separation):
    position, _ = ahead_of(robot, separation)
    standing = track(1, position, std=0.04, velocity_var=(STANDING_VELOCITY_STD**2,) * 2)
    # the tracked person, with its raw detection (the track explains it: same velocity)
    monitor = monitor_with(robot, tracks(0.0, standing), detections(0.0, position))
    assert [h.label for h in monitor.humans] == ["track 1", "detection 0 (track 1)"]
    allowed = speed_allowed_toward(monitor, robot)
    v_h = K * STANDING_VELOCITY_STD  # directed speed 0 + k sigma
    hand = allowed_speed_by_hand(separation, v_h, K * 0.04, BASE_DECEL[robot.name])  # the track's Z_d limits
    assert allowed == pytest.approx(hand, rel=1e-9)
    # before: v_h = 1.6 m/s whatever the tracker says (as a raw detection still gets)
    before = allowed_speed_by_hand(separation, 1.6, K * 0.04, BASE_DECEL[robot.name])
    assert allowed > 2.0 * before
    untracked = monitor_with(robot, detections(0.0, position))
    assert speed_allowed_toward(untracked, robot) == pytest.approx(
        allowed_speed_by_hand(separation, 1.6, K * 0.03, BASE_DECEL[robot.name]), rel=1e-9)  # fmt: skip
    # at these distances the robot's top speed toward the standing person passes, unchanged
    top = base_velocity(robot, robot.v_max[0])
    assert monitor.filter(0, H, robot.home_q, top, top, top).velocity is top
    print(f"\n{robot.name} {separation} m from a standing person: {allowed:.3f} m/s allowed "
          f"(v_h 1.6 m/s: {before:.3f} m/s)")


def test_a_person_walking_at_the_robot_counts_with_its_directed_speed():
    position = ahead_of_wrist(2.0)
    walker = track(4, position, velocity=(-1.0, 0.0), velocity_var=(0.01, 0.01))  # 1 m/s at wrist_3
    monitor = monitor_with(RIDGEBACK, tracks(0.0, walker))
    nu = base_velocity(RIDGEBACK, 0.5)
    table = monitor.pair_table(0, RIDGEBACK.home_q, nu)
    v_h = 1.0 + K * 0.1
    assert table.human_speed[0, WRIST_3] == pytest.approx(v_h, abs=1e-12)
    hand = v_h * (0.1 + 0.2) + 0.5 * 0.1 + 0.5 * 0.2 / 2 + K * 0.04 + 0.12
    assert table.protective_distance(1.0)[0, WRIST_3] == pytest.approx(hand, abs=1e-9)
    # toward the base sphere the walker heads obliquely: only the component along the line counts
    c = RIDGEBACK.sphere_centers_numeric(RIDGEBACK.home_q)[:2, 0]
    u = (c - np.array(position)) / np.linalg.norm(c - np.array(position))
    assert 0 < u @ [-1.0, 0.0] < 1.0
    assert table.human_speed[0, 0] == pytest.approx(u @ [-1.0, 0.0] + K * 0.1, abs=1e-12)
    # walking straight at the robot costs speed: at 1.0 m the approach is slowed where a standing person's is not
    at_one = ahead_of_wrist(1.0)
    moving = monitor_with(RIDGEBACK, tracks(0.0, track(4, at_one, velocity=(-1.0, 0.0), velocity_var=(0.01, 0.01))))
    standing = monitor_with(RIDGEBACK, tracks(0.0, track(4, at_one, velocity_var=(0.01, 0.01))))
    assert speed_allowed_toward(moving, RIDGEBACK) == pytest.approx(
        allowed_speed_by_hand(1.0, v_h, K * 0.04, 2.5), rel=1e-9)  # fmt: skip
    assert speed_allowed_toward(moving, RIDGEBACK) < RIDGEBACK.v_max[0] < speed_allowed_toward(standing, RIDGEBACK)
    # walking away counts as standing: the directed speed is never negative
    leaving = monitor_with(RIDGEBACK, tracks(0.0, track(4, position, velocity=(1.0, 0.0), velocity_var=(0.01, 0.01))))
    assert leaving.pair_table(0, RIDGEBACK.home_q, nu).human_speed[0, WRIST_3] == pytest.approx(K * 0.1, abs=1e-12)


def test_a_person_walking_past_counts_only_with_the_velocity_uncertainty_toward_the_robot():
    # 1.2 m/s sideways (+y), across the line to wrist_3 (+x); the velocity covariance is larger along y
    position = ahead_of_wrist(1.0)
    passer = track(5, position, velocity=(0.0, 1.2), velocity_var=(0.01, 0.09))
    monitor = monitor_with(RIDGEBACK, tracks(0.0, passer))
    table = monitor.pair_table(0, RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5))
    # directed speed 0; sigma along the line to the sphere (x) is 0.1 m/s, not the 0.3 m/s along y
    assert table.human_speed[0, WRIST_3] == pytest.approx(K * 0.1, abs=1e-12)
    assert speed_allowed_toward(monitor, RIDGEBACK) == pytest.approx(
        allowed_speed_by_hand(1.0, K * 0.1, K * 0.04, 2.5), rel=1e-9)  # fmt: skip
    # a full-covariance check: rotate the same covariance by 30 degrees, sigma^2 = u^T Sigma u
    a = math.radians(30.0)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    cov_v = rot @ np.diag([0.01, 0.09]) @ rot.T
    cov = np.zeros((4, 4))
    cov[:2, :2] = np.eye(2) * 0.04**2
    cov[2:, 2:] = cov_v
    tilted = Track(track_id=5, status="confirmed", position=position, velocity=[0.0, 1.2], covariance=cov.tolist(),
                   radius=0.3, last_seen_ns=0)  # fmt: skip
    table = monitor_with(RIDGEBACK, tracks(0.0, tilted)).pair_table(0, RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5))
    u = np.array([-1.0, 0.0])
    assert table.human_speed[0, WRIST_3] == pytest.approx(K * math.sqrt(u @ cov_v @ u), abs=1e-12)


@pytest.mark.parametrize("case", ["lost", "tentative", "stale tracks", "coasting", "raw detection"])
def test_a_person_whose_speed_is_not_monitored_gets_the_iso_13855_speed(case):
    position = ahead_of_wrist(0.6)
    walker = dict(velocity=(0.0, 0.0), velocity_var=(0.01, 0.01))  # standing: tracked, it would get k * 0.1
    t_s, data = 0.0, None
    if case in ("lost", "tentative"):
        data = tracks(0.0, track(2, position, status=case, **walker))
    elif case == "stale tracks":  # the tracker stopped: its last (confirmed) tracks are 0.4 s old
        data, t_s = tracks(0.0, track(2, position, **walker)), 0.4
    elif case == "coasting":  # a fresh message, but the confirmed track was last seen 0.35 s before it
        data, t_s = tracks(0.35, track(2, position, last_seen_s=0.0, **walker)), 0.35
    else:
        data = detections(0.0, position)
    monitor = monitor_with(RIDGEBACK, data, t_s=t_s)
    table = monitor.pair_table(int(round(t_s * NS)), RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5))
    np.testing.assert_allclose(table.human_speed, 1.6)
    reason = monitor.filter(int(round(t_s * NS)), H, RIDGEBACK.home_q, *(base_velocity(RIDGEBACK, 0.5),) * 3).reason
    assert "v_h 1.60 m/s, ISO 13855 speed" in reason
    # the same person, confirmed and fresh, is monitored: k sigma only
    tracked = monitor_with(RIDGEBACK, tracks(t_s, track(2, position, last_seen_s=t_s, **walker)), t_s=t_s)
    table = tracked.pair_table(int(round(t_s * NS)), RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5))
    np.testing.assert_allclose(table.human_speed, K * 0.1)


def test_a_track_is_monitored_only_while_fresh_within_a_tick():
    standing = track(2, ahead_of_wrist(1.5), velocity_var=(0.01, 0.01))  # last seen at 0
    monitor = monitor_with(RIDGEBACK, tracks(0.0, standing), t_s=0.25)  # the tick starts at 0.25 s
    nu = base_velocity(RIDGEBACK, 0.5)
    fresh = monitor.pair_table(int(0.30 * NS), RIDGEBACK.home_q, nu)  # 0.30 s old: track_fresh_s
    late = monitor.pair_table(int(0.31 * NS), RIDGEBACK.home_q, nu)  # 0.31 s: no longer
    np.testing.assert_allclose(fresh.human_speed, K * 0.1)
    np.testing.assert_allclose(late.human_speed, 1.6)


def test_a_detection_takes_the_velocity_of_the_confirmed_track_that_explains_it():
    p = SeparationParameters()
    walker = track(3, [2.0, 0.0], velocity=(-1.0, 0.0), velocity_var=(0.01, 0.01))  # tracks at 0.0 s
    # 0.1 s later the walker is detected 0.1 m closer: where the track predicts it
    humans, _ = select_humans(tracks(0.0, walker), detections(0.1, [1.9, 0.0], [4.0, 0.0]), int(0.1 * NS), p)
    assert [h.label for h in humans] == ["track 3", "detection 0 (track 3)", "detection 1"]
    explained, unexplained = humans[1], humans[2]
    np.testing.assert_array_equal(explained.velocity, [-1.0, 0.0])
    assert explained.monitored(int(0.1 * NS), p.track_fresh_s)
    assert unexplained.velocity is None and not unexplained.monitored(int(0.1 * NS), p.track_fresh_s)
    # a lost track explains nothing: its person may be anywhere
    lost = track(3, [2.0, 0.0], status="lost", velocity=(-1.0, 0.0))
    humans, _ = select_humans(tracks(0.0, lost), detections(0.1, [1.9, 0.0]), int(0.1 * NS), p)
    assert humans[1].label == "detection 0" and humans[1].velocity is None


# ---------------------------------------------------------------------------- T_s: per body part


def test_the_stopping_time_is_the_body_parts_base_spheres_the_base_arm_spheres_the_whole_robot():
    # Ridgeback sideways toward a person on its right (-y) while the shoulder lifts (slow to stop)
    nu = np.zeros(RIDGEBACK.nv)
    nu[1], nu[4] = -0.5, 1.0  # vy: 0.5 / 2.5 = 0.2 s; shoulder_lift: 1 / 2.16 = 0.463 s
    base = RIDGEBACK.sphere_centers_numeric(RIDGEBACK.home_q)[:, 0]
    person = [base[0], base[1] - 0.6 - 0.3 - 1.0]  # 1.0 m to the right of the base sphere
    monitor = monitor_with(RIDGEBACK, detections(0.0, person))
    table = monitor.pair_table(0, RIDGEBACK.home_q, nu)
    t_base, t_robot = 0.2, 1.0 / 2.16
    assert table.base_stopping_time == pytest.approx(t_base) and table.robot_stopping_time == pytest.approx(t_robot)
    assert table.stopping_time[0, 0] == pytest.approx(t_base)  # the base sphere
    assert table.stopping_time[0, WRIST_3] == pytest.approx(t_robot)  # the shoulder lift moves the wrist
    # the base sphere's S_p by hand: v_r = 0.5 m/s, B = 0.5 * 0.2 / 2 (the base's own stop, not 0.463 s)
    hand = 1.6 * (0.1 + t_base) + 0.5 * 0.1 + 0.5 * t_base / 2 + K * 0.03 + 0.12
    assert table.protective_distance(1.0)[0, 0] == pytest.approx(hand, abs=1e-9)
    # Stretch: the mast is on the base, the telescoping arm is not
    nu = np.zeros(STRETCH.nv)
    nu[0], nu[3] = 0.2, 0.4  # v: 0.2 / 0.3 = 0.667 s; arm_extension: 0.4 / 0.4 = 1.0 s
    table = monitor_with(STRETCH, detections(0.0, [3.0, 0.0])).pair_table(0, STRETCH.home_q, nu)
    names = STRETCH.sphere_names
    for name in ("base_front", "base_rear", "mast_0", "mast_4", "head", "lift"):
        assert table.stopping_time[0, names.index(name)] == pytest.approx(0.2 / 0.3), name
    for name in ("arm_l0", "wrist_yaw", "gripper_fingers"):
        assert table.stopping_time[0, names.index(name)] == pytest.approx(1.0), name


def test_the_monitors_stop_brakes_the_base_at_its_own_limits_and_the_arm_with_the_whole_robot():
    nu = np.zeros(RIDGEBACK.nv)
    nu[0], nu[4] = 0.5, 1.0
    decel = np.maximum(RIDGEBACK.u_max, -RIDGEBACK.u_min)
    t, base_rest, arm_rest, v = 0.0, None, None, nu.copy()
    while np.any(v):
        nxt = chain_brake_step(v, H, RIDGEBACK.u_min, RIDGEBACK.u_max, 3)
        assert np.all(np.abs(nxt - v) <= decel * H + 1e-12) and np.all(np.abs(nxt) <= np.abs(v))
        v, t = nxt, t + H
        if base_rest is None and not np.any(v[:3]):
            base_rest = t
        if arm_rest is None and not np.any(v[3:]):
            arm_rest = t
    assert base_rest == pytest.approx(0.2, abs=1.5 * H) and arm_rest == pytest.approx(1.0 / 2.16, abs=1.5 * H)
    # the monitor stops an approach that way
    monitor = monitor_with(RIDGEBACK, detections(0.0, ahead_of_wrist(0.3)))
    decision = monitor.filter(0, H, RIDGEBACK.home_q, nu, nu, nu)
    assert decision.state == "stopping"
    np.testing.assert_allclose(decision.velocity, chain_brake_step(nu, H, RIDGEBACK.u_min, RIDGEBACK.u_max, 3))
    assert decision.velocity[0] == pytest.approx(0.5 - 2.5 * H)  # the base at its own limit


def test_with_a_monitor_the_watchdog_stops_the_same_way():
    nu = np.zeros(RIDGEBACK.nv)
    nu[0], nu[3] = 0.5, 1.0  # base 0.2 s, shoulder_pan 0.463 s
    for monitor, base_rest in ((SafetyMonitor(RIDGEBACK), 0.2), (None, 1.0 / 2.16)):
        driver = Driver(RIDGEBACK, SimBackend(RIDGEBACK, RIDGEBACK.home_q), monitor=monitor)
        driver.tick(0)
        driver.on_command(constant_command(RIDGEBACK, 0.0, nu, rows=2, valid_for_s=0.2))
        t_ns, rest = 0, None
        while rest is None and t_ns < 2 * NS:
            t_ns += int(H * NS)
            r = driver.tick(t_ns)
            if t_ns > 0.2 * NS and not any(r.state.nu[:3]):
                rest = t_ns / NS - 0.2
        assert rest == pytest.approx(base_rest, abs=2 * H)


# ---------------------------------------------------------------------------- counting intervened substeps


def test_the_substep_counter_counts_exactly_the_substeps_in_which_the_command_was_changed():
    monitor = monitor_with(RIDGEBACK, detections(0.0, ahead_of_wrist(0.6)))
    forward, backward = base_velocity(RIDGEBACK, 0.5), base_velocity(RIDGEBACK, -0.5)
    last, changed, calls = forward, 0, 0
    # toward the person (slowed, then held), then away (ramping back up, then passing), then bypassed
    for k, nu in enumerate([forward] * 40 + [backward] * 40):
        decision = monitor.filter(k * int(H * NS), H, RIDGEBACK.home_q, nu, last, last)
        changed += not np.array_equal(decision.velocity, nu)
        calls += 1
        last = decision.velocity
    for _ in range(3):
        monitor.bypass()
    assert monitor.substeps == calls + 3 == 83
    assert monitor.intervened_substeps == changed
    assert 40 < changed < 80 and monitor.interventions == 1  # one intervention, many substeps
    # the driver publishes them (every substep counted, also those the monitor leaves alone)
    driver = Driver(RIDGEBACK, SimBackend(RIDGEBACK, RIDGEBACK.home_q), monitor=SafetyMonitor(RIDGEBACK))
    seen: list[bool] = []
    filter_ = driver.monitor.filter

    def recording(t_ns, h, q, nu, last_velocity, measured):
        decision = filter_(t_ns, h, q, nu, last_velocity, measured)
        seen.append(not np.array_equal(decision.velocity, nu))
        return decision

    driver.monitor.filter = recording
    driver.tick(0)
    human = ahead_of_wrist(2.0)  # passes at first, then held back
    for k in range(30):
        driver.on_detections(detections(k * 0.1, human))
        driver.on_command(constant_command(RIDGEBACK, k * 0.1, base_velocity(RIDGEBACK, 0.5)))
        result = driver.tick(int(round((k + 1) * 0.1 * NS)))
    status = result.safety
    assert status.substeps == driver.substeps == 300 == len(seen)
    assert status.intervened_substeps == driver.intervened_substeps == sum(seen)
    assert 0 < sum(seen) < 300 and status.interventions >= 1
    assert driver.monitor_share == pytest.approx(sum(seen) / 300)
    print(f"\nmonitor changed {sum(seen)} of 300 substeps ({driver.monitor_share:.0%}), "
          f"{status.interventions} intervention(s)")


def test_safety_status_counts_are_optional_and_consistent():
    old = SafetyStatus.model_validate({"stamp_ns": 1, "state": "ok", "interventions": 2})  # an older driver's
    assert old.substeps == 0 and old.intervened_substeps == 0
    assert SafetyStatus(stamp_ns=1, state="slowing", substeps=10, intervened_substeps=4).intervened_substeps == 4
    with pytest.raises(ValidationError, match="intervened_substeps"):
        SafetyStatus(stamp_ns=1, state="slowing", substeps=3, intervened_substeps=4)


# ---------------------------------------------------------------------------- decisions


def test_a_human_far_away_leaves_the_command_unchanged_bitwise():
    nu = np.array([0.7, -0.3, 0.4, 0.5, -0.2, 0.1, 0.3, 0.0, -0.6])
    monitor = monitor_with(RIDGEBACK, detections(0.0, [20.0, -15.0]), tracks(0.0, track(1, [-12.0, 9.0])))
    decision = monitor.filter(H * NS, H, RIDGEBACK.home_q, nu, nu, nu)
    assert decision.velocity is nu and decision.state == "ok" and decision.reason == ""
    assert monitor.interventions == 0 and len(monitor.humans) == 2
    assert monitor.substeps == 1 and monitor.intervened_substeps == 0


def test_no_human_data_leaves_the_command_unchanged_bitwise():
    nu = base_velocity(STRETCH, 0.3)
    monitor = monitor_with(STRETCH)
    assert monitor.filter(H * NS, H, STRETCH.home_q, nu, nu, nu).velocity is nu


def test_a_close_human_ahead_slows_the_approach_to_the_largest_speed_that_satisfies_sp():
    nu = base_velocity(RIDGEBACK, 0.5)
    monitor = monitor_with(RIDGEBACK, detections(0.0, ahead_of_wrist(0.6)))
    decision = monitor.filter(0, H, RIDGEBACK.home_q, nu, nu, nu)
    assert decision.state == "slowing" and monitor.interventions == 1
    # by hand: S_p(s) = 0.371 + (1.6 * 0.2 + 0.5 * 0.1) s + (0.5 * 0.2 / 2) s^2 = 0.6
    s_hand = (-0.37 + math.sqrt(0.37**2 + 4 * 0.05 * (0.6 - (0.16 + K * 0.03 + 0.12)))) / (2 * 0.05)
    assert decision.scale == pytest.approx(s_hand, abs=1e-9) and 0.5 < decision.scale < 0.6
    np.testing.assert_array_equal(decision.target, decision.scale * nu)
    # at the allowed velocity every approaching pair keeps d >= S_p, and the limiting one holds it exactly
    table = monitor.pair_table(0, RIDGEBACK.home_q, decision.target)
    approaching = table.approaching
    assert np.all(table.separation[approaching] >= table.protective_distance()[approaching] - 1e-9)
    assert np.min((table.separation - table.protective_distance())[approaching]) == pytest.approx(0.0, abs=1e-9)
    # the velocity asked for ramps toward it at the deceleration limit (0.5 -> 0.287 m/s takes 85 ms)
    assert decision.velocity[0] == pytest.approx(0.5 - 2.5 * H) and not np.any(decision.velocity[1:])
    assert "detection 0" in decision.reason and "wrist_3" in decision.reason


def test_slowing_the_whole_body_keeps_the_direction_of_the_command():
    nu = np.zeros(RIDGEBACK.nv)
    nu[[0, 1, 3]] = [0.5, 0.2, 0.8]  # base forward and sideways while the shoulder pans
    monitor = monitor_with(RIDGEBACK, detections(0.0, ahead_of_wrist(0.55)))
    decision = monitor.filter(0, H, RIDGEBACK.home_q, nu, nu, nu)
    assert decision.state == "slowing"
    np.testing.assert_array_equal(decision.target, decision.scale * nu)
    np.testing.assert_allclose(decision.velocity, nu * (decision.velocity[0] / nu[0]), atol=1e-12)
    assert decision.scale < decision.velocity[0] / nu[0] < 1.0


def test_a_human_inside_sp_at_rest_stops_the_approach_but_lets_the_robot_retreat():
    monitor = monitor_with(RIDGEBACK, detections(0.0, ahead_of_wrist(0.3)))  # S_p(0) = 0.371 m > 0.3 m
    forward, backward = base_velocity(RIDGEBACK, 0.5), base_velocity(RIDGEBACK, -0.5)
    decision = monitor.filter(0, H, RIDGEBACK.home_q, forward, forward, forward)
    assert decision.state == "stopping" and decision.scale == 0.0 and not np.any(decision.target)
    assert decision.velocity[0] == pytest.approx(0.5 - 2.5 * H)  # a controlled stop at the deceleration limit
    assert "approach stopped" in decision.reason
    at_rest = np.zeros(RIDGEBACK.nv)
    decision = monitor.filter(H * NS, H, RIDGEBACK.home_q, forward, at_rest, at_rest)
    assert decision.state == "stopped" and not np.any(decision.velocity)
    assert monitor.interventions == 1  # one intervention: stopping -> stopped
    # backing away passes: the velocity ramps up to the command at the acceleration limit, then is the command
    retreat = monitor.filter(2 * H * NS, H, RIDGEBACK.home_q, backward, at_rest, at_rest)
    assert retreat.scale == 1.0 and retreat.velocity[0] == pytest.approx(-2.5 * H) and "resuming" in retreat.reason
    last = retreat.velocity
    for k in range(3, 30):
        retreat = monitor.filter(k * H * NS, H, RIDGEBACK.home_q, backward, last, last)
        last = retreat.velocity
    assert retreat.velocity is backward and retreat.state == "ok" and monitor.interventions == 1
    # a pure lift of a Stretch next to a human moves no sphere toward it
    lift = np.zeros(STRETCH.nv)
    lift[2] = 0.1
    stretch = monitor_with(STRETCH, detections(0.0, [0.35, 0.0]))
    assert stretch.filter(0, H, STRETCH.home_q, lift, lift, lift).velocity is lift


@pytest.mark.parametrize("robot", [RIDGEBACK, STRETCH], ids=lambda r: r.name)
def test_a_human_behind_does_not_block_forward_motion(robot):
    centers = robot.sphere_centers_numeric(robot.home_q)
    rear = np.argmin(centers[0] - robot.sphere_radii)
    behind = [centers[0, rear] - robot.sphere_radii[rear] - 0.3 - 0.1, centers[1, rear]]  # 0.1 m behind: < S_p(0)
    monitor = monitor_with(robot, detections(0.0, behind))
    forward = base_velocity(robot, 0.3)
    decision = monitor.filter(0, H, robot.home_q, forward, forward, forward)
    assert decision.velocity is forward and decision.state == "ok"
    backward = base_velocity(robot, -0.3)  # ... but backing into that human is stopped
    assert monitor.filter(H * NS, H, robot.home_q, backward, backward, backward).state == "stopping"


def test_extending_the_stretch_arm_toward_a_human_is_stopped_and_retracting_it_is_not():
    # the Stretch's telescoping arm points to -y at home; a human 0.2 m beyond the gripper
    centers = STRETCH.sphere_centers_numeric(STRETCH.home_q)
    tip = np.argmin(centers[1])
    human = [centers[0, tip], centers[1, tip] - STRETCH.sphere_radii[tip] - 0.3 - 0.2]
    monitor = monitor_with(STRETCH, detections(0.0, human))
    extend = np.zeros(STRETCH.nv)
    extend[3] = 0.2
    assert monitor.filter(0, H, STRETCH.home_q, extend, extend, extend).state == "stopping"
    retract = -extend
    assert monitor.filter(H * NS, H, STRETCH.home_q, retract, retract, retract).velocity is retract


# ---------------------------------------------------------------------------- human data


def test_a_recently_lost_track_is_kept_though_detections_show_nobody():
    lost = track(3, ahead_of_wrist(0.2), status="lost", last_seen_s=0.5)
    humans, _ = select_humans(tracks(1.0, lost), detections(1.0), int(1.0 * NS), SeparationParameters())
    assert [h.label for h in humans] == ["track 3"]


def test_a_stale_track_is_dismissed_only_when_fresh_detections_show_nobody_there():
    p = SeparationParameters()
    stale = track(3, [2.0, 0.0], status="lost", last_seen_s=0.0)  # unseen for 1.5 s > stale_s
    t = int(1.5 * NS)
    nobody, note = select_humans(tracks(1.5, stale), detections(1.5, [6.0, 0.0]), t, p)
    assert [h.label for h in nobody] == ["detection 0"] and "dismissed" in note
    somebody, _ = select_humans(tracks(1.5, stale), detections(1.5, [2.2, 0.1]), t, p)
    assert sorted(h.label for h in somebody) == ["detection 0", "track 3"]
    no_detections, _ = select_humans(tracks(1.5, stale), None, t, p)
    assert [h.label for h in no_detections] == ["track 3"]
    old_detections, _ = select_humans(tracks(1.5, stale), detections(0.2), t, p)  # stale themselves
    assert [h.label for h in old_detections] == ["track 3"]


def test_when_the_tracker_stops_its_last_tracks_are_kept_with_a_zone_growing_at_the_human_speed():
    monitor = monitor_with(RIDGEBACK, tracks(0.0, track(1, ahead_of_wrist(1.5))), t_s=3.0)
    table = monitor.pair_table(3 * NS, RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5))
    assert table.rest_distance[0, 0] == pytest.approx(1.6 * (0.1 + 3.0) + K * 0.04 + 0.12)
    decision = monitor.filter(3 * NS, H, RIDGEBACK.home_q, base_velocity(RIDGEBACK, 0.5),
                              base_velocity(RIDGEBACK, 0.5), base_velocity(RIDGEBACK, 0.5))  # fmt: skip
    assert decision.state == "stopping" and "tracks 3.0 s old" in decision.reason


def test_stale_detections_give_way_to_newer_tracks():
    p = SeparationParameters()
    humans, _ = select_humans(tracks(2.0, track(1, [3.0, 0.0])), detections(0.5, [1.0, 0.0]), 2 * NS, p)
    assert [h.label for h in humans] == ["track 1"]
    humans, note = select_humans(None, detections(0.5, [1.0, 0.0]), 2 * NS, p)  # nothing newer: kept
    assert [h.label for h in humans] == ["detection 0"] and "detections 1.5 s old" in note


def test_the_data_used_is_the_newest_stamped_before_the_tick_whatever_the_arrival_order():
    monitor = monitor_with(RIDGEBACK)
    monitor.on_detections(detections(0.2, [30.0, 0.0]))  # arrives first, stamped later
    monitor.on_detections(detections(0.1, ahead_of_wrist(0.3)))
    monitor.use_data_until(int(0.15 * NS))
    assert monitor.humans[0].stamp_ns == int(0.1 * NS)
    monitor.use_data_until(int(0.2 * NS))
    assert monitor.humans[0].position[0] == 30.0
    monitor.forget_humans()
    monitor.use_data_until(int(0.3 * NS))
    assert monitor.humans == []


def test_detections_in_another_frame_are_refused_with_a_clear_error():
    monitor = monitor_with(RIDGEBACK)
    msg = HumanDetections(stamp_ns=0, frame="base_link", detections=[Detection(position=[1.0, 0.0])])
    with pytest.raises(ValueError, match="frame 'base_link'"):
        monitor.on_detections(msg)


def test_ramp_toward_is_synchronized_and_within_the_limits():
    current = np.array([1.0, -0.5] + [0.0] * (RIDGEBACK.nv - 2))
    out = ramp_toward(current, np.zeros_like(current), H, RIDGEBACK.u_min, RIDGEBACK.u_max)
    np.testing.assert_allclose(out[:2], current[:2] * (1 - H / 0.4))  # vx limits: 1.0 / 2.5 = 0.4 s
    assert np.all(np.abs(out - current) <= np.maximum(RIDGEBACK.u_max, -RIDGEBACK.u_min) * H + 1e-12)


# ---------------------------------------------------------------------------- parameters


@pytest.mark.parametrize("field, value", [("human_speed", -1.0), ("reaction_time_s", float("nan")),
                                          ("stale_s", 0.0), ("intrusion_m", float("inf"))])  # fmt: skip
def test_bad_parameters_are_refused_naming_the_parameter(field, value):
    with pytest.raises(ValueError, match=field):
        SeparationParameters(**{field: value})


def test_cli_builds_the_monitor_with_its_parameters_or_none():
    args = build_parser().parse_args(["--safety-human-speed", "2.0", "--safety-intrusion-m", "0"])
    monitor = make_monitor(args, STRETCH)
    assert monitor.params == SeparationParameters(human_speed=2.0, intrusion_m=0.0)
    assert make_monitor(build_parser().parse_args(["--no-safety-monitor"]), STRETCH) is None
    assert make_monitor(build_parser().parse_args(["--safety-monitor", "off"]), STRETCH) is None
    assert make_monitor(build_parser().parse_args(["--safety-monitor", "on"]), STRETCH) is not None
    assert make_monitor(build_parser().parse_args([]), STRETCH).params == SeparationParameters()
    args = build_parser().parse_args(["--safety-track-fresh-s", "0.1"])
    assert make_monitor(args, STRETCH).params.track_fresh_s == 0.1
    with pytest.raises(StartError, match="reaction_time_s"):
        make_monitor(build_parser().parse_args(["--safety-reaction-s", "nan"]), STRETCH)
