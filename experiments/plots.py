"""Box-and-whisker figures in the style of the paper's Figs. 4 and 7: one box per method within each
group on the x axis, the median as the line in the box and the mean as a ×; every run as a dot.

:func:`study_figures` writes the PNGs of one study and returns their paths.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from experiments.table import select, values, weight_ratio_of  # noqa: E402

METHOD_COLORS = {"sm2ith": "#1f77b4", "weighted": "#ff7f0e", "cvmm": "#2ca02c", "react": "#d62728"}
METHOD_LABELS = {"sm2ith": "SM²ITH", "weighted": "Weighted", "cvmm": "CVMM", "react": "React"}
ROBOT_LABELS = {"stretch3": "Stretch 3", "ridgeback_ur10": "Ridgeback-UR10"}
ROBOT_SHORT = {"stretch3": "Stretch 3", "ridgeback_ur10": "Ridgeback"}
METRIC_LABELS = {
    "mean_ee_error_m": "mean EE tracking error [m]",
    "max_ee_error_m": "max EE tracking error [m]",
    "nav_time_s": "navigation time [s]",
    "goal_arrival_s": "time to reach the goal (0.2 m) [s]",
    "path_deviation_m": "mean deviation from optimal base path [m]",
    "time_in_intimate_space_s": "time in intimate space (0.45 m) [s]",
    "time_in_personal_space_s": "time in personal space (1.2 m) [s]",
    "mean_human_distance_m": "mean robot-human distance [m]",
    "min_human_distance_m": "min robot-human clearance [m]",
    "retreat_m": "largest retreat from the goal [m]",
    "resume_s": "time the robot resumes progress [s]",
    "solver_p95_ms": "solver p95 [ms]",
}


@dataclass(frozen=True)
class Panel:
    """One box plot: ``metric`` of the records matching ``where``, grouped on x by ``groups``."""

    title: str
    metric: str
    where: dict[str, Any]
    groups: Sequence[tuple[str, dict[str, Any]]]  # (x label, extra filter)
    methods: Sequence[str]


def draw_panel(ax, records: list[dict[str, Any]], panel: Panel) -> None:
    """Draw ``panel`` on ``ax``: per group, one box per method (median line, mean ×, runs as dots)."""
    width = 0.8 / max(1, len(panel.methods))
    rng = np.random.default_rng(0)
    if not panel.groups:
        ax.text(0.5, 0.5, "no runs", ha="center", va="center", transform=ax.transAxes, color="gray")
    for gi, (_, extra) in enumerate(panel.groups):
        for mi, method in enumerate(panel.methods):
            data = values(select(records, **panel.where, **extra, method=method), panel.metric)
            x = gi + (mi - (len(panel.methods) - 1) / 2) * width
            color = METHOD_COLORS.get(method, "gray")
            if not data:
                ax.text(x, 0.0, "n/a", ha="center", va="bottom", fontsize=6, color=color,
                        transform=ax.get_xaxis_transform())
                continue
            ax.boxplot([data], positions=[x], widths=width * 0.85, showmeans=True, patch_artist=True,
                       medianprops={"color": "black", "linewidth": 1.5},
                       meanprops={"marker": "x", "markeredgecolor": "black", "markersize": 7},
                       boxprops={"facecolor": color, "alpha": 0.55}, flierprops={"markersize": 3})  # fmt: skip
            jitter = rng.uniform(-width * 0.2, width * 0.2, len(data))
            ax.scatter(x + jitter, data, s=8, color=color, edgecolors="black", linewidths=0.3, zorder=3)
    ax.set_xticks(range(len(panel.groups)))
    ax.set_xticklabels([label for label, _ in panel.groups])
    ax.set_xlim(-0.6, len(panel.groups) - 0.4)
    ax.set_title(panel.title, fontsize=9)
    ax.set_ylabel(METRIC_LABELS.get(panel.metric, panel.metric), fontsize=8)
    ax.tick_params(labelsize=8)
    ax.grid(axis="y", alpha=0.3)


def legend(fig, methods: Sequence[str]) -> None:
    handles = [plt.Rectangle((0, 0), 1, 1, color=METHOD_COLORS.get(m, "gray"), alpha=0.55) for m in methods]
    handles.append(plt.Line2D([], [], color="black", linewidth=1.5))
    handles.append(plt.Line2D([], [], marker="x", color="black", linestyle="none"))
    labels = [METHOD_LABELS.get(m, m) for m in methods] + ["median", "mean"]
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8, frameon=False)


def figure(path: Path, records: list[dict[str, Any]], panels: Sequence[Panel], title: str, cols: int = 2) -> Path:
    """Write the panels as one PNG."""
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows + 0.6), squeeze=False)
    for ax, panel in zip(axes.flat, panels):
        draw_panel(ax, records, panel)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    methods = list(dict.fromkeys(m for p in panels for m in p.methods))
    legend(fig, methods)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.06, 1, 0.96))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _humans(n: int) -> str:
    return f"{n} human" + ("s" if n != 1 else "")


def _levels(records: list[dict[str, Any]], field: str, **where: Any) -> list[Any]:
    return sorted({r[field] for r in select(records, **where) if r.get(field) is not None})


# ------------------------------------------------------------------ per study
#: Shades of the weighted sum's colour, lightest for the lowest ratio (Study A runs it at several).
WEIGHTED_SHADES = ("#ffbb78", "#ff7f0e", "#a05000", "#603000")


def by_weight_ratio(records: list[dict[str, Any]]) -> tuple[list[dict[str, Any]], tuple[str, ...]]:
    """The records with each weighted run's method named by its ratio (``weighted 10:1``), and the methods
    in order: SM²ITH, then the ratios from the lowest (colours and labels registered)."""
    ratios = sorted({w for w in map(weight_ratio_of, records) if w is not None})
    named = [r if weight_ratio_of(r) is None else {**r, "method": f"weighted {weight_ratio_of(r):g}:1"}
             for r in records]  # fmt: skip
    for i, w in enumerate(ratios):
        name = f"weighted {w:g}:1"
        METHOD_COLORS.setdefault(name, WEIGHTED_SHADES[min(i, len(WEIGHTED_SHADES) - 1)])
        METHOD_LABELS.setdefault(name, f"Weighted {w:g}:1")
    weighted = tuple(f"weighted {w:g}:1" for w in ratios) or ("weighted",)
    return named, ("sm2ith",) + weighted


def figures_a(records: list[dict[str, Any]], out: Path) -> list[Path]:
    records, methods = by_weight_ratio(records)

    def by_nh(task: str) -> list[tuple[str, dict[str, Any]]]:
        return [(_humans(n), {"n_h": n}) for n in _levels(records, "n_h", task=task)]

    paper = [
        Panel("(a) Banner (E ≥ B): mean EE error", "mean_ee_error_m", {"task": "banner"}, by_nh("banner"), methods),
        Panel("(b) Banner (E ≥ B): max EE error", "max_ee_error_m", {"task": "banner"}, by_nh("banner"), methods),
        Panel("(c) Cup (B ≥ E): navigation time", "nav_time_s", {"task": "cup"}, by_nh("cup"), methods),
        Panel("(d) Cup (B ≥ E): base-path deviation", "path_deviation_m", {"task": "cup"}, by_nh("cup"), methods),
    ]  # fmt: skip
    other = [
        Panel("Cup (B ≥ E): mean EE error", "mean_ee_error_m", {"task": "cup"}, by_nh("cup"), methods),
        Panel("Cup (B ≥ E): max EE error", "max_ee_error_m", {"task": "cup"}, by_nh("cup"), methods),
        Panel("Banner (E ≥ B): navigation time", "nav_time_s", {"task": "banner"}, by_nh("banner"), methods),
        Panel("Banner (E ≥ B): base-path deviation", "path_deviation_m", {"task": "banner"}, by_nh("banner"), methods),
        Panel("Cup (B ≥ E): time to reach the goal (0.2 m)", "goal_arrival_s", {"task": "cup"}, by_nh("cup"), methods),
        Panel("Banner (E ≥ B): time to reach the goal (0.2 m)", "goal_arrival_s", {"task": "banner"}, by_nh("banner"),
              methods),
    ]  # fmt: skip
    return [
        figure(out / "fig4_task_prioritization.png", records, paper, "Task prioritization (cf. paper Fig. 4)"),
        figure(out / "fig4_other_metrics.png", records, other, "The lower-priority task of each scenario, and goal arrival",
               cols=3),
    ]


def figures_b(records: list[dict[str, Any]], out: Path) -> list[Path]:
    methods = ("sm2ith", "cvmm", "react")
    pick = select(records, task="pick_place")
    groups = [(f"{ROBOT_SHORT.get(r, r)}\n{_humans(n)}", {"robot": r, "n_h": n})
              for r in _levels(pick, "robot") for n in _levels(pick, "n_h", robot=r)]  # fmt: skip
    def robot_groups(robot: str) -> list[tuple[str, dict[str, Any]]]:
        return [(_humans(n), {"n_h": n}) for n in _levels(pick, "n_h", robot=robot)]

    panels = [
        Panel("(a) total runtime", "nav_time_s", {"task": "pick_place"}, groups, methods),
        Panel("(b) base deviation from the optimal path", "path_deviation_m", {"task": "pick_place"}, groups, methods),
        Panel("(c) intimate space, Ridgeback-UR10", "time_in_intimate_space_s",
              {"task": "pick_place", "robot": "ridgeback_ur10"}, robot_groups("ridgeback_ur10"), methods),
        Panel("(d) intimate space, Stretch 3", "time_in_intimate_space_s",
              {"task": "pick_place", "robot": "stretch3"}, robot_groups("stretch3"), methods),
        Panel("(e) mean robot-human distance", "mean_human_distance_m", {"task": "pick_place"}, groups, methods),
        Panel("(f) min robot-human clearance", "min_human_distance_m", {"task": "pick_place"}, groups, methods),
        Panel("(g) personal space (1.2 m), beyond the paper", "time_in_personal_space_s", {"task": "pick_place"},
              groups, methods),
    ]  # fmt: skip
    return [figure(out / "fig7_human_models.png", pick, panels, "Human models in pick-and-place (cf. paper Fig. 7)",
                   cols=4)]  # fmt: skip


def figures_c(records: list[dict[str, Any]], out: Path, curves: dict[str, tuple[np.ndarray, np.ndarray]]) -> list[Path]:
    """Distance to the goal over time for every run (``curves``: run_id -> (t, distance)), and boxes."""
    methods = ("sm2ith", "cvmm")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    ax = axes[0]
    for r in records:
        curve = curves.get(r["run_id"])
        if curve is None:
            continue
        color = METHOD_COLORS.get(r["method"], "gray")
        ax.plot(curve[0], curve[1], color=color, alpha=0.7, linewidth=1.2)
        if r.get("resume_s") is not None and r.get("resumed"):
            k = int(np.argmin(np.abs(curve[0] - r["resume_s"])))
            ax.plot(curve[0][k], curve[1][k], "o", color=color, markersize=4)
    ax.set_xlabel("time [s]", fontsize=8)
    ax.set_ylabel("base distance to the goal [m]", fontsize=8)
    ax.set_title("distance to the goal (dots: progress resumes)", fontsize=9)
    ax.grid(alpha=0.3)
    names = {"adversarial": "person blocks, then leaves", "adversarial_passing": "person blocks, then walks past"}
    groups = [(names.get(t, t), {"task": t}) for t in _levels(records, "task")]
    draw_panel(axes[1], records, Panel("largest retreat", "retreat_m", {}, groups, methods))
    draw_panel(axes[2], records, Panel("when progress resumes", "resume_s", {}, groups, methods))
    legend(fig, methods)
    fig.suptitle("Adversarial human (cf. paper Fig. 8)", fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    path = out / "fig8_adversarial.png"
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]


def figures_sweep(records: list[dict[str, Any]], out: Path) -> list[Path]:
    methods = tuple(m for m in ("sm2ith", "cvmm", "react") if select(records, method=m))
    groups = [(f"{n} humans", {"n_h": n}) for n in _levels(records, "n_h")]
    panels = [
        Panel("time to reach the goal (0.2 m)", "goal_arrival_s", {}, groups, methods),
        Panel("min robot-human clearance", "min_human_distance_m", {}, groups, methods),
        Panel("time in personal space (1.2 m)", "time_in_personal_space_s", {}, groups, methods),
        Panel("mean robot-human distance", "mean_human_distance_m", {}, groups, methods),
        Panel("base-path deviation", "path_deviation_m", {}, groups, methods),
        Panel("solver p95", "solver_p95_ms", {}, groups, methods),
    ]
    return [figure(out / "sweep_crowd_density.png", records, panels, "Denser crowds, random crossings", cols=3)]
