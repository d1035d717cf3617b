"""When do SM²ITH and CVMM drive differently? Study B's crossing in process: the world's own people (RVO2,
:class:`services.world.sim.WorldSim`) and one controller at a time, no Zenoh, ground-truth tracks.

The robot drives a base leg along y = 0 from x = -3 to ``--goal-x``; one person crosses that leg along
x = ``--cross-x`` from the near wall, released so as to reach the leg when the robot does. The people are the
scene's reactive walkers; what is varied is how early they start to yield (RVO2's time horizon, ``--horizons``)
and the personal space they keep. Printed per (horizon, method): time to the goal, the base's largest distance
from the line, the smallest clearance, and whether the pair's runs were the same (time within 0.1 s and
clearance within 3 mm: Study B's "identical" test).

    python -m experiments.interaction_probe [--robot stretch3] [--horizons 2,1,0.5] [METHOD ...]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import robots
from schemas import MissionEvent, RobotState
from services.runtime.cli import positive_float
from services.world.config import CrowdSettings, RobotStart, RoomConfig, WalkerConfig, WorldSection
from services.world.sim import WorldSim
from sm2ith.config import ControllerConfig
from sm2ith.controller import Controller
from sm2ith.humans import HumanState
from sm2ith.safety import exact_clearance
from sm2ith.state import RobotStateInput
from sm2ith.tasks import BasePositionTask

#: The person's walking speed, m/s (the Fig. 6 scenes').
SPEED = 0.6
#: Same run: Study B's pairing test (experiments.report's identical pairs).
SAME_TIME_S, SAME_CLEARANCE_M = 0.1, 0.003


@dataclass(frozen=True)
class ProbeRun:
    method: str
    horizon_s: float
    goal_time_s: float
    max_line_distance_m: float
    min_clearance_m: float
    wall_s: float

    def line(self) -> str:
        return (f"τ_walker {self.horizon_s:4.2f} s  {self.method:7s} goal {self.goal_time_s:5.1f} s, off the line "
                f"{1e3 * self.max_line_distance_m:6.1f} mm, min clearance {self.min_clearance_m:.3f} m "
                f"({self.wall_s:.0f} s wall)")  # fmt: skip


def world(robot: str, horizon_s: float, personal_space: float, route: tuple, release_s: float) -> WorldSim:
    walker = WalkerConfig(kind="reactive", start=list(route[0]), waypoints=[list(route[1])], route="on_event",
                          release_on=["started"], speed=SPEED, release_delay_s=release_s)  # fmt: skip
    section = WorldSection(room=RoomConfig(center=[0.0, 0.0], size=[8.0, 6.0]), walkers={"h1": walker},
                           crowd=CrowdSettings(time_horizon=horizon_s, personal_space=personal_space))  # fmt: skip
    sim = WorldSim(section, RobotStart(name=robot, start=[-3.0, 0.0, 0.0]))
    sim.apply_event(MissionEvent(stamp_ns=0, mission_id="probe", event="started", active_level_names=["base"]))
    return sim


def probe(method: str, args: argparse.Namespace, horizon_s: float) -> ProbeRun:
    robot = robots.get_robot(args.robot)
    controller = Controller(ControllerConfig(robot=args.robot, method=method, backend="sqp", max_humans=1),
                            robot=robot)  # fmt: skip
    sim = world(args.robot, horizon_s, args.personal_space, args.route, args.release_s)
    tasks = [BasePositionTask(target=(args.goal_x, 0.0))]
    dt, period_steps = 0.1, round(0.1 / (sim.dt_ns * 1e-9))
    step = robot.dynamics(dt)
    x = np.concatenate([np.asarray(sim.robot_q, dtype=float), np.zeros(robot.nv)])
    goal_time, line, clearance = float("nan"), 0.0, np.inf
    started = time.monotonic()
    for k in range(int(round(args.duration / dt))):
        q, nu = x[: robot.nq], x[robot.nq:]
        sim.set_robot(RobotState(stamp_ns=sim.now_ns, robot_name=robot.name, q=q.tolist(), nu=nu.tolist(),
                                 joint_names=list(robot.joint_names), base_pose=q[:3].tolist(), mode="running",
                                 ee_position=np.asarray(robot.ee_position(q)).ravel().tolist()))  # fmt: skip
        truth = sim.ground_truth()
        humans = [HumanState(position=np.array(h.position), velocity=np.array(h.velocity)) for h in truth.humans]
        out = controller.step(RobotStateInput(q=q.copy(), nu=nu.copy()), humans, [], tasks)
        x = np.asarray(step(x, out.command.u[0])).ravel()
        sim.advance(period_steps)
        people = sim.crowd.positions()
        clearance = min(clearance, float(exact_clearance(robot, x[: robot.nq], people, np.zeros((0, 3)), 0.3).min()))
        line = max(line, abs(float(x[1])))
        if np.isnan(goal_time) and np.hypot(x[0] - args.goal_x, x[1]) < 0.15:
            goal_time = (k + 1) * dt
            break
    return ProbeRun(method, horizon_s, goal_time, line, clearance, time.monotonic() - started)


def same(a: ProbeRun, b: ProbeRun) -> bool:
    return abs(a.goal_time_s - b.goal_time_s) <= SAME_TIME_S and abs(a.min_clearance_m - b.min_clearance_m) <= (
        SAME_CLEARANCE_M)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments.interaction_probe", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("methods", nargs="*", default=["sm2ith", "cvmm"], metavar="METHOD",
                        help="controller methods to compare (default: sm2ith cvmm)")
    parser.add_argument("--robot", default="stretch3", choices=robots.ROBOT_NAMES)
    parser.add_argument("--horizons", default="2,1,0.5",
                        help="the walkers' RVO2 time horizons to try, s, comma-separated (default 2,1,0.5)")
    parser.add_argument("--personal-space", type=float, default=0.15, help="the walkers' personal space, m")
    parser.add_argument("--cross-x", type=float, default=0.0,
                        help="where the person crosses the leg, from y = -2.5 to 2.5, m (default 0)")
    parser.add_argument("--head-on", action="store_true",
                        help="the person walks the leg against the robot instead, from x = 3.5 (y = 0.05)")
    parser.add_argument("--goal-x", type=float, default=2.5, help="the leg's end, m")
    parser.add_argument("--release-s", type=float, default=None,
                        help="the person's release delay, s (default: meet the robot at the crossing)")
    parser.add_argument("--duration", type=positive_float, default=60.0, help="simulated s at most")
    args = parser.parse_args(argv)
    horizons = [positive_float(h) for h in args.horizons.split(",")]
    args.route = ((3.5, 0.05), (-3.5, 0.05)) if args.head_on else ((args.cross_x, -2.5), (args.cross_x, 2.5))
    if args.release_s is None:  # crossing: the robot's base reaches the crossing when the person reaches the leg
        v = float(robots.get_robot(args.robot).v_max[0])
        args.release_s = 0.0 if args.head_on else max(0.0, (args.cross_x + 3.0 - 0.5) / v - 2.5 / SPEED)
    for horizon in horizons:
        runs = [probe(m, args, horizon) for m in args.methods]
        for run in runs:
            print(run.line(), flush=True)
        if len(runs) == 2:
            print(f"  -> {'the same run' if same(*runs) else 'different runs'}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
