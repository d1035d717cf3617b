"""The studies as lists of runs: the paper's Section V (A, B, C) and a denser-crowd sweep.

Each run is a :class:`RunSpec`: one launch of ``deploy/scenarios/default.yaml`` with a scene, a
method, a world seed (mocap noise and the people's RVO2 perturbation) and the number of people the
controller plans with. Scenes are the stock ``deploy/scenes/`` files; a run that needs a variant
(the sweep's random crossings, randomized pick/place seeds, the short missions of the small presets)
carries it as ``scene_data``, a scene that ``extends:`` a stock one, written into the run's folder.

Two factors beyond the paper's: the driver's separation monitor (``monitor``: ``on`` as deployed, ``off``
the paper's setting, which had no such layer; the ``full`` preset runs every cell both ways) and, in Study
A, the weighted-sum baseline's weight ratio (the paper: "the optimal weights are not consistent across
scenarios"; :data:`A_WEIGHT_RATIOS`, the extra ratios in the paper's setting, monitor off).

Presets: ``full`` (the paper's run counts, both monitor settings), ``quick`` (a few runs per study,
for CI, minutes) and ``smoke`` (one short run per study group, for the tests).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from experiments.scenes import (
    FIG8_GOAL,
    ROBOT_SCENE,
    adversary_passing_scene,
    SHORT_GOAL,
    SHORT_TIMEOUT_S,
    crossing_scene,
    pick_place_scene,
    random_targets_scene,
    short_variant,
)

STUDIES = ("A", "B", "C", "sweep")
PRESETS = ("full", "quick", "smoke")
#: Wall-clock cap of one run, s (a mission's own timeouts normally end it long before).
RUN_TIMEOUT_S = {"full": 900.0, "quick": 420.0, "smoke": 300.0}
STUDY_TITLES = {
    "A": "Study A - task prioritization (paper Figs. 3-5)",
    "B": "Study B - human models in pick-and-place (paper Figs. 6-7)",
    "C": "Study C - adversarial human (paper Fig. 8)",
    "sweep": "Sweep - denser crowds with randomized crossings (beyond the paper)",
}

@dataclass(frozen=True)
class RunSpec:
    """One experiment run."""

    study: str
    task: str  # banner | cup | pick_place | random_pick_place | adversarial | crossing
    robot: str  # stretch3 | ridgeback_ur10
    n_h: int
    method: str  # sm2ith | weighted | cvmm | react
    seed: int
    scene: str  # a stock scene name, or the name of the generated scene in scene_data
    max_humans: int
    scene_data: dict[str, Any] | None = field(default=None, compare=False, hash=False)
    variant: str = ""  # "short" etc.: a tag in the run id and the metrics
    monitor: str = "on"  # the driver's separation monitor: on (as deployed) | off (the paper's setting)
    weight_ratio: float | None = None  # weighted: the weights 1 : 1/ratio (None: the controller's default)

    def __post_init__(self) -> None:
        if self.monitor not in MONITOR_SETTINGS:
            raise ValueError(f"monitor {self.monitor!r}: choose from {', '.join(MONITOR_SETTINGS)}")
        if self.weight_ratio is not None and (self.method != "weighted" or not self.weight_ratio > 0):
            raise ValueError(f"weight_ratio {self.weight_ratio!r}: a positive ratio, for the weighted method only")

    @property
    def weighted_ratio(self) -> float | None:
        """The weighted method's ratio as run (its default if not set), None for the other methods."""
        if self.method != "weighted":
            return None
        return self.weight_ratio if self.weight_ratio is not None else DEFAULT_WEIGHT_RATIO

    @property
    def run_id(self) -> str:
        tag = f"-{self.variant}" if self.variant else ""
        ratio = f"-w{self.weight_ratio:g}" if self.weight_ratio is not None else ""
        monitor = "-moff" if self.monitor == "off" else ""
        return f"{self.study}-{self.task}{tag}-{self.robot}-{self.n_h}h-{self.method}{ratio}-s{self.seed}{monitor}"

    def labels(self) -> dict[str, Any]:
        """The fields every metrics row carries."""
        return {"study": self.study, "run_id": self.run_id, "task": self.task, "variant": self.variant,
                "robot": self.robot, "n_h": self.n_h, "method": self.method, "seed": self.seed,
                "scene": self.scene, "max_humans": self.max_humans, "monitor": self.monitor,
                "weight_ratio": self.weighted_ratio}  # fmt: skip


