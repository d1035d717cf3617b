"""Soak: the full stack of ``make run`` in lockstep for many simulated minutes, each service's memory sampled.

    python -m bench.soak [--sim-minutes 10] [--quick] [--out runs/soak] [--method react] [--sample-s S]
                         [--without viz,...]

Every service of deploy/scenarios/default.yaml (router, evaluator, recorder, viz, driver, tracker,
predictor, controller, sequencer, world) runs in lockstep while the Ridgeback-UR10 patrols the room
back and forth (a mission of as many base legs as the run needs) and two people walk to and fro
(``pingpong`` routes). Every ``--sample-s`` wall seconds the resident set size of each service's
process is read from ``/proc/<pid>/status`` (``VmRSS``), with the simulated time. The run stops once
the simulated time reaches ``--sim-minutes`` (``--quick``: 1 minute).

Reported per service (printed, ``<out>/soak.json``, plotted to ``<out>/soak.png``): the RSS after the
warm-up (the first sample at ``--warmup`` = 20 % of the simulated time), at the end, the peak, and the
growth from warm-up to end. Exit code 0 when every service grew less than ``--limit-pct`` (10 %) after
the warm-up, none crashed or was restarted, and the run reached its simulated time; 1 otherwise
(the reasons are printed and listed under ``problems``); 2 for bad options.
The session (the evaluator's summary.json, recording/, viz.rrd, logs/) is left in ``<out>/run``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from schemas import WorldClock
from services.evaluator.session import TeeSink
from services.launcher import Stack
from services.launcher.scenario import load_scenario, split_names
from services.launcher.stack import LAUNCHER, LaunchError
from services.runtime import Node, load_config

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "deploy" / "scenarios" / "default.yaml"
ROBOT_ID = "r1"
NS = 1e9
#: The robot patrols along y = 0.5 between these base goals; a leg takes well over 4 simulated seconds.
PATROL = ([-2.5, 0.5], [2.5, 0.5])
LEG_MIN_S = 4.0
#: Two people pacing along the room, one on each side of the patrol line.
WALKERS = {
    "h1": {"kind": "reactive", "start": [-2.5, -1.3], "waypoints": [[-2.5, -1.3], [2.5, -1.3]], "route": "pingpong",
           "speed": 0.6},
    "h2": {"kind": "reactive", "start": [2.5, 2.3], "waypoints": [[2.5, 2.3], [-2.5, 2.3]], "route": "pingpong",
           "speed": 0.5, "enabled": True},
}  # fmt: skip


# ---------------------------------------------------------------------------------------------- the scene
def write_patrol_scene(folder: Path, legs: int, walkers: dict[str, dict] | None = None,
                       base_scene: str = "fig6_ridgeback_2h.yaml", leg_timeout_s: float = 60.0) -> Path:  # fmt: skip
    """A scene file in ``folder``: ``base_scene`` with ``walkers`` and a mission of ``legs`` patrol legs
    (one ``base_line`` level each, between the :data:`PATROL` goals; the last leg's event is ``done``; a leg
    fails the mission after ``leg_timeout_s`` of simulated time)."""
    if legs < 1:
        raise ValueError(f"legs must be >= 1, got {legs}")
    phases = [{"name": f"leg_{i}", "event": "done" if i == legs else "task_switched", "timeout_s": leg_timeout_s,
               "hold_s": 0.3, "complete_when": {"patrol": 0.15},
               "levels": [{"kind": "base_line", "name": "patrol", "start": "here", "goal": PATROL[i % 2],
                           "cruise_speed": 0.8}]}
              for i in range(1, legs + 1)]  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    mission = folder / "patrol.yaml"
    mission.write_text(yaml.safe_dump({"robot": "ridgeback_ur10", "kind": "phases", "phases": phases}))
    scene = folder / "patrol_scene.yaml"
    scene.write_text(yaml.safe_dump({"extends": str(REPO / "deploy" / "scenes" / base_scene),
                                     "world": {"walkers": WALKERS if walkers is None else walkers},
                                     "mission": {"file": str(mission)}}))  # fmt: skip
    return scene


# ---------------------------------------------------------------------------------------------- sampling
def read_rss_kb(pid: int) -> int | None:
    """``VmRSS`` of ``pid`` in kB, from ``/proc/<pid>/status`` (None if the process is gone)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return None


