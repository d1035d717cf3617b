"""``python -m experiments``: the paper's studies in simulation, by one command.

    python -m experiments [--quick | --preset full|quick|smoke] [--study A|B|C|sweep ...] [--jobs 2]
                          [--backend sqp|ipopt] [--out runs/experiments] [--resume] [--list] [--report-only]
                          [--synthetic]

Runs every run of the chosen studies (default: all) through the full simulated stack, ``--jobs`` at a
time (each its own process set on its own router port), with a progress bar per study; then writes
``<out>/<study>/metrics.csv``, box-and-whisker PNGs and ``report.md``, and ``<out>/README.md``;
prints the suite's wall time and a headline per study. Exit code 0 when every run ended (its mission
done or failed with a stated reason) with zero collisions, 1 otherwise, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from experiments.runner import remeasure, run_all
from experiments.scenario import DEFAULT_BACKEND
from experiments.studies import PRESETS, RUN_TIMEOUT_S, STUDIES, plan_runs
from experiments.suite import finish_study, headline, load_suite, save_suite, split_by_study, write_index
from experiments.table import read_csv
from services.runtime.cli import positive_float, positive_int
from sm2ith.backends import available_backends


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m experiments", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("--study", nargs="+", choices=STUDIES, default=list(STUDIES), metavar="STUDY",
                        help=f"studies to run: {' '.join(STUDIES)} (default: all)")  # fmt: skip
    size = parser.add_mutually_exclusive_group()
    size.add_argument("--quick", dest="preset", action="store_const", const="quick",
                      help="a few short runs per study (CI; minutes)")  # fmt: skip
    size.add_argument("--preset", choices=PRESETS, default="full",
                      help="full (the paper's run counts, default), quick, or smoke (one short run per group)")
    parser.set_defaults(preset="full")
    parser.add_argument("--jobs", type=positive_int, default=2, help="runs in parallel (default 2: the 2 cores)")
    parser.add_argument("--backend", choices=available_backends(), default=DEFAULT_BACKEND,
                        help=f"the controller's solver backend (default {DEFAULT_BACKEND})")
    parser.add_argument("--out", type=Path, default=Path("runs/experiments"), help="output folder")
    parser.add_argument("--timeout", type=positive_float, default=None,
                        help="wall-clock cap of one run, s (default: 900 full, 420 quick, 300 smoke)")  # fmt: skip
    parser.add_argument("--monitor", choices=("on", "off"), default=None,
                        help="only the runs with the driver's separation monitor on (as deployed) or off (the "
                             "paper's setting); default: what the preset runs (full: both, side by side)")
    parser.add_argument("--only", action="append", default=[], metavar="TEXT",
                        help="only the runs whose id contains TEXT (repeatable; see --list)")  # fmt: skip
    parser.add_argument("--resume", action="store_true", help="keep the runs of an earlier call that ended")
    parser.add_argument("--list", action="store_true", help="print the planned runs and exit")
    parser.add_argument("--report-only", action="store_true",
                        help="rebuild figures and reports from the existing metrics.csv files (the metrics "
                             "computed from recordings are computed again where the run folders remain)")  # fmt: skip
    parser.add_argument("--synthetic", action="store_true",
                        help="figures and reports from made-up records (no runs; for checking the output)")
    return parser


def _bars(specs: Sequence, studies: Sequence[str]) -> dict[str, tqdm]:
    counts = {s: sum(1 for spec in specs if spec.study == s) for s in studies}
    return {s: tqdm(total=n, desc=f"study {s:<5}", position=i, unit="run", dynamic_ncols=True, leave=True)
            for i, (s, n) in enumerate((s, n) for s, n in counts.items() if n)}  # fmt: skip


def _finish(by_study: dict, args: argparse.Namespace, wall_s: float | None,
            notes: dict[str, list[str]] | None = None) -> int:  # fmt: skip
    """Per study: metrics.csv, figures, report; the index. 0 if every run ended without a collision."""
    ok = True
    for study, records in by_study.items():
        paths = finish_study(study, records, args.out / study, preset=args.preset, notes=(notes or {}).get(study, ()))
        print(headline(study, records) + f"  -> {paths['report']}")
        ok &= all(r.get("ended") and r.get("collisions") == 0 for r in records)
    index = write_index(args.out, by_study, preset=args.preset, wall_s=wall_s)
    shown = "unknown" if wall_s is None else f"{wall_s:.0f} s ({wall_s / 60:.1f} min)"
    print(f"suite wall time {shown}; index {index}")
    return 0 if ok else 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    studies = list(dict.fromkeys(args.study))
    specs = plan_runs(studies, args.preset)
    if args.monitor:
        specs = [s for s in specs if s.monitor == args.monitor]
    if args.only:
        specs = [s for s in specs if any(text in s.run_id for text in args.only)]
        if not specs:
            parser.exit(2, f"{parser.prog}: error: --only {args.only}: no planned run matches (see --list)\n")
        studies = [s for s in studies if any(spec.study == s for spec in specs)]
    if args.list:
        for spec in specs:
            print(spec.run_id)
        print(f"{len(specs)} runs")
        return 0
    started = time.monotonic()
    if args.report_only:
        by_study = {}
        for study in studies:
            path = args.out / study / "metrics.csv"
            if not path.is_file():
                parser.exit(2, f"{parser.prog}: error: --report-only: {path} does not exist (run the study first)\n")
            by_study[study] = [remeasure(r) for r in read_csv(path)]
        return _finish(by_study, args, load_suite(args.out).get("wall_s"))
    if args.synthetic:
        from experiments.synthetic import synthetic_records

        by_study = split_by_study(synthetic_records(studies, args.preset), studies)
        note = ["**Synthetic records (`--synthetic`): made-up numbers for checking the output format.**"]
        return _finish(by_study, args, None, {s: note for s in by_study})
    timeout_s = args.timeout or RUN_TIMEOUT_S[args.preset]
    print(f"{len(specs)} runs ({args.preset} preset), {args.jobs} at a time, controller backend {args.backend}, "
          f"into {args.out}", flush=True)
    bars = _bars(specs, studies)

    def on_done(spec, record) -> None:
        bar = bars[spec.study]
        bar.set_postfix_str(f"{spec.run_id}: {str(record.get('status'))[:40]}", refresh=False)
        bar.update(1)

    def on_signal(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        records = run_all(specs, args.out, jobs=args.jobs, timeout_s=timeout_s, resume=args.resume, on_done=on_done,
                          backend=args.backend)
    except KeyboardInterrupt:
        print("\ninterrupted: the running runs were stopped; `--resume` keeps the finished ones", file=sys.stderr)
        return 130
    finally:
        for bar in bars.values():
            bar.close()
    wall = time.monotonic() - started
    save_suite(args.out, preset=args.preset, wall_s=wall, studies=studies, runs=len(records))
    return _finish(split_by_study(records, studies), args, wall)


if __name__ == "__main__":
    sys.exit(main())
