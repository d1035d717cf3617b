"""People and the robot's footprint (its arm's spheres on the floor), and the Fig. 8 adversary who stops
short of the robot, blocks it for a while and then walks away."""

import numpy as np
import pytest

from schemas import RobotState
from services.world.config import RobotStart, WorldSection
from services.world.crowd import Crowd, CrowdConfig, WalkerSpec
from services.world.robot_base import RobotBaseReader
from services.world.sim import WorldSim

STRETCH = RobotBaseReader("stretch3")


def step_for(crowd: Crowd, seconds: float, robot_xy, footprint=None) -> np.ndarray:
    track = []
    for _ in range(int(round(seconds / crowd.config.dt))):
        crowd.step(robot_xy, (0.0, 0.0), footprint)
        track.append(crowd.positions().copy())
    return np.array(track)


def test_the_stretch_footprint_is_its_arm_not_its_mast():
    links = [STRETCH.model.sphere_links[i] for i in STRETCH.footprint.indices]
    assert "link_gripper_s3_body" in links and "link_arm_l0" in links
    assert not any(link in ("base_link", "link_mast", "link_lift") for link in links)
    assert STRETCH.footprint.radii == tuple(STRETCH.model.sphere_radii[i] for i in STRETCH.footprint.indices)


def test_footprint_follows_the_arm_and_its_velocity_is_a_finite_difference():
    names = STRETCH.model.joint_names
    q0, q1 = STRETCH.start_q((0.0, 0.0, 0.0)), STRETCH.start_q((0.0, 0.0, 0.0))
    q1[names.index("arm_extension")] += 0.1

    def st(q, t):
        return RobotState(stamp_ns=t, robot_name="stretch3", q=q, nu=[0.0] * STRETCH.model.nv, joint_names=names,
                          ee_position=[0.0, 0.0, 0.5], base_pose=q[:3], mode="running")  # fmt: skip

    first = STRETCH.footprint_motion(st(q0, 0))
    assert np.allclose(first.velocities, 0.0)  # at rest, no previous state: the base's (zero) motion
    second = STRETCH.footprint_motion(st(q1, 100_000_000), first)
    moved = np.linalg.norm(second.centres - first.centres, axis=1)
    assert moved.max() > 0.05  # the gripper goes out with the telescoping arm
    assert np.allclose(second.velocities, (second.centres - first.centres) / 0.1)
    ahead, _ = second.at(150_000_000)
    assert np.allclose(ahead, second.centres + 0.05 * second.velocities)


def test_a_reactive_walker_goes_round_an_arm_circle_that_sticks_out_of_the_base():
    # the base is far off the walker's line; one footprint circle (an arm reaching out) sits on it
    arm = np.array([[2.0, 0.0]])
    route = dict(start=(0.0, 0.0), waypoints=((4.0, 0.0),), speed=1.0, route="once", kind="reactive")
    crowd = Crowd([WalkerSpec("a", **route)], robot_radius=0.3, footprint_radii=(0.1,))
    track = step_for(crowd, 6.0, robot_xy=(2.0, 3.0), footprint=(arm, np.zeros((1, 2))))
    gap = np.min(np.linalg.norm(track[:, 0] - arm[0], axis=1)) - 0.1 - 0.3
    assert gap > -0.01, gap
    assert np.allclose(track[-1, 0], (4.0, 0.0), atol=0.15)
    # without the footprint the same walker walks straight through that spot
    blind = Crowd([WalkerSpec("a", **route)], robot_radius=0.3, footprint_radii=(0.1,))
    track = step_for(blind, 6.0, robot_xy=(2.0, 3.0))
    assert np.min(np.linalg.norm(track[:, 0] - arm[0], axis=1)) - 0.4 < -0.2


def test_footprint_rows_must_fit_the_slots_and_be_finite():
    crowd = Crowd([WalkerSpec("a", start=(0, 0), waypoints=((1, 0),))], footprint_radii=(0.1,))
    with pytest.raises(ValueError, match="footprint: 2 centres"):
        crowd.step((0.0, 0.0), (0.0, 0.0), (np.zeros((2, 2)), np.zeros((2, 2))))
    with pytest.raises(ValueError, match="finite"):
        crowd.step((0.0, 0.0), (0.0, 0.0), (np.array([[np.nan, 0.0]]), np.zeros((1, 2))))


