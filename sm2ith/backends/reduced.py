"""The reduced-space view of one level's NLP, used by the real-time SQP backend (:mod:`sm2ith.backends.sqp`).

Every SM2ITH level has as many equality constraints as *dependent* variables: the robot dynamics fix the
states ``x`` given the inputs ``u``, and the ORCA-KKT block (``hum_dyn``, ``hum_kkt_stat``, ``hum_kkt_fb``)
fixes the humans' velocities, slacks, multipliers and positions given the robot's plan. What is left free
are the *independent* variables (the inputs ``u`` and the CBF slacks). :class:`ReducedNlp` splits the
NLP that way, with

* :meth:`ReducedNlp.restore`: Newton's method on the equalities for the dependent variables (the inputs
  held), so every iterate satisfies the dynamics and the human block's KKT conditions to round-off;
* :meth:`ReducedNlp.linearize`: values and sparse Jacobians of the cost residuals, equalities and
  inequalities at one point, and the sensitivity ``Z = d(dependent)/d(independent) = -E_S^{-1} E_V``,
  from which the reduced (condensed) QP of one SQP iteration is formed.

All CasADi functions are evaluated through preallocated buffers (no per-call conversion), optionally
compiled (:mod:`sm2ith.backends.codegen`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

INDEPENDENT_VARIABLES = ("u", "cbf_slack")
"""Variables of the formulation left free by the equalities (see the module docstring)."""
SLACK_VARIABLES = "cbf_slack"
"""The DT-CBF slacks: entering their rows linearly, they can make any point satisfy them (``lift_slacks``)."""


class StructureError(ValueError):
    """The NLP has not the square equality structure the reduced-space SQP needs."""


class BufferedFunction:
    """A CasADi function evaluated into preallocated NumPy arrays (outputs are reused: copy to keep them)."""

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self._buf, self._trigger = fn.buffer()
        self._args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outputs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outputs):
            self._buf.set_res(i, memoryview(a))

    def replace(self, fn: ca.Function) -> None:
        """Swap in an equivalent function (e.g. its compiled twin), keeping the buffers' shapes."""
        for i in range(fn.n_in()):
            if fn.nnz_in(i) != self.fn.nnz_in(i):
                raise ValueError(f"replace: input {i} of {fn.name()} has another size")
        self.__init__(fn)

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for dst, src in zip(self._args, args):
            dst[:] = src
        self._trigger()
        return self.outputs


