"""Step-by-step trace of one in-process closed-loop bench run: what each control step executed and why.

``python -m bench.step_trace --humans 8 --seed 0 --from 38 --to 52`` prints, per step, the executed plan's
source (``none`` = every level solved; ``partial``, ``shifted``, ``rescue``, ``braking``), its wall time, each
level's status, solve time and constraint violation, the plan's largest CBF slack and smallest barrier value,
and the controller's message. It answers "why did this run brake here" (e.g. the SQP's unconverged iterates
refused by the slack rule in a crowd) without a debugger. Same scenarios and controller settings as
``python -m bench.solver`` (real-time step budget).
"""

from __future__ import annotations

import argparse
from typing import Sequence

import robots
from bench.solver import make_controller, scenario
from sm2ith import sim
from sm2ith.backends import available_backends
from sm2ith.state import ControllerOutput


def format_step(index: int, out: ControllerOutput) -> str:
    st = out.stats
    levels = "; ".join(f"{lv.task}: {lv.status} {lv.solve_ms:.0f} ms viol {lv.violation:.1e}" for lv in st.levels)
    return (f"{index:4d} {st.fallback:8s} {st.total_ms:6.0f} ms  slack {st.slack_max:.3f}  min h {st.min_cbf:+.3f}  "
            f"[{levels}]" + (f"  {st.message}" if st.message else ""))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.step_trace", description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", choices=robots.ROBOT_NAMES, default="ridgeback_ur10")
    parser.add_argument("--humans", type=int, default=3, help="people in the bench scenario (default 3)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--N", type=int, default=10, help="horizon (default 10)")
    parser.add_argument("--backend", choices=available_backends(), default="sqp")
    parser.add_argument("--from", dest="first", type=int, default=0, help="first step printed (default 0)")
    parser.add_argument("--to", dest="last", type=int, default=None, help="last step printed (default: the end)")
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    args = parser.parse_args(argv)
    if args.humans < 0 or args.N < 1:
        parser.error("--humans must be >= 0 and --N >= 1")
    robot = robots.get_robot(args.robot)
    ctrl = make_controller(args.backend, robot, args.humans, args.N)
    res = sim.run(ctrl, scenario(robot, args.humans, args.seed), duration=args.duration)
    last = len(res.outputs) - 1 if args.last is None else min(args.last, len(res.outputs) - 1)
    for i in range(max(args.first, 0), last + 1):
        print(format_step(i, res.outputs[i]))
    print(res.summary())
    print(f"executed plans by source: {res.fallbacks}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
