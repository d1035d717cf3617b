"""``report.md`` of a study: each claim of the paper, whether the simulation reproduces it and by how
much (difference of medians, Cliff's δ, Mann–Whitney p), the figures, safety and solver numbers, the
runs that did not succeed, and the definitions behind the numbers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.claims import Check, Claim, RateCheck, render
from experiments.metrics import ARRIVAL_M, PERSONAL_SPACE_M, RETREAT_MIN_M, SETTLE_M
from experiments.plots import METHOD_LABELS, ROBOT_LABELS
from experiments.scenes import B_YIELD_HORIZON_S
from experiments.studies import STUDY_TITLES
from experiments.table import STEP_COLUMNS, levels, select, values, weight_ratio_of
from experiments.verdicts import CLAIMS_FILE, at_default_ratio, evaluate, monitor_of, verdict_table, write_claims
from services.scene import load_scene
from sm2ith.config import ControllerConfig, SafetyConfig

ROBOTS = ("ridgeback_ur10", "stretch3")


def _humans(n: int) -> str:
    return f"{n} human" + ("s" if n != 1 else "")


def _no_collision(record: dict[str, Any]) -> bool:
    return record.get("collisions") == 0


def safety_claim(ident: str) -> Claim:
    return Claim(ident, "No run collides with a person.", "Sections V-A to V-C (collision-free runs; the brief: "
                 "collisions must be zero)", [RateCheck("every run: zero collisions (world ground truth)", {},
                                                         _no_collision)])  # fmt: skip


# ------------------------------------------------------------------ Study A
def claims_a(records: list[dict[str, Any]]) -> list[Claim]:
    def nh(task: str, among: Sequence[int] | None = None) -> list[int]:
        return [n for n in levels(select(records, task=task), "n_h") if among is None or n in among]

    def pair(task: str, n: int) -> tuple[dict[str, Any], dict[str, Any]]:
        return {"task": task, "n_h": n, "method": "sm2ith"}, {"task": task, "n_h": n, "method": "weighted"}

    def checks(task: str, metric: str, expect: str, among: Sequence[int] | None = None) -> list[Check]:
        return [Check(f"{task}, {_humans(n)}: SM²ITH vs weighted", metric, *pair(task, n), expect)
                for n in nh(task, among)]  # fmt: skip

    return [
        Claim("A1", "Banner (E ≥ B): with 1 and 2 humans SM²ITH's mean EE tracking error is similar to the "
              "weighted-sum controller's.", "Section V-A, Fig. 4a", checks("banner", "mean_ee_error_m", "similar", (1, 2))),
        Claim("A2", "Banner (E ≥ B): with 3 humans SM²ITH's mean EE tracking error is significantly lower.",
              "Section V-A, Fig. 4a", checks("banner", "mean_ee_error_m", "significantly lower", (3,))),
        Claim("A3", "Banner (E ≥ B): SM²ITH's maximum EE tracking error is lower at every human density.",
              "Section V-A, Fig. 4b", checks("banner", "max_ee_error_m", "lower")),
        Claim("A4", "Cup (B ≥ E): SM²ITH completes the navigation task faster (navigation time).",
              "Section V-A, Fig. 4c", checks("cup", "nav_time_s", "lower") + checks("cup", "goal_arrival_s", "lower"),
              note=f"`nav_time_s`: mission started → done (completed runs only); `goal_arrival_s`: until the base "
                   f"first came within {ARRIVAL_M} m of the goal (also counts runs the sequencer never completed). "
                   "The base line is time-indexed (its reference moves at the cruise speed whatever the base does), so "
                   "a base that keeps up arrives when the reference does: navigation time measures the reference, "
                   "and the base path deviation (A5) is the cup's discriminating metric."),
        Claim("A5", "Cup (B ≥ E): SM²ITH deviates less from the optimal base path.", "Section V-A, Fig. 4d",
              checks("cup", "path_deviation_m", "lower"), note=A5_NOTE),
        safety_claim("A6"),
    ]  # fmt: skip


#: What binds in the cup (measured in process: ``python -m experiments.hierarchy_probe``).
A5_NOTE = ("What binds: the hierarchy is strict within each plan, not over the closed loop. Each step's second "
           "level (the cup held out) leaves the arm extended towards the person walking at it; the next step's "
           "first level starts from that state and, within its 1 s horizon and the arm's acceleration limits, "
           "clears the arm partly by swinging the base. In process (`python -m experiments.hierarchy_probe`, the "
           "scene's h1 alone, not reacting) the base line alone keeps the base 2.7 mm from the line on average "
           "(peak 8.0 mm, peak yaw 0.044 rad); SM²ITH with the cup below it 6.2 mm (peak 19.9 mm, yaw 0.19 rad), "
           "the weighted sum 6.1 mm at 100:1 and 7.1 mm at 10:1, with mean EE errors of 64, 162 and 120 mm. So the "
           "weighted sum at 100:1 matches or beats SM²ITH on the base only by giving up the cup (the weight-ratio "
           "table below): a property of a per-step lexicographic MPC with a short horizon, not of the simulation.")


# ------------------------------------------------------------------ Study B
#: The paper's proxemics metric, and a wider one (beyond the paper) that still separates methods when the
#: driver's separation monitor keeps people out of the intimate space.
PROXEMICS = ("time_in_intimate_space_s", "time_in_personal_space_s")
PROXEMICS_NOTE = (f"`time_in_personal_space_s` (a person's centre within {PERSONAL_SPACE_M} m of the robot's body) is "
                  "not in the paper. The 0.45 m intimate space is rarely entered, so its time is often 0 for every "
                  "method: with the monitor on, the driver's speed-and-separation monitor stops approaches closer "
                  "than ~0.5 m; with it off, the simulated people keep their own personal space.")


def claims_b(records: list[dict[str, Any]]) -> list[Claim]:
    pick = {"task": "pick_place"}
    robots_here = [r for r in ROBOTS if select(records, robot=r, **pick)]

    def vs(metric: str, robot: str, a: str, b: str, expect: str) -> Check:
        return Check(f"{ROBOT_LABELS[robot]}: {METHOD_LABELS[a]} vs {METHOD_LABELS[b]}", metric,
                     {**pick, "robot": robot, "method": a}, {**pick, "robot": robot, "method": b}, expect)  # fmt: skip

    rb = "ridgeback_ur10"
    similar_pairs = (("sm2ith", "cvmm"), ("sm2ith", "react"), ("cvmm", "react"))
    randoms = [r for r in ROBOTS if select(records, robot=r, task="random_pick_place")]
    return [
        Claim("B1", "CVMM yields the largest deviation from the optimal base path, on both robots (React stays "
              "closer to it).", "Section V-B, Figs. 7a-b",
              [vs("path_deviation_m", r, "cvmm", other, "higher") for r in robots_here for other in ("sm2ith", "react")]),
        Claim("B2", "CVMM leads to the highest total runtimes, on both robots.", "Section V-B, Figs. 7a-b",
              [vs("nav_time_s", r, "cvmm", other, "higher") for r in robots_here for other in ("sm2ith", "react")]),
        Claim("B3", "Ridgeback-UR10: React, lacking prediction, spends the longest time in the humans' intimate "
              "space; CVMM reduces it.", "Section V-B, Fig. 7c",
              [vs(m, rb, "react", other, "higher") for m in PROXEMICS for other in ("sm2ith", "cvmm")],
              note=PROXEMICS_NOTE),
        Claim("B4", "Ridgeback-UR10: SM²ITH balances efficiency and safety - less detour and runtime than CVMM, "
              "less time in intimate space than React.", "Section V-B, Figs. 7a-c",
              [vs("path_deviation_m", rb, "sm2ith", "cvmm", "lower"), vs("nav_time_s", rb, "sm2ith", "cvmm", "lower"),
               vs("time_in_intimate_space_s", rb, "sm2ith", "react", "lower")]),
        Claim("B5", "Stretch 3: the proxemics metrics show no significant differences between the methods.",
              "Section V-B, Fig. 7d",
              [vs(m, "stretch3", a, b, "similar") for m in ("time_in_intimate_space_s", "mean_human_distance_m")
               for a, b in similar_pairs]),
        Claim("B6", "Every method has longer runtimes on the Stretch 3 (max 0.3 m/s) than on the Ridgeback-UR10.",
              "Section V-B, Figs. 7a-b",
              [Check(f"{METHOD_LABELS[m]}: Stretch 3 vs Ridgeback-UR10", "nav_time_s",
                     {**pick, "robot": "stretch3", "method": m}, {**pick, "robot": rb, "method": m}, "higher")
               for m in ("sm2ith", "cvmm", "react")]),
        Claim("B7", "The Ridgeback-UR10 spends far less time in the humans' intimate space than the Stretch 3.",
              "Section V-B, Figs. 7c-d",
              [Check(f"{METHOD_LABELS[m]}: Ridgeback-UR10 vs Stretch 3", metric,
                     {**pick, "robot": rb, "method": m}, {**pick, "robot": "stretch3", "method": m}, "lower")
               for metric in PROXEMICS for m in ("sm2ith", "cvmm", "react")], note=PROXEMICS_NOTE),
        Claim("B8", "SM²ITH generalizes to randomized pick-and-place targets on both robots.", "Section V-B, last "
              "paragraph", [RateCheck(f"{ROBOT_LABELS[r]}: randomized targets, mission done",
                                      {"robot": r, "task": "random_pick_place"}, lambda rec: bool(rec.get("success")))
                            for r in randoms]),
        safety_claim("B9"),
    ]  # fmt: skip


# ------------------------------------------------------------------ Study C
#: Study C: a difference in when the robot resumes shorter than this (s) is too small to matter.
C_MIN_S = 0.5


def claims_c(records: list[dict[str, Any]]) -> list[Claim]:
    tasks = [t for t in ("adversarial", "adversarial_passing") if select(records, task=t)]
    methods = [m for m in ("sm2ith", "cvmm") if select(records, method=m)]
    label = {"adversarial": "person blocks, then leaves", "adversarial_passing": "person blocks, then walks past"}

    def vs(metric: str, expect: str, min_difference: float) -> list[Check]:
        return [Check(f"{label[t]}: SM²ITH vs CVMM", metric, {"task": t, "method": "sm2ith"},
                      {"task": t, "method": "cvmm"}, expect, min_difference) for t in tasks]  # fmt: skip

    return [
        Claim("C1", "With either model the robot first backs away from the person walking at it.",
              "Section V-C, Fig. 8(a)",
              [RateCheck(f"{label[t]}, {METHOD_LABELS[m]}: the base retreats by ≥ {RETREAT_MIN_M} m",
                         {"task": t, "method": m}, lambda rec: bool(rec.get("retreated")))
               for t in tasks for m in methods]),
        Claim("C2", "SM²ITH's interactive prediction lets the robot resume progress towards its target, while "
              "CVMM keeps retreating.", "Section V-C, Fig. 8(b)",
              [RateCheck(f"{label[t]}, SM²ITH: progress resumes after the retreat",
                         {"task": t, "method": "sm2ith", "retreated": True}, lambda rec: bool(rec.get("resumed")))
               for t in tasks] + vs("resume_s", "lower", C_MIN_S) + vs("retreat_m", "lower", RETREAT_MIN_M)
              + vs("plan_advances_s", "lower", C_MIN_S),
              note="`resume_s`: when the retreat was deepest (after it the base gains on the goal again); "
                   "`plan_advances_s`: the first plan after the retreat began whose end point is closer to the "
                   f"goal than the base; `retreat_m`: how far the base backed off. Differences of medians below "
                   f"{C_MIN_S:g} s / {RETREAT_MIN_M:g} m count as `weak` at most (too small to matter)."),
        Claim("C3", "SM²ITH reaches its target despite the adversarial person.", "Section V-C, Fig. 8",
              [RateCheck(f"{label[t]}, SM²ITH: mission done", {"task": t, "method": "sm2ith"},
                         lambda rec: bool(rec.get("success"))) for t in tasks]),
        safety_claim("C4"),
    ]  # fmt: skip


def claims_sweep(records: list[dict[str, Any]]) -> list[Claim]:
    return [safety_claim("S1")]


CLAIMS = {"A": claims_a, "B": claims_b, "C": claims_c, "sweep": claims_sweep}


# ------------------------------------------------------------------ tables
def _fmt(x: float | None, digits: int = 3) -> str:
    if isinstance(x, bool):
        return "yes" if x else "no"
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def _median(records: list[dict[str, Any]], metric: str) -> float:
    v = values(records, metric)
    return float(np.median(v)) if v else math.nan


GROUP_FIELDS = {"A": ("task", "n_h", "method", "weight_ratio", "monitor"), "B": ("task", "robot", "n_h", "method", "monitor"),
                "C": ("task", "method", "monitor"), "sweep": ("n_h", "method", "monitor")}  # fmt: skip
TABLE_METRICS = {
    "A": ("mean_ee_error_m", "max_ee_error_m", "nav_time_s", "goal_arrival_s", "path_deviation_m"),
    "B": ("nav_time_s", "path_deviation_m", "time_in_intimate_space_s", "time_in_personal_space_s",
          "mean_human_distance_m"),
    "C": ("retreat_m", "retreat_start_s", "resume_s", "resumed", "regained_s", "plan_advances_s", "nav_time_s"),
    "sweep": ("nav_time_s", "goal_arrival_s", "path_deviation_m", "time_in_intimate_space_s",
              "time_in_personal_space_s", "mean_human_distance_m"),
}
COMMON_METRICS = ("min_human_distance_m", "solver_p50_ms", "solver_p95_ms", "monitor_share_pct")


def groups_of(records: list[dict[str, Any]], fields: Sequence[str]) -> list[tuple[tuple, list[dict[str, Any]]]]:
    keys = sorted({tuple(r.get(f) for f in fields) for r in records}, key=lambda k: tuple(str(x) for x in k))
    return [(key, [r for r in records if tuple(r.get(f) for f in fields) == key]) for key in keys]


def median_table(study: str, records: list[dict[str, Any]]) -> list[str]:
    """Per group: runs, successes, collisions and the medians of the study's metrics."""
    fields = GROUP_FIELDS[study]
    metrics = TABLE_METRICS[study] + COMMON_METRICS
    head = list(fields) + ["runs", "done", "collisions"] + [f"median {m}" for m in metrics]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, group in groups_of(records, fields):
        collisions = sum(int(r.get("collisions") or 0) for r in group)
        cells = [str(k) for k in key] + [str(len(group)), str(sum(bool(r.get("success")) for r in group)),
                                         str(collisions)] + [_fmt(_median(group, m)) for m in metrics]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


