"""After the runs: per study ``metrics.csv``, figures and ``report.md``; and the suite's index.

Layout under the output folder (default ``runs/experiments``)::

    README.md                 the index: each study's verdicts and the suite's wall time
    <study>/metrics.csv       one row per run
    <study>/*.png             box-and-whisker figures (cf. the paper's Figs. 4, 7, 8)
    <study>/report.md         the paper's claims and what the simulation says
    <study>/runs/<run_id>/    each run's summary.json, metrics.json, recording/, logs/
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments import plots
from experiments.measure import goal_of, mission_window, task_intervals
from experiments.recorded import TraceError, kinematics, load_trace
from experiments.report import CLAIMS, write_report
from experiments.verdicts import evaluate, verdict_table
from experiments.studies import STUDY_TITLES
from experiments.table import select, values, write_csv

FIGURES = {"A": plots.figures_a, "B": plots.figures_b, "sweep": plots.figures_sweep}


def goal_distance_curve(run_dir: str | Path, robot: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, base distance to the goal) over the mission of a recorded run; None without a recording or goal."""
    try:
        trace = load_trace(Path(run_dir) / "recording")
        kin = kinematics(trace, robot)
    except (TraceError, OSError):
        return None
    window = mission_window(trace)
    goal = goal_of(task_intervals(trace, window))
    if goal is None:
        return None
    sel = (trace.t >= window[0]) & (trace.t <= window[1])
    return trace.t[sel] - window[0], np.linalg.norm(kin.base_xy[sel] - goal, axis=1)


def study_figures(study: str, records: list[dict[str, Any]], out: Path) -> list[Path]:
    """The study's PNGs."""
    if study == "C":
        curves = {}
        for r in records:
            curve = goal_distance_curve(r["run_dir"], r["robot"]) if r.get("run_dir") else None
            if curve is not None:
                curves[r["run_id"]] = curve
        return plots.figures_c(records, out, curves)
    return FIGURES[study](records, out)


def finish_study(study: str, records: list[dict[str, Any]], out: Path, *, preset: str,
                 wall_s: float | None = None, notes: Sequence[str] = ()) -> dict[str, Path]:  # fmt: skip
    """Write ``metrics.csv``, the figures and ``report.md`` of one study into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "metrics.csv"
    write_csv(csv_path, records)
    figures = study_figures(study, records, out)
    report = write_report(study, records, figures, out, preset=preset, wall_s=wall_s, notes=notes)
    return {"metrics": csv_path, "report": report, **{f.stem: f for f in figures}}


SUITE_FILE = "suite.json"


def save_suite(out: Path, *, preset: str, wall_s: float, studies: Sequence[str], runs: int) -> None:
    """Remember how the last suite in ``out`` ran (``--report-only`` reports its wall time)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / SUITE_FILE).write_text(json.dumps({"preset": preset, "wall_s": round(wall_s, 1), "studies": list(studies),
                                              "runs": runs, "finished": time.strftime("%Y-%m-%d %H:%M:%S")}, indent=2))


def load_suite(out: Path) -> dict[str, Any]:
    try:
        return json.loads((out / SUITE_FILE).read_text())
    except (OSError, ValueError):
        return {}


def write_index(out: Path, by_study: dict[str, list[dict[str, Any]]], *, preset: str, wall_s: float | None) -> Path:
    """``README.md`` of the suite: per study, its runs and the verdict of each claim."""
    when = "unknown" if wall_s is None else f"{wall_s / 60:.1f} min ({wall_s:.0f} s)"
    lines = ["# SM2ITH experiments in simulation", "", f"Preset `{preset}`; suite wall time {when}.", ""]
    for study, records in by_study.items():
        done = sum(bool(r.get("success")) for r in records)
        collisions = sum(int(r.get("collisions") or 0) for r in records)
        lines += [f"## [{STUDY_TITLES[study]}]({study}/report.md)", "",
                  f"{len(records)} runs, {done} completed, {collisions} collisions in total.", "",
                  "| claim | simulation |", "|---|---|"]  # fmt: skip
        lines = lines[:-2] + verdict_table(evaluate(CLAIMS[study], records))
    path = out / "README.md"
    path.write_text("\n".join(lines))
    return path


def headline(study: str, records: list[dict[str, Any]]) -> str:
    """One line for the console: runs, successes, collisions, the worst clearance, solver p95, claims."""
    done = sum(bool(r.get("success")) for r in records)
    collisions = sum(int(r.get("collisions") or 0) for r in records)
    parts = [f"{study}: {done}/{len(records)} done", f"{collisions} collisions"]
    clear = values(records, "min_human_distance_m")
    if clear:
        parts.append(f"min clearance {min(clear):.3f} m")
    p95 = values(records, "solver_p95_ms")
    if p95:
        parts.append(f"solver p95 up to {max(p95):.0f} ms")
    for monitor, results in evaluate(CLAIMS[study], records).items():
        tested = [r.verdict for r in results if not r.verdict.startswith("not tested")]
        parts.append(f"monitor {monitor}: claims reproduced {sum(v == 'reproduced' for v in tested)}/{len(tested)} "
                     "tested")
    return ", ".join(parts)


def split_by_study(records: list[dict[str, Any]], studies: Sequence[str]) -> dict[str, list[dict[str, Any]]]:
    return {s: select(records, study=s) for s in studies if select(records, study=s)}
