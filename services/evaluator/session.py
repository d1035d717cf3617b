"""A run of a whole scenario with its session folder and metrics summary: what ``make run`` does.

    python -m services.evaluator.session [SCENARIO] [--set NAME=VALUE ...] [--without recorder,viz]
                                         [--runs-dir runs] [--duration S] [--grace S] [--no-color]

Creates ``<runs-dir>/<YYYYmmdd-HHMMSS>/``, runs the scenario (default
``deploy/scenarios/default.yaml``) through the launcher with ``RUN_DIR`` set to that folder (the
evaluator writes ``summary.json`` there, the recorder and viz their files), tees every service's
output into ``logs/<service>.log``, and when the run ends (the scenario's ``exit_with`` service
exited, ``--duration`` passed, or Ctrl-C) adds the run's wall time and the services' exit codes
to ``summary.json`` and prints the summary. The exit code is the launcher's (the sequencer's:
0 when the mission is done).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from services.evaluator.service import SUMMARY_FILE, write_json
from services.launcher.cli import assignment, duration
from services.launcher.output import make_sink
from services.launcher.scenario import ScenarioError, load_scenario, split_names
from services.launcher.stack import LAUNCHER, LaunchError, Stack

DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "deploy" / "scenarios" / "default.yaml"


def session_dir(runs_dir: Path, now: float | None = None) -> Path:
    """A new, empty ``runs_dir/<YYYYmmdd-HHMMSS>[-n]`` folder."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    path, n = runs_dir / stamp, 1
    while path.exists():
        n += 1
        path = runs_dir / f"{stamp}-{n}"
    (path / "logs").mkdir(parents=True)
    return path


class TeeSink:
    """Prints ``[service] line`` and appends the line to ``logs/<service>.log``."""

    def __init__(self, names: Sequence[str], logs: Path, color: bool | None, stream: TextIO | None = None) -> None:
        self.console = make_sink(names, color=color, stream=stream)
        self.logs = logs
        self.files: dict[str, TextIO] = {}
        self.lock = threading.Lock()

    def __call__(self, name: str, line: str) -> None:
        self.console(name, line)
        with self.lock:
            handle = self.files.get(name)
            if handle is None:
                handle = self.files[name] = open(self.logs / f"{name}.log", "a", encoding="utf-8")  # noqa: SIM115
            handle.write(line + "\n")
            handle.flush()

    def close(self) -> None:
        with self.lock:
            for handle in self.files.values():
                handle.close()
            self.files.clear()


def _value(summary: dict[str, Any], key: str, unit: str = "", digits: int = 2) -> str:
    value = summary.get(key)
    if value is None:
        return "n/a"
    return f"{value:.{digits}f}{unit}" if isinstance(value, float) else f"{value}{unit}"


def _recordings(folder: Path) -> list[tuple[str, Path]]:
    """The MCAP recording(s) and the Rerun file the run left in its session folder."""
    found = [("recording", p) for p in sorted(folder.glob("recording/*.mcap"))]
    return found + [("rerun", p) for p in sorted(folder.glob("*.rrd"))]


def _steps(summary: dict[str, Any]) -> str:
    """The control steps by what they executed, the fallbacks among them and those the driver's separation
    monitor held back (a summary from before per-kind counts: its fallback statuses)."""
    steps = summary.get("steps")
    if not isinstance(steps, dict):
        statuses = {k: v for k, v in (summary.get("solver_statuses") or {}).items() if k != "ok"}
        return "fallbacks: " + (", ".join(f"{k} {v}" for k, v in statuses.items()) or "none")
    kinds = ", ".join(f"{kind} {n}" for kind, n in steps.items() if n or kind == "solved")
    text = f"steps {sum(steps.values())}: {kinds} ({summary.get('fallback_steps', 0)} fallbacks)"
    held = summary.get("steps_held_by_monitor")
    if held is not None:
        share = summary.get("monitor_time_share")
        text += f"; {held} held back by the separation monitor" + (f" ({share:.1%} of the time)"
                                                                   if isinstance(share, float) else "")
    return text


