"""The lexicographic sequence (HTMPC): solve level 1..L, each constrained by the optimal errors above it.

A :class:`Hierarchy` holds the built levels and solvers of one task structure; it is built once
per (robot, config, task structures, backend) and cached in memory (:func:`get_hierarchy`).
Every level shares the same decision variables and the same leading constraints, so the primal
solution and the leading multipliers of level l warm-start level l+1 directly.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from sm2ith.backends import LIMIT_STATUSES, SolveResult, Solver, SolverBackend
from sm2ith.config import ControllerConfig
from sm2ith.formulation import LevelFormulation, build_level
from sm2ith.tasks import Task, task_cost_numeric


@dataclass
class WarmStart:
    """Initial guess for the first level: primal, bound multipliers, leading constraint multipliers."""

    w: np.ndarray
    lam_x: np.ndarray | None = None
    lam_g: np.ndarray | None = None


@dataclass
class LevelOutcome:
    level: int
    formulation: LevelFormulation
    result: SolveResult
    p: np.ndarray
    usable: bool
    violation: float
    errors: list[np.ndarray] = field(default_factory=list)
    task_costs: list[float] = field(default_factory=list)


@dataclass
class HierarchyResult:
    outcomes: list[LevelOutcome]

    @property
    def best(self) -> LevelOutcome | None:
        """The last usable level of the uninterrupted chain from the top (None: the first level failed)."""
        best = None
        for out in self.outcomes:
            if not out.usable:
                break
            best = out
        return best

    @property
    def complete(self) -> bool:
        return bool(self.outcomes) and all(o.usable for o in self.outcomes)


class Hierarchy:
    """Built levels (or the single weighted NLP) of one task structure, with their solvers."""

    def __init__(self, robot, config: ControllerConfig, tasks: Sequence[Task], backend: SolverBackend) -> None:
        self.robot = robot
        self.config = config
        self.structure = tuple(t.structure() for t in tasks)
        levels: list[int | None] = [None] if config.method == "weighted" else list(range(len(tasks)))
        self.levels: list[LevelFormulation] = [build_level(robot, config, tasks, lv) for lv in levels]
        self.backend = backend  # held, so a cache key made from id(backend) cannot be reused while cached
        self.solvers: list[Solver] = [build_solver(backend, lv) for lv in self.levels]
        self._g_fns = [ca.Function("g", [lv.nlp.w, lv.nlp.p], [lv.nlp.g]) for lv in self.levels]

    @property
    def first(self) -> LevelFormulation:
        return self.levels[0]

    def violation(self, index: int, w: np.ndarray, p: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> float:
        """Largest violation of any constraint or bound of level ``index`` at ``w``."""
        nlp = self.levels[index].nlp
        if not np.all(np.isfinite(w)):
            return float("inf")
        g = np.asarray(self._g_fns[index](w, p)).ravel()
        viol = [np.max(np.maximum(nlp.lbg - g, g - nlp.ubg), initial=0.0),
                np.max(np.maximum(lbw - w, w - ubw), initial=0.0)]
        return float(max(viol))

    def solve(self, common: dict[str, np.ndarray], task_values: Sequence[tuple[np.ndarray, np.ndarray]],
              tolerances: Sequence[float], warm: WarmStart, lbw: np.ndarray, ubw: np.ndarray,
              time_limit: float, max_violation: float, accept_unconverged: bool = False,
              max_levels: int | None = None) -> HierarchyResult:
        """Solve the levels in priority order; stop at the first level that fails.

        ``common``: values of the parameters every level has (x0, humans, obstacles...);
        ``task_values``: per task (references, weights); ``tolerances``: per task lexicographic tolerance.
        A level is *usable* if it converged (or, with ``accept_unconverged``, stopped on a budget) and its
        solution violates no constraint or bound by more than ``max_violation``. ``max_levels`` stops after
        that many levels (e.g. 1: the top-priority task only).
        """
        values = dict(common)
        for i, (ref, weights) in enumerate(task_values):
            values[f"ref{i}"] = ref
            values[f"w{i}"] = weights
        outcomes: list[LevelOutcome] = []
        w0, lam_x, lam_g = warm.w, warm.lam_x, warm.lam_g
        n_levels = len(self.levels) if max_levels is None else min(max_levels, len(self.levels))
        for index, (lv, solver) in enumerate(zip(self.levels[:n_levels], self.solvers[:n_levels])):
            nlp = lv.nlp
            p = nlp.pack_parameters({k: v for k, v in values.items() if k in nlp.parameters})
            lam_g0 = None
            if lam_g is not None:
                lam_g0 = np.zeros(nlp.g.numel())
                n = min(lam_g.size, lam_g0.size)
                lam_g0[:n] = lam_g[:n]
            res = solver.solve(w0, p, lam_x, lam_g0, time_limit, lbw, ubw)
            violation = self.violation(index, res.w, p, lbw, ubw)
            stopped = accept_unconverged and res.status in LIMIT_STATUSES
            usable = bool((res.success or stopped) and violation <= max_violation)
            out = LevelOutcome(index, lv, res, p, usable, violation)
            if usable:
                out.errors = [np.asarray(e) for e in lv.errors_fn.call([res.w, p])]
                out.task_costs = [task_cost_numeric(e, tv[1]) for e, tv in zip(out.errors, task_values)]
            outcomes.append(out)
            if not usable:
                break
            if lv.level is not None:
                e_star = out.errors[lv.level][:, 1:]
                values[f"lexb{lv.level}"] = np.abs(e_star) + tolerances[lv.level]
            w0, lam_x, lam_g = res.w, res.lam_x, res.lam_g
        return HierarchyResult(outcomes)


def build_solver(backend: SolverBackend, level: LevelFormulation) -> Solver:
    """``backend.build_level(level)`` when the backend exploits the formulation's structure (e.g. the cost's
    least-squares form, the human block), else the plain ``backend.build(level.nlp)``."""
    build_level_solver = getattr(backend, "build_level", None)
    return build_level_solver(level) if callable(build_level_solver) else backend.build(level.nlp)


_CACHE: dict[tuple, Hierarchy] = {}
_LOCK = threading.Lock()


def get_hierarchy(robot, config: ControllerConfig, tasks: Sequence[Task], backend: SolverBackend,
                  backend_key: object | None = None) -> Hierarchy:
    """The cached :class:`Hierarchy` for this robot, config structure, task structure and backend."""
    key = (robot.name, repr(config.structure_key()), tuple(t.structure() for t in tasks),
           backend.name if backend_key is None else backend_key)
    with _LOCK:
        hier = _CACHE.get(key)
        if hier is None or (backend_key is not None and hier.backend is not backend):
            hier = Hierarchy(robot, config, tasks, backend)
            _CACHE[key] = hier
        return hier


def clear_cache() -> None:
    with _LOCK:
        _CACHE.clear()