#: The driver's separation monitor as a study factor.
MONITOR_SETTINGS = ("on", "off")
#: The weighted method's default ratio (the controller's ``weighted_weights`` 1, 0.1).
DEFAULT_WEIGHT_RATIO = 10.0
#: Study A's weighted-sum ratios: the default and two more, an order of magnitude apart around it.
A_WEIGHT_RATIOS = (3.0, 10.0, 100.0)


def monitors_for(preset: str) -> tuple[str, ...]:
    """The monitor settings a preset runs: both for ``full``, as deployed for the small presets."""
    return MONITOR_SETTINGS if preset == "full" else ("on",)


# ------------------------------------------------------------------ Study A
def study_a(preset: str) -> list[RunSpec]:
    """Stretch 3, banner (E >= B) and cup (B >= E), n_h in {1, 2, 3}, sm2ith vs weighted."""
    if preset == "full":
        cells = [(task, n, seed, None) for task in ("banner", "cup") for n in (1, 2, 3) for seed in range(5)]
    elif preset == "quick":
        cells = [(task, 3, 0, None) for task in ("banner", "cup")]
    else:
        cells = [("cup", 2, 0, "short")]
    runs = []
    for task, n, seed, variant in cells:
        scene = f"fig3_{task}_{n}h"
        data = short_variant(scene) if variant else None
        name = scene + (f"_{variant}" if variant else "")
        for monitor in monitors_for(preset):
            # the paper's two methods in every setting; the other weight ratios in the paper's (no monitor)
            ratios = [r for r in A_WEIGHT_RATIOS if r != DEFAULT_WEIGHT_RATIO] if preset == "full" and monitor == "off" else []
            for method, ratio in [("sm2ith", None), ("weighted", None), *(("weighted", r) for r in ratios)]:
                runs.append(RunSpec("A", task, "stretch3", n, method, seed, name, max_humans=n, scene_data=data,
                                    variant=variant or "", monitor=monitor, weight_ratio=ratio))  # fmt: skip
    return runs


# ------------------------------------------------------------------ Study B
#: Trials per method in Study B (paper: ten for SM2ITH, five for each baseline).
B_TRIALS = {"sm2ith": 10, "cvmm": 5, "react": 5}
#: Randomized pick-and-place runs per robot (SM2ITH; each seed draws its own targets).
B_RANDOM_TRIALS = 5


def study_b(preset: str) -> list[RunSpec]:
    """Both robots, n_h in {1, 2}, sm2ith / cvmm / react pick-and-place; plus randomized targets."""
    runs = []
    if preset == "full":
        cells = [(robot, n, method, seed) for robot in ROBOT_SCENE for n in (1, 2)
                 for method, trials in B_TRIALS.items() for seed in range(trials)]  # fmt: skip
        randoms = [(robot, seed) for robot in ROBOT_SCENE for seed in range(B_RANDOM_TRIALS)]
    elif preset == "quick":
        cells = [("ridgeback_ur10", 2, method, 0) for method in B_TRIALS]
        randoms = []
    else:
        cells = [("ridgeback_ur10", 1, "sm2ith", 0)]
        randoms = []
    for monitor in monitors_for(preset):
        for robot, n, method, seed in cells:
            data = pick_place_scene(robot, n)
            scene = f"fig6_{ROBOT_SCENE[robot]}_{n}h" + ("_approach" if robot == "stretch3" else "") + "_late"
            runs.append(RunSpec("B", "pick_place", robot, n, method, seed, scene, max_humans=n, scene_data=data,
                                monitor=monitor))  # fmt: skip
        for robot, seed in randoms:
            scene = f"fig6_{ROBOT_SCENE[robot]}_random_s{seed}"
            runs.append(RunSpec("B", "random_pick_place", robot, 1, "sm2ith", seed, scene, max_humans=1,
                                scene_data=random_targets_scene(robot, seed), monitor=monitor))  # fmt: skip
    return runs