#: Study A's high-priority metric per task (lower is better): the banner's EE error, the cup's base path deviation
#: (its navigation time follows the time-indexed reference: 29.1 s for every method and ratio in the 2026-12-20 runs).
A_PRIORITY_METRIC = {"banner": "mean_ee_error_m", "cup": "path_deviation_m"}
#: ... and the other task's, which a weighted sum trades for it.
A_SECOND_METRIC = {"banner": "path_deviation_m", "cup": "mean_ee_error_m"}
WEIGHTS_NOTE = ("The weighted sum at ratio r minimizes J_top + J_second / r + J_eff: its top task weighs 1, as each "
                "of SM²ITH's levels does (the paper: each STMPC \"optimizes a single task cost, regularized by an effort "
                "cost\"), so both trade the top task against the same effort regularization. Per scene, the top task's "
                "median first, then the second task's; the best ratio is the one with the lowest top-task median.")


def weight_ratio_table(records: list[dict[str, Any]]) -> list[str]:
    """Study A, per scene and monitor setting: both tasks' medians for SM²ITH and each weight ratio of the
    weighted sum, and which ratio did best on the top task (the paper: "the optimal weights are not
    consistent across scenarios")."""
    ratios = sorted({w for w in map(weight_ratio_of, records) if w is not None})
    if not ratios:
        return ["No weighted runs.", ""]
    head = ["task", "humans", "monitor", "metric", "SM²ITH"] + [f"weighted {w:g}:1" for w in ratios] + ["best ratio"]
    lines = [WEIGHTS_NOTE, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (task, n, monitor), group in groups_of([{**r, "monitor": monitor_of(r)} for r in records],
                                               ("task", "n_h", "monitor")):
        if task not in A_PRIORITY_METRIC:
            continue
        for metric in (A_PRIORITY_METRIC[task], A_SECOND_METRIC[task]):
            by_ratio = {w: _median([r for r in group if weight_ratio_of(r) == w], metric) for w in ratios}
            best = _best_ratio(by_ratio) if metric == A_PRIORITY_METRIC[task] else "(second task)"
            cells = [str(task), str(n), monitor, metric, _fmt(_median(select(group, method="sm2ith"), metric))]
            lines.append("| " + " | ".join(cells + [_fmt(by_ratio[w]) for w in ratios] + [best]) + " |")
    return lines + [""]


def _best_ratio(by_ratio: dict[float, float]) -> str:
    tried = {w: m for w, m in by_ratio.items() if not math.isnan(m)}
    lowest = min(tried.values(), default=math.nan)
    winners = [w for w, m in tried.items() if m <= lowest * (1 + 1e-6) + 1e-12]
    return "n/a (one ratio run)" if len(tried) < 2 else "tie" if len(winners) > 1 else f"{winners[0]:g}:1"


#: Two paired runs are the same run within these (navigation time, s; minimum clearance, m).
IDENTICAL_TIME_S, IDENTICAL_CLEARANCE_M = 0.1, 0.003


def _same_run(a: dict[str, Any], b: dict[str, Any]) -> bool:
    def close(metric: str, tol: float) -> bool:
        x, y = a.get(metric), b.get(metric)
        if x in (None, "") or y in (None, ""):
            return x in (None, "") and y in (None, "")
        x, y = float(x), float(y)
        return (math.isnan(x) and math.isnan(y)) or abs(x - y) <= tol

    time = "nav_time_s" if a.get("success") and b.get("success") else "goal_arrival_s"
    return close(time, IDENTICAL_TIME_S) and close("min_human_distance_m", IDENTICAL_CLEARANCE_M)


def identical_pairs(records: list[dict[str, Any]], other: str) -> tuple[int, int]:
    """(identical, paired): SM²ITH's runs with a run of ``other`` on the same scene, seed and monitor setting
    (the weighted sum at its default ratio), and how many of those pairs are the same run."""
    def key(r: dict[str, Any]) -> tuple:
        return (r.get("task"), r.get("variant"), r.get("robot"), r.get("n_h"), r.get("seed"), monitor_of(r))

    others = {key(r): r for r in records if r.get("method") == other and at_default_ratio(r)}
    pairs = [(r, others[key(r)]) for r in records if r.get("method") == "sm2ith" and key(r) in others]
    return sum(_same_run(a, b) for a, b in pairs), len(pairs)


def pairs_table(records: list[dict[str, Any]]) -> list[str]:
    """Per method compared with SM²ITH: how many paired runs were the same run."""
    lines = ["| SM²ITH vs | paired runs | identical | share |", "|---|---|---|---|"]
    for other in ("weighted", "cvmm", "react"):
        same, n = identical_pairs(records, other)
        if n:
            lines.append(f"| {METHOD_LABELS.get(other, other)} | {n} | {same} | {100.0 * same / n:.0f} % |")
    return (lines if len(lines) > 2 else ["No paired runs."]) + [""]


def per_run_table(records: list[dict[str, Any]], metrics: Sequence[str]) -> list[str]:
    head = ["run", "status"] + list(metrics)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in records:
        lines.append("| " + " | ".join([r["run_id"], str(r.get("status"))] + [_fmt(r.get(m)) for m in metrics]) + " |")
    return lines + [""]


def _total(records: list[dict[str, Any]], column: str) -> int | None:
    """The sum of ``column`` over ``records`` (None if no record has it)."""
    known = [r[column] for r in records if isinstance(r.get(column), int) and not isinstance(r.get(column), bool)]
    return sum(known) if known else None


def _count(n: int | None) -> str:
    return "n/a" if n is None else str(n)


def step_table(records: list[dict[str, Any]]) -> list[str]:
    """Per method (and robot, if several): the control steps of its runs by what they executed, the
    fallbacks among them and the steps the driver's separation monitor held back."""
    counted = [r for r in records if r.get("control_steps") is not None]
    if not counted:
        return ["These runs' records have no per-kind step counts (an evaluator from before them); fallback steps "
                f"(plans whose status was not `ok`) in all: {_count(_total(records, 'fallback_steps'))}.", ""]
    fields = ("robot", "method") if len(levels(counted, "robot")) > 1 else ("method",)
    kinds = [c.removeprefix("steps_") for c in STEP_COLUMNS]
    head = [*fields, "runs", "steps", *kinds, "fallback steps", "fallback %", "held by monitor", "held %"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, group in groups_of(counted, fields):
        total, fallbacks = _total(group, "control_steps"), _total(group, "fallback_steps")
        held = _total(group, "steps_held_by_monitor")
        pct = ["n/a" if n is None or not total else f"{100.0 * n / total:.1f}" for n in (fallbacks, held)]
        cells = [str(k) for k in key] + [str(len(group)), _count(total)]
        cells += [_count(_total(group, c)) for c in STEP_COLUMNS]
        cells += [_count(fallbacks), pct[0], _count(held), pct[1]]
        lines.append("| " + " | ".join(cells) + " |")
    missing = len(records) - len(counted)
    return lines + [""] + ([f"({missing} run(s) without per-kind counts left out.)", ""] if missing else [])


def not_succeeded(records: list[dict[str, Any]]) -> list[str]:
    bad = [r for r in records if not r.get("success")]
    if not bad:
        return ["Every run completed its mission.", ""]
    return [f"- `{r['run_id']}`: {r.get('status')}" + ("" if r.get("ended") else " (the mission did not end by itself)")
            for r in bad] + [""]  # fmt: skip


DEFINITIONS = f"""- **success**: the mission ended with `done` (the sequencer's verdict); a `failed` mission states why.
- **collisions**, **min robot-human clearance**, **time in intimate space**, **solver p50/p95**: the evaluator's
  (`summary.json`), from the world's ground truth: clearance = robot collision spheres to a person's cylinder (< 0 is
  contact); intimate space = a person's centre within 0.45 m of the robot's body.
- **navigation time / total runtime**: simulated time from the mission's `started` to `done` (successful runs only);
  **goal arrival**: until the base first came within {ARRIVAL_M} m of its final `base_line` goal (any run).
- **mean / max EE tracking error**: |EE − target| in the task's frame (the banner/cup EE task is in the base frame),
  over each EE task's interval from the moment the EE has settled: it came within {SETTLE_M} m of its target and
  its error stopped falling (the arm starts stowed; unfolding it is the same for every method).
- **mean deviation from the optimal base path**: the time-mean distance of the base from the straight leg it is on:
  the `base_line` task's start → goal where there is one (Studies A, C and the sweep), else the segment between where
  the base was at the leg's start and end (the pick-and-place legs of Study B).
- **control steps by what they executed** (`steps_<kind>`, the evaluator's count of the controller's plans by
  `step_kind`, and of its hold commands): `solved` (every level of the hierarchy solved), `partial` (a lower level
  failed: the upper levels' plan), `unconverged` (the first level's feasible but unconverged iterate, where braking
  would violate the barrier), `rescue` (the top task re-planned with constant-velocity predictions after the
  interactive solve failed), `shifted` (the previous plan shifted by one step), `brake` (a braking trajectory),
  `hold` (no solve: the robot held still, e.g. before the first task hierarchy). **fallback steps**
  (`fallback_steps`): every control step that was not `solved`; `control_steps`: all of them.
- **monitor share** (`monitor_share_pct`, not in the paper): the share of control steps whose command the driver's
  speed-and-separation monitor slowed or stopped (`steps_held_by_monitor` / `control_steps`: a step counts when the
  monitor changed the commanded velocity in one of the driver's 10 ms substeps during it, or, for a driver without
  substep counters, when its safety status was slowing/stopping/stopped then; records from before that count:
  `driver_interventions` / `solver_steps`); `monitor_time_share`: the share of all substeps it changed. Its
  protective distance (ISO/TS 15066 5.5.4.2.3) takes each person's tracked speed *towards* each body part (plus
  k σ of its covariance) where the person is tracked and fresh, 1.6 m/s (ISO 13855) where not, over that part's own
  stopping time. `monitor off` runs have no such layer (the paper's setting).
- **identical paired runs**: SM²ITH and the other method on the same scene, seed and monitor setting, with
  navigation (or goal-arrival) times within {IDENTICAL_TIME_S} s and minimum clearances within {IDENTICAL_CLEARANCE_M} m:
  the same run, whatever the prediction model.
- **time in personal space** (not in the paper): a person's centre within {PERSONAL_SPACE_M} m of the robot's body.
- **mean robot-human distance**: the time-mean, over the mission, of the distance from the robot's body (nearest
  collision-sphere surface) to the nearest person's centre.
- **retreat** (Study C): progress = initial distance to the goal − current distance; the retreat is its largest drop
  below its running maximum (≥ {RETREAT_MIN_M} m counts); it starts when progress leaves that maximum and the robot
  **resumes progress** at the bottom of the drop (`resumed`: progress then grows again by ≥ {RETREAT_MIN_M} m; a run that
  never turns round has `resume_s` = the mission's end, i.e. censored); **regained**: progress back at its level
  before the retreat.
- Effect sizes: Δ median = median(A) − median(B); Cliff's δ of A against B (negative: A tends lower; |δ| < 0.147
  negligible, < 0.33 small, < 0.474 medium, else large); p: two-sided Mann-Whitney U. A directional claim is
  reproduced when Δ median has the paper's sign and |δ| ≥ 0.147 in that direction ("weak": right direction,
  negligible size, or not significant where the paper says significantly); "similar" needs p ≥ 0.05 (no
  significant difference; with fewer than 2 runs a side, |δ| < 0.33).
"""


#: The controller's default plan (its horizon is what Study B's people are timed against).
PLAN = ControllerConfig()


def adversary_note(scene: str = "fig8_adversarial.yaml") -> str:
    """Study C's person as the stock scene has them (read from the scene, so that the note cannot drift)."""
    world = load_scene(scene)["world"]
    person = world["walkers"]["adversary"]
    standoff = world.get("crowd", {}).get("adversary_standoff", 0.0)
    return (f"- The person (`deploy/scenes/{scene}`, an RVO2 *adversarial* walker) walks at the robot at "
            f"{person['speed']:g} m/s and stops {standoff:g} m from its footprint, arm included "
            f"(`crowd.adversary_standoff`; the plan keeps {SafetyConfig().human_margin:g} m), following when it "
            f"backs off. They stay as long as the robot keeps backing away and move on once it has not for "
            f"{person['leave_when_unyielding_s']:g} s (`leave_when_unyielding_s`), or at the latest "
            f"{person['block_s']:g} s after first reaching it (`block_s`, the cap), walking off to the far wall. A "
            f"robot that keeps retreating keeps the person on it; one that holds its ground sends them on.")


def automatic_notes(study: str, records: list[dict[str, Any]]) -> list[str]:
    """What a reader must know to read this study's numbers (deviations from the paper's setup)."""
    notes = []
    if study == "B" and select(records, robot="stretch3"):
        notes.append("- The Stretch 3 runs use a base-approach mission (`experiments.scenes.stretch_approach_mission`: "
                     "the base goes to a standoff beside each pick/place point, top priority, while the EE reaches) "
                     "instead of the stock `pick_place_stretch3`, whose EE-only levels took 130 s to pick the hat and "
                     "timed out placing it in a probe run.")
    if study == "B":
        notes.append(f"- The people are the stock scenes' RVO2 walkers, but yield late: they start avoiding once a "
                     f"collision is {B_YIELD_HORIZON_S:g} s away (`crowd.time_horizon`, "
                     f"`experiments.scenes.B_YIELD_HORIZON_S`; the stock scenes' 2 s), i.e. within the robot's "
                     f"{PLAN.N * PLAN.dt:g} s plan. People who yield earlier leave the robot no interaction to "
                     f"predict: the two models' runs were then the same (in process: `python -m bench.fidelity "
                     f"--walker-horizon S`).")
    if study == "C":
        notes.append(adversary_note())
    if study == "C" and select(records, task="adversarial_passing"):
        notes.append("- `adversarial_passing` (beyond the paper): after blocking, the same person walks on past the "
                     "robot to its side of the room (`experiments.scenes.adversary_passing_scene`).")
    if study == "C" and any((r.get("path_length_m") or 0) > 12 for r in records):
        notes.append("- The room has no walls: a robot that keeps retreating leaves the 8 m x 6 m room "
                     "(retreats longer than the room are possible).")
    if study == "sweep":
        planned = sorted({r.get("max_humans") for r in records if r.get("max_humans") is not None})
        notes.append(f"- The controller plans with the nearest {planned[-1] if planned else '?'} people at most "
                     "(`MAX_HUMANS`); the people cross the room once between its long walls, routes and timing drawn "
                     "from the seed (`experiments.studies.random_crossers`).")
    return notes


def write_report(study: str, records: list[dict[str, Any]], figures: Sequence[Path], out: Path, *,
                 preset: str, wall_s: float | None = None, notes: Sequence[str] = ()) -> Path:  # fmt: skip
    """Write ``out/report.md`` for ``study`` and return its path."""
    by_monitor = evaluate(CLAIMS[study], records)
    write_claims(out, study, by_monitor)
    done = sum(bool(r.get("success")) for r in records)
    ended = sum(bool(r.get("ended")) for r in records)
    lines = [f"# {STUDY_TITLES[study]}", ""]
    run_wall = sum(values(records, "wall_time_s"))
    lines.append(f"Preset `{preset}`: {len(records)} runs, {done} completed their mission, {ended - done} failed "
                 f"with a stated reason, {len(records) - ended} did not end by themselves; the runs took "
                 f"{run_wall / 60:.1f} min of wall time in all" + (f" (the study {wall_s / 60:.1f} min)." if wall_s
                                                                   is not None else "."))  # fmt: skip
    if preset != "full":
        lines.append(f"**This is the `{preset}` preset: one or a few runs per group, so the effect sizes below are "
                     "not evidence either way; run the `full` preset for the paper's run counts.**")  # fmt: skip
    notes = [*notes, *automatic_notes(study, records)]
    lines += ["", *notes, ""] if notes else [""]
    lines += ["## Verdicts", "", f"Each claim with the driver's separation monitor on and off (`{CLAIMS_FILE}` has "
              "every check's numbers).", ""] + verdict_table(by_monitor)
    lines += ["## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures] + [""]
    lines += ["## Claims in detail", ""]
    for monitor, results in by_monitor.items():
        if len(by_monitor) > 1:
            lines += [f"## Monitor {monitor}", ""]
        for r in results:
            lines += render(r)
    if study == "A":
        lines += ["## The weighted sum's weight ratio", ""] + weight_ratio_table(records)
    lines += ["## Identical paired runs", "", f"The same scene and seed run by SM²ITH and another method; identical: "
              f"times within {IDENTICAL_TIME_S} s and minimum clearances within {IDENTICAL_CLEARANCE_M} m.", ""]
    lines += pairs_table(records)
    lines += ["## Per-group medians", ""] + median_table(study, records)
    lines += ["## Control steps by what they executed", ""] + step_table(records)
    if study == "C":
        lines += ["## Each run", ""] + per_run_table(records, TABLE_METRICS["C"] + ("min_human_distance_m",))
    lines += ["## Runs that did not complete their mission", ""] + not_succeeded(records)
    lines += ["## Definitions", "", DEFINITIONS]
    path = out / "report.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines))
    return path
