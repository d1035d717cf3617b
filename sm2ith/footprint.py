"""The robot as the humans' ORCA model sees it: planar discs that cover the whole robot, base and arm.

SICNav models the robot as one disc, which fits a mobile base. A mobile manipulator reaches out: the
UR10's wrist is 1 m from the Ridgeback's centre, 0.4 m beyond its 0.6 m base disc, and the Stretch 3's
telescoping arm reaches 0.8 m sideways out of a 0.31 m footprint. If the ORCA lower level (eq. 4) sees
only the base, the predicted person steps round the base and into the arm, and a plan that relies on that
prediction drives the arm into a person. So each human's ORCA problem gets one agent row per disc of
:class:`RobotFootprint` (the robot's reciprocal agents), all moving with the robot's planned motion:

- disc 0, the **base**: the smallest disc about the base spheres' box centre holding every base sphere
  (:func:`base_disc`), rigid in the base frame;
- the **arm** discs, derived from the same collision spheres as the DT-CBF (5f): by default one per arm
  sphere that can leave the base disc (checked over ``samples`` configurations drawn uniformly within the
  joint limits, plus home), its floor projection, exact. With ``max_arm_discs`` K, consecutive ones (in
  chain order) are merged, cheapest merge first (the smallest resulting radius), until at most K remain; a
  merged disc is centred at the mean of its spheres' centres, projected onto the floor, with the radius that
  covers every projected sphere of the group: exact for spheres on one rigid link (their distances are
  constant), otherwise the largest over the samples plus :data:`SAMPLED_MARGIN`. Merged discs are larger than
  the arm: a person the model sees inside one is predicted to escape it (ORCA's collision case) while still
  clear of the spheres, which is why the default keeps the spheres.

In the MPC the arm discs sit where the measured configuration puts them relative to the base and move
rigidly with the planned base motion (see :meth:`RobotFootprint.motion` for why). Humans are infinitely
tall cylinders in this stack (``SafetyConfig.human_height`` None), so an arm disc counts at every height,
as the DT-CBF does. Pure geometry, no I/O.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

SAMPLED_MARGIN = 0.02
"""m added to the radius of a disc merged across joints (its radius is a maximum over samples)."""
DEFAULT_SAMPLES = 2000


@dataclass(frozen=True)
class FootprintDisc:
    """One disc: the mean of ``spheres``' centres (None: the base disc's centre) and a radius, m."""

    name: str
    radius: float
    spheres: tuple[int, ...] | None = None


@dataclass(frozen=True)
class RobotFootprint:
    """The discs the humans' ORCA model avoids: the base disc first, then the arm discs."""

    discs: tuple[FootprintDisc, ...]
    base_centre: tuple[float, float]
    """Centre of the base disc in the base frame, m."""

    @property
    def radii(self) -> tuple[float, ...]:
        return tuple(d.radius for d in self.discs)

    @property
    def n_discs(self) -> int:
        return len(self.discs)

    def motion(self, robot, q, nu, q_arm) -> tuple[ca.SX, ca.SX]:
        """(2R) stacked planar centres and velocities of the discs at ``(q, ν)`` (disc i: rows 2i, 2i+1).

        The arm discs keep the place relative to the base that they have at the configuration ``q_arm``
        (the measured one, in the MPC) and move rigidly with the base: the humans' model sees where the arm
        is, carried by the planned base motion. Letting the discs follow the planned arm motion too made
        IPOPT diverge on the first step of a 2-person crossing (100 iterations, violation 9.7, against 16
        iterations with the arm frozen), the arm joints then steering the people's predicted velocities."""
        q = ca.SX(q) if not isinstance(q, (ca.SX, ca.MX)) else q
        nu = ca.SX(nu) if not isinstance(nu, (ca.SX, ca.MX)) else nu
        pos, vel = base_motion(robot, q, nu, np.asarray(self.base_centre))
        centres, velocities = [pos], [vel]
        arm = [d for d in self.discs if d.spheres is not None]
        if arm:
            C = robot.sphere_centers(q_arm)
            ref = robot.base_pose(q_arm)
            c0, s0 = ca.cos(ref[2]), ca.sin(ref[2])
            for d in arm:
                world = ca.sum2(C[:2, list(d.spheres)]) / len(d.spheres) - ref[:2]
                local = ca.vertcat(c0 * world[0] + s0 * world[1], -s0 * world[0] + c0 * world[1])
                c_pos, c_vel = base_motion(robot, q, nu, local)
                centres.append(c_pos)
                velocities.append(c_vel)
        return ca.vertcat(*centres), ca.vertcat(*velocities)

    def at(self, robot, q, nu) -> tuple[np.ndarray, np.ndarray]:
        """Numeric (R×2 centres, R×2 velocities) of the discs at ``(q, ν)``, the arm placed by ``q`` itself."""
        pos, vel = _discs_function(self, robot)(q, nu)
        return np.asarray(pos).reshape(-1, 2), np.asarray(vel).reshape(-1, 2)

    def nearest(self, centres: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Index of the disc nearest to each point (its gap: centre distance minus radius), for points n×2."""
        centres, points = np.asarray(centres).reshape(-1, 2), np.asarray(points).reshape(-1, 2)
        gaps = np.linalg.norm(centres[:, None, :] - points[None, :, :], axis=2) - np.asarray(self.radii)[:, None]
        return np.argmin(gaps, axis=0)

    def describe(self) -> str:
        return ", ".join(f"{d.name} r {d.radius:.2f} m" for d in self.discs)


@functools.lru_cache(maxsize=16)
def _discs_function(footprint: RobotFootprint, robot) -> ca.Function:
    """(q, ν) -> the discs' stacked centres and velocities, built once per footprint and robot."""
    qs, nus = ca.SX.sym("q", robot.nq), ca.SX.sym("nu", robot.nv)
    return ca.Function("discs", [qs, nus], [*footprint.motion(robot, qs, nus, qs)])


def base_motion(robot, q, nu, centre) -> tuple[ca.SX, ca.SX]:
    """World position and planar velocity of a point fixed in the base frame at ``centre`` (numbers or SX)."""
    pose = robot.base_pose(q)
    c, s = ca.cos(pose[2]), ca.sin(pose[2])
    off = ca.vertcat(c * centre[0] - s * centre[1], s * centre[0] + c * centre[1])
    qdot = ca.mtimes(robot.G(q), nu)
    vel = qdot[:2] + qdot[2] * ca.vertcat(-off[1], off[0])
    return pose[:2] + off, vel


def base_disc(robot) -> tuple[np.ndarray, float]:
    """Disc (centre in the base frame, radius) holding every base sphere."""
    q = _base_at_origin(robot, robot.home_q)
    centers = np.asarray(robot.sphere_centers(q))[:2, : robot.n_base_spheres]
    radii = np.asarray(robot.sphere_radii, dtype=float)[: robot.n_base_spheres]
    centre = 0.5 * (centers.min(axis=1) + centers.max(axis=1))
    radius = float(np.max(np.hypot(centers[0] - centre[0], centers[1] - centre[1]) + radii))
    return centre, radius


def _base_at_origin(robot, q) -> np.ndarray:
    q = np.asarray(q, dtype=float).copy()
    q[:3] = 0.0
    return q


def _sample_configurations(robot, samples: int, seed: int) -> np.ndarray:
    """(samples + 1) x nq: home, then configurations uniform within the joint limits (base at the origin)."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.q_min), robot.q_min, -np.pi)
    hi = np.where(np.isfinite(robot.q_max), robot.q_max, np.pi)
    Q = rng.uniform(lo, hi, size=(samples, robot.nq))
    Q = np.vstack([np.asarray(robot.home_q, dtype=float), Q])
    Q[:, :3] = 0.0
    return Q


def _cover_radius(centres: np.ndarray, radii: np.ndarray, group: list[int], rigid: bool) -> float:
    """Radius about the group's mean projected centre covering every projected sphere, over all samples."""
    xy = centres[:, :2, group]  # S x 2 x g
    mean = xy.mean(axis=2, keepdims=True)
    reach = np.linalg.norm(xy - mean, axis=1) + radii[group][None, :]
    return float(reach.max()) + (0.0 if rigid else SAMPLED_MARGIN)


@functools.lru_cache(maxsize=16)
def _footprint_cached(robot_name: str, max_arm_discs: int | None, samples: int, seed: int) -> RobotFootprint:
    import robots

    return build_footprint(robots.get_robot(robot_name), max_arm_discs, samples, seed)


def robot_footprint_discs(robot, max_arm_discs: int | None = None, samples: int = DEFAULT_SAMPLES,
                          seed: int = 0) -> RobotFootprint:
    """The robot's footprint (cached per robot name and settings); ``max_arm_discs`` None: one per arm sphere."""
    try:
        import robots

        if robots.get_robot(robot.name) is robot:
            return _footprint_cached(robot.name, max_arm_discs, int(samples), int(seed))
    except Exception:  # a robot model not in the registry: build it directly
        pass
    return build_footprint(robot, max_arm_discs, samples, seed)


def build_footprint(robot, max_arm_discs: int | None = None, samples: int = DEFAULT_SAMPLES,
                    seed: int = 0) -> RobotFootprint:
    """Build the footprint of ``robot`` (see the module docstring); ``max_arm_discs`` None: a disc per arm sphere
    that can leave the base disc, 0: the base disc only, K: at most K merged arm discs."""
    if not (max_arm_discs is None or (isinstance(max_arm_discs, (int, np.integer)) and max_arm_discs >= 0)):
        raise ValueError(f"max_arm_discs must be None or an integer >= 0, got {max_arm_discs!r}")
    centre, radius = base_disc(robot)
    base = FootprintDisc("base", radius, None)
    nb = int(robot.n_base_spheres)
    radii = np.asarray(robot.sphere_radii, dtype=float)
    if max_arm_discs == 0 or len(radii) == nb:
        return RobotFootprint((base,), (float(centre[0]), float(centre[1])))
    Q = _sample_configurations(robot, int(samples), int(seed))
    centres = np.asarray(robot.sphere_centers.map(Q.shape[0])(Q.T)).reshape(3, -1, Q.shape[0], order="F")
    centres = np.transpose(centres, (2, 0, 1))  # S x 3 x ns
    dist = np.hypot(centres[:, 0, :] - centre[0], centres[:, 1, :] - centre[1]) + radii[None, :]
    outside = [i for i in range(nb, len(radii)) if float(dist[:, i].max()) > radius + 1e-9]
    if not outside:
        return RobotFootprint((base,), (float(centre[0]), float(centre[1])))
    links = list(robot.sphere_links)
    groups = [[i] for i in outside]

    def radius_of(group: list[int]) -> float:
        return _cover_radius(centres, radii, group, rigid=len({links[i] for i in group}) == 1)

    while max_arm_discs is not None and len(groups) > max_arm_discs:
        costs = [radius_of(groups[i] + groups[i + 1]) for i in range(len(groups) - 1)]
        best = int(np.argmin(costs))
        groups[best:best + 2] = [groups[best] + groups[best + 1]]
    arm = []
    for group in groups:
        names = sorted({links[i] for i in group}, key=[links[i] for i in group].index)
        name = names[0] if len(names) == 1 else f"{names[0]}..{names[-1]}"
        arm.append(FootprintDisc(name, radius_of(group), tuple(group)))
    return RobotFootprint((base, *arm), (float(centre[0]), float(centre[1])))