# ------------------------------------------------------------------ Study C
#: Runs per method of the Fig. 8 variant whose person walks on past the robot after blocking it.
C_PASSING_TRIALS = 3


def study_c(preset: str) -> list[RunSpec]:
    """Stretch 3 against an adversarial person (``deploy/scenes/fig8_adversarial.yaml``: they walk at
    the robot, stop at a short personal distance, block it for a while, then leave), sm2ith vs cvmm."""
    seeds = {"full": range(5), "quick": range(1), "smoke": range(1)}[preset]
    methods = ("sm2ith", "cvmm") if preset != "smoke" else ("sm2ith",)
    # the small presets keep the goal but stop the mission earlier (unhindered the robot needs ~32 s;
    # the person blocks it from ~9 s to ~15 s)
    timeout = {"full": None, "quick": 75.0, "smoke": 40.0}[preset]
    variant = "" if timeout is None else f"t{timeout:.0f}"
    data = None if timeout is None else short_variant("fig8_adversarial", goal=FIG8_GOAL, timeout_s=timeout)
    scene = "fig8_adversarial" + (f"_{variant}" if variant else "")
    runs = [RunSpec("C", "adversarial", "stretch3", 1, method, seed, scene, max_humans=1, scene_data=data,
                    variant=variant, monitor=monitor)
            for monitor in monitors_for(preset) for method in methods for seed in seeds]  # fmt: skip
    if preset == "full":  # beyond the stock scene: after blocking, the person walks on past the robot
        runs += [RunSpec("C", "adversarial_passing", "stretch3", 1, method, seed, "fig8_adversarial_passing",
                         max_humans=1, scene_data=adversary_passing_scene(), monitor=monitor)
                 for monitor in monitors_for(preset) for method in methods for seed in range(C_PASSING_TRIALS)]  # fmt: skip
    return runs


# ------------------------------------------------------------------ sweep
#: The sweep: crowd sizes, methods and seeds per preset; the controller plans with at most this many.
SWEEP_MAX_PLANNED = 4


def sweep(preset: str) -> list[RunSpec]:
    """Stretch 3 cup task among 2, 4 and 6 randomly crossing people; sm2ith / cvmm / react."""
    if preset == "full":
        cells = [(n, method, seed) for n in (2, 4, 6) for method in ("sm2ith", "cvmm", "react") for seed in range(3)]
    elif preset == "quick":
        cells = [(4, method, 0) for method in ("sm2ith", "react")]
    else:
        cells = [(3, "sm2ith", 0)]
    # the small presets: smoke a nearer goal, quick the full crossing but a shorter timeout
    mission, variant = {"full": (None, ""), "quick": ({"timeout_s": 60.0}, "t60"),
                        "smoke": ({"goal": list(SHORT_GOAL), "timeout_s": SHORT_TIMEOUT_S}, "short")}[preset]
    suffix = f"_{variant}" if variant else ""
    return [RunSpec("sweep", "crossing", "stretch3", n, method, seed, f"crossing_{n}h_s{seed}{suffix}",
                    max_humans=min(n, SWEEP_MAX_PLANNED), scene_data=crossing_scene(n, seed, mission), variant=variant,
                    monitor=monitor)
            for monitor in monitors_for(preset) for n, method, seed in cells]  # fmt: skip


BUILDERS = {"A": study_a, "B": study_b, "C": study_c, "sweep": sweep}


def plan_runs(studies: list[str], preset: str) -> list[RunSpec]:
    """All runs of ``studies`` under ``preset``."""
    unknown = [s for s in studies if s not in BUILDERS]
    if unknown:
        raise ValueError(f"unknown study {unknown[0]!r}; choose from {', '.join(STUDIES)}")
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    runs = [run for study in studies for run in BUILDERS[study](preset)]
    ids = [r.run_id for r in runs]
    duplicates = {i for i in ids if ids.count(i) > 1}
    if duplicates:
        raise ValueError(f"two runs share an id: {sorted(duplicates)}")
    return runs