def test_adversary_stops_at_its_standoff_from_the_arm_blocks_then_walks_away():
    arm = np.array([[1.0, 0.0]])  # an arm reaching 1 m out towards the adversary
    spec = WalkerSpec("x", start=(4.0, 0.0), kind="adversarial", speed=0.6, block_s=3.0, waypoints=((4.0, 3.0),),
                      route="once")  # fmt: skip
    crowd = Crowd([spec], robot_radius=0.3, footprint_radii=(0.1,), config=CrowdConfig(adversary_standoff=0.5))
    track = step_for(crowd, 6.0, robot_xy=(0.0, 0.0), footprint=(arm, np.zeros((1, 2))))
    gaps = np.linalg.norm(track[:, 0] - arm[0], axis=1) - 0.1 - 0.3
    assert gaps.min() > 0.4  # stopped at about its standoff from the arm, not from the base
    assert gaps[-1] == pytest.approx(0.5, abs=0.06)  # still blocking 6 s in (got there at ~4.2 s)
    track = step_for(crowd, 8.0, robot_xy=(0.0, 0.0), footprint=(arm, np.zeros((1, 2))))
    assert np.allclose(track[-1, 0], (4.0, 3.0), atol=0.15)  # gave up and walked to its waypoint


def test_an_adversary_follows_a_retreating_robot_and_one_without_block_s_never_gives_up():
    spec = WalkerSpec("x", start=(2.0, 0.0), kind="adversarial", speed=0.6)
    crowd = Crowd([spec], robot_radius=0.3, config=CrowdConfig(adversary_standoff=0.5))
    step_for(crowd, 4.0, robot_xy=(0.0, 0.0))
    here = crowd.positions()[0].copy()
    track = step_for(crowd, 20.0, robot_xy=(-2.0, 0.0))  # the robot backed off by 2 m
    assert track[-1, 0, 0] < here[0] - 1.5  # followed, and still there 20 s on
    assert crowd.robot_gap(track[-1, 0], 0.3) == pytest.approx(0.5, abs=0.06)
    with pytest.raises(ValueError, match="block_s"):
        WalkerSpec("x", start=(0, 0), kind="adversarial", block_s=-1.0)


def _drive(crowd: Crowd, seconds: float, robot_xy, velocity) -> tuple[np.ndarray, np.ndarray]:
    """Step with the robot moving at ``velocity`` from ``robot_xy``: (walker track, robot track)."""
    xy, v = np.array(robot_xy, dtype=float), np.asarray(velocity, dtype=float)
    walker, robot = [], []
    for _ in range(int(round(seconds / crowd.config.dt))):
        crowd.step(xy, v)
        xy = xy + crowd.config.dt * v
        walker.append(crowd.positions()[0].copy())
        robot.append(xy.copy())
    return np.array(walker), np.array(robot)


def test_an_adversary_holds_its_ground_where_a_reactive_walker_steps_aside():
    # the robot drives at a person standing a little off its way: a reactive walker steps aside, an adversary
    # (who walks at the robot and stops at its standoff) lets the robot come closer than that instead
    spec = WalkerSpec("x", start=(1.5, -0.1), kind="reactive", speed=0.6, waypoints=((1.5, -0.1),), route="once")
    crowd = Crowd([spec], robot_radius=0.3, config=CrowdConfig(adversary_standoff=0.5))
    walker, _ = _drive(crowd, 4.5, (-1.0, 0.0), (0.4, 0.0))
    assert np.max(np.linalg.norm(walker - (1.5, -0.1), axis=1)) > 0.1
    spec = WalkerSpec("x", start=(1.5, -0.1), kind="adversarial", speed=0.6)
    crowd = Crowd([spec], robot_radius=0.3, config=CrowdConfig(adversary_standoff=0.5))
    walker, robot = _drive(crowd, 2.5, (-1.0, 0.0), (0.4, 0.0))
    assert crowd.robot_gap(walker[-1], 0.3) < 0.2  # the robot pushed in; the person did not give way
    assert np.ptp(walker[-50:], axis=0).max() < 1e-9  # it stood there while the robot closed in


