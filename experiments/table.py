"""Per-run metric records: the ``metrics.csv`` of a study, and selecting groups of them.

A record is a flat dict (one run). Empty CSV cells are missing values (None); numbers are read
back as floats or ints, ``True``/``False`` as booleans.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from schemas.plan import STEP_KINDS

#: A run's control steps by what they executed (the evaluator's ``steps``: solved, partial, unconverged,
#: rescue, shifted, brake, hold), one column each.
STEP_COLUMNS = tuple(f"steps_{kind}" for kind in STEP_KINDS)
#: The columns written first, in this order; any other keys follow, sorted.
COLUMNS = (
    "study", "run_id", "task", "variant", "robot", "n_h", "method", "seed", "scene", "max_humans",
    "status", "success", "ended", "mission_status", "mission_reason", "nav_time_s", "goal_arrival_s",
    "mission_time_s", "recorded_mission_time_s",
    "mean_ee_error_m", "max_ee_error_m", "ee_settle_s", "path_deviation_m", "path_length_m",
    "time_in_intimate_space_s", "time_in_personal_space_s", "mean_human_distance_m", "min_human_distance_m", "collisions",
    "collision_time_s", "obstacle_collisions", "min_obstacle_distance_m", "retreated", "retreat_m",
    "retreat_start_s", "resume_s", "resumed", "regained_s", "plan_advances_s", "solver_p50_ms", "solver_p95_ms",
    "solver_max_ms", "solver_steps", "control_steps", *STEP_COLUMNS, "fallback_steps", "steps_held_by_monitor",
    "monitor_time_share", "holds", "driver_interventions", "sim_time_s",
    "wall_time_s", "exit_reason", "trace_error", "run_dir",
)  # fmt: skip


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def write_csv(path: Path, records: Iterable[dict[str, Any]]) -> None:
    """Write ``records`` as CSV (the :data:`COLUMNS` first)."""
    rows = list(records)
    extra = sorted({k for r in rows for k in r} - set(COLUMNS))
    columns = list(COLUMNS) + extra
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k)) for k in columns})


def _parse(text: str) -> Any:
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_csv(path: Path) -> list[dict[str, Any]]:
    """The records of a ``metrics.csv``."""
    with open(path, newline="", encoding="utf-8") as handle:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(handle)]


def weight_ratio_of(record: dict[str, Any]) -> float | None:
    """The weight ratio a weighted-sum run recorded; None for the other methods and runs without one."""
    ratio = record.get("weight_ratio")
    return float(ratio) if record.get("method") == "weighted" and ratio not in (None, "") else None


def select(records: Iterable[dict[str, Any]], **where: Any) -> list[dict[str, Any]]:
    """The records whose fields equal ``where`` (a tuple/list value: any of those)."""
    out = []
    for r in records:
        if all(r.get(k) in v if isinstance(v, (tuple, list, set)) else r.get(k) == v for k, v in where.items()):
            out.append(r)
    return out


def _ratio_pct(numerator: str, denominator: str):
    def share(record: dict[str, Any]) -> float | None:
        num, den = record.get(numerator), record.get(denominator)
        if isinstance(num, bool) or isinstance(den, bool) or not isinstance(num, (int, float)) \
                or not isinstance(den, (int, float)) or den <= 0:
            return None
        return 100.0 * float(num) / float(den)

    return share


def _monitor_share_pct(record: dict[str, Any]) -> float | None:
    """Control steps the driver's separation monitor slowed or stopped, % of all steps; a record from before
    ``steps_held_by_monitor``: its interventions per solve instead."""
    if record.get("steps_held_by_monitor") is not None:
        return _ratio_pct("steps_held_by_monitor", "control_steps")(record)
    return _ratio_pct("driver_interventions", "solver_steps")(record)


#: Metrics computed from a record's other fields (so reports built from older ``metrics.csv`` files have them).
DERIVED = {
    "monitor_share_pct": _monitor_share_pct,
    # control steps that were not solved (a fallback plan or a hold), % of all steps
    "fallback_share_pct": _ratio_pct("fallback_steps", "control_steps"),
}


def values(records: Iterable[dict[str, Any]], metric: str) -> list[float]:
    """The finite values of ``metric`` (missing ones dropped; :data:`DERIVED` ones computed)."""
    out = []
    derive = DERIVED.get(metric)
    for r in records:
        v = derive(r) if derive is not None else r.get(metric)
        if isinstance(v, bool) or v is None:
            continue
        try:
            f = float(v)
        except (TypeError, ValueError):
            continue
        if math.isfinite(f):
            out.append(f)
    return out


def levels(records: Iterable[dict[str, Any]], field: str) -> list[Any]:
    """The distinct values of ``field``, sorted."""
    return sorted({r.get(field) for r in records if r.get(field) is not None}, key=lambda v: (str(type(v)), v))
