"""Does SM2ITH behave as the paper's method? The in-process closed loop among people who react (RVO2).

    python -m bench.fidelity [--quick] [--robots ridgeback_ur10 stretch3] [--humans 2 4] [--seeds 0 1 2 3 4]
                             [--methods sm2ith cvmm react] [--backend sqp] [--cv-guard STAGES]
                             [--walker-horizon S] [--out runs/bench]

The robot crosses the room on a straight base path with its arm held (base task above the EE task) while
people cross that path, timed to meet it, from alternating sides. They are RVO2 agents (``pyrvo``, through
the world service's :class:`services.world.crowd.Crowd`: never the controller's own ORCA code) that avoid
each other and the robot's base disc and arm footprint, as the world service's reactive walkers do, keeping
Hall's intimate distance (0.45 m) clear rather than only their 0.3 m body (the world's
:data:`~services.world.crowd.PERSONAL_SPACE_M`). The
controller sees exact positions and finite-difference velocities, no Zenoh and no separation monitor (the
paper's setting). Each method runs the same seeded scenes.

Per run (``runs/bench/fidelity.json``): navigation time to the goal, the base's largest lateral deviation
from the straight path, the smallest distance from any robot sphere to any person's cylinder (also between
control instants, every 10 ms), time with a person's centre within 0.45 m of the robot (Hall's intimate
space), contacts, the steps by what executed, and ``identical_to_cvmm``: the executed base trajectory stays
within 1 cm of the CVMM run of the same scene throughout (and both end together).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from sm2ith.config import ControllerConfig, SafetyConfig
from sm2ith.controller import Controller
from sm2ith.safety import exact_clearance
from sm2ith.sim import INTIMATE_SPACE, _human_state
from sm2ith.state import RobotStateInput
from sm2ith.tasks import BasePathTask, EEPositionTask

ROBOTS = ("ridgeback_ur10", "stretch3")
METHODS = ("sm2ith", "cvmm", "react")
IDENTICAL_M = 0.01
CROWD_DT = 0.01
#: How far ahead the people look for collisions by default, s: the world service's (CrowdConfig.time_horizon).
WALKER_HORIZON_S = 2.0


@dataclass(frozen=True)
class Scene:
    robot: str
    n_humans: int
    seed: int
    length: float
    cruise: float
    walkers: tuple  # WalkerSpec
    duration: float


@dataclass
class FidelityRun:
    robot: str
    method: str
    seed: int
    humans: int
    nav_time_s: float | None
    path_deviation_m: float
    min_human_distance_m: float
    time_in_intimate_space_s: float
    collisions: int
    steps: dict = field(default_factory=dict)
    prediction_shift_m: float = 0.0
    """Median over steps of the largest distance, over the people, between the plan's prediction of a person at
    the horizon's end and the constant-velocity one (0 for cvmm): how much the ORCA model moved them."""
    steps_predictions_moved: int = 0
    """Steps whose prediction of some person ends over 5 cm from the constant-velocity one."""
    step_ms_median: float = 0.0
    step_ms_p95: float = 0.0
    identical_to_cvmm: bool | None = None
    base_xy: list = field(default_factory=list, repr=False)


def crossing_scene(robot, n_humans: int, seed: int, angle_deg: float = 45.0) -> Scene:
    """People cross the robot's straight path from alternating sides, each timed (seeded jitter) to reach it
    about when the robot does, then walk on 3 m and stop. ``angle_deg`` tilts their walk from square across
    the path (0) toward the robot (90: head-on along the path); the default 45 makes each crossing a
    conflict that needs avoiding by someone."""
    from services.world.crowd import WalkerSpec

    rng = np.random.default_rng(seed)
    holonomic = robot.base_kind == "holonomic"
    length, cruise = (6.0, 0.6) if holonomic else (3.0, 0.25)
    fractions = np.linspace(0.35, 0.75, n_humans) if n_humans > 1 else np.array([0.5])
    walkers = []
    for j, frac in enumerate(fractions):
        side = -1.0 if j % 2 == 0 else 1.0
        speed = float(rng.uniform(0.5, 0.8))
        theta = np.radians(angle_deg + rng.uniform(-10.0, 10.0))
        heading = np.array([-np.sin(theta), -side * np.cos(theta)])  # from the ``side`` half, toward the robot
        cross = np.array([float(frac * length + rng.uniform(-0.3, 0.3)), 0.0])
        leg = 3.0
        arrival = cross[0] / cruise + float(rng.uniform(-1.0, 1.0))
        delay = max(0.0, arrival - leg / speed)
        start, end = cross - leg * heading, cross + leg * heading
        walkers.append(WalkerSpec(f"h{j + 1}", start=tuple(map(float, start)), waypoints=(tuple(map(float, end)),),
                                  kind="reactive", speed=speed, route="once", start_delay_s=delay))
    return Scene(robot.name, n_humans, seed, length, cruise, tuple(walkers), duration=2.5 * length / cruise + 6.0)


