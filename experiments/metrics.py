"""The paper's per-run metrics from sampled trajectories; pure numpy, no I/O.

Inputs are arrays over the K ground-truth samples of a run (one per control period), already
restricted to the mission (from its ``started`` to its ``done``/``failed`` event):

- :func:`ee_tracking_errors` — Section V-A: mean and maximum end-effector tracking error. The arm
  starts stowed, so the errors are taken from the moment the EE has settled: it came within
  ``settle_m`` of its target and its error stopped falling (the end of unfolding the arm, the same
  transient for every method, which would otherwise decide the maximum: taken from the first sample
  within ``settle_m``, the maximum was that sample, 0.05 m in every run of every method);
- :func:`path_deviation` — mean distance of the base from the optimal base path, a polyline of
  straight legs (Section V-A: the base line start → goal; V-B: the straight segments between where
  the base was at each leg's start and end);
- :func:`mean_nearest_distance` — mean over time of the robot–human distance to the nearest person;
- :func:`progress` — Section V-C: how far the robot backed away from its goal and when it resumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: One straight leg of an optimal base path: (t_start, t_end, a, b).
Leg = tuple[float, float, np.ndarray, np.ndarray]
#: The EE counts as having reached its target (errors are measured from then on) within this, m.
SETTLE_M = 0.05
#: Backing off by less than this (m) is noise, not a retreat.
RETREAT_MIN_M = 0.05
#: Hall's personal space: a person's centre within this of the robot's body (the paper uses the 0.45 m
#: intimate space; this wider zone still tells methods apart when a safety monitor keeps everyone out
#: of the intimate one).
PERSONAL_SPACE_M = 1.2
#: The longest time one sample stands for (s), as in the evaluator.
MAX_SAMPLE_S = 0.5
#: The base counts as arrived at its goal within this (m): looser than the missions' 0.1 m completion
#: tolerance, so that a diff-drive base parked a little beside its line still counts.
ARRIVAL_M = 0.2


def point_segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each of ``points`` (K, 2) to the segment ``a`` → ``b`` (a point if a == b)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ab = b - a
    length2 = float(ab @ ab)
    s = np.zeros(len(p)) if length2 == 0 else np.clip((p - a) @ ab / length2, 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)


@dataclass(frozen=True)
class EETracking:
    mean_m: float
    max_m: float
    settle_s: float  # time from the first sample to the settling sample (NaN: never settled)
    settled: bool


def settled_tail(errors: np.ndarray, settle_m: float = SETTLE_M) -> tuple[np.ndarray, int | None]:
    """The finite ``errors`` from the settling sample on, and its index (None: never settled, and then all
    finite errors are returned). The settling sample ends the descent that brought the error within
    ``settle_m``: the first one within it, and on while each next finite error is smaller."""
    e = np.asarray(errors, dtype=float)
    active = np.isfinite(e)
    within = np.flatnonzero(active & (e <= settle_m))
    start = int(within[0]) if within.size else None
    if start is not None:
        later = np.flatnonzero(active[start + 1:]) + start + 1
        for i in later:
            if e[i] >= e[start]:
                break
            start = int(i)
    tail = e[(start or 0):]
    return tail[np.isfinite(tail)], start


def ee_tracking_errors(t: np.ndarray, errors: np.ndarray, settle_m: float = SETTLE_M) -> EETracking:
    """Mean and max of ``errors`` (K,) from the settling sample on (:func:`settled_tail`).

    NaN entries (no EE task active then) are ignored. If the EE never settles, the whole run
    counts and ``settled`` is False; with no EE task at all every number is NaN.
    """
    t = np.asarray(t, dtype=float)
    tail, start = settled_tail(errors, settle_m)
    if tail.size == 0:
        return EETracking(math.nan, math.nan, math.nan, False)
    settle = math.nan if start is None else float(t[start] - t[0])
    return EETracking(float(np.mean(tail)), float(np.max(tail)), settle, start is not None)


def path_deviation(t: np.ndarray, base_xy: np.ndarray, legs: list[Leg]) -> float:
    """Mean distance of the base from the leg it is on: ``legs`` are ``(t_start, t_end, a, b)``.

    A sample belongs to the first leg whose ``[t_start, t_end]`` holds its time; samples outside
    every leg are ignored. NaN when no sample falls in a leg.
    """
    t, xy = np.asarray(t, dtype=float), np.asarray(base_xy, dtype=float).reshape(-1, 2)
    dist = np.full(len(t), np.nan)
    for t0, t1, a, b in legs:
        sel = (t >= t0) & (t <= t1) & np.isnan(dist)
        if sel.any():
            dist[sel] = point_segment_distance(xy[sel], a, b)
    return float(np.nanmean(dist)) if np.isfinite(dist).any() else math.nan


def straight_legs(t: np.ndarray, base_xy: np.ndarray, boundaries: list[float]) -> list[Leg]:
    """Legs between consecutive ``boundaries`` (times), each the segment from where the base was at
    the leg's start to where it was at its end (the sample nearest each time)."""
    t, xy = np.asarray(t, dtype=float), np.asarray(base_xy, dtype=float).reshape(-1, 2)
    if t.size == 0:
        return []
    times = sorted(set(float(b) for b in boundaries))
    legs = []
    for t0, t1 in zip(times, times[1:]):
        i0, i1 = int(np.argmin(np.abs(t - t0))), int(np.argmin(np.abs(t - t1)))
        legs.append((t0, t1, xy[i0].copy(), xy[i1].copy()))
    return legs


