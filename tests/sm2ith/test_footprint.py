"""The robot as the people's ORCA model sees it (sm2ith.footprint): discs that cover the whole robot."""

from __future__ import annotations

import numpy as np
import pytest

from sm2ith.config import ControllerConfig
from sm2ith.footprint import build_footprint, robot_footprint_discs
from sm2ith.formulation import build_level
from sm2ith.tasks import BasePositionTask


@pytest.mark.parametrize("name", ["ridgeback_ur10", "stretch3"])
def test_the_discs_cover_every_collision_sphere_in_configurations_never_sampled(robot_models, name):
    robot = robot_models[name]
    for fp in (robot_footprint_discs(robot), robot_footprint_discs(robot, 3)):  # one per arm sphere; merged
        assert fp.discs[0].name == "base" and fp.n_discs >= 2
        rng = np.random.default_rng(123)  # not the footprint's own sampling seed
        lo = np.where(np.isfinite(robot.q_min), robot.q_min, -np.pi)
        hi = np.where(np.isfinite(robot.q_max), robot.q_max, np.pi)
        radii = np.asarray(robot.sphere_radii)
        for _ in range(100):
            q = rng.uniform(lo, hi)
            q[:3] = rng.uniform([-3, -3, -np.pi], [3, 3, np.pi])  # anywhere, any heading
            centres, _ = fp.at(robot, q, np.zeros(robot.nv))
            spheres = np.asarray(robot.sphere_centers(q))[:2]
            for i in range(spheres.shape[1]):
                inside = np.linalg.norm(centres - spheres[:, i], axis=1) + radii[i] <= np.asarray(fp.radii) + 1e-6
                assert inside.any(), (name, i, q)
    merged = robot_footprint_discs(robot, 3)
    assert merged.n_discs <= 4 and max(merged.radii[1:]) > max(robot_footprint_discs(robot).radii[1:])


@pytest.mark.parametrize("name", ["ridgeback_ur10", "stretch3"])
def test_the_discs_move_rigidly_with_the_planned_base_from_where_the_arm_is(robot_models, name):
    robot = robot_models[name]
    fp = robot_footprint_discs(robot)
    import casadi as ca

    q0 = np.asarray(robot.home_q, dtype=float)
    nu = np.zeros(robot.nv)
    nu[0], nu[2], nu[3] = 0.3, 0.5, 1.0  # forward, turning, and the arm moving
    qs, nus = ca.SX.sym("q", robot.nq), ca.SX.sym("nu", robot.nv)
    motion = ca.Function("m", [qs, nus], list(fp.motion(robot, qs, nus, q0)))
    pos, vel = (np.asarray(v).ravel() for v in motion(q0, nu))
    qdot = np.asarray(robot.G(q0)).reshape(robot.nq, robot.nv) @ nu
    eps = 1e-6
    moved = q0 + eps * qdot
    pos2 = np.asarray(motion(moved, nu)[0]).ravel()
    np.testing.assert_allclose((pos2 - pos) / eps, vel, atol=1e-4)  # the velocity is the position's derivative
    # the arm joints' own motion does not move the discs (they are placed by q0): only the base's does
    arm_only = q0.copy()
    arm_only[3:] += 0.3
    np.testing.assert_allclose(np.asarray(motion(arm_only, nu)[0]).ravel(), pos, atol=1e-12)


def test_no_arm_discs_is_the_base_disc_alone_and_each_person_avoids_its_nearest_disc(ridgeback):
    assert build_footprint(ridgeback, 0).n_discs == 1
    fp = robot_footprint_discs(ridgeback)
    centres, _ = fp.at(ridgeback, np.asarray(ridgeback.home_q, dtype=float), np.zeros(ridgeback.nv))
    far_ahead, behind = centres[-1] + np.array([1.0, 0.0]), np.array([-1.5, 0.0])
    assert list(fp.nearest(centres, np.array([far_ahead, behind]))) == [fp.n_discs - 1, 0]


def test_the_cv_guard_is_off_by_default_and_a_named_option(ridgeback):
    tasks = [BasePositionTask(target=(1.0, 0.0))]
    paper = ControllerConfig(robot="ridgeback_ur10", method="sm2ith", max_humans=1, max_obstacles=0)
    assert "cbf_reaction" not in build_level(ridgeback, paper, tasks, 0).nlp.constraints
    assert not any(o.startswith("cv_guard") for o in paper.method_options())
    guarded = paper.replace(safety=paper.safety.__class__(reaction_steps=None))
    assert "cbf_reaction" in build_level(ridgeback, guarded, tasks, 0).nlp.constraints
    assert "cv_guard=auto" in guarded.method_options()
