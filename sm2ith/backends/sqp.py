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
   onto the equalities (chord Newton).
3. *Check*: converged when the QP step is below ``step_tol`` and the inequalities hold to
   ``violation_tol``. If not converged within ``max_iter`` iterations (or the QP or the restoration
   fails), fall back to IPOPT warm-started from the best iterate and multiplier estimates, so quality
   never drops silently; :attr:`SqpSolver.counters` and :class:`SqpResult` tell how each solve ended.

Because every iterate satisfies the dynamics and the human block's KKT conditions, a budget stop
returns a consistent plan; only the inequalities (DT-CBF, self-collision, lexicographic, state bounds)
are then checked by the hierarchy.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import daqp
import numpy as np

from sm2ith.backends import SolveResult
from sm2ith.backends.ipopt import IpoptBackend
from sm2ith.backends.reduced import INDEPENDENT_VARIABLES, Linearization, ReducedNlp, StructureError

_INF = 1e30


@dataclass(frozen=True)
class SqpOptions:
    """Tuning of the real-time SQP (defaults measured on the Ridgeback-UR10 crossing scenarios)."""

    max_iter: int = 8
    """SQP iterations per level before the fallback."""
    step_tol: float = 1e-3
    """Converged when the QP step's largest entry (inputs, slacks) is below this..."""
    violation_tol: float = 1e-4
    """...and no inequality or bound is violated by more than this (IPOPT's ``constr_viol_tol``)."""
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
    fallback: Literal["ipopt", "ipopt-if-infeasible", "none"] = "ipopt"
    """When not converged within ``max_iter``: ``ipopt`` re-solves with IPOPT from the best iterate;
    ``ipopt-if-infeasible`` does so only if the iterate violates a constraint, else returns it as a budget
    stop (``Maximum_Iterations_Exceeded``, which the hierarchy executes only with ``accept_unconverged``,
    exactly as it treats IPOPT's own budget stops); ``none`` always returns the iterate."""
    qp_iter_limit: int = 2000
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


@dataclass
class SqpResult(SolveResult):
    """A :class:`SolveResult` that also says how the SQP ended."""

    sqp_iterations: int = 0
    converged: bool = False
    fallback: str = ""
    """'' (the SQP converged), or why IPOPT was called ('not converged', 'qp failed', ...)."""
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
class _Point:
    """An iterate with its cost, inequality values and equality residuals."""

    w: np.ndarray
    f: float
    G: np.ndarray
    E: np.ndarray