@dataclass
class Sample:
    """The RSS (kB) of every running service at one moment, with the wall and simulated time."""

    wall_s: float
    sim_s: float
    rss_kb: dict[str, int]


class SimClock:
    """The newest simulated time, from the world's ``WorldClock`` on the stack's router."""

    def __init__(self, port: int) -> None:
        config = load_config("soak", {"connect": (f"tcp/127.0.0.1:{port}",)}, env={}, robot_id=ROBOT_ID, clock="real")
        self.node = Node(config, handle_signals=False)
        self._lock = threading.Lock()
        self._sim_ns = 0
        self.node.subscribe(WorldClock, self._on_clock, max_age_s=None, max_future_s=None)

    def _on_clock(self, msg: WorldClock) -> None:
        with self._lock:
            self._sim_ns = max(self._sim_ns, msg.sim_time_ns)

    @property
    def sim_s(self) -> float:
        with self._lock:
            return self._sim_ns / NS

    def close(self) -> None:
        self.node.close()


# ---------------------------------------------------------------------------------------------- the report
@dataclass
class ServiceMemory:
    """One service's RSS over the run (MB) and its process record."""

    warm_mb: float | None
    end_mb: float | None
    peak_mb: float | None
    growth_pct: float | None
    samples: int
    restarts: int = 0
    exit_codes: list[int] = field(default_factory=list)


def memory_report(samples: Sequence[Sample], warm_sim_s: float) -> dict[str, ServiceMemory]:
    """Per service: RSS at the first sample at or after ``warm_sim_s``, at its last sample, peak, growth."""
    names = sorted({name for s in samples for name in s.rss_kb})
    report = {}
    for name in names:
        series = [(s.sim_s, s.rss_kb[name] / 1024.0) for s in samples if name in s.rss_kb]
        warm = next((mb for sim_s, mb in series if sim_s >= warm_sim_s), None)
        end = series[-1][1] if series else None
        growth = None if warm is None or end is None or warm <= 0 else (end - warm) / warm * 100.0
        peak = max(mb for _, mb in series) if series else None
        report[name] = ServiceMemory(warm, end, peak, None if growth is None else round(growth, 2), len(series))
    return report


def problems_of(report: dict[str, ServiceMemory], services: Sequence[str], limit_pct: float) -> list[str]:
    """What makes the soak fail: growth at or above ``limit_pct``, a missing sample, a restart or an exit."""
    problems = []
    for name in services:
        mem = report.get(name)
        if mem is None or mem.growth_pct is None:
            problems.append(f"{name}: no RSS after the warm-up (not running?)")
            continue
        if mem.growth_pct >= limit_pct:
            problems.append(f"{name}: RSS grew {mem.growth_pct:.1f} % after the warm-up (limit {limit_pct:g} %)")
        if mem.restarts:
            problems.append(f"{name}: restarted {mem.restarts} time(s) (exit codes {mem.exit_codes})")
        elif mem.exit_codes:
            problems.append(f"{name}: exited during the run (exit codes {mem.exit_codes})")
    return problems


def format_table(report: dict[str, ServiceMemory]) -> str:
    rows = [f"{'service':<11} {'warm-up MB':>10} {'end MB':>8} {'peak MB':>8} {'growth':>8}  samples"]
    for name, m in report.items():
        def mb(x: float | None) -> str:
            return "n/a" if x is None else f"{x:.1f}"

        growth = "n/a" if m.growth_pct is None else f"{m.growth_pct:+.1f} %"
        rows.append(f"{name:<11} {mb(m.warm_mb):>10} {mb(m.end_mb):>8} {mb(m.peak_mb):>8} {growth:>8}  {m.samples}")
    return "\n".join(rows)


