"""Synthetic per-run metric records: the shape of real ones, with numbers drawn so that the paper's
claims hold (``agree=True``) or are reversed (``agree=False``). For developing and testing the
tables, figures and reports without running the stack (``python -m experiments --synthetic``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from experiments.studies import RunSpec, plan_runs


def _draw(rng: np.random.Generator, centre: float, spread: float = 0.1) -> float:
    return float(max(0.0, centre * (1 + spread * rng.standard_normal())))


def synthetic_record(spec: RunSpec, rng: np.random.Generator, agree: bool = True) -> dict[str, Any]:
    """One made-up run of ``spec`` (see the module docstring)."""
    good = (spec.method == "sm2ith") == agree  # the method the paper favours does better
    n = spec.n_h
    r: dict[str, Any] = spec.labels() | {"status": "done", "success": True, "ended": True, "mission_status": "done",
                                         "collisions": 0, "obstacle_collisions": 0}  # fmt: skip
    r["mean_ee_error_m"] = _draw(rng, 0.006 if good or n < 3 else 0.006 * (1 + 0.5 * n))
    r["max_ee_error_m"] = _draw(rng, 0.03 if good else 0.05 + 0.02 * n)
    r["nav_time_s"] = _draw(rng, 36 + (0 if good else 4 * n), 0.03)
    r["goal_arrival_s"] = r["nav_time_s"] - 0.5
    r["path_deviation_m"] = _draw(rng, 0.02 + (0 if good else 0.05 * n))
    r["min_human_distance_m"] = _draw(rng, 0.5)
    r["mean_human_distance_m"] = _draw(rng, 1.5)
    r["time_in_intimate_space_s"] = _draw(rng, 0.5 if spec.robot == "stretch3" else 0.1)
    r["solver_p50_ms"], r["solver_p95_ms"] = _draw(rng, 60), _draw(rng, 160)
    if spec.study == "B":
        slow = 2.0 if spec.robot == "stretch3" else 1.0
        detour = {"sm2ith": 0.2, "cvmm": 0.5, "react": 0.15}[spec.method]
        intimate = {"sm2ith": 0.3, "cvmm": 0.2, "react": 1.5}[spec.method]
        if not agree:
            detour, intimate = 0.7 - detour, 1.7 - intimate
        r["nav_time_s"] = _draw(rng, slow * (40 + 30 * detour))
        r["path_deviation_m"] = _draw(rng, detour)
        r["time_in_intimate_space_s"] = _draw(rng, intimate if spec.robot == "ridgeback_ur10" else 2.0, 0.3)
        r["time_in_personal_space_s"] = 5 * r["time_in_intimate_space_s"]
    if spec.study == "C":
        r |= {"retreated": True, "retreat_m": _draw(rng, 0.3 if good else 1.2), "retreat_start_s": _draw(rng, 6),
              "resume_s": _draw(rng, 10 if good else 25), "resumed": True, "regained_s": _draw(rng, 14 if good else 40),
              "plan_advances_s": _draw(rng, 9 if good else 24)}  # fmt: skip
    return r


def synthetic_records(studies: list[str], preset: str = "full", seed: int = 0, agree: bool = True) -> list[dict[str, Any]]:
    """Made-up records for every run of ``studies`` under ``preset``."""
    rng = np.random.default_rng(seed)
    return [synthetic_record(spec, rng, agree) for spec in plan_runs(studies, preset)]
