"""Solver-backend benchmark: the IPOPT reference and the real-time SQP backend, side by side in one process.

    python -m bench.solver [--quick] [--out runs/bench] [--backends ipopt sqp] [--seeds 0 1 2]
        [--only main|sweep] [--robots R..] [--humans H..] [--horizons N..] [--duration S]
        [--qp-solver auto|dense|sparse] [--step-budget S]

For each case (robot, humans, N) every backend drives the same seeded closed-loop crossing scenario
(:func:`sm2ith.sim.crossing_scenario`, extended by further walkers beyond three humans) with the same
controller configuration and warm-start rules; seeds are run backend after backend, so load drifts on a
shared machine hit both alike. Printed and written to ``<out>/solver.json``: per backend the full-step
time (``stats.total_ms``, all levels; the first, cold step left out) median / p95 / max, mean solver
iterations per step, failures (steps executed from a controller fallback: partial, shifted, rescue,
braking), the SQP's IPOPT fallbacks and budget stops (levels executed unconverged but feasible, see
:mod:`sm2ith.backends.sqp`), the 100 ms deadline misses of a 10 Hz loop, the ratios to the
reference, and the closed-loop quality (goal, minimum clearance to humans, EE error). A scaling sweep
(N = 10/20/30, humans 1-8) is plotted to ``<out>/solver_scaling.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sm2ith import sim
from sm2ith.config import REALTIME_STEP_BUDGET_S, ControllerConfig
from sm2ith.controller import Controller

REFERENCE = "ipopt"
DEADLINE_MS = 100.0
EXTRA_CROSSINGS = [(0.35, 1.0, 0.6), (0.62, -1.0, 0.55), (0.9, 1.0, 0.5), (0.15, -1.0, 0.6), (0.7, 1.0, 0.65)]
"""Beyond the crossing scenario's three walkers: (fraction of the path, side, speed) of each further one."""


def scenario(robot, n_humans: int, seed: int) -> sim.Scenario:
    """The seeded crossing scenario; for more than three humans, further walkers cross the path too."""
    if n_humans <= 3:
        return sim.crossing_scenario(robot, n_humans, seed=seed)
    if n_humans > 3 + len(EXTRA_CROSSINGS):
        raise ValueError(f"scenario: at most {3 + len(EXTRA_CROSSINGS)} humans, got {n_humans}")
    sc = sim.crossing_scenario(robot, 3, seed=seed)
    rng = np.random.default_rng(1000 + seed)
    length = float(sc.tasks[0].goal[0])
    cruise = float(sc.tasks[0].cruise_speed)
    for frac, side, speed in EXTRA_CROSSINGS[: n_humans - 3]:
        x_cross = frac * length + rng.uniform(-0.2, 0.2)
        arrival = x_cross / cruise + rng.uniform(-0.5, 0.5)
        sc.walkers.append(sim.ScriptedWalker([(x_cross, 3.0 * side), (x_cross, -3.0 * side)], speed=speed,
                                             start_time=max(0.0, arrival - 3.0 / speed)))
    sc.name = f"{robot.name}-crossing-{n_humans}h-s{seed}"
    return sc


@dataclass
class BackendRun:
    """One backend on one case, pooled over seeds."""

    backend: str
    steps: int = 0
    median_ms: float = float("nan")
    p95_ms: float = float("nan")
    max_ms: float = float("nan")
    mean_iterations: float = float("nan")
    failures: int = 0
    ipopt_fallbacks: int = 0
    budget_stops: int = 0
    """Level solves returned unconverged but feasible (the SQP's iteration limit or step wall-time budget)."""
    late_failures: int = 0
    """Level solves still infeasible when the step budget ran out (the controller's fallbacks took over)."""
    deadline_misses: int = 0
    deadline_miss_pct: float = float("nan")
    goals: str = ""
    time_to_goal: float = float("nan")
    min_clearance: float = float("nan")
    ee_error_mean: float = float("nan")
    ee_error_max: float = float("nan")
    ratio_median: float | None = None
    ratio_p95: float | None = None
    quality_ok: bool | None = None
    times_ms: list = field(default_factory=list, repr=False)


