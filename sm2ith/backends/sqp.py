"""A real-time backend: reduced-space Gauss-Newton SQP with a dense active-set QP (DAQP), IPOPT as fallback.

Per level (see :mod:`sm2ith.backends.reduced` for the split of the NLP):

1. *Restore*: solve the equalities for the dependent variables (robot states, the humans' ORCA-KKT
   block), the inputs and CBF slacks held — stage by stage (:mod:`sm2ith.backends.staged`: the robot
   rollout, then each stage's independent ORCA problems by batched Newton, exactly where Newton stalls),
   or by Newton on the whole block (``staged_restoration``). From the controller's warm start (previous solution
   shifted, robot rolled out) this is exactly the humans' ORCA rollout along the robot's warm-start
   trajectory, so the backend tells the controller it needs no numeric rollout of its own
   (``handles_human_warm_start``).
2. *Iterate*: linearize at the restored point; condense with the sensitivity ``Z = -E_S^{-1} E_V`` to a
   QP in the independent variables only (~120 for 3 humans), with the Gauss-Newton Hessian of the cost's
   least-squares form; solve it with DAQP (dual active set) on a working set of rows — those near their
   bounds and those active in the previous iteration — grown until its solution violates no row (so it
   is the full QP's solution); backtrack with a (cost, infeasibility) filter, every trial point restored
   onto the equalities (chord Newton); a trial the linearization error leaves outside the DT-CBF rows is
   judged again with its CBF slacks lifted onto them (``lift_trial_slacks``).
   For long horizons (``qp_solver``, chosen by size) the same QP is solved in the full space instead: every
   variable, the linearized equalities as constraints, PIQP's sparse interior point with its multistage
   KKT factorization on the variables in stage order -- no dense sensitivity is formed.
3. *Check*: converged when the QP step is below ``step_tol`` / ``slack_step_tol`` and the inequalities hold to
   ``violation_tol``.

Real-time discipline (``step_budget``): the levels of one control step share a wall-time budget (the first
level's solve starts its clock; the first level may use ``first_level_share`` of it). No iteration or
line-search trial is started that is predicted to end past the level's deadline. When the budget (or
``max_iter``) stops the iteration, the iterate is returned if it is *feasible* -- the equalities restored,
every inequality and bound within ``violation_tol``, and its CBF slacks optimized by at least one step (or
no larger than the initial guess's) -- as a budget stop: ``Maximum_WallTime_Exceeded`` /
``Maximum_Iterations_Exceeded``, ``success=False``, :attr:`SqpResult.budget_stop`, which the hierarchy
executes with ``accept_unconverged`` and reports as not converged. Every solve starts feasible: after the
restoration the CBF slacks are lifted to the least values satisfying their rows, and the line search's
feasibility band keeps later iterates feasible. An infeasible iterate goes to IPOPT (warm-started from the
best iterate and the multiplier estimates) only while the budget lasts; after it the level fails and the
controller's own fallbacks (shifted plan, rescue re-plan, braking) take over. :attr:`SqpSolver.counters`
and :class:`SqpResult` tell how each solve ended.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import daqp
import numpy as np
import scipy.sparse as sp

from sm2ith.backends import SolveResult
from sm2ith.backends.ipopt import IpoptBackend
from sm2ith.backends.reduced import INDEPENDENT_VARIABLES, Linearization, ReducedNlp, StructureError

_INF = 1e30
_TIMED_OUT = object()  # the line search ran out of time


@dataclass(frozen=True)
class SqpOptions:
    """Tuning of the real-time SQP (defaults measured on the Ridgeback-UR10 crossing scenarios)."""

    max_iter: int = 8
    """SQP iterations per level before the fallback."""
    step_tol: float = 1e-2
    """Converged when the QP step's largest input entry (an acceleration, m/s^2 or rad/s^2) is below this, its
    largest CBF-slack entry below ``slack_step_tol`` and no row is violated by more than ``violation_tol``.
    An input step of 0.01 changes the first period's velocity by 1 mm/s and its position by 0.05 mm, and the
    next control step plans again. Measured (Ridgeback, 3 humans, 3 seeds): 1e-3 -> 1e-2 cut the median step
    18.7 -> 16.7 ms at the same EE error (1.22 / 1.18 mm; IPOPT 1.17 mm)."""
    slack_step_tol: float = 1e-3
    """Largest CBF-slack entry (m) of a converged QP step."""
    violation_tol: float = 1e-4
    """Largest violation of an inequality or bound of a converged (or executable) iterate (IPOPT's
    ``constr_viol_tol``)."""
    stop_before_short_step: bool = True
    """Converged as soon as the QP step is that short at a feasible iterate, without taking it (no line search
    for it). Measured at ``step_tol`` 1e-2 (Ridgeback, 3 humans): median step 16.7 -> 15.2 ms, EE error
    1.18 / 1.23 mm. Both together on the Stretch 3 (3 humans): 23.1 -> 17.2 ms, EE error 3.21 / 3.20 mm."""
    filter_weight: float = 1e3
    """Cost increase the line search tolerates per unit of infeasibility removed (the CBF slacks' l1
    price)."""
    equality_tol: float = 1e-9
    """Residual to which the restoration solves the equalities (dynamics, ORCA-KKT)."""
    equality_tol_converged: float = 1e-6
    """Largest equality residual of a converged iterate (full-space steps: ``feasible_iterates`` off)."""
    feasible_iterates: bool = True
    """Restore every iterate onto the equalities (reduced-space SQP); off: plain full-space steps on the
    linearized equalities (the equality residual joins the merit function)."""
    newton_iter: int = 40
    chord_iter: int = 4
    """Restoration of a line-search trial point: chord steps with the iterate's factorization first."""
    screen_margin: float | None = 0.05
    """The QP starts from the rows within this distance of their bounds (and those active in the previous
    iteration); rows its solution violates are added and it is solved again (``working_set_rounds``), so
    the result is the full QP's. None: all rows from the start."""
    working_set_rounds: int = 8
    regularization: float = 1e-8
    min_step: float = 1.0 / 64
    """Smallest line-search step before the iteration is declared stuck."""
    fallback: Literal["ipopt", "ipopt-if-infeasible", "none"] = "ipopt-if-infeasible"
    """When not converged within ``max_iter`` (or the budget): ``ipopt`` re-solves with IPOPT from the best
    iterate; ``ipopt-if-infeasible`` does so only if the iterate violates a constraint, else returns it as a
    budget stop (``Maximum_Iterations_Exceeded`` / ``Maximum_WallTime_Exceeded``, :attr:`SqpResult.budget_stop`,
    which the hierarchy executes only with ``accept_unconverged``, exactly as it treats IPOPT's own budget
    stops); ``none`` always returns the iterate. Once the step budget is spent IPOPT is never called: an
    infeasible iterate then fails the level (``Sqp_Failed (time limit, infeasible)``) and the controller's own
    fallbacks (shifted plan, rescue, braking) take over."""
    step_budget: float | None = 0.075
    """Wall time (s) for all levels of one control step (real-time iteration discipline): the first level's
    solve starts the step's clock (shared by the backend's solvers), level i of L may run until
    ``level_share(i, L)`` of it. No iteration is started (and no line-search trial after the first) that is
    predicted to end past the level's deadline, from the running mean of this solver's iteration times.
    None: no budget (only the hierarchy's ``time_limit`` per level)."""
    first_level_share: float = 0.6
    """Fraction of ``step_budget`` the first (highest-priority) level may use; the last level may use all of
    it, levels in between linearly."""
    lift_slacks: bool = True
    """Start every solve from a feasible point: after the restoration, raise each CBF slack to the least
    value that satisfies its DT-CBF rows (they are linear in it with coefficient 1, checked when built), so
    the line search's feasibility band keeps every iterate feasible."""
    lift_trial_slacks: bool = True
    """Second-order correction of a line-search trial, for free: a trial whose DT-CBF rows the step's
    linearization error left violated (outside the feasibility band) gets its CBF slacks lifted onto those
    rows (no equality holds a slack, so nothing is restored) and is judged again. Measured (3 humans, closed
    loop): without it the first level crawled at step lengths of 1/16 while people crossed (p95 50 -> 38 ms;
    8 humans: 12.7 % -> 0.7 % of steps over 100 ms)."""
    budget_slack_tol: float = 5e-3
    """A budget stop is returned only if its largest CBF slack (m) is at most this or the largest slack of the
    solve's initial guess (the previous plan's): lifted slacks make any plan satisfy its softened DT-CBF rows,
    and an unconverged iterate still leaning on them (measured: slacks of 1-4 cm where the converged plan has
    none, i.e. less clearance) is not executed -- the first level then iterates on to the end of the step
    budget, and failing that, the solve counts as infeasible (the controller's fallbacks). Such an iterate is
    reported (``SqpResult.slack_refused``): when braking would violate the barrier too, as in a crowd, the
    controller executes it rather than brake."""
    qp_iter_limit: int = 2000
    qp_solver: Literal["auto", "dense", "sparse"] = "auto"
    """``dense``: the condensed QP in the independent variables (dense sensitivity ``Z``, DAQP); ``sparse``:
    the full-space QP (every variable, the linearized equalities as constraints) with PIQP's sparse
    interior-point solver, which exploits the stage structure instead of condensing it away; ``auto``: sparse
    from ``sparse_min_horizon`` stages on. Both solve the same QP (same step)."""
    sparse_min_horizon: int = 25
    """Measured (3 humans, closed loop): at N = 20 the dense path is faster (median 166 vs 236 ms per step),
    at N = 30 the sparse one has the lower p95 (934 vs 1181 ms) at a similar median (PIQP needs ~20
    interior-point iterations of a ~6000-row KKT system; DAQP's warm working sets stay competitive)."""
    compile: tuple[str, ...] = ()
    """Evaluators to compile with gcc, cached on disk (:mod:`sm2ith.backends.codegen`; interpreted when no
    compiler is found): any of ``"equalities"``, ``"merit"``, ``"linearize"``. Off by default: measured on
    the 3-human crossing it changed the median step by < 0.5 ms, while a first build compiles for 1-2
    minutes (``"linearize"``: several)."""
    staged_restoration: Literal["fallback", "always", "off"] = "always"
    """Stage-wise restoration (:mod:`sm2ith.backends.staged`: robot rollout, then each stage's ORCA problems
    one by one, exactly where Newton stalls): ``fallback`` when ``staged_newton_iter`` whole-block Newton
    iterations do not restore an iterate, ``always`` instead of them, ``off`` never (IPOPT then takes over)."""
    staged_newton_iter: int = 6
    blas_threads: int | None = 1
    """Process-wide BLAS thread limit applied when a solver is built (threadpoolctl): the QPs' dense
    algebra is small, and multi-threaded BLAS on a shared machine costs 10x more than it saves.
    None: leave BLAS alone."""


    def __post_init__(self) -> None:
        if self.step_budget is not None and not self.step_budget > 0:
            raise ValueError(f"SqpOptions.step_budget = {self.step_budget!r}: must be None or > 0 (seconds)")
        if not 0.0 < self.first_level_share <= 1.0:
            raise ValueError(f"SqpOptions.first_level_share = {self.first_level_share!r}: must be in (0, 1]")
        if self.qp_solver not in ("auto", "dense", "sparse"):
            raise ValueError(f"SqpOptions.qp_solver = {self.qp_solver!r}: must be 'auto', 'dense' or 'sparse'")
        if self.fallback not in ("ipopt", "ipopt-if-infeasible", "none"):
            raise ValueError(f"SqpOptions.fallback = {self.fallback!r}: must be 'ipopt', 'ipopt-if-infeasible' "
                             "or 'none'")