class SqpSolver:
    """The reduced-space SQP for one level's NLP (see the module docstring)."""

    def __init__(self, nlp, residuals, options: SqpOptions, fallback=None,
                 independent: tuple[str, ...] = INDEPENDENT_VARIABLES) -> None:
        self.nlp = nlp
        self.options = options
        self.reduced = ReducedNlp(nlp, residuals, independent, options.compile)
        self.fallback_solver = fallback
        self.counters = {"solves": 0, "converged": 0, "fallbacks": 0, "fallback_success": 0, "iterations": 0,
                         "budget_stops": 0}
        self.trace: list | None = None
        """Set to a list to record one dict per SQP iteration (step, violation, line-search step...)."""

    # ------------------------------------------------------------------ public
    def solve(self, w0, p, lam_x0=None, lam_g0=None, time_limit=None, lbw=None, ubw=None) -> SqpResult:
        t0 = time.perf_counter()
        opts, red, nlp = self.options, self.reduced, self.nlp
        deadline = t0 + (float("inf") if time_limit is None else float(time_limit))
        lbw = nlp.lbw if lbw is None else np.asarray(lbw, dtype=float)
        ubw = nlp.ubw if ubw is None else np.asarray(ubw, dtype=float)
        p = np.asarray(p, dtype=float)
        self.counters["solves"] += 1
        timings = {"restore": 0.0, "linearize": 0.0, "qp": 0.0, "line_search": 0.0}

        w = np.array(w0, dtype=float, copy=True)
        w[red.V] = np.clip(w[red.V], lbw[red.V], ubw[red.V])
        tic = time.perf_counter()
        w, ok, _ = red.restore(w, p, opts.equality_tol, opts.newton_iter)
        timings["restore"] += time.perf_counter() - tic
        if not ok and opts.feasible_iterates:
            return self._fall_back("restoration failed", np.asarray(w0, float), p, lam_x0, lam_g0, lbw, ubw,
                                   t0, deadline, 0, timings)
        point = _Point(w, *red.merit_terms(w, p))
        lam_x, lam_g, active = None, None, None
        it, converged, why = 0, False, "not converged"
        while it < opts.max_iter:
            if time.perf_counter() > deadline:
                why = "time limit"
                break
            it += 1
            tic = time.perf_counter()
            lin = red.linearize(point.w, p)
            timings["linearize"] += time.perf_counter() - tic
            if lin is None:
                why = "singular equalities"
                break
            tic = time.perf_counter()
            qp = self._reduced_qp(lin, point.w, lbw, ubw)
            d, lam, ok = self._solve_qp(qp, active)
            timings["qp"] += time.perf_counter() - tic
            if not ok:
                why = "qp failed"
                break
            lam_x, lam_g = self._multipliers(lin, qp, lam)
            active = np.flatnonzero(lam[red.n_V:] != 0.0)
            step = float(np.max(np.abs(d), initial=0.0))
            tic = time.perf_counter()
            accepted = self._line_search(lin, qp, d, point, p, lbw, ubw)
            timings["line_search"] += time.perf_counter() - tic
            if accepted is None:
                if step <= opts.step_tol and self._feasible(point, lbw, ubw):
                    converged = True  # no progress possible, but already stationary and feasible
                else:
                    why = "line search failed"
                break
            point, alpha = accepted
            if self.trace is not None:
                self.trace.append({"it": it, "step": step, "alpha": alpha, "f": point.f,
                                   "active_rows": int(active.size), "viol": red.violation(point.G, point.w, lbw, ubw),
                                   "eq": float(np.max(np.abs(point.E), initial=0.0))})
            if step <= opts.step_tol and self._feasible(point, lbw, ubw):
                converged = True
                break
        w, f = point.w, point.f
        self.counters["iterations"] += it
        feasible_stop = (not converged and opts.fallback == "ipopt-if-infeasible" and why != "singular equalities"
                         and self._feasible(point, lbw, ubw))
        if feasible_stop:
            self.counters["budget_stops"] += 1
            why = "not converged"
        elif not converged and opts.fallback != "none" and self.fallback_solver is not None:
            return self._fall_back(why, w, p, lam_x if lam_x is not None else lam_x0,
                                   lam_g if lam_g is not None else lam_g0, lbw, ubw, t0, deadline, it, timings)
        if converged:
            self.counters["converged"] += 1
        status = "Solve_Succeeded" if converged else (
            "Maximum_WallTime_Exceeded" if why == "time limit" else
            "Maximum_Iterations_Exceeded" if why == "not converged" else f"Sqp_Failed ({why})")
        n_g = int(nlp.g.numel())
        return SqpResult(w=w, lam_x=np.zeros(red.n_w) if lam_x is None else lam_x,
                         lam_g=np.zeros(n_g) if lam_g is None else lam_g, cost=f, status=status,
                         success=converged, iterations=it, solve_ms=(time.perf_counter() - t0) * 1e3,
                         sqp_iterations=it, converged=converged, fallback="", timings=_ms(timings))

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

    def _line_search(self, lin: Linearization, qp: _Qp, d: np.ndarray, point: _Point, p: np.ndarray,
                     lbw: np.ndarray, ubw: np.ndarray):
        """Backtracking with a two-entry filter (cost, infeasibility) against the current iterate.

        A trial is accepted if it decreases the cost along the QP step (Armijo) without leaving the
        feasibility band ``max(theta_0, violation_tol)``, or if it reduces the infeasibility without raising
        the cost by more than the infeasibility it removes (weighted by ``filter_weight``). With
        ``feasible_iterates`` every trial is first restored onto the equalities."""
        red, opts = self.reduced, self.options
        theta0 = self._theta(point, lbw, ubw)
        band = max(theta0, opts.violation_tol)
        slope = min(float(qp.g @ d), 0.0)
        dS = lin.Z @ d + qp.dS0
        alpha = 1.0
        while alpha >= opts.min_step:
            w = point.w.copy()
            w[red.S] += alpha * dS
            w[red.V] = np.clip(w[red.V] + alpha * d, lbw[red.V], ubw[red.V])
            ok = True
            if opts.feasible_iterates:
                w, ok, _ = red.restore(w, p, opts.equality_tol, opts.newton_iter, lu=lin.lu,
                                       chord_iter=opts.chord_iter)
            if ok:
                trial = _Point(w, *red.merit_terms(w, p))
                theta = self._theta(trial, lbw, ubw)
                descent = trial.f <= point.f + 1e-4 * alpha * slope + 1e-12 * abs(point.f) and theta <= band
                restoring = (theta <= (1 - 1e-4) * theta0
                             and trial.f <= point.f + opts.filter_weight * (theta0 - theta))
                if np.isfinite(trial.f) and (descent or restoring):
                    return trial, alpha
                if self.trace is not None:
                    self.trace.append({"trial": alpha, "f0": point.f, "f": trial.f, "slope": slope,
                                       "theta0": theta0, "theta": theta})
            alpha *= 0.5
        return None

    def _fall_back(self, why: str, w: np.ndarray, p, lam_x, lam_g, lbw, ubw, t0: float, deadline: float,
                   iterations: int, timings: dict) -> SqpResult:
        self.counters["fallbacks"] += 1
        if self.fallback_solver is None or self.options.fallback == "none":
            n_g = int(self.nlp.g.numel())
            return SqpResult(w=w, lam_x=np.zeros(self.reduced.n_w), lam_g=np.zeros(n_g), cost=float("nan"),
                             status=f"Sqp_Failed ({why})", success=False, iterations=iterations,
                             solve_ms=(time.perf_counter() - t0) * 1e3, sqp_iterations=iterations,
                             fallback=why, timings=_ms(timings))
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
    docstring): the controller then skips its numeric ORCA rollout on warm steps."""

    @classmethod
    def from_config(cls, config, options: SqpOptions | None = None) -> SqpBackend:
        return cls(options=options or SqpOptions(), fallback=IpoptBackend.from_config(config))

    def build_level(self, level) -> SqpSolver:
        """The solver of one built level (uses its cost residuals); IPOPT alone if the structure does not fit."""
        if level.cost_residuals is None:
            raise StructureError("SqpBackend.build_level: the level has no cost residuals")
        limit_blas_threads(self.options.blas_threads)
        fallback = self.fallback.build(level.nlp) if self.fallback is not None else None
        solver = SqpSolver(level.nlp, level.cost_residuals, self.options, fallback)
        if self.options.staged_restoration != "off" and getattr(level, "stages", None) is not None:
            from sm2ith.backends.staged import StagedRestoration

            solver.reduced.use_staged(StagedRestoration(level, tol=0.1 * self.options.equality_tol),
                                      self.options.staged_restoration, self.options.staged_newton_iter)
        return solver

    def build(self, nlp) -> SqpSolver:
        """Build from a bare NLP: the cost must then be given as residuals, which a bare NLP lacks."""
        raise StructureError("SqpBackend needs the level's cost residuals: build it through "
                             "sm2ith.htmpc.build_solver (Hierarchy does) or call build_level")