def make_controller(robot, method: str, n_humans: int, backend: str, cv_guard: int | None, **changes) -> Controller:
    cfg = ControllerConfig(robot=robot.name, method=method, max_humans=n_humans, max_obstacles=0, backend=backend,
                           time_limit=30.0, safety=SafetyConfig(reaction_steps=cv_guard))
    safety = {k[len("safety_"):]: changes.pop(k) for k in list(changes) if k.startswith("safety_")}
    cfg = cfg.replace(safety=cfg.safety.__class__(**{**cfg.safety.__dict__, **safety}), **changes)
    return Controller(cfg, robot=robot)


def intended_velocity(spec, position: np.ndarray, t: float) -> np.ndarray:
    """What a walker of :func:`crossing_scene` means to do: its speed toward its waypoint (0 before it sets
    off and once there), whatever it does to avoid others."""
    (goal,) = spec.waypoints
    offset = np.asarray(goal, dtype=float) - position
    dist = float(np.linalg.norm(offset))
    if t < spec.start_delay_s or dist <= spec.arrive_tol:
        return np.zeros(2)
    return spec.speed * offset / dist


def run_scene(ctrl: Controller, scene: Scene, goal_tolerance: float = 0.15, desired: str = "measured",
              walker_horizon_s: float = WALKER_HORIZON_S) -> FidelityRun:
    """The closed loop of one scene: controller at its dt, people and contacts every 10 ms. ``desired``: the
    people's desired velocity in the ORCA model (eq. 4a), ``measured`` (the paper's example: the latest
    measured velocity) or ``intent`` (each walker's velocity toward its waypoint: an oracle of intent).
    ``walker_horizon_s``: how far ahead the people look for collisions (RVO2's time horizon)."""
    from services.world.crowd import Crowd, CrowdConfig
    from services.world.robot_base import BaseDisc, Footprint

    robot, cfg = ctrl.robot, ctrl.config
    ctrl.reset()
    disc = BaseDisc.of(robot)
    footprint = Footprint.of(robot, disc)
    crowd = Crowd(list(scene.walkers), robot_radius=disc.radius, footprint_radii=footprint.radii,
                  config=CrowdConfig(dt=CROWD_DT, seed=scene.seed, time_horizon=walker_horizon_s))
    q0 = np.asarray(robot.home_q, dtype=float).copy()
    q0[:3] = 0.0
    x = np.concatenate([q0, np.zeros(robot.nv)])
    ee_home = np.asarray(robot.ee_position_base(q0)).ravel()
    holonomic = robot.base_kind == "holonomic"
    tasks = [BasePathTask(start=(0.0, 0.0), goal=(scene.length, 0.0), cruise_speed=scene.cruise, weight=1.0,
                          heading_weight=0.0 if holonomic else 0.3),
             EEPositionTask(target=tuple(ee_home), frame="base", weight=1.0)]
    dt = cfg.dt
    sub = int(round(dt / CROWD_DT))
    sub_fns = [robot.dynamics(dt * (i + 1) / sub) for i in range(sub)]
    omega = robot.velocity_names.index("omega")
    radius = cfg.safety.human_radius
    steps: dict[str, int] = {}
    step_ms, base_xy, shifts = [], [x[:2].tolist()], []
    min_d, intimate, contacts, in_contact, deviation = np.inf, 0.0, 0, False, 0.0
    prev = crowd.positions()
    nav_time = None
    for k in range(int(round(scene.duration / dt))):
        now = crowd.positions()
        state = RobotStateInput(q=x[: robot.nq].copy(), nu=x[robot.nq:].copy())
        humans = [_human_state(now[j], prev[j], dt, None) for j in range(len(now))]
        if desired == "intent":
            humans = [replace(h, desired_velocity=intended_velocity(spec, now[j], k * dt))
                      for j, (h, spec) in enumerate(zip(humans, scene.walkers))]
        out = ctrl.step(state, humans, [], tasks)
        steps[out.stats.fallback] = steps.get(out.stats.fallback, 0) + 1
        step_ms.append(out.stats.total_ms)
        shifts.append(prediction_shift(out.plan, humans, cfg.dt))
        prev = now
        u0 = out.command.u[0]
        x_start = x
        for i, fn in enumerate(sub_fns):
            xi = np.asarray(fn(x_start, u0)).ravel()
            q, nu = xi[: robot.nq], xi[robot.nq:]
            pose = q[:3]
            v_base = np.asarray(robot.base_velocity_world(q, nu), dtype=float).reshape(-1)[:2]
            centres = footprint.centres(robot, q)
            r = centres - pose[:2]
            fp_vel = v_base + float(nu[omega]) * np.stack([-r[:, 1], r[:, 0]], axis=1) if len(r) else r
            crowd.step(disc.center(pose), disc.velocity(pose, v_base, float(nu[omega])), (centres, fp_vel))
            people = crowd.positions()
            if len(people):
                clear = exact_clearance(robot, q, people, np.zeros((0, 3)), radius)
                d = float(clear.min())
                min_d = min(min_d, d)
                touching = d < 0.0
                contacts += int(touching and not in_contact)
                in_contact = touching
                centre_gap = float(exact_clearance(robot, q, people, np.zeros((0, 3)), 1e-9).min())
                if centre_gap < INTIMATE_SPACE:
                    intimate += CROWD_DT
        x = np.asarray(sub_fns[-1](x_start, u0)).ravel()
        base_xy.append(x[:2].tolist())
        deviation = max(deviation, abs(float(x[1])))
        if tasks[0].is_satisfied(robot, RobotStateInput(x[: robot.nq], x[robot.nq:]), goal_tolerance):
            nav_time = (k + 1) * dt
            break
    ms = np.asarray(step_ms[1:] or step_ms, dtype=float)
    return FidelityRun(robot=robot.name, method=cfg.method, seed=scene.seed, humans=scene.n_humans,
                       nav_time_s=nav_time, path_deviation_m=deviation,
                       min_human_distance_m=float(min_d) if np.isfinite(min_d) else None,
                       time_in_intimate_space_s=round(intimate, 3), collisions=contacts, steps=steps,
                       prediction_shift_m=float(np.median(shifts)) if shifts else 0.0,
                       steps_predictions_moved=int(np.sum(np.asarray(shifts) > 0.05)),
                       step_ms_median=float(np.median(ms)), step_ms_p95=float(np.percentile(ms, 95)),
                       base_xy=base_xy)