@dataclass
class SqpResult(SolveResult):
    """A :class:`SolveResult` that also says how the SQP ended."""

    sqp_iterations: int = 0
    converged: bool = False
    fallback: str = ""
    """'' (the SQP converged, or stopped on a budget), or why IPOPT was called ('not converged', 'qp failed',
    ...)."""
    budget_stop: bool = False
    """Not converged, but the returned iterate is feasible (equalities restored, every inequality and bound
    within ``violation_tol``): stopped on the iteration limit or the step's wall-time budget."""
    slack_refused: float | None = None
    """Not converged and refused only by the slack rule (``budget_slack_tol``): the iterate satisfies every
    equality and inequality, but leans on this much CBF slack (m). The controller may still execute it when
    braking would be worse (see ``Controller._fallback``). None: not such an iterate."""
    timings: dict = field(default_factory=dict)


@dataclass
class _Qp:
    """``min 1/2 d'Hd + g'd  s.t.  lower <= A d <= upper, lower_V <= d <= upper_V``; the rows of ``A`` are the
    inequalities (``n_G``) then the bounds of the dependent variables ``rows_S`` (indices into S)."""

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    lower_V: np.ndarray
    upper_V: np.ndarray
    n_G: int
    rows_S: np.ndarray
    dS0: np.ndarray  # the dependent variables' step that restores the linearized equalities alone


