"""The mocap anchor of the base pose: SE(2) anchoring, odometry carried forward, yaw continuity, rejections,
staleness; and the driver working in the mocap frame with it (sim backend, in process)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import robots
from schemas import MocapBasePose
from services.driver.backends import SimBackend
from services.driver.base_pose import MocapAnchor, MocapRejected, compose, inverse
from services.driver.driver import Driver
from tests.services.driver.driver_helpers import DT, NS, constant_command

MS = 1_000_000


def anchored(stamp_ns: int, odom, mocap, **options) -> MocapAnchor:
    """An anchor with odometry ``odom`` at 0 and ``stamp_ns`` and the mocap pose ``mocap`` at ``stamp_ns``."""
    anchor = MocapAnchor(**options)
    anchor.on_odometry(0, *odom)
    anchor.on_odometry(stamp_ns, *odom)
    anchor.on_mocap(stamp_ns, "world", *mocap, now_ns=stamp_ns)
    return anchor


def rejection(anchor: MocapAnchor, stamp_ns: int, pose, now_ns: int | None, frame: str = "world") -> str:
    with pytest.raises(MocapRejected) as info:
        anchor.on_mocap(stamp_ns, frame, *pose, now_ns=now_ns)
    return info.value.reason


def test_compose_and_inverse_are_se2():
    a, b = (1.0, -2.0, 0.7), (0.3, 0.4, -1.2)
    assert compose(a, inverse(a)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert compose(inverse(a), compose(a, b)) == pytest.approx(b, abs=1e-12)
    # b's position, rotated by a's yaw and moved to a's position
    assert compose(a, b)[:2] == pytest.approx((1.0 + 0.3 * math.cos(0.7) - 0.4 * math.sin(0.7),
                                               -2.0 + 0.3 * math.sin(0.7) + 0.4 * math.cos(0.7)))  # fmt: skip


def test_before_any_mocap_pose_the_odometry_is_reported_and_marked_stale():
    anchor = MocapAnchor()
    anchor.on_odometry(0, 1.0, 2.0, 0.5)
    assert anchor.world_pose(1.0, 2.0, 0.5) == (1.0, 2.0, 0.5)
    assert anchor.stale_reason(0) == "no mocap pose yet"
    assert "STALE (no mocap pose yet)" in anchor.summary(0)


def test_the_pose_at_the_mocap_stamp_is_the_mocap_pose():
    odom, mocap = (1.0, 2.0, 0.5), (1.3, 1.6, 0.9)
    anchor = anchored(100 * MS, odom, mocap)
    assert anchor.world_pose(*odom) == pytest.approx(mocap, abs=1e-12)
    assert anchor.stale_reason(100 * MS) is None
    assert anchor.accepted == 1 and not anchor.rejected


def test_odometry_increments_are_carried_forward_from_the_mocap_pose():
    odom_s, mocap = (1.0, 2.0, 0.5), (-0.4, 3.0, 2.0)
    anchor = anchored(100 * MS, odom_s, mocap)
    for increment in [(0.3, 0.0, 0.0), (0.2, -0.1, 0.4), (-1.0, 0.5, -2.5)]:  # in the base's frame at s
        odom_t = compose(odom_s, increment)
        expected = compose(mocap, compose(inverse(odom_s), odom_t))  # mocap ⊕ (odom_t ⊖ odom_s)
        assert anchor.world_pose(*odom_t) == pytest.approx(expected, abs=1e-12)
        assert anchor.world_pose(*odom_t) == pytest.approx(compose(mocap, increment), abs=1e-12)
    # a world-frame velocity turns with the correction (here by 1.5 rad) and back
    vx, vy = anchor.world_velocity(1.0, 0.0)
    assert (vx, vy) == pytest.approx((math.cos(1.5), math.sin(1.5)))
    assert anchor.odometry_velocity(vx, vy) == pytest.approx((1.0, 0.0))


def test_odometry_is_interpolated_at_a_mocap_stamp_between_ticks_and_a_pose_ahead_waits_for_its_tick():
    anchor = MocapAnchor(max_future_s=0.05)
    for k in range(3):  # moving along x at 1 m/s, turning at 1 rad/s; ticks every 10 ms
        anchor.on_odometry(k * 10 * MS, 0.01 * k, 0.0, 0.01 * k)
    anchor.on_mocap(15 * MS, "world", 5.0, 5.0, 0.0, now_ns=20 * MS)
    assert anchor.world_pose(0.015, 0.0, 0.015) == pytest.approx((5.0, 5.0, 0.0), abs=1e-12)
    # stamped 5 ms after the newest odometry: used once the odometry reaches it, at the stamp's pose
    correction = anchor.correction
    anchor.on_mocap(25 * MS, "world", 6.0, 6.0, 0.0, now_ns=20 * MS)
    assert anchor.correction == correction
    anchor.on_odometry(30 * MS, 0.03, 0.0, 0.03)
    assert anchor.world_pose(0.025, 0.0, 0.025) == pytest.approx((6.0, 6.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("odom_yaw, mocap_yaw, reported", [
    (3.10, -3.13, 2 * math.pi - 3.13),  # across +-pi: the reported yaw stays near the odometry's
    (-3.10, 3.13, 3.13 - 2 * math.pi),
    (2 * math.pi + 0.10, 0.15, 2 * math.pi + 0.15),  # odometry one turn on (the model's yaw is unbounded)
])  # fmt: skip
def test_the_mocap_yaw_is_unwrapped_so_the_reported_yaw_stays_continuous(odom_yaw, mocap_yaw, reported):
    odom = (0.0, 0.0, odom_yaw)
    anchor = anchored(100 * MS, odom, (1.0, 1.0, mocap_yaw))
    x, y, yaw = anchor.world_pose(*odom)
    assert (x, y, yaw) == pytest.approx((1.0, 1.0, reported), abs=1e-12)
    assert math.remainder(yaw - mocap_yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    # turning on through +-pi: no jump
    assert anchor.world_pose(0.0, 0.0, odom_yaw + 0.2)[2] == pytest.approx(reported + 0.2, abs=1e-12)


def test_bad_mocap_poses_are_rejected_and_counted_and_change_nothing():
    odom, mocap = (1.0, 2.0, 0.5), (1.3, 1.6, 0.9)
    anchor = anchored(400 * MS, odom, mocap, max_age_s=0.5, max_future_s=0.05)
    now = 500 * MS
    anchor.on_odometry(now, *odom)
    assert rejection(anchor, 450 * MS, (math.nan, 0.0, 0.0), now) == "non_finite"
    assert rejection(anchor, 450 * MS, (0.0, math.inf, 0.0), now) == "non_finite"
    assert rejection(anchor, 450 * MS, (0.0, 0.0, 0.0), now, frame="mocap") == "wrong_frame"
    assert rejection(anchor, 399 * MS, (0.0, 0.0, 0.0), now) == "out_of_order"
    assert rejection(anchor, 400 * MS, (0.0, 0.0, 0.0), now) == "out_of_order"
    assert rejection(anchor, now - 501 * MS, (0.0, 0.0, 0.0), now) == "stale"
    assert rejection(anchor, now + 51 * MS, (0.0, 0.0, 0.0), now) == "future"
    assert dict(anchor.rejected) == {"non_finite": 2, "wrong_frame": 1, "out_of_order": 2, "stale": 1, "future": 1}
    assert anchor.world_pose(*odom) == pytest.approx(mocap, abs=1e-12)
    assert anchor.accepted == 1 and anchor.newest_stamp_ns == 400 * MS
    assert "rejected: future 1, non_finite 2, out_of_order 2, stale 1, wrong_frame 1" in anchor.summary(now)


def test_a_mocap_pose_before_the_odometry_history_is_rejected():
    anchor = MocapAnchor(max_age_s=0.5)
    assert rejection(anchor, 0, (0.0, 0.0, 0.0), None) == "no_odometry"  # the driver has not ticked
    assert rejection(anchor, 0, (0.0, 0.0, 0.0), 0) == "no_odometry"  # no odometry recorded yet
    anchor.on_odometry(200 * MS, 0.0, 0.0, 0.0)
    assert rejection(anchor, 100 * MS, (0.0, 0.0, 0.0), 200 * MS) == "no_odometry"
    assert anchor.rejected["no_odometry"] == 3


def test_without_fresh_mocap_poses_the_last_anchoring_is_carried_by_odometry_and_marked_stale():
    odom, mocap = (0.0, 0.0, 0.0), (2.0, 1.0, 0.5)
    anchor = anchored(100 * MS, odom, mocap, max_age_s=0.5)
    assert anchor.stale_reason(600 * MS) is None  # exactly max_age old: still fresh
    anchor.on_odometry(700 * MS, 1.0, 0.0, 0.0)
    assert anchor.stale_reason(700 * MS) == "newest mocap pose 0.60 s old (limit 0.5 s)"
    assert anchor.world_pose(1.0, 0.0, 0.0) == pytest.approx(compose(mocap, (1.0, 0.0, 0.0)), abs=1e-12)
    anchor.on_mocap(700 * MS, "world", 3.0, 1.0, 0.5, now_ns=700 * MS)  # fresh again
    assert anchor.stale_reason(700 * MS) is None and anchor.world_pose(1.0, 0.0, 0.0) == pytest.approx((3.0, 1.0, 0.5))


def test_a_clock_going_back_forgets_the_stamps_and_keeps_the_anchoring():
    odom, mocap = (0.0, 0.0, 0.0), (2.0, 1.0, 0.5)
    anchor = anchored(900 * MS, odom, mocap)
    anchor.on_odometry(0, *odom)  # a restarted world
    assert anchor.world_pose(*odom) == pytest.approx(mocap, abs=1e-12)
    assert anchor.stale_reason(0) == "no mocap pose since the clock went back"
    anchor.on_mocap(0, "world", 2.5, 1.0, 0.5, now_ns=0)  # older than before the restart: accepted
    assert anchor.world_pose(*odom) == pytest.approx((2.5, 1.0, 0.5), abs=1e-12)


# ---------------------------------------------------------------------- the driver with an anchor
def mocap_driver(name: str, q0=None) -> Driver:
    robot = robots.get_robot(name)
    q0 = robot.home_q if q0 is None else np.asarray(q0, dtype=float)
    return Driver(robot, SimBackend(robot, q0), base_pose=MocapAnchor(max_age_s=0.5))


def mocap_pose(t_ns: int, pose) -> MocapBasePose:
    return MocapBasePose(stamp_ns=t_ns, frame="world", body="robot", pose=list(pose), height=0.3)


def drive(driver: Driver, nu, steps: int, start_step: int = 1):
    """Lockstep-like ticks every DT with a constant command answering each; the states."""
    states = []
    for k in range(start_step, start_step + steps):
        driver.on_command(constant_command(driver.robot, (k - 1) * DT, nu))
        states.append(driver.tick(int(round(k * DT * NS))).state)
    return states


def test_the_driver_reports_the_mocap_pose_and_moves_in_the_mocap_frame_holonomic():
    driver = mocap_driver("ridgeback_ur10")
    robot = driver.robot
    first = driver.tick(0)
    assert first.base_pose_stale == "no mocap pose yet"
    assert first.state.base_pose == pytest.approx(list(robot.home_q[:3]))
    pose = (robot.home_q[0] + 1.5, robot.home_q[1] - 0.5, robot.home_q[2] + math.pi / 2)  # odometry turned by 90°
    driver.on_mocap(mocap_pose(0, pose))
    still = driver.tick(int(DT * NS))
    assert still.base_pose_stale is None
    assert still.state.base_pose == pytest.approx(pose, abs=1e-12) and still.state.q[:3] == still.state.base_pose
    assert still.state.ee_position == pytest.approx(np.asarray(robot.ee_position(still.state.q)).ravel(), abs=1e-12)
    nu = np.zeros(robot.nv)
    nu[0] = 0.2  # +x in the mocap frame
    states = drive(driver, nu, steps=10, start_step=2)
    end = states[-1]
    assert end.nu[0] == pytest.approx(0.2, abs=1e-9) and end.nu[1] == pytest.approx(0.0, abs=1e-9)
    assert end.base_pose[1] == pytest.approx(pose[1], abs=1e-9) and end.base_pose[2] == pytest.approx(pose[2])
    assert end.base_pose[0] > pose[0] + 0.1
    # the plant itself went along its own -y: the command was turned back into the odometry's frame
    plant = driver.backend.q
    assert plant[0] == pytest.approx(robot.home_q[0], abs=1e-9) and plant[1] < robot.home_q[1] - 0.1
    assert drive(driver, nu, steps=5, start_step=12)[-1].mode == "running"
    assert "base pose from mocap STALE (newest mocap pose" in driver.summary()


def test_the_driver_carries_a_diff_drive_forward_along_the_mocap_heading():
    driver = mocap_driver("stretch3")
    robot = driver.robot
    driver.tick(0)
    pose = (2.0, 1.0, 0.6)
    driver.on_mocap(mocap_pose(0, pose))
    nu = np.zeros(robot.nv)
    nu[0] = 0.1  # forward: the body frame is the same in both frames
    end = drive(driver, nu, steps=10)[-1]
    dx, dy = end.base_pose[0] - pose[0], end.base_pose[1] - pose[1]
    assert math.hypot(dx, dy) > 0.05 and math.atan2(dy, dx) == pytest.approx(0.6, abs=1e-9)
    assert end.nu[0] == pytest.approx(0.1, abs=1e-9)