def make_controller(backend: str, robot, n_humans: int, N: int, sqp_options=None, **changes) -> Controller:
    """The benchmark's controller (the paper's method, the default configuration; ``changes``: config fields)."""
    cfg = ControllerConfig(robot=robot.name, max_humans=max(n_humans, 1), max_obstacles=0, N=N, backend=backend,
                           step_budget=REALTIME_STEP_BUDGET_S, **changes)  # fmt: skip
    if backend == "sqp" and sqp_options is not None:
        from sm2ith.backends.sqp import SqpBackend

        return Controller(cfg, robot=robot, backend=SqpBackend.from_config(cfg, sqp_options))
    return Controller(cfg, robot=robot)


SQP_COUNTERS = {"ipopt_fallbacks": "fallbacks", "budget_stops": "budget_stops", "late_failures": "late_failures"}
"""BackendRun field -> the SQP solvers' counter it sums (over the main hierarchy's levels)."""


def _sqp_counters(ctrl: Controller, tasks) -> dict[str, int]:
    solvers = [s for s in ctrl.hierarchy(tasks).solvers if hasattr(s, "counters")]
    return {field_: sum(s.counters.get(key, 0) for s in solvers) for field_, key in SQP_COUNTERS.items()}


def run_case(robot, n_humans: int, N: int, backends: list[str], seeds: list[int], duration: float | None,
             warmup: int, progress=None, sqp_options=None) -> dict[str, BackendRun]:
    """Every backend on the same seeded scenarios (seed-major, backend after backend); ``sqp_options``
    configure the SQP backend (None: its defaults)."""
    ctrls = {b: make_controller(b, robot, n_humans, N, sqp_options) for b in backends}
    runs = {b: BackendRun(b) for b in backends}
    per = {b: {"goals": [], "ttg": [], "clear": [], "ee_mean": [], "ee_max": [], "iters": [], "fb0": {}} for b in backends}
    for b, ctrl in ctrls.items():  # build everything (and let the SQP compile) before timing anything
        ctrl.hierarchy(scenario(robot, n_humans, seeds[0]).tasks)
        per[b]["fb0"] = _sqp_counters(ctrl, scenario(robot, n_humans, seeds[0]).tasks)
    for seed in seeds:
        sc = scenario(robot, n_humans, seed)
        for b, ctrl in ctrls.items():
            res = sim.run(ctrl, sc, duration=duration, progress=progress)
            run, acc = runs[b], per[b]
            run.times_ms.extend(res.step_ms[warmup:].tolist())
            acc["iters"].extend(res.iterations[warmup:].tolist())
            run.failures += sum(n for kind, n in res.fallbacks.items() if kind != "none")
            acc["goals"].append(res.goal_reached)
            acc["ttg"].append(res.time_to_goal)
            acc["clear"].append(res.min_clearance_humans)
            acc["ee_mean"].append(res.ee_error_mean)
            acc["ee_max"].append(res.ee_error_max)
    for b, run in runs.items():
        acc = per[b]
        t = np.asarray(run.times_ms) if run.times_ms else np.full(1, np.nan)
        run.steps = len(run.times_ms)
        run.median_ms, run.p95_ms, run.max_ms = (float(np.median(t)), float(np.percentile(t, 95)),
                                                 float(np.max(t)))
        run.mean_iterations = float(np.mean(acc["iters"])) if acc["iters"] else float("nan")
        for key, value in _sqp_counters(ctrls[b], scenario(robot, n_humans, seeds[0]).tasks).items():
            setattr(run, key, value - acc["fb0"][key])
        run.deadline_misses = int(np.sum(t > DEADLINE_MS))
        run.deadline_miss_pct = 100.0 * run.deadline_misses / max(run.steps, 1)
        run.goals = f"{sum(acc['goals'])}/{len(acc['goals'])}"
        run.time_to_goal = float(np.nanmean(acc["ttg"])) if any(acc["goals"]) else float("nan")
        run.min_clearance = float(np.min(acc["clear"]))
        run.ee_error_mean = float(np.nanmean(acc["ee_mean"]))
        run.ee_error_max = float(np.nanmax(acc["ee_max"]))
    if REFERENCE in runs:
        ref = runs[REFERENCE]
        for b, run in runs.items():
            run.ratio_median = run.median_ms / ref.median_ms
            run.ratio_p95 = run.p95_ms / ref.p95_ms
            run.quality_ok = quality_matches(run, ref)
    return runs