@dataclass
class SparsePattern:
    """A CasADi sparsity in CSC form, to wrap a vector of nonzeros as a SciPy matrix without copying."""

    shape: tuple[int, int]
    indptr: np.ndarray
    indices: np.ndarray

    @classmethod
    def of(cls, expr: ca.SX) -> SparsePattern:
        sp_ = expr.sparsity()
        return cls((expr.shape[0], expr.shape[1]), np.asarray(sp_.colind(), dtype=np.int32),
                   np.asarray(sp_.row(), dtype=np.int32))

    @property
    def nnz(self) -> int:
        return int(self.indices.size)

    def csc(self, nz: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((nz, self.indices, self.indptr), shape=self.shape)

    def __post_init__(self) -> None:
        self.cols = np.repeat(np.arange(self.shape[1]), np.diff(self.indptr))

    def dense(self, nz: np.ndarray) -> np.ndarray:
        out = np.zeros(self.shape)
        out[self.indices, self.cols] = nz
        return out

    def add_to(self, out: np.ndarray, nz: np.ndarray) -> np.ndarray:
        """``out += matrix`` for a dense ``out`` of this shape (in place; returns ``out``)."""
        out[self.indices, self.cols] += nz
        return out


@dataclass
class Linearization:
    """Everything one SQP iteration needs at a point ``w`` (dependent variables restored)."""

    f: float
    grad: np.ndarray  # (n_w,)
    r: np.ndarray  # (n_r,)
    E: np.ndarray  # (n_eq,)
    G: np.ndarray  # (n_in,)
    Jr_S: sp.csc_matrix
    Jr_V: sp.csc_matrix
    JG_S: sp.csc_matrix
    JG_V: sp.csc_matrix
    lu: spla.SuperLU  # factorization of E_S
    Z: np.ndarray | None  # (n_S, n_V) = -E_S^{-1} E_V (None: not asked for)
    dS0: np.ndarray  # (n_S,) = -E_S^{-1} E: the Newton step of the equalities alone
    JE_S: sp.csc_matrix | None = None  # the equalities' Jacobian (for full-space QPs)
    JE_V: sp.csc_matrix | None = None


class ReducedNlp:
    """The split of one NLP into dependent / independent variables and equality / inequality rows.

    ``residuals`` is a function ``(w, p) -> r`` with ``f = 1/2 ||r||^2 + (linear in w)``; its Jacobian is the
    Gauss-Newton Hessian factor. ``independent`` names the free variable blocks. ``compile_functions``
    names the evaluators to compile (``"equalities"``, ``"merit"``, ``"linearize"``; cached on disk).
    """

    def __init__(self, nlp, residuals: ca.Function, independent: tuple[str, ...] = INDEPENDENT_VARIABLES,
                 compile_functions: tuple[str, ...] = ()) -> None:
        self.nlp = nlp
        w, p = nlp.w, nlp.p
        n_w = int(w.numel())
        names = [n for n in independent if n in nlp.variables]
        V = np.concatenate([np.arange(nlp.variables[n].start, nlp.variables[n].start + nlp.variables[n].size)
                            for n in names]) if names else np.zeros(0, dtype=int)
        self.V = np.sort(V).astype(int)
        self.S = np.setdiff1d(np.arange(n_w), self.V)
        self.eq = np.flatnonzero(nlp.lbg == nlp.ubg)
        self.ineq = np.flatnonzero((nlp.lbg != nlp.ubg) & (np.isfinite(nlp.lbg) | np.isfinite(nlp.ubg)))
        if self.eq.size != self.S.size:
            raise StructureError(f"reduced SQP: {self.eq.size} equality rows for {self.S.size} dependent variables "
                                 f"(independent blocks {names}); the equalities must fix the dependent variables")
        self.n_w, self.n_S, self.n_V = n_w, int(self.S.size), int(self.V.size)
        self.lbE = nlp.lbg[self.eq]
        self.lbG, self.ubG = nlp.lbg[self.ineq], nlp.ubg[self.ineq]

        E = nlp.g[self.eq.tolist()] if self.eq.size else ca.SX(0, 1)
        G = nlp.g[self.ineq.tolist()] if self.ineq.size else ca.SX(0, 1)
        r = residuals(w, p)
        f_linear = nlp.f - 0.5 * ca.sumsqr(r)
        self._check_least_squares(f_linear, w, p)
        S_idx, V_idx = self.S.tolist(), self.V.tolist()
        JE, JG, Jr = ca.jacobian(E, w), ca.jacobian(G, w), ca.jacobian(r, w)
        parts = {"E_S": JE[:, S_idx], "E_V": JE[:, V_idx], "r_S": Jr[:, S_idx], "r_V": Jr[:, V_idx],
                 "G_S": JG[:, S_idx], "G_V": JG[:, V_idx]}
        self.patterns = {k: SparsePattern.of(v) for k, v in parts.items()}
        nz = {k: (v.nz[:] if v.nnz() else ca.SX(0, 1)) for k, v in parts.items()}
        self.n_r = int(r.numel())
        # the columns of E_V that are not empty: only they give nonzero sensitivities
        self._ev_cols = np.flatnonzero(np.diff(self.patterns["E_V"].indptr) > 0)
        self.functions = {
            "equalities": ca.Function("sqp_equalities", [w, p], [E, nz["E_S"]]),
            "merit": ca.Function("sqp_merit", [w, p], [nlp.f, G, E]),
            "linearize": ca.Function("sqp_linearize", [w, p], [nlp.f, ca.gradient(nlp.f, w), r, E, G, nz["E_S"],
                                                                nz["E_V"], nz["r_S"], nz["r_V"], nz["G_S"],
                                                                nz["G_V"]]),
        }
        blk = nlp.variables.get(SLACK_VARIABLES)
        self.slack_idx = np.zeros(0, dtype=int) if blk is None else np.arange(blk.start, blk.start + blk.size)
        self._slack_rows = self._find_slack_rows(E, G, w, p)
        from sm2ith.backends.codegen import compiled

        self.evaluators = {k: BufferedFunction(compiled(fn) if k in compile_functions else fn)
                           for k, fn in self.functions.items()}
        self.staged = None  # a StagedRestoration (use_staged)
        self.staged_mode, self.staged_newton_iter, self.staged_calls = "fallback", 6, 0

    @staticmethod
    def _check_least_squares(f_linear: ca.SX, w: ca.SX, p: ca.SX) -> None:
        """``f - 1/2 ||r||^2`` must be linear in ``w`` (checked numerically at random points)."""
        grad = ca.Function("lin_check", [w, p], [ca.gradient(f_linear, w)])
        rng = np.random.default_rng(0)
        pv = rng.uniform(0.5, 1.5, p.numel())
        g1 = np.asarray(grad(rng.normal(size=w.numel()), pv)).ravel()
        g2 = np.asarray(grad(rng.normal(size=w.numel()), pv)).ravel()
        if not np.allclose(g1, g2, rtol=1e-8, atol=1e-8 * (1 + np.abs(g1).max(initial=0))):
            raise StructureError("reduced SQP: the cost residuals do not match the cost (f - 1/2||r||^2 is not "
                                 "linear in w)")

    def _find_slack_rows(self, E: ca.SX, G: ca.SX, w: ca.SX, p: ca.SX) -> tuple[np.ndarray, np.ndarray] | None:
        """(inequality rows, slack index) of the rows ``g(w) + s >= lb`` with one CBF slack ``s`` of unit
        coefficient, if every row that depends on a slack is of that form and no equality does; else None."""
        idx = self.slack_idx
        if not idx.size or not self.ineq.size:
            return None
        slacks = w[idx.tolist()]
        J = ca.jacobian(G, slacks)
        if ca.depends_on(E, slacks) or ca.depends_on(J, ca.vertcat(w, p)):
            return None
        Jn = np.asarray(ca.Function("slack_jacobian", [w, p], [ca.densify(J)])(np.zeros(w.numel()),
                                                                             np.zeros(p.numel())))
        rows = np.flatnonzero(np.any(Jn != 0.0, axis=1))
        if not rows.size:
            return None
        ones = np.sum(Jn[rows] != 0.0, axis=1) == 1
        cols = np.argmax(Jn[rows] != 0.0, axis=1)
        lifts = ones & (Jn[rows, cols] == 1.0) & np.isfinite(self.lbG[rows]) & ~np.isfinite(self.ubG[rows])
        if not lifts.all():
            return None
        return rows, cols

    @property
    def can_lift_slacks(self) -> bool:
        return self._slack_rows is not None

    def lift_slacks(self, w: np.ndarray, G: np.ndarray, ubw: np.ndarray) -> np.ndarray | None:
        """``w`` with every CBF slack raised to the least value satisfying its rows (None: none needs raising).

        The rows are ``G = g(x) + s >= lb``, so ``s >= lb - (G - s)``; the dependent variables do not depend on
        the slacks (no equality contains one), so nothing needs restoring afterwards."""
        rows, cols = self._slack_rows
        s = w[self.slack_idx]
        need = s.copy()
        np.maximum.at(need, cols, self.lbG[rows] - (G[rows] - s[cols]))
        need = np.minimum(need, ubw[self.slack_idx])
        if not np.any(need > s):
            return None
        out = w.copy()
        out[self.slack_idx] = need
        return out

    # ------------------------------------------------------------------ assembling
    def compose(self, S: np.ndarray, V: np.ndarray) -> np.ndarray:
        w = np.empty(self.n_w)
        w[self.S], w[self.V] = S, V
        return w

    def _factor(self, nz: np.ndarray) -> spla.SuperLU | None:
        try:
            return spla.splu(self.patterns["E_S"].csc(nz), permc_spec="COLAMD")
        except RuntimeError:  # exactly singular
            return None

    # ------------------------------------------------------------------ equalities
    def use_staged(self, staged, mode: str = "fallback", newton_iter: int = 6) -> None:
        """Restore with ``staged`` (a :class:`~sm2ith.backends.staged.StagedRestoration`): ``"fallback"`` when
        at most ``newton_iter`` whole-block Newton iterations do not, ``"always"`` instead of them."""
        if mode not in ("fallback", "always"):
            raise ValueError(f"use_staged: mode must be 'fallback' or 'always', got {mode!r}")
        self.staged, self.staged_mode, self.staged_newton_iter = staged, mode, int(newton_iter)

    def restore(self, w: np.ndarray, p: np.ndarray, tol: float, max_iter: int,
                lu: spla.SuperLU | None = None, chord_iter: int = 0) -> tuple[np.ndarray, bool, int]:
        """Solve the equalities for the dependent variables of ``w`` (independent ones held).

        Damped Newton on the whole block; with ``lu`` (a factorization of E_S near ``w``), the first
        ``chord_iter`` iterations reuse it (chord method) before fresh Jacobians are taken. With a staged
        restoration (:meth:`use_staged`) that takes over when Newton fails (or always). Returns
        (w, converged, iterations)."""
        if self.staged is None:
            return self._newton_restore(w, p, tol, max_iter, lu, chord_iter)
        if self.staged_mode == "fallback":
            out = self._newton_restore(w, p, tol, min(max_iter, self.staged_newton_iter + chord_iter), lu,
                                       chord_iter)
            if out[1]:
                return out
        self.staged_calls += 1
        w_s, ok = self.staged.restore(w, p)
        if ok:
            E = self.evaluators["equalities"](w_s, p)[0]
            ok = bool(np.max(np.abs(E - self.lbE), initial=0.0) <= tol)
        return w_s, ok, 1

    def _newton_restore(self, w: np.ndarray, p: np.ndarray, tol: float, max_iter: int,
                        lu: spla.SuperLU | None = None, chord_iter: int = 0) -> tuple[np.ndarray, bool, int]:
        ev = self.evaluators["equalities"]
        w = np.array(w, dtype=float, copy=True)
        E, nz = (a.copy() for a in ev(w, p))
        res = float(np.max(np.abs(E - self.lbE), initial=0.0))
        for it in range(max_iter):
            if not np.isfinite(res):
                return w, False, it
            if res <= tol:
                return w, True, it
            fresh = lu is None or it >= chord_iter
            if fresh:
                lu = self._factor(nz)
                if lu is None:
                    return w, False, it
            step = lu.solve(-(E - self.lbE))
            alpha, accepted = 1.0, False
            while alpha >= 1.0 / 64:
                trial = w.copy()
                trial[self.S] += alpha * step
                E_t, nz_t = ev(trial, p)
                res_t = float(np.max(np.abs(E_t - self.lbE), initial=0.0))
                if np.isfinite(res_t) and (res_t < (1 - 1e-4 * alpha) * res or res_t <= tol):
                    accepted = True
                    break
                if not fresh:  # a stale chord step that does not help: take a fresh Newton step instead
                    break
                alpha *= 0.5
            if not accepted:
                if fresh:
                    return w, False, it + 1
                lu = None
                E, nz = (a.copy() for a in ev(w, p))
                continue
            w, E, nz, res = trial, E_t.copy(), nz_t.copy(), res_t
        return w, res <= tol, max_iter

    # ------------------------------------------------------------------ linearization
    def linearize(self, w: np.ndarray, p: np.ndarray, sensitivity: bool = True) -> Linearization | None:
        """Values, Jacobians and (``sensitivity``) the dense sensitivity Z at ``w`` (None if E_S is singular
        there); without it, the equalities' sparse Jacobian instead (for a full-space QP)."""
        out = self.evaluators["linearize"](w, p)
        f, grad, r, E, G, es, ev, rs, rv, gs, gv = out
        lu = self._factor(es)
        if lu is None:
            return None
        pat = self.patterns
        Z, JE_S, JE_V = None, None, None
        if sensitivity:
            Z = np.zeros((self.n_S, self.n_V), order="F")  # column-major: faster sparse @ Z
            if self._ev_cols.size:
                EV = pat["E_V"].dense(ev)[:, self._ev_cols]
                Z[:, self._ev_cols] = -lu.solve(EV)
        else:
            JE_S, JE_V = pat["E_S"].csc(es.copy()), pat["E_V"].csc(ev.copy())
        dS0 = -lu.solve(E - self.lbE)
        return Linearization(f=float(f[0]), grad=grad.copy(), r=r.copy(), E=E.copy(), G=G.copy(), dS0=dS0,
                             Jr_S=pat["r_S"].csc(rs.copy()), Jr_V=pat["r_V"].csc(rv.copy()),
                             JG_S=pat["G_S"].csc(gs.copy()), JG_V=pat["G_V"].csc(gv.copy()), lu=lu, Z=Z,
                             JE_S=JE_S, JE_V=JE_V)

    def merit_terms(self, w: np.ndarray, p: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """(f, inequality values, equality residuals) at ``w``."""
        f, G, E = self.evaluators["merit"](w, p)
        return float(f[0]), G.copy(), E - self.lbE

    def violation(self, G: np.ndarray, w: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> float:
        """Largest violation of the inequalities and of the variable bounds."""
        viol = max(float(np.max(self.lbG - G, initial=0.0)), float(np.max(G - self.ubG, initial=0.0)))
        return max(viol, float(np.max(lbw - w, initial=0.0)), float(np.max(w - ubw, initial=0.0)))

    def l1_violation(self, G: np.ndarray, w: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> float:
        return float(np.sum(np.maximum(self.lbG - G, 0.0)) + np.sum(np.maximum(G - self.ubG, 0.0))
                     + np.sum(np.maximum(lbw - w, 0.0)) + np.sum(np.maximum(w - ubw, 0.0)))