def test_an_adversary_stays_while_the_robot_retreats_and_leaves_once_it_stops_yielding():
    spec = WalkerSpec("x", start=(2.0, 0.0), kind="adversarial", speed=0.6, block_s=30.0, leave_when_unyielding_s=2.0,
                      waypoints=((2.0, 3.0),), route="once")  # fmt: skip
    crowd = Crowd([spec], robot_radius=0.3, config=CrowdConfig(adversary_standoff=0.5))
    _drive(crowd, 2.0, (0.0, 0.0), (0.0, 0.0))  # it walks up and stops at its standoff (~1.4 s in)
    assert crowd.robot_gap(crowd.positions()[0], 0.3) == pytest.approx(0.5, abs=0.06)
    # the robot backs away at 0.1 m/s for 10 s: the person follows the whole time
    walker, robot = _drive(crowd, 10.0, (0.0, 0.0), (-0.1, 0.0))
    assert walker[-1, 0] < 1.5 - 0.8
    assert crowd.robot_gap(walker[-1], 0.3) == pytest.approx(0.5, abs=0.08)
    # the robot holds its ground: 2 s later the person gives up and walks to their waypoint
    walker, _ = _drive(crowd, 1.5, robot[-1], (0.0, 0.0))
    assert crowd.robot_gap(walker[-1], 0.3) == pytest.approx(0.5, abs=0.08)  # not yet
    walker, _ = _drive(crowd, 8.0, robot[-1], (0.0, 0.0))
    assert np.allclose(walker[-1], (2.0, 3.0), atol=0.15)
    with pytest.raises(ValueError, match="leave_when_unyielding_s"):
        WalkerSpec("x", start=(0, 0), kind="adversarial", leave_when_unyielding_s=0.0)


def test_an_adversary_facing_a_robot_that_never_stops_yielding_leaves_at_its_cap():
    spec = WalkerSpec("x", start=(1.5, 0.0), kind="adversarial", speed=0.6, block_s=6.0, leave_when_unyielding_s=2.0,
                      waypoints=((-3.0, 3.0),), route="once")  # fmt: skip
    crowd = Crowd([spec], robot_radius=0.3, config=CrowdConfig(adversary_standoff=0.5))
    _drive(crowd, 2.0, (0.0, 0.0), (0.0, 0.0))
    walker, robot = _drive(crowd, 4.0, (0.0, 0.0), (-0.15, 0.0))  # retreating: still there (reached at 0.6 s)
    assert crowd.robot_gap(walker[-1], 0.3) == pytest.approx(0.5, abs=0.08)
    walker, _ = _drive(crowd, 7.0, robot[-1], (-0.15, 0.0))  # still retreating, but the 6 s cap ran out
    assert crowd.robot_gap(walker[-1], 0.3) > 1.0


def test_world_people_avoid_the_stretch_arm_reaching_out_over_their_path():
    # the Stretch stands at the origin facing +x, its arm reaching out to -y; a reactive walker
    # crosses along y = -0.75, clear of the base disc but through where the gripper is
    section = WorldSection.model_validate({"walkers": {"h": {"kind": "reactive", "start": [-2.5, -0.75],
                                                             "waypoints": [[2.5, -0.75]], "route": "once",
                                                             "speed": 0.8}}})  # fmt: skip
    sim = WorldSim(section, RobotStart(name="stretch3", start=(0.0, 0.0, 0.0)), robot=STRETCH)
    m = STRETCH.model
    q = STRETCH.start_q((0.0, 0.0, 0.0))
    q[m.joint_names.index("arm_extension")] = 0.4
    sim.set_robot(RobotState(stamp_ns=0, robot_name=m.name, q=q, nu=[0.0] * m.nv, joint_names=m.joint_names,
                             ee_position=[0.0, -0.8, 0.9], base_pose=q[:3], mode="running"))  # fmt: skip
    arm = sim.footprint.centres
    assert arm[:, 1].min() < -0.6  # the arm does reach over the walker's line
    closest = np.inf
    for _ in range(80):
        sim.advance(10)
        p = sim.crowd.positions()[0]
        closest = min(closest, float(np.min(np.hypot(*(arm - p).T) - np.array(STRETCH.footprint.radii)) - 0.3))
    assert closest > -0.01, closest