@dataclass
class _SparseQp:
    """``min 1/2 x'Px + c'x  s.t.  Ax = b, h_l <= Gx <= h_u, x_l <= x <= x_u`` in ``x = (dS, dV)``; ``P`` upper
    triangular; ``rows_S``: the dependent variables with a finite bound."""

    P: sp.csc_matrix
    c: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    G: sp.csc_matrix
    h_l: np.ndarray
    h_u: np.ndarray
    x_l: np.ndarray
    x_u: np.ndarray
    n_G: int
    rows_S: np.ndarray


@dataclass
class _Point:
    """An iterate with its cost, inequality values and equality residuals."""

    w: np.ndarray
    f: float
    G: np.ndarray
    E: np.ndarray


class StepClock:
    """The wall-time budget of one control step, shared by the solvers of a backend's levels: the first
    level's solve starts it (see :attr:`SqpOptions.step_budget`)."""

    STALE = 1.0
    """A clock started longer ago than this (s) belongs to an earlier step (e.g. a lower level solved on its
    own): the solve starts a fresh one."""

    def __init__(self) -> None:
        self.start: float | None = None

    def begin(self, now: float) -> None:
        self.start = now

    def started(self, now: float) -> float:
        if self.start is None or now - self.start > max(self.STALE, 0.0):
            self.start = now
        return self.start


def level_share(index: int, n_levels: int, first: float) -> float:
    """Fraction of the step budget spent by the end of level ``index`` (0-based) of ``n_levels``."""
    if n_levels <= 1 or index >= n_levels - 1:
        return 1.0
    return first + (1.0 - first) * index / (n_levels - 1)