def format_summary(summary: dict[str, Any], folder: Path | str) -> str:
    """The summary as the lines ``make run`` prints."""
    s = summary
    mode = s.get("mode", "")
    method = s.get("method")
    if method and s.get("method_options"):
        method = f"{method} (+ {', '.join(s['method_options'])}: not in the paper)"
    what = ", ".join(str(x) for x in (s.get("scene"), s.get("robot"), method, mode) if x)
    status = s.get("mission_status", "n/a")
    mission = f"{status}" + (f" in {_value(s, 'mission_time_s', ' s')} of simulated time" if s.get("mission_time_s")
                             is not None else "") + (f" - {s['mission_reason']}" if s.get("mission_reason") else "")
    rows = [
        ("run", what or "n/a"),
        ("mission", mission),
        ("collisions", f"{s.get('collisions', 'n/a')} with people ({_value(s, 'collision_time_s', ' s')} in contact), "
                       f"{s.get('obstacle_collisions', 'n/a')} with obstacles - from the world's ground truth"),
        ("min distance", f"{_value(s, 'min_human_distance_m', ' m', 3)} robot body to a person "
                         f"(obstacles: {_value(s, 'min_obstacle_distance_m', ' m', 3)})"),
        ("intimate space", f"{_value(s, 'time_in_intimate_space_s', ' s')} with a person's centre within "
                           f"{s.get('intimate_space_m', 0.45)} m of the robot"),
        ("solver", f"p50 {_value(s, 'solver_p50_ms', ' ms', 0)}, p95 {_value(s, 'solver_p95_ms', ' ms', 0)} over "
                   f"{s.get('solver_steps', 0)} solves; {_steps(s)}"),
        ("commands", f"{s.get('commands', 0)} ({s.get('holds', 0)} holds), largest gap "
                     f"{_value(s, 'max_command_gap_s', ' s')} of simulated time"),
        ("wall time", f"{_value(s, 'wall_time_s', ' s', 1)} for the run ({_value(s, 'mission_wall_time_s', ' s', 1)} "
                      "from mission start to end)"),
        ("session", str(folder)),
        *[(label, str(path)) for label, path in _recordings(Path(folder))],
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(["SM2ITH run summary"] + [f"  {k:<{width}}  {v}" for k, v in rows])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m services.evaluator.session", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO),
                        help="scenario YAML (default deploy/scenarios/default.yaml)")  # fmt: skip
    parser.add_argument("--set", dest="overrides", type=assignment, action="append", default=[],
                        metavar="NAME=VALUE", help="a ${NAME} of the scenario, e.g. --set SCENE=fig3_cup_2h")
    parser.add_argument("--without", type=split_names, default=[], metavar="NAMES",
                        help="services not to start, e.g. --without viz,recorder")  # fmt: skip
    parser.add_argument("--runs-dir", default="runs", help="where session folders go (default runs/)")
    parser.add_argument("--duration", type=duration, help="stop after this many wall seconds")
    parser.add_argument("--grace", type=duration, default=5.0, help="seconds between SIGTERM and SIGKILL (default 5)")
    parser.add_argument("--no-color", dest="color", action="store_const", const=False, default=None)
    return parser


def finish_summary(folder: Path, stack: Stack, wall_s: float, code: int) -> dict[str, Any]:
    """``summary.json`` with the run's wall time, exit reason and the services' exit codes added."""
    path = folder / SUMMARY_FILE
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):
        summary = {"mission_status": "n/a (no summary.json: did the evaluator run?)"}
    summary["wall_time_s"] = round(wall_s, 1)
    summary["exit_code"] = code
    summary["exit_reason"] = stack.exit_reason
    summary["services"] = {name: {"starts": c.starts, "restarts": c.restarts, "exit_codes": c.returncodes}
                           for name, c in stack.children.items() if c.starts}  # fmt: skip
    write_json(path, summary)
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    overrides = dict(args.overrides)
    try:
        load_scenario(args.scenario, {"RUN_DIR": "runs/check", **overrides})  # fail early, before a folder exists
        folder = session_dir(Path(args.runs_dir))
        overrides.setdefault("RUN_DIR", str(folder))
        scenario = load_scenario(args.scenario, overrides)
        unknown = sorted(set(args.without) - set(scenario.names()))
        if unknown:
            raise ScenarioError(f"--without: no service(s) {unknown} in {args.scenario} (it has {scenario.names()})")
    except (ScenarioError, OSError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    sink = TeeSink(scenario.names() + [LAUNCHER], folder / "logs", args.color)
    only = [name for name in scenario.names() if name not in args.without]
    stack = Stack(scenario, only=only, sink=sink, grace_s=args.grace)

    def on_signal(signum: int, _frame: object) -> None:
        stack.request_stop(f"{signal.Signals(signum).name} received")

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    started = time.monotonic()
    stack.say(f"session folder {folder}")
    code = 1
    try:
        stack.start_all()
        code = stack.run(args.duration)
    except LaunchError as exc:
        stack.say(f"error: {exc}")
        stack.exit_reason = f"error: {exc}"
    finally:
        stack.teardown()
        stack.say(stack.summary())
        sink.close()
    code = code if code != 0 else stack.final_code()
    summary = finish_summary(folder, stack, time.monotonic() - started, code)
    print(format_summary(summary, folder), flush=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