def quality_matches(run: BackendRun, ref: BackendRun, tolerance: float = 0.10) -> bool:
    """Same goals reached; minimum clearance and EE error (mean) within ``tolerance`` of the reference's
    (with a floor of 5 mm for the EE error, whose reference value is a few mm)."""
    if run.goals != ref.goals:
        return False
    clear_ok = run.min_clearance >= ref.min_clearance - tolerance * abs(ref.min_clearance)
    ee_ok = run.ee_error_mean <= ref.ee_error_mean * (1 + tolerance) + 5e-3 * tolerance
    return bool(clear_ok and ee_ok)


def format_table(cases: list[dict]) -> str:
    head = (f"{'robot':<15}{'hum':>4}{'N':>4} {'backend':<8}{'steps':>6}{'median':>8}{'p95':>8}{'max':>8}"
            f"{'iters':>7}{'fail':>5}{'ipfb':>5}{'bstop':>6}{'>100ms':>8}{'x med':>7}{'x p95':>7}{'goal':>6}"
            f"{'clear m':>9}{'ee mm':>7}{'ok':>4}")
    lines = [head, "-" * len(head)]
    for case in cases:
        for b, r in case["backends"].items():
            ratio = lambda v: f"{v:7.2f}" if v is not None else f"{'-':>7}"  # noqa: E731
            ok = "-" if r["quality_ok"] is None else ("yes" if r["quality_ok"] else "NO")
            lines.append(f"{case['robot']:<15}{case['humans']:>4}{case['N']:>4} {b:<8}{r['steps']:>6}"
                         f"{r['median_ms']:>8.1f}{r['p95_ms']:>8.1f}{r['max_ms']:>8.1f}{r['mean_iterations']:>7.1f}"
                         f"{r['failures']:>5}{r['ipopt_fallbacks']:>5}{r.get('budget_stops', 0):>6}{r['deadline_miss_pct']:>7.1f}%"
                         f"{ratio(r['ratio_median'])}{ratio(r['ratio_p95'])}{r['goals']:>6}"
                         f"{r['min_clearance']:>9.3f}{1e3 * r['ee_error_mean']:>7.2f}{ok:>4}")
    return "\n".join(lines)