class SqpSolver:
    """The reduced-space SQP for one level's NLP (see the module docstring).

    ``level_index`` / ``n_levels`` place the level in its hierarchy, ``clock`` is the step clock it shares
    with the other levels' solvers (for :attr:`SqpOptions.step_budget`); ``human_stages``: the stages of the
    human block (K; None: the horizon), to order a sparse QP's variables by stage."""

    def __init__(self, nlp, residuals, options: SqpOptions, fallback=None,
                 independent: tuple[str, ...] = INDEPENDENT_VARIABLES, level_index: int = 0, n_levels: int = 1,
                 clock: StepClock | None = None, human_stages: int | None = None) -> None:
        self.nlp = nlp
        self.options = options
        self.reduced = ReducedNlp(nlp, residuals, independent, options.compile)
        self.fallback_solver = fallback
        self.level_index, self.n_levels = int(level_index), int(n_levels)
        self.clock = clock if clock is not None else StepClock()
        self.counters = {"solves": 0, "converged": 0, "fallbacks": 0, "fallback_success": 0, "iterations": 0,
                         "budget_stops": 0, "late_failures": 0, "slack_corrections": 0}
        """``budget_stops``: unconverged but feasible iterates returned; ``late_failures``: infeasible when the
        step budget ran out (failed without IPOPT, the controller's fallbacks take over); ``slack_corrections``:
        line-search trials accepted after lifting their CBF slacks (:attr:`SqpOptions.lift_trial_slacks`)."""
        self.trace: list | None = None
        """Set to a list to record one dict per SQP iteration (step, violation, line-search step...)."""
        self._iteration_s: float | None = None  # running mean of one iteration's wall time (budget planning)
        self._v_is_slack = np.isin(self.reduced.V, self.reduced.slack_idx)  # which QP variables are CBF slacks
        horizon = int(nlp.variables["u"].shape[1]) if "u" in nlp.variables else 0
        self.sparse = options.qp_solver == "sparse" or (options.qp_solver == "auto"
                                                        and horizon >= options.sparse_min_horizon)
        """Full-space sparse QPs (PIQP) instead of condensed dense ones (see :attr:`SqpOptions.qp_solver`)."""
        if self.sparse:  # the QP's variables (dependent, then independent) in stage order, for PIQP's KKT solver
            stages = variable_stages(nlp, horizon, human_stages)[np.concatenate([self.reduced.S, self.reduced.V])]
            self._stage_order = np.argsort(stages, kind="stable")

    # ------------------------------------------------------------------ public
    def deadline(self, t0: float, time_limit: float | None) -> float:
        """When this solve must stop: the hierarchy's ``time_limit`` and this level's share of the step budget."""
        opts = self.options
        deadline = t0 + (float("inf") if time_limit is None else float(time_limit))
        if opts.step_budget is not None:
            if self.level_index == 0:
                self.clock.begin(t0)
            start = self.clock.started(t0)
            share = level_share(self.level_index, self.n_levels, opts.first_level_share)
            deadline = min(deadline, start + float(opts.step_budget) * share)
        return deadline

    def _step_end(self, t0: float) -> float:
        """When the whole step budget ends (inf without one)."""
        if self.options.step_budget is None:
            return float("inf")
        return self.clock.started(t0) + float(self.options.step_budget)

    def solve(self, w0, p, lam_x0=None, lam_g0=None, time_limit=None, lbw=None, ubw=None) -> SqpResult:
        t0 = time.perf_counter()
        opts, red, nlp = self.options, self.reduced, self.nlp
        deadline = self.deadline(t0, time_limit)
        lbw = nlp.lbw if lbw is None else np.asarray(lbw, dtype=float)
        ubw = nlp.ubw if ubw is None else np.asarray(ubw, dtype=float)
        p = np.asarray(p, dtype=float)
        self.counters["solves"] += 1
        timings = {"restore": 0.0, "linearize": 0.0, "qp": 0.0, "line_search": 0.0}

        w = np.array(w0, dtype=float, copy=True)
        w[red.V] = np.clip(w[red.V], lbw[red.V], ubw[red.V])
        slack_cap = max(opts.budget_slack_tol, float(np.max(w[red.slack_idx], initial=0.0)))
        tic = time.perf_counter()
        w, ok, _ = red.restore(w, p, opts.equality_tol, opts.newton_iter)
        timings["restore"] += time.perf_counter() - tic
        if not ok and opts.feasible_iterates:
            return self._fall_back("restoration failed", np.asarray(w0, float), p, lam_x0, lam_g0, lbw, ubw,
                                   t0, deadline, 0, timings)
        point = _Point(w, *red.merit_terms(w, p))
        if opts.lift_slacks and red.can_lift_slacks:
            lifted = red.lift_slacks(point.w, point.G, ubw)
            if lifted is not None:
                point = _Point(lifted, *red.merit_terms(lifted, p))
        lam_x, lam_g, active = None, None, None
        it, converged, why = 0, False, "not converged"
        min_iter = 1 if self.level_index == 0 else 0  # the safety-critical first level always iterates
        step_end = self._step_end(t0)
        while it < opts.max_iter:
            now = time.perf_counter()
            # the first level may run on to the end of the step budget while its iterate is not executable
            level_end = deadline if self.level_index or self._executable(point, lbw, ubw, slack_cap) else max(
                deadline, step_end)
            if it >= min_iter and (now > level_end or (self._iteration_s is not None
                                                       and now + self._iteration_s > level_end)):
                why = "time limit"
                break
            it += 1
            tic = time.perf_counter()
            lin = red.linearize(point.w, p, sensitivity=not self.sparse)
            timings["linearize"] += time.perf_counter() - tic
            if lin is None:
                why = "singular equalities"
                break
            tic = time.perf_counter()
            if self.sparse:
                qp = self._full_qp(lin, point.w, lbw, ubw)
                dS, d, lam, ok = self._solve_sparse_qp(qp)
                slope = float(lin.grad[red.S] @ dS + lin.grad[red.V] @ d)
            else:
                qp = self._reduced_qp(lin, point.w, lbw, ubw)
                d, lam, ok = self._solve_qp(qp, active)
                dS = lin.Z @ d + qp.dS0
                slope = float(qp.g @ d)
            timings["qp"] += time.perf_counter() - tic
            if not ok:
                why = "qp failed"
                break
            lam_x, lam_g = self._multipliers(lin, qp, lam)
            active = np.flatnonzero(lam[red.n_V:] != 0.0)
            step = float(np.max(np.abs(d), initial=0.0))
            short = self._short(d)
            if opts.stop_before_short_step and short and self._feasible(point, lbw, ubw):
                converged = True  # stationary and feasible here: the short step is not taken
                break
            tic = time.perf_counter()
            accepted = self._line_search(slope, dS, d, point, p, lbw, ubw, lin.lu, level_end)
            timings["line_search"] += time.perf_counter() - tic
            elapsed = time.perf_counter() - now
            self._iteration_s = elapsed if self._iteration_s is None else 0.7 * self._iteration_s + 0.3 * elapsed
            if accepted is _TIMED_OUT:
                why = "time limit"
                break
            if accepted is None:
                if short and self._feasible(point, lbw, ubw):
                    converged = True  # no progress possible, but already stationary and feasible
                else:
                    why = "line search failed"
                break
            point, alpha = accepted
            if self.trace is not None:
                self.trace.append({"it": it, "step": step, "alpha": alpha, "f": point.f,
                                   "active_rows": int(active.size), "viol": red.violation(point.G, point.w, lbw, ubw),
                                   "eq": float(np.max(np.abs(point.E), initial=0.0))})
            if short and self._feasible(point, lbw, ubw):
                converged = True
                break
        w, f = point.w, point.f
        self.counters["iterations"] += it
        feasible = why != "singular equalities" and self._executable(point, lbw, ubw, slack_cap)
        late = why == "time limit" or time.perf_counter() > deadline
        if not converged and opts.fallback != "none" and not (opts.fallback == "ipopt-if-infeasible" and feasible):
            if not late and self.fallback_solver is not None:
                return self._fall_back(why, w, p, lam_x if lam_x is not None else lam_x0,
                                       lam_g if lam_g is not None else lam_g0, lbw, ubw, t0, deadline, it, timings)
            if not feasible:
                self._failed_late()
                why = f"{why}, infeasible"
        budget_stop = not converged and feasible
        slack_refused = None
        if not converged and not feasible and why != "singular equalities" and self._feasible(point, lbw, ubw):
            slack_refused = float(np.max(point.w[red.slack_idx], initial=0.0))
        if converged:
            self.counters["converged"] += 1
        elif budget_stop:
            self.counters["budget_stops"] += 1
        status = "Solve_Succeeded" if converged else (
            ("Maximum_WallTime_Exceeded" if why == "time limit" else "Maximum_Iterations_Exceeded")
            if budget_stop or why in ("time limit", "not converged") else f"Sqp_Failed ({why})")
        n_g = int(nlp.g.numel())
        return SqpResult(w=w, lam_x=np.zeros(red.n_w) if lam_x is None else lam_x,
                         lam_g=np.zeros(n_g) if lam_g is None else lam_g, cost=f, status=status,
                         success=converged, iterations=it, solve_ms=(time.perf_counter() - t0) * 1e3,
                         sqp_iterations=it, converged=converged, fallback="", budget_stop=budget_stop,
                         slack_refused=slack_refused, timings=_ms(timings))

    def _short(self, d: np.ndarray) -> bool:
        """Whether the QP step ``d`` (independent variables) is below the step tolerances."""
        opts, slack = self.options, self._v_is_slack
        return bool(np.max(np.abs(d[~slack]), initial=0.0) <= opts.step_tol
                    and np.max(np.abs(d[slack]), initial=0.0) <= opts.slack_step_tol)

    def _failed_late(self) -> None:
        self.counters["late_failures"] += 1

    def _executable(self, point: _Point, lbw: np.ndarray, ubw: np.ndarray, slack_cap: float) -> bool:
        """Whether an unconverged iterate may be executed: feasible, and its CBF slacks no larger than
        ``slack_cap`` (see :attr:`SqpOptions.budget_slack_tol`)."""
        return (self._feasible(point, lbw, ubw)
                and float(np.max(point.w[self.reduced.slack_idx], initial=0.0)) <= slack_cap)

    def _feasible(self, point: _Point, lbw: np.ndarray, ubw: np.ndarray) -> bool:
        opts = self.options
        return (self.reduced.violation(point.G, point.w, lbw, ubw) <= opts.violation_tol
                and float(np.max(np.abs(point.E), initial=0.0)) <= opts.equality_tol_converged)

    # ------------------------------------------------------------------ QP
    def _reduced_qp(self, lin: Linearization, w: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> _Qp:
        """The condensed QP in the independent variables: Gauss-Newton Hessian, every inequality row."""
        red, opts = self.reduced, self.options
        Z, dS0 = lin.Z, lin.dS0
        S, V = w[red.S] + dS0, w[red.V]
        Jr = red.patterns["r_V"].add_to(lin.Jr_S @ Z, lin.Jr_V.data)
        H = Jr.T @ Jr
        H[np.diag_indices_from(H)] += opts.regularization
        g = lin.grad[red.V] + Z.T @ lin.grad[red.S] + Jr.T @ (lin.Jr_S @ dS0)
        G0 = lin.G + lin.JG_S @ dS0
        lbS, ubS = lbw[red.S], ubw[red.S]
        bounded = np.flatnonzero(np.isfinite(lbS) | np.isfinite(ubS))
        A = np.empty((G0.size + bounded.size, red.n_V))
        A[:G0.size] = lin.JG_S @ Z
        red.patterns["G_V"].add_to(A[:G0.size], lin.JG_V.data)
        A[G0.size:] = Z[bounded]
        lower = np.concatenate([red.lbG - G0, lbS[bounded] - S[bounded]])
        upper = np.concatenate([red.ubG - G0, ubS[bounded] - S[bounded]])
        return _Qp(H, g, A, np.maximum(lower, -_INF), np.minimum(upper, _INF),
                   np.maximum(lbw[red.V] - V, -_INF), np.minimum(ubw[red.V] - V, _INF), G0.size, bounded, dS0)

    def _solve_qp(self, qp: _Qp, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, bool]:
        """DAQP on a working set of rows (those near their bounds, and ``keep``), grown by the rows the
        solution violates until none is (the QP's solution, at a fraction of the rows' setup cost)."""
        opts = self.options
        n = qp.H.shape[0]
        near = np.minimum(-qp.lower, qp.upper) <= (np.inf if opts.screen_margin is None else opts.screen_margin)
        if keep is not None:
            near[keep] = True
        rows = np.flatnonzero(near)
        for _ in range(opts.working_set_rounds):
            A = qp.A[rows]
            x, _fval, flag, info = daqp.solve(qp.H, qp.g, A, np.concatenate([qp.upper_V, qp.upper[rows]]),
                                              np.concatenate([qp.lower_V, qp.lower[rows]]),
                                              iter_limit=opts.qp_iter_limit)
            if flag not in (1, 2) or not np.all(np.isfinite(x)):
                return np.zeros(n), np.zeros(n + qp.A.shape[0]), False
            pred = qp.A @ x
            out = np.flatnonzero((pred < qp.lower - 1e-9) | (pred > qp.upper + 1e-9))
            out = out[~near[out]]
            if out.size == 0:
                break
            near[out] = True
            rows = np.flatnonzero(near)
        else:
            return np.zeros(n), np.zeros(n + qp.A.shape[0]), False
        lam = np.zeros(n + qp.A.shape[0])
        lam_qp = np.asarray(info["lam"])
        lam[:n] = lam_qp[:n]
        lam[n + rows] = lam_qp[n:]
        return np.asarray(x), lam, True

    def _full_qp(self, lin: Linearization, w: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> _SparseQp:
        """The same QP as :meth:`_reduced_qp`, in every variable (ordered dependent, then independent): the
        linearized equalities stay constraints, so all its matrices keep the stages' sparsity."""
        red, opts = self.reduced, self.options
        Jr = sp.hstack([lin.Jr_S, lin.Jr_V], format="csc")
        P = (Jr.T @ Jr + opts.regularization * sp.identity(red.n_w, format="csc")).tocsc()
        c = np.concatenate([lin.grad[red.S], lin.grad[red.V]])
        A = sp.hstack([lin.JE_S, lin.JE_V], format="csc")
        G = sp.hstack([lin.JG_S, lin.JG_V], format="csc")
        order = np.concatenate([red.S, red.V])
        lbS = lbw[red.S]
        bounded = np.flatnonzero(np.isfinite(lbS) | np.isfinite(ubw[red.S]))
        return _SparseQp(P=sp.triu(P, format="csc"), c=c, A=A, b=-(lin.E - red.lbE), G=G, h_l=red.lbG - lin.G,
                         h_u=red.ubG - lin.G, x_l=lbw[order] - w[order], x_u=ubw[order] - w[order],
                         n_G=int(lin.G.size), rows_S=bounded)

    def _solve_sparse_qp(self, qp: _SparseQp) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """PIQP (sparse interior point) on the full-space QP: (dS, dV, duals in the dense layout, ok)."""
        import piqp

        red = self.reduced
        n_S, n_V = red.n_S, red.n_V
        order = self._stage_order  # position i of PIQP's variables holds QP variable order[i]
        solver = piqp.SparseSolver()
        solver.settings.verbose = False
        solver.settings.eps_abs, solver.settings.eps_rel = 1e-9, 1e-10
        solver.settings.max_iter = self.options.qp_iter_limit
        solver.settings.kkt_solver = piqp.KKTSolver.sparse_multistage  # block-banded KKT in stage order
        P = qp.P + sp.triu(qp.P, k=1, format="csc").T  # symmetric, permuted, upper part again
        solver.setup(sp.triu(P[order][:, order], format="csc"), qp.c[order], qp.A[:, order].tocsc(), qp.b,
                     qp.G[:, order].tocsc(), qp.h_l, qp.h_u, qp.x_l[order], qp.x_u[order])
        status = solver.solve()
        res = solver.result
        x = np.empty(red.n_w)
        x[order] = np.asarray(res.x)
        lam = np.zeros(n_V + qp.n_G + qp.rows_S.size)
        if status != piqp.PIQP_SOLVED or not np.all(np.isfinite(x)):
            return np.zeros(n_S), np.zeros(n_V), lam, False
        z_bound = np.empty(red.n_w)
        z_bound[order] = np.asarray(res.z_bu) - np.asarray(res.z_bl)  # CasADi's signs: + upper active, - lower
        lam[:n_V] = z_bound[n_S:]
        lam[n_V:n_V + qp.n_G] = np.asarray(res.z_u) - np.asarray(res.z_l)
        lam[n_V + qp.n_G:] = z_bound[:n_S][qp.rows_S]
        return x[:n_S], x[n_S:], lam, True

    def _multipliers(self, lin: Linearization, qp: _Qp, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full-space multiplier estimates (CasADi's signs) from the QP's duals; the equalities' by adjoint."""
        red = self.reduced
        n_V, n_G = red.n_V, qp.n_G
        lam_x = np.zeros(red.n_w)
        lam_x[red.V] = lam[:n_V]
        lam_x[red.S[qp.rows_S]] = lam[n_V + n_G:]
        lam_in = lam[n_V:n_V + n_G]
        rhs = lin.grad[red.S] + lin.JG_S.T @ lam_in + lam_x[red.S]
        lam_g = np.zeros(int(self.nlp.g.numel()))
        lam_g[red.ineq] = lam_in
        lam_g[red.eq] = -lin.lu.solve(rhs, trans="T")
        return lam_x, lam_g

    # ------------------------------------------------------------------ globalization
    def _theta(self, pt: _Point, lbw: np.ndarray, ubw: np.ndarray) -> float:
        """Infeasibility of an iterate: largest violation of an inequality, a bound or an equality."""
        return max(self.reduced.violation(pt.G, pt.w, lbw, ubw), float(np.max(np.abs(pt.E), initial=0.0)))

    def _line_search(self, slope: float, dS: np.ndarray, d: np.ndarray, point: _Point, p: np.ndarray,
                     lbw: np.ndarray, ubw: np.ndarray, lu, deadline: float = float("inf")):
        """Backtracking with a two-entry filter (cost, infeasibility) against the current iterate.

        A trial is accepted if it decreases the cost along the QP step (Armijo) without leaving the
        feasibility band ``max(theta_0, violation_tol)``, or if it reduces the infeasibility without raising
        the cost by more than the infeasibility it removes (weighted by ``filter_weight``). With
        ``feasible_iterates`` every trial is first restored onto the equalities; one left outside the band by
        its DT-CBF rows is judged again with its CBF slacks lifted onto them (``lift_trial_slacks``). A trial
        after the first that would end past ``deadline`` (predicted from the last trial's cost) is not
        started: ``_TIMED_OUT``."""
        red, opts = self.reduced, self.options
        theta0 = self._theta(point, lbw, ubw)
        band = max(theta0, opts.violation_tol)
        slope = min(slope, 0.0)
        lift = opts.lift_trial_slacks and red.can_lift_slacks

        def acceptable(trial: _Point, theta: float) -> bool:
            descent = trial.f <= point.f + 1e-4 * alpha * slope + 1e-12 * abs(point.f) and theta <= band
            restoring = (theta <= (1 - 1e-4) * theta0
                         and trial.f <= point.f + opts.filter_weight * (theta0 - theta))
            return bool(np.isfinite(trial.f) and (descent or restoring))

        alpha, trial_s = 1.0, 0.0
        while alpha >= opts.min_step:
            started = time.perf_counter()
            if alpha < 1.0 and started + trial_s > deadline:
                return _TIMED_OUT
            w = point.w.copy()
            w[red.S] += alpha * dS
            w[red.V] = np.clip(w[red.V] + alpha * d, lbw[red.V], ubw[red.V])
            ok = True
            if opts.feasible_iterates:
                w, ok, _ = red.restore(w, p, opts.equality_tol, opts.newton_iter, lu=lu,
                                       chord_iter=opts.chord_iter)
            if ok:
                trial = _Point(w, *red.merit_terms(w, p))
                theta = self._theta(trial, lbw, ubw)
                accepted = acceptable(trial, theta)
                if not accepted and lift and theta > band:
                    # second-order correction for free: the step's linearization error left CBF rows
                    # violated; their slacks absorb it (no equality holds a slack: nothing to restore)
                    lifted = red.lift_slacks(trial.w, trial.G, ubw)
                    if lifted is not None:
                        trial = _Point(lifted, *red.merit_terms(lifted, p))
                        theta = self._theta(trial, lbw, ubw)
                        accepted = acceptable(trial, theta)
                        self.counters["slack_corrections"] += int(accepted)
                if accepted:
                    return trial, alpha
                if self.trace is not None:
                    self.trace.append({"trial": alpha, "f0": point.f, "f": trial.f, "slope": slope,
                                       "theta0": theta0, "theta": theta})
            trial_s = time.perf_counter() - started
            alpha *= 0.5
        return None

    def _fall_back(self, why: str, w: np.ndarray, p, lam_x, lam_g, lbw, ubw, t0: float, deadline: float,
                   iterations: int, timings: dict) -> SqpResult:
        """IPOPT from ``w`` (an infeasible or failed iterate) -- unless the deadline has passed (or there is no
        IPOPT): then a failed result, for the controller's fallbacks."""
        late = time.perf_counter() > deadline
        if late or self.fallback_solver is None or self.options.fallback == "none":
            if late:
                self._failed_late()
                why = f"{why}, infeasible"
            n_g = int(self.nlp.g.numel())
            return SqpResult(w=w, lam_x=np.zeros(self.reduced.n_w), lam_g=np.zeros(n_g), cost=float("nan"),
                             status=f"Sqp_Failed ({why})", success=False, iterations=iterations,
                             solve_ms=(time.perf_counter() - t0) * 1e3, sqp_iterations=iterations,
                             fallback=why, timings=_ms(timings))
        self.counters["fallbacks"] += 1
        # IPOPT's own (configured) wall-time limit: a solver instance per distinct limit would be rebuilt
        res = self.fallback_solver.solve(w, p, lam_x, lam_g, None, lbw, ubw)
        if res.success:
            self.counters["fallback_success"] += 1
        timings = _ms(timings)
        timings["fallback"] = res.solve_ms
        return SqpResult(w=res.w, lam_x=res.lam_x, lam_g=res.lam_g, cost=res.cost, status=res.status,
                         success=res.success, iterations=iterations + max(res.iterations, 0),
                         solve_ms=(time.perf_counter() - t0) * 1e3, sqp_iterations=iterations, converged=False,
                         fallback=why, timings=timings)


def variable_stages(nlp, N: int, human_stages: int | None = None) -> np.ndarray:
    """The stage of every variable of ``nlp`` (as :func:`sm2ith.controller.shift_blocks` reads the layout: a
    block whose column count is a multiple of its stage count holds groups of that many columns, one stage
    each; N stages, or ``human_stages`` for the human block); 0 for a block without stages."""
    from sm2ith.formulation import HUMAN_PREFIX

    stages = np.zeros(int(nlp.w.numel()), dtype=int)
    for name, blk in nlp.variables.items():
        n = human_stages if human_stages is not None and name.startswith(HUMAN_PREFIX) else N
        rows, cols = blk.shape
        col_stage = np.arange(cols) % n if n >= 1 and cols % n == 0 else np.zeros(cols, dtype=int)
        stages[blk.start:blk.start + blk.size] = np.repeat(col_stage[None, :], rows, axis=0).ravel(order="F")
    return stages


def limit_blas_threads(n: int | None) -> None:
    """Limit every BLAS library loaded in this process to ``n`` threads (None: no change)."""
    if n is not None:
        from threadpoolctl import threadpool_limits

        threadpool_limits(int(n), user_api="blas")


def _ms(timings: dict) -> dict:
    return {k: v * 1e3 for k, v in timings.items()}


@dataclass
class SqpBackend:
    """Builds :class:`SqpSolver` objects (each with an IPOPT fallback built from the same config)."""

    options: SqpOptions = field(default_factory=SqpOptions)
    fallback: IpoptBackend | None = None
    name: str = "sqp"
    handles_human_warm_start: bool = True
    """The solver's restoration re-solves the human block along the robot's warm start (see the module
    docstring): the controller then skips its numeric ORCA rollout, on warm and cold steps alike."""
    clock: StepClock = field(default_factory=StepClock)
    """The step clock shared by the solvers this backend builds (:attr:`SqpOptions.step_budget`)."""

    @classmethod
    def from_config(cls, config, options: SqpOptions | None = None) -> SqpBackend:
        """The backend for ``config``; without ``options``, the defaults with ``config.step_budget``."""
        if options is None:
            options = SqpOptions(step_budget=config.step_budget)
        return cls(options=options, fallback=IpoptBackend.from_config(config))

    def build_level(self, level) -> SqpSolver:
        """The solver of one built level (uses its cost residuals); IPOPT alone if the structure does not fit."""
        if level.cost_residuals is None:
            raise StructureError("SqpBackend.build_level: the level has no cost residuals")
        limit_blas_threads(self.options.blas_threads)
        fallback = self.fallback.build(level.nlp) if self.fallback is not None else None
        index, n_levels = (0, 1) if level.level is None else (int(level.level), len(level.tasks))
        human_stages = getattr(level.humans, "N", None) if level.humans is not None else None
        solver = SqpSolver(level.nlp, level.cost_residuals, self.options, fallback, level_index=index,
                           n_levels=n_levels, clock=self.clock, human_stages=human_stages)
        if self.options.staged_restoration != "off" and getattr(level, "stages", None) is not None:
            from sm2ith.backends.staged import StagedRestoration

            solver.reduced.use_staged(StagedRestoration(level, tol=0.1 * self.options.equality_tol),
                                      self.options.staged_restoration, self.options.staged_newton_iter)
        return solver

    def build(self, nlp) -> SqpSolver:
        """Build from a bare NLP: the cost must then be given as residuals, which a bare NLP lacks."""
        raise StructureError("SqpBackend needs the level's cost residuals: build it through "
                             "sm2ith.htmpc.build_solver (Hierarchy does) or call build_level")