def plot(samples: Sequence[Sample], warm_sim_s: float, path: Path, title: str) -> None:
    """RSS (MB) of each service over simulated time, the warm-up marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 5))
    for name in sorted({n for s in samples for n in s.rss_kb}):
        pts = [(s.sim_s / 60.0, s.rss_kb[name] / 1024.0) for s in samples if name in s.rss_kb]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], label=name)
    ax.axvline(warm_sim_s / 60.0, color="grey", linestyle="--", label="end of warm-up")
    ax.set_xlabel("simulated time [min]")
    ax.set_ylabel("RSS [MB]")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8, ncol=2)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------- the run
#: Per service: its restarts and exit codes.
Processes = tuple[int, list[int]]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def soak(args: argparse.Namespace) -> dict[str, Any]:
    """Run the stack, sample, stop at the simulated time asked for; the JSON-ready result."""
    out = Path(args.out)
    run_dir = out / "run"
    (run_dir / "logs").mkdir(parents=True, exist_ok=True)
    sim_target_s = args.sim_minutes * 60.0
    legs = math.ceil(sim_target_s / LEG_MIN_S) + 10
    scene = write_patrol_scene(out, legs)
    port = args.port or free_port()
    overrides = {"ROUTER_PORT": str(port), "RUN_DIR": str(run_dir), "SCENE": str(scene), "MODE": "lockstep",
                 "METHOD": args.method, "SEED": str(args.seed), "MAX_HUMANS": "2"}  # fmt: skip
    scenario = load_scenario(SCENARIO, overrides)
    with open(os.devnull, "w") as quiet:  # each service's output goes to <run>/logs/<service>.log only
        sink = TeeSink(scenario.names() + [LAUNCHER], run_dir / "logs", color=False, stream=quiet)
        try:
            only = [name for name in scenario.names() if name not in args.without]
            stack = Stack(scenario, only=only, sink=sink, grace_s=5.0, cwd=REPO)
            samples, ended, wall_s, processes = _sample_run(stack, port, sim_target_s, args)
        finally:
            sink.close()
    warm_sim_s = args.warmup * sim_target_s
    report = memory_report(samples, warm_sim_s)
    for name, (restarts, exit_codes) in processes.items():
        if name in report:
            report[name].restarts, report[name].exit_codes = restarts, exit_codes
    problems = problems_of(report, list(processes), args.limit_pct)
    sim_s = samples[-1].sim_s if samples else 0.0
    if ended != "reached":
        problems.insert(0, f"the run ended at {sim_s:.0f} s simulated, before {sim_target_s:.0f} s: {ended}")
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        summary = {}
    return {
        "settings": {"sim_minutes": args.sim_minutes, "method": args.method, "seed": args.seed, "mode": "lockstep",
                     "sample_s": args.sample_s, "warmup_fraction": args.warmup, "limit_pct": args.limit_pct,
                     "mission_legs": legs, "scene": str(scene), "without": list(args.without)},
        "sim_s": round(sim_s, 1),
        "wall_s": round(wall_s, 1),
        "passed": not problems,
        "problems": problems,
        "warmup_sim_s": warm_sim_s,
        "services": {name: asdict(mem) for name, mem in report.items()},
        "run_summary": {k: summary.get(k) for k in ("mission_status", "collisions", "min_human_distance_m",
                                                    "solver_p50_ms", "solver_p95_ms", "solver_steps")},
        "samples": [asdict(s) for s in samples],
    }  # fmt: skip


def _sample_run(stack: Stack, port: int, sim_target_s: float,
                args: argparse.Namespace) -> tuple[list[Sample], str, float, dict[str, Processes]]:  # fmt: skip
    """Start the stack, sample until the simulated target (or the run ends): the samples, how the run
    ended, its wall time, and per service its restarts and exit codes before the teardown."""
    samples: list[Sample] = []
    started = time.monotonic()
    wall_limit = args.wall_limit_s or 15.0 * sim_target_s + 300.0
    ended = "reached"
    with stack:
        clock = SimClock(port)
        try:
            while True:
                sim_s = clock.sim_s
                rss = {name: kb for name, pid in stack.pids.items() if (kb := read_rss_kb(pid)) is not None}
                samples.append(Sample(round(time.monotonic() - started, 2), round(sim_s, 2), rss))
                if sim_s >= sim_target_s:
                    break
                if stack.stop_event.is_set():
                    ended = stack.exit_reason or "the run ended"
                    break
                if time.monotonic() - started > wall_limit:
                    ended = f"wall-time limit of {wall_limit:.0f} s reached"
                    break
                if args.progress and len(samples) % max(1, int(30 / args.sample_s)) == 0:
                    print(f"  {time.monotonic() - started:6.0f} s wall, {sim_s:6.0f} s simulated", flush=True)
                stack.stop_event.wait(args.sample_s)
        finally:
            clock.close()
        processes = {name: (stack.restarts(name), stack.returncodes(name)) for name in stack.selected}
    return samples, ended, time.monotonic() - started, processes


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m bench.soak", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("--sim-minutes", type=float, default=10.0, help="simulated minutes to run (default 10)")
    parser.add_argument("--quick", action="store_true", help="1 simulated minute (overrides --sim-minutes)")
    parser.add_argument("--out", default="runs/soak", help="output folder (default runs/soak)")
    parser.add_argument("--method", default="react", choices=["sm2ith", "cvmm", "react", "weighted"],
                        help="controller method (default react: the cheapest real solve per step)")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    parser.add_argument("--sample-s", type=float, default=None,
                        help="wall seconds between RSS samples (default 2; --quick: 0.5)")  # fmt: skip
    parser.add_argument("--warmup", type=float, default=0.2, help="warm-up, fraction of the run (default 0.2)")
    parser.add_argument("--limit-pct", type=float, default=10.0, help="allowed RSS growth after warm-up (10)")
    parser.add_argument("--wall-limit-s", type=float, default=None, help="give up after this many wall seconds")
    parser.add_argument("--port", type=int, default=None, help="router port (default: a free one)")
    parser.add_argument("--without", type=split_names, default=[], metavar="NAMES",
                        help="services not to start, e.g. --without viz (default: every service)")  # fmt: skip
    parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress lines")
    return parser


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.quick:
        args.sim_minutes = 1.0
    if args.sample_s is None:
        args.sample_s = 0.5 if args.quick else 2.0
    for name in ("sim_minutes", "sample_s"):
        if not getattr(args, name) > 0:
            parser.error(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    if not 0 <= args.warmup < 1:
        parser.error(f"--warmup must be in [0, 1), got {args.warmup}")
    if not args.limit_pct > 0:
        parser.error(f"--limit-pct must be > 0, got {args.limit_pct}")
    unknown = sorted(set(args.without) - set(load_scenario(SCENARIO, {"RUN_DIR": "unused"}).names()))
    if unknown or {"router", "world", "driver", "controller", "sequencer"} & set(args.without):
        parser.error(f"--without {','.join(args.without)}: only optional services can be left out "
                     "(evaluator, recorder, viz, tracker, predictor)")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    check_args(parser, args)
    out = Path(args.out)
    print(f"soak: full stack in lockstep for {args.sim_minutes:g} simulated minute(s), method {args.method}; "
          f"RSS every {args.sample_s:g} s wall; results in {out}", flush=True)  # fmt: skip
    try:
        result = soak(args)
    except LaunchError as exc:
        print(f"soak: the stack did not start: {exc}", file=sys.stderr)
        return 1
    (out / "soak.json").write_text(json.dumps(result, indent=1) + "\n")
    samples = [Sample(**s) for s in result["samples"]]
    title = (f"soak: {result['sim_s'] / 60:.1f} simulated min in {result['wall_s'] / 60:.1f} wall min "
             f"(lockstep, {args.method})")  # fmt: skip
    if samples:
        plot(samples, result["warmup_sim_s"], out / "soak.png", title)
    report = {name: ServiceMemory(**m) for name, m in result["services"].items()}
    print(title)
    print(format_table(report))
    print(f"run: {result['run_summary']}")
    for problem in result["problems"]:
        print(f"FAIL {problem}")
    print("soak passed" if result["passed"] else "soak FAILED", f"(soak.json, soak.png in {out})")
    return 0 if result["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
