"""Why Study A's cup (B ≥ E) does not keep its base on the line better than a weighted sum: the scene's
conflict in process (``sm2ith.sim``, no Zenoh), one controller at a time.

The Stretch 3 drives the line y = 0 at 0.2 m/s with its arm held out to -y (the cup's EE task, base frame); a
person walks head-on along y = -0.8 at 0.3 m/s and does not react (the Fig. 3 scene's h1). Printed per
controller: the base's mean and peak distance from the line, its peak yaw, the mean EE error, the minimum
clearance. ``base only`` is the cup's first level alone: the deviation a strict hierarchy promises not to
exceed within each plan.

    python -m experiments.hierarchy_probe [--duration 22] [CONTROLLER ...]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import numpy as np

import robots
from services.runtime.cli import positive_float
from sm2ith.config import ControllerConfig
from sm2ith.controller import Controller
from sm2ith.sim import Scenario, ScriptedWalker, run
from sm2ith.state import RobotStateInput
from sm2ith.tasks import BasePathTask, EEPositionTask

LINE = BasePathTask(start=(-3.0, 0.0), goal=(3.0, 0.0), cruise_speed=0.2, heading_weight=0.3)
CUP = EEPositionTask(target=(-0.02, -0.81, 0.91), frame="base")  # deploy/missions/cup_stretch3.yaml
H1 = ScriptedWalker([(3.0, -0.8), (-3.6, -0.8)], speed=0.3)  # deploy/scenes/fig3_base.yaml


def controllers() -> dict[str, tuple[ControllerConfig, list]]:
    base = ControllerConfig(robot="stretch3", backend="sqp", max_humans=1)
    return {
        "sm2ith": (base.replace(method="sm2ith"), [LINE, CUP]),
        "base only": (base.replace(method="sm2ith"), [LINE]),
        "weighted 100:1": (base.replace(method="weighted", weighted_weights=(1.0, 0.01)), [LINE, CUP]),
        "weighted 10:1": (base.replace(method="weighted", weighted_weights=(1.0, 0.1)), [LINE, CUP]),
    }


def probe(name: str, duration: float) -> str:
    config, tasks = controllers()[name]
    robot = robots.get_robot("stretch3")
    q0 = np.asarray(robot.home_q, dtype=float).copy()
    q0[:3] = (-3.0, 0.0, 0.0)
    scenario = Scenario("cup-h1", "stretch3", RobotStateInput(q=q0, nu=np.zeros(robot.nv)), [H1], [], tasks,
                        duration=duration)  # fmt: skip
    started = time.monotonic()
    res = run(Controller(config, robot=robot), scenario, stop_at_goal=False)
    y, yaw = np.abs(res.q[:, 1]), np.abs(res.q[:, 2])
    ee = f"{1e3 * res.ee_error_mean:6.1f} mm" if np.isfinite(res.ee_error_mean) else "   (none)"
    return (f"{name:15s} line distance mean {1e3 * y.mean():5.1f} mm, peak {1e3 * y.max():5.1f} mm; peak yaw "
            f"{yaw.max():.3f} rad; EE error mean {ee}; min clearance {res.min_clearance_humans:.3f} m "
            f"({time.monotonic() - started:.0f} s wall)")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    names = list(controllers())
    parser = argparse.ArgumentParser(prog="python -m experiments.hierarchy_probe", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("controllers", nargs="*", metavar="CONTROLLER",
                        help=f"some of {', '.join(repr(n) for n in names)} (default: all)")
    parser.add_argument("--duration", type=positive_float, default=22.0,
                        help="simulated s (default 22: past the meeting)")
    args = parser.parse_args(argv)
    unknown = [n for n in args.controllers if n not in names]
    if unknown:
        parser.error(f"unknown controller(s) {unknown}: choose from {names}")
    for name in args.controllers or names:
        print(probe(name, args.duration), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