def mean_nearest_distance(distances: np.ndarray) -> float:
    """Mean over samples of the distance to the nearest person; ``distances`` (K, M), NaN = absent."""
    d = np.asarray(distances, dtype=float)
    if d.ndim != 2 or d.size == 0:
        return math.nan
    present = np.isfinite(d).any(axis=1)
    if not present.any():
        return math.nan
    return float(np.mean(np.nanmin(d[present], axis=1)))


@dataclass(frozen=True)
class Progress:
    """Progress towards a goal over a run (Section V-C)."""

    retreat_m: float  # the largest drop of progress below its running maximum
    retreat_start_s: float  # when that drop began (progress at its running maximum), NaN without a retreat
    resume_s: float  # when progress was lowest in that drop (censored: the last sample, if it never turned round)
    resumed: bool  # progress grew again by >= the retreat threshold after the lowest point
    regained_s: float  # when progress was back at its level before the retreat (NaN: never)
    final_progress_m: float  # progress at the last sample
    retreated: bool


def progress(t: np.ndarray, base_xy: np.ndarray, goal: np.ndarray, min_retreat_m: float = RETREAT_MIN_M) -> Progress:
    """Progress = initial distance to ``goal`` minus the current one; its largest drawdown (a retreat)."""
    t = np.asarray(t, dtype=float)
    xy = np.asarray(base_xy, dtype=float).reshape(-1, 2)
    if t.size == 0:
        return Progress(math.nan, math.nan, math.nan, False, math.nan, math.nan, False)
    dist = np.linalg.norm(xy - np.asarray(goal, dtype=float), axis=1)
    p = dist[0] - dist
    peak = np.maximum.accumulate(p)
    drawdown = peak - p
    bottom = int(np.argmax(drawdown))
    depth = float(drawdown[bottom])
    if depth < min_retreat_m:
        return Progress(depth, math.nan, math.nan, False, math.nan, float(p[-1]), False)
    start = int(np.flatnonzero(p[: bottom + 1] >= peak[bottom])[-1])
    again = np.flatnonzero(p[bottom:] >= peak[bottom])
    regained = float(t[bottom + again[0]] - t[0]) if again.size else math.nan
    resumed = float(np.max(p[bottom:]) - p[bottom]) >= min_retreat_m
    return Progress(depth, float(t[start] - t[0]), float(t[bottom] - t[0]), resumed, regained, float(p[-1]), True)


def planned_advance(base_now: np.ndarray, plan_end: np.ndarray, goal: np.ndarray) -> float:
    """How much closer to ``goal`` the plan's last base point is than the base now (m; < 0: a retreat)."""
    g = np.asarray(goal, dtype=float)
    return float(np.linalg.norm(np.asarray(base_now, float) - g) - np.linalg.norm(np.asarray(plan_end, float) - g))


def arrival_time(t: np.ndarray, base_xy: np.ndarray, goal: np.ndarray, within_m: float = ARRIVAL_M) -> float:
    """Time from the first sample until the base first comes within ``within_m`` of ``goal``; NaN: never."""
    t = np.asarray(t, dtype=float)
    if t.size == 0:
        return math.nan
    near = np.flatnonzero(np.linalg.norm(np.asarray(base_xy, dtype=float).reshape(-1, 2) - goal, axis=1) <= within_m)
    return float(t[near[0]] - t[0]) if near.size else math.nan


def time_within(t: np.ndarray, distances: np.ndarray, radius: float = PERSONAL_SPACE_M) -> float:
    """Time during which some person is closer than ``radius``: each sample of ``distances`` (K, M;
    NaN = absent) stands for the time until the next one (at most :data:`MAX_SAMPLE_S`)."""
    t = np.asarray(t, dtype=float)
    d = np.asarray(distances, dtype=float)
    if t.size < 2 or d.ndim != 2 or d.shape[1] == 0:
        return 0.0
    with np.errstate(invalid="ignore"):
        inside = np.any(d < radius, axis=1)
    dt = np.minimum(np.diff(t), MAX_SAMPLE_S)
    return float(np.sum(dt[inside[:-1]]))