def prediction_shift(plan, humans, dt: float) -> float:
    """Largest distance, over the planned people, between the plan's position of a person at the horizon's end
    and where constant velocity from the same measurement puts them (the plan lists the nearest first)."""
    n = min(len(humans), plan.humans.shape[0])
    if n == 0:
        return 0.0
    horizon = plan.humans.shape[1] - 1
    measured = {tuple(np.round(h.position, 9)): h for h in humans}
    out = 0.0
    for j in range(n):
        h = measured.get(tuple(np.round(plan.humans[j, 0], 9)))
        if h is None:
            continue
        cv = np.asarray(h.position) + horizon * dt * np.asarray(h.velocity)
        out = max(out, float(np.linalg.norm(plan.humans[j, -1] - cv)))
    return out


def same_trajectory(a: FidelityRun, b: FidelityRun, tol: float = IDENTICAL_M) -> bool:
    """The two executed base trajectories stay within ``tol`` of each other throughout and end together."""
    pa, pb = np.asarray(a.base_xy), np.asarray(b.base_xy)
    if abs(len(pa) - len(pb)) > 1:
        return False
    n = min(len(pa), len(pb))
    return bool(np.max(np.linalg.norm(pa[:n] - pb[:n], axis=1)) <= tol)


def summarize(runs: list[FidelityRun]) -> dict:
    """Per robot and method: median nav time, worst clearance, contacts, identical-to-CVMM share."""
    out = {}
    for robot in sorted({r.robot for r in runs}):
        for method in sorted({r.method for r in runs}):
            rows = [r for r in runs if r.robot == robot and r.method == method]
            if not rows:
                continue
            times = [r.nav_time_s if r.nav_time_s is not None else np.inf for r in rows]
            ident = [r.identical_to_cvmm for r in rows if r.identical_to_cvmm is not None]
            steps: dict[str, int] = {}
            for r in rows:
                for kind, n in r.steps.items():
                    steps[kind] = steps.get(kind, 0) + n
            out[f"{robot}/{method}"] = {
                "runs": len(rows), "finished": sum(r.nav_time_s is not None for r in rows),
                "nav_time_median_s": float(np.median(times)),
                "min_human_distance_m": float(min(r.min_human_distance_m for r in rows)),
                "intimate_s_total": float(sum(r.time_in_intimate_space_s for r in rows)),
                "collisions": int(sum(r.collisions for r in rows)),
                "identical_to_cvmm": f"{sum(ident)}/{len(ident)}" if ident else None,
                "prediction_shift_median_m": float(np.median([r.prediction_shift_m for r in rows])),
                "steps_predictions_moved": int(sum(r.steps_predictions_moved for r in rows)),
                "control_steps": int(sum(sum(r.steps.values()) for r in rows)),
                "steps": steps,
            }
    return out