def plot_scaling(cases: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweep = [c for c in cases if c["robot"] == "ridgeback_ur10"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (xkey, fixed, label) in zip(axes, [("humans", ("N", 10), "humans (N = 10)"),
                                               ("N", ("humans", 3), "horizon N (3 humans)")]):
        pts = sorted((c for c in sweep if c[fixed[0]] == fixed[1]), key=lambda c: c[xkey])
        backends = sorted({b for c in pts for b in c["backends"]})
        for b in backends:
            xs = [c[xkey] for c in pts if b in c["backends"]]
            med = [c["backends"][b]["median_ms"] for c in pts if b in c["backends"]]
            p95 = [c["backends"][b]["p95_ms"] for c in pts if b in c["backends"]]
            line, = ax.plot(xs, med, "o-", label=f"{b} median")
            ax.plot(xs, p95, "s--", color=line.get_color(), alpha=0.6, label=f"{b} p95")
        ax.axhline(DEADLINE_MS, color="gray", lw=0.8, ls=":", label="_deadline")
        ax.set_xlabel(label)
        ax.set_ylabel("full step, ms")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        if any(not ln.get_label().startswith("_") for ln in ax.get_lines()):
            ax.legend(fontsize=8)
    fig.suptitle("SM2ITH step time, ridgeback_ur10 (closed loop, 10 Hz)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plan(quick: bool, seeds: list[int] | None) -> list[dict]:
    """The cases to run: headline cases (reference and fast) and the scaling sweep."""
    main_seeds = seeds or ([0] if quick else [0, 1, 2])
    few = seeds or ([0] if quick else [0, 1])
    cases = [
        dict(kind="main", robot="ridgeback_ur10", humans=3, N=10, seeds=main_seeds, duration=None),
        dict(kind="main", robot="ridgeback_ur10", humans=8, N=10, seeds=few, duration=3.0 if quick else None),
        dict(kind="main", robot="stretch3", humans=3, N=10, seeds=few, duration=6.0 if quick else None),
    ]
    sweep_backends = ["sqp"] if quick else None
    sweep_duration = 2.5 if quick else 8.0
    for n in ([1, 2, 5] if quick else [1, 2, 4, 5, 6, 7]):
        cases.append(dict(kind="sweep", robot="ridgeback_ur10", humans=n, N=10, seeds=[0], duration=sweep_duration,
                          backends=sweep_backends))
    for N in (20, 30):
        cases.append(dict(kind="sweep", robot="ridgeback_ur10", humans=3, N=N, seeds=[0], duration=sweep_duration,
                          backends=sweep_backends))
    return cases


class _Shadowed:
    """A controller for :func:`sim.run` that also steps ``shadows`` (other controllers) on the same inputs."""

    def __init__(self, main: Controller, shadows: dict[str, Controller], record) -> None:
        self.main, self.shadows, self.record = main, shadows, record
        self.robot, self.config = main.robot, main.config

    def reset(self) -> None:
        self.main.reset()
        for c in self.shadows.values():
            c.reset()

    def step(self, state, humans, obstacles, tasks):
        out = self.main.step(state, humans, obstacles, tasks)
        self.record(state, humans, out, {k: c.step(state, humans, obstacles, tasks) for k, c in self.shadows.items()})
        return out


def kkt_stages_study(robot, n_humans: int, N: int, stages: list[int], seeds: list[int], duration: float | None,
                     backend: str = "sqp", warmup: int = 1, progress=None) -> dict:
    """What limiting the ORCA-KKT block to K stages costs and saves.

    The full-horizon controller drives the seeded scenario; a controller per K is stepped on the same
    states (open loop, its own warm starts). Per K: step time (median / p95), the predicted human positions'
    deviation from the full block's over the horizon (mean and max, m; present humans, steps where both
    solved), and the first-stage human velocity's deviation from the exact ORCA QP (max, m/s)."""
    from sm2ith.formulation import exact_first_reaction

    base = ControllerConfig(robot=robot.name, max_humans=max(n_humans, 1), max_obstacles=0, N=N, backend=backend,
                            step_budget=REALTIME_STEP_BUDGET_S)  # fmt: skip
    acc = {k: {"ms": [], "dev": [], "dev_max": [], "v0_err": []} for k in ["full", *map(str, stages)]}

    def record(state, humans, out, shadows):
        if not humans:
            return
        # the plan lists the humans nearest first (as the controller selects them)
        humans = sorted(humans, key=lambda h: float(np.linalg.norm(np.asarray(h.position, float) - state.q[:2])))
        exact = exact_first_reaction(robot, base, state.q, state.nu, humans)
        for key, o in [("full", out), *shadows.items()]:
            a = acc[key]
            a["ms"].append(o.stats.total_ms)
            if o.stats.fallback in ("none", "partial"):
                a["v0_err"].append(float(np.max(np.linalg.norm(o.plan.human_velocities[:, 0] - exact, axis=1))))
                if out.stats.fallback in ("none", "partial"):
                    d = np.linalg.norm(o.plan.humans - out.plan.humans, axis=2)
                    a["dev"].append(float(np.mean(d)))
                    a["dev_max"].append(float(np.max(d)))

    for seed in seeds:
        cfg_of = lambda K: base.replace(human_kkt_stages=K)  # noqa: E731
        main = Controller(base, robot=robot)
        shadows = {str(K): Controller(cfg_of(K), robot=robot) for K in stages}
        sim.run(_Shadowed(main, shadows, record), scenario(robot, n_humans, seed), duration=duration,
                progress=progress)
    rows = {}
    for key, a in acc.items():
        t = np.asarray(a["ms"][warmup:]) if len(a["ms"]) > warmup else np.full(1, np.nan)
        rows[key] = {"median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)),
                     "deadline_miss_pct": float(100 * np.mean(t > DEADLINE_MS)),
                     "human_dev_mean_m": float(np.mean(a["dev"])) if a["dev"] else float("nan"),
                     "human_dev_max_m": float(np.max(a["dev_max"])) if a["dev_max"] else float("nan"),
                     "v0_err_max_mps": float(np.max(a["v0_err"])) if a["v0_err"] else float("nan")}
    return {"robot": robot.name, "humans": n_humans, "N": N, "backend": backend, "seeds": seeds, "stages": rows}


def format_stages(study: dict) -> str:
    head = f"{'K':>5}{'median':>8}{'p95':>8}{'>100ms':>8}{'dev mean m':>12}{'dev max m':>11}{'v0 err m/s':>12}"
    lines = [f"ORCA-KKT stages: {study['robot']}, {study['humans']} humans, N = {study['N']}, {study['backend']}",
             head, "-" * len(head)]
    for key, r in study["stages"].items():
        lines.append(f"{key:>5}{r['median_ms']:>8.1f}{r['p95_ms']:>8.1f}{r['deadline_miss_pct']:>7.1f}%"
                     f"{r['human_dev_mean_m']:>12.4f}{r['human_dev_max_m']:>11.4f}{r['v0_err_max_mps']:>12.2e}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.solver", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one seed, shorter runs, sweep on the fast backend only")
    ap.add_argument("--backends", nargs="+", default=[REFERENCE, "sqp"])
    ap.add_argument("--seeds", nargs="+", type=int, default=None)
    ap.add_argument("--out", default="runs/bench", help="folder for solver.json and solver_scaling.png")
    ap.add_argument("--warmup", type=int, default=1, help="steps left out of the timing at the start of each run")
    ap.add_argument("--only", choices=["main", "sweep"], default=None, help="run only these cases")
    ap.add_argument("--kkt-stages", nargs="+", type=int, default=None, metavar="K",
                    help="instead of the cases: the ORCA-KKT stage study (these K against the full horizon; "
                         "3 humans, N = 10, sqp) written to <out>/kkt_stages.json")
    ap.add_argument("--duration", type=float, default=None,
                    help="seconds per run, for every case (default: each case's own; runs end at the goal)")
    ap.add_argument("--robots", nargs="+", default=None, help="run only the cases of these robots")
    ap.add_argument("--qp-solver", choices=["auto", "dense", "sparse"], default=None,
                    help="the SQP's QP: condensed dense (DAQP), full-space sparse (PIQP), or by size (default)")
    ap.add_argument("--step-budget", type=float, default=None, metavar="S",
                    help="the SQP's wall-time budget per control step, s (default: SqpOptions'; 0: none)")
    ap.add_argument("--humans", nargs="+", type=int, default=None, help="run only the cases with these humans")
    ap.add_argument("--horizons", nargs="+", type=int, default=None, help="run only the cases with these N")
    args = ap.parse_args(argv)
    from sm2ith.backends import available_backends

    unknown = set(args.backends) - set(available_backends())
    if unknown:
        ap.error(f"unknown backends {sorted(unknown)}; known: {available_backends()}")
    from tqdm import tqdm

    import robots
    from sm2ith.backends.sqp import limit_blas_threads

    limit_blas_threads(1)  # the same process-wide BLAS setting for every backend
    if args.kkt_stages:
        robot = robots.get_robot("ridgeback_ur10")
        steps = int(round((args.duration or scenario(robot, 3, 0).duration) / 0.1)) * len(args.seeds or [0])
        with tqdm(total=steps, unit="step", file=sys.stderr) as bar:
            study = kkt_stages_study(robot, 3, 10, args.kkt_stages, args.seeds or [0], args.duration,
                                     progress=bar.update)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "kkt_stages.json").write_text(json.dumps(study, indent=2, allow_nan=True))
        print(format_stages(study))
        print(f"results: {out / 'kkt_stages.json'}")
        return 0
    todo = [c for c in plan(args.quick, args.seeds) if args.only in (None, c["kind"])
            and (args.robots is None or c["robot"] in args.robots)
            and (args.humans is None or c["humans"] in args.humans)
            and (args.horizons is None or c["N"] in args.horizons)]
    if args.duration is not None:
        todo = [dict(c, duration=args.duration) for c in todo]
    models = {name: robots.get_robot(name) for name in {c["robot"] for c in todo}}
    total = 0
    for c in todo:
        bks = [b for b in args.backends if c.get("backends") is None or b in c["backends"]]
        for seed in c["seeds"]:
            sc = scenario(models[c["robot"]], c["humans"], seed)
            total += int(round((c["duration"] or sc.duration) / 0.1)) * len(bks)
    sqp_options = None
    if args.qp_solver is not None or args.step_budget is not None:
        from sm2ith.backends.sqp import SqpOptions

        changes = {} if args.qp_solver is None else {"qp_solver": args.qp_solver}
        if args.step_budget is not None:
            changes["step_budget"] = args.step_budget if args.step_budget > 0 else None
        sqp_options = SqpOptions(**changes)
    cases = []
    started = time.time()
    with tqdm(total=total, unit="step", file=sys.stderr) as bar:
        for c in todo:
            bks = [b for b in args.backends if c.get("backends") is None or b in c["backends"]]
            bar.set_description(f"{c['robot']} {c['humans']}h N={c['N']}")
            runs = run_case(models[c["robot"]], c["humans"], c["N"], bks, c["seeds"], c["duration"], args.warmup,
                            progress=bar.update, sqp_options=sqp_options)
            cases.append({"kind": c["kind"], "robot": c["robot"], "humans": c["humans"], "N": c["N"],
                          "seeds": c["seeds"], "duration_s": c["duration"],
                          "backends": {b: {k: v for k, v in asdict(r).items() if k != "times_ms"}
                                       for b, r in runs.items()}})
        bar.total = bar.n
        bar.refresh()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"command": "python -m bench.solver " + " ".join(argv if argv is not None else sys.argv[1:]),
              "reference": REFERENCE, "deadline_ms": DEADLINE_MS,
              "sqp_options": None if sqp_options is None else asdict(sqp_options),
              "wall_s": round(time.time() - started, 1),
              "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "load_avg": list(os.getloadavg()) if hasattr(os, "getloadavg") else None},
              "cases": cases}
    (out / "solver.json").write_text(json.dumps(report, indent=2, allow_nan=True))
    print(format_table(cases))
    if any(c["kind"] == "sweep" for c in cases):
        plot_scaling(cases, out / "solver_scaling.png")
        print(f"scaling plot: {out / 'solver_scaling.png'}")
    print(f"results: {out / 'solver.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
