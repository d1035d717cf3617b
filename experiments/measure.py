"""The paper's metrics of one run from its :class:`~experiments.recorded.RunTrace` (no I/O).

The mission window runs from the ``started`` event to ``done``/``failed`` (else the last sample).
Within it, the task hierarchies split the run into *task intervals* (a new interval whenever the
levels change). Per interval:

- the EE error is measured against the interval's highest-priority ``ee_position`` level (in its
  frame), from the moment the EE first settles within :data:`~experiments.metrics.SETTLE_M` of it;
- the optimal base path is the interval's ``base_line`` (start → goal) if it has one, else the
  straight segment from where the base was at the interval's start to where it was at its end. A
  line the sequencer re-anchored (same level, same goal, a new start where the base was stuck beside
  the goal) keeps the start of the original line: the optimal path is still the one first planned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiments.metrics import (
    Leg,
    arrival_time,
    time_within,
    mean_nearest_distance,
    path_deviation,
    planned_advance,
    progress,
    settled_tail,
)
from experiments.recorded import Kinematics, RunTrace

END_EVENTS = ("done", "failed")


@dataclass(frozen=True)
class TaskInterval:
    t0: float
    t1: float
    levels: list[dict[str, Any]]

    def first(self, kind: str) -> dict[str, Any] | None:
        return next((lvl for lvl in self.levels if lvl.get("kind") == kind), None)


def mission_window(trace: RunTrace) -> tuple[float, float]:
    """(start, end) of the mission in simulated seconds."""
    last = float(trace.t[-1]) if trace.samples else 0.0
    start = trace.event_time("started")
    end = trace.event_time(*END_EVENTS)
    return (float(trace.t[0]) if start is None else start), (last if end is None else end)


def task_intervals(trace: RunTrace, window: tuple[float, float]) -> list[TaskInterval]:
    """Consecutive equal hierarchies merged, clipped to ``window``."""
    merged: list[tuple[float, list[dict[str, Any]]]] = []
    for t, levels in trace.hierarchies:
        if not merged or merged[-1][1] != levels:
            merged.append((t, levels))
    start, end = window
    out = []
    for i, (t, levels) in enumerate(merged):
        t0 = max(t, start)
        t1 = min(merged[i + 1][0] if i + 1 < len(merged) else end, end)
        if t1 > t0:
            out.append(TaskInterval(t0, t1, levels))
    return out


def _in(t: np.ndarray, t0: float, t1: float) -> np.ndarray:
    return (t >= t0 - 1e-9) & (t <= t1 + 1e-9)


def ee_errors(trace: RunTrace, kin: Kinematics, intervals: list[TaskInterval]) -> tuple[float, float, float]:
    """(mean, max, time to first settle) of the EE error over the intervals that have an EE task,
    each interval's errors counted from when the EE first settled on that interval's target."""
    tails, settle = [], math.nan
    for iv in intervals:
        task = iv.first("ee_position")
        sel = _in(trace.t, iv.t0, iv.t1)
        if task is None or not sel.any():
            continue
        ee = kin.ee_base[sel] if task.get("frame") == "base" else kin.ee_world[sel]
        err = np.linalg.norm(ee - np.asarray(task["target"], dtype=float), axis=1)
        tail, start = settled_tail(err)
        tails.append(tail)
        if math.isnan(settle) and start is not None:
            settle = float(trace.t[sel][start] - trace.t[0])
    e = np.concatenate(tails) if tails else np.zeros(0)
    if e.size == 0:
        return math.nan, math.nan, math.nan
    return float(np.mean(e)), float(np.max(e)), settle


def base_legs(trace: RunTrace, kin: Kinematics, intervals: list[TaskInterval]) -> list[Leg]:
    """The optimal base path, one straight leg per task interval (see the module docstring)."""
    legs = []
    previous: tuple[tuple, np.ndarray] | None = None  # (level name, goal) of the last line and its start
    for iv in intervals:
        line = iv.first("base_line")
        if line is not None:
            ident = (line.get("name"), tuple(np.round(np.asarray(line["goal"], float), 6)))
            start = previous[1] if previous is not None and previous[0] == ident else np.asarray(line["start"], float)
            previous = (ident, start)
            legs.append((iv.t0, iv.t1, start, np.asarray(line["goal"], float)))
            continue
        previous = None
        i0 = int(np.argmin(np.abs(trace.t - iv.t0)))
        i1 = int(np.argmin(np.abs(trace.t - iv.t1)))
        legs.append((iv.t0, iv.t1, kin.base_xy[i0].copy(), kin.base_xy[i1].copy()))
    return legs


def goal_of(intervals: list[TaskInterval], last: bool = False) -> np.ndarray | None:
    """The goal of the first (``last``: the last) ``base_line`` task, if any (Study C's target)."""
    for iv in reversed(intervals) if last else intervals:
        line = iv.first("base_line")
        if line is not None:
            return np.asarray(line["goal"], dtype=float)
    return None


def first_planned_advance_s(trace: RunTrace, kin: Kinematics, goal: np.ndarray, after_s: float) -> float:
    """The first plan after ``after_s`` (relative to the first sample) whose end point is closer to the
    goal than the base was: when the plan turned towards the target again. NaN: never."""
    t0 = float(trace.t[0])
    for t, base in trace.plans:
        if t - t0 < after_s or base.size == 0:
            continue
        k = int(np.argmin(np.abs(trace.t - t)))
        if planned_advance(kin.base_xy[k], base[-1, :2], goal) > 0:
            return t - t0
    return math.nan


def measure(trace: RunTrace, kin: Kinematics) -> dict[str, float | bool]:
    """The per-run metrics (NaN where a metric does not apply to the run's tasks)."""
    window = mission_window(trace)
    intervals = task_intervals(trace, window)
    in_window = _in(trace.t, *window)
    mean_ee, max_ee, settle = ee_errors(trace, kin, intervals)
    deviation = path_deviation(trace.t, kin.base_xy, base_legs(trace, kin, intervals))
    out: dict[str, float | bool] = {
        "recorded_mission_time_s": window[1] - window[0] if trace.event_time(*END_EVENTS) is not None else math.nan,
        "mean_ee_error_m": mean_ee,
        "max_ee_error_m": max_ee,
        "ee_settle_s": settle,
        "path_deviation_m": deviation,
        "mean_human_distance_m": mean_nearest_distance(kin.human_distance[in_window]),
        "time_in_personal_space_s": time_within(trace.t[in_window], kin.human_distance[in_window]),
        "path_length_m": float(np.sum(np.linalg.norm(np.diff(kin.base_xy[in_window], axis=0), axis=1)))
        if in_window.sum() > 1 else 0.0,  # fmt: skip
    }
    final_goal = goal_of(intervals, last=True)
    if final_goal is not None:
        out["goal_arrival_s"] = arrival_time(trace.t[in_window], kin.base_xy[in_window], final_goal)
    goal = goal_of(intervals)
    if goal is not None:
        prog = progress(trace.t[in_window], kin.base_xy[in_window], goal)
        out |= {
            "retreated": prog.retreated,
            "retreat_m": prog.retreat_m,
            "retreat_start_s": prog.retreat_start_s,
            "resume_s": prog.resume_s,
            "resumed": prog.resumed,
            "regained_s": prog.regained_s,
            "plan_advances_s": first_planned_advance_s(trace, kin, goal, prog.retreat_start_s)
            if prog.retreated else math.nan,  # fmt: skip
        }
    return out