def format_summary(summary: dict) -> str:
    lines = [f"{'robot/method':28s} {'runs':>4s} {'done':>4s} {'nav p50 s':>9s} {'min d m':>8s} "
             f"{'intim s':>7s} {'coll':>4s} {'=cvmm':>6s} {'moved':>11s}  steps"]
    for key, s in summary.items():
        lines.append(f"{key:28s} {s['runs']:4d} {s['finished']:4d} {s['nav_time_median_s']:9.2f} "
                     f"{s['min_human_distance_m']:8.3f} {s['intimate_s_total']:7.2f} {s['collisions']:4d} "
                     f"{s['identical_to_cvmm'] or '-':>6s} {s['steps_predictions_moved']:>5d}/{s['control_steps']:<5d}"
                     f"  {s['steps']}")
    return "\n".join(lines)


def run_all(robot_names, humans, seeds, methods, backend: str, cv_guard: int | None, progress=None,
            desired: str = "measured", walker_horizon_s: float = WALKER_HORIZON_S) -> list[FidelityRun]:
    import robots

    runs: list[FidelityRun] = []
    for name in robot_names:
        robot = robots.get_robot(name)
        for n in humans:
            controllers = {m: make_controller(robot, m, n, backend, cv_guard) for m in methods}
            for seed in seeds:
                scene = crossing_scene(robot, n, seed)
                by_method = {}
                for m in methods:
                    by_method[m] = run_scene(controllers[m], scene, desired=desired, walker_horizon_s=walker_horizon_s)
                    if progress is not None:
                        progress(by_method[m])
                ref = by_method.get("cvmm")
                for m, r in by_method.items():
                    r.identical_to_cvmm = None if ref is None or m == "cvmm" else same_trajectory(r, ref)
                runs += by_method.values()
    return runs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.fidelity", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="+", choices=ROBOTS, default=list(ROBOTS))
    ap.add_argument("--humans", nargs="+", type=int, default=[2, 4], help="people per scene (default 2 4)")
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    ap.add_argument("--backend", default="sqp", help="solver backend (default sqp)")
    ap.add_argument("--cv-guard", type=int, default=0, metavar="STAGES",
                    help="the constant-velocity guard's stages (default 0: off, the paper's method; -1: auto)")
    ap.add_argument("--desired", choices=("measured", "intent"), default="measured",
                    help="the people's desired velocity in the ORCA model: measured (default, the paper's example) "
                         "or intent (each walker's velocity toward its waypoint, an oracle)")
    ap.add_argument("--walker-horizon", type=float, default=WALKER_HORIZON_S, metavar="S",
                    help=f"how far ahead the people start to yield, s (RVO2's time horizon; default "
                         f"{WALKER_HORIZON_S:g}, the world's; Study B's people: experiments.scenes.B_YIELD_HORIZON_S)")
    ap.add_argument("--quick", action="store_true", help="one seed, 2 people (a smoke run)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench"))
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.humans = args.seeds[:1], [2]
    guard = None if args.cv_guard < 0 else args.cv_guard
    if not args.walker_horizon > 0:
        ap.error(f"--walker-horizon must be > 0 s, got {args.walker_horizon}")
    from tqdm import tqdm

    total = len(args.robots) * len(args.humans) * len(args.seeds) * len(args.methods)
    bar = tqdm(total=total, desc="fidelity runs", unit="run", file=sys.stderr)

    def progress(run: FidelityRun) -> None:
        bar.set_postfix_str(f"{run.robot} {run.method} {run.humans}h s{run.seed}: "
                            f"{run.nav_time_s if run.nav_time_s is not None else 'timeout'} s")
        bar.update(1)

    t0 = time.time()
    runs = run_all(args.robots, args.humans, args.seeds, args.methods, args.backend, guard, progress, args.desired,
                   args.walker_horizon)
    bar.close()
    summary = summarize(runs)
    print(format_summary(summary))
    args.out.mkdir(parents=True, exist_ok=True)
    stem = ("fidelity" if args.desired == "measured" and guard == 0 else
            f"fidelity-{args.desired}-guard{'auto' if guard is None else guard}")
    horizon = "" if args.walker_horizon == WALKER_HORIZON_S else f"-horizon{args.walker_horizon:g}"
    path = args.out / f"{stem}{horizon}.json"
    payload = {"backend": args.backend, "cv_guard": guard, "desired": args.desired,
               "walker_horizon_s": args.walker_horizon, "wall_s": round(time.time() - t0, 1),
               "summary": summary,
               "runs": [{k: v for k, v in asdict(r).items() if k != "base_xy"} for r in runs]}
    path.write_text(json.dumps(payload, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
