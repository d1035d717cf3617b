"""Stage-wise restoration of a level's equalities (robot dynamics, the humans' ORCA-KKT block).

The equalities of an SM2ITH level are block lower-triangular in the stages: given the inputs, the robot
states follow by rolling the dynamics out; given the robot's plan, the humans' problems of stage k depend
only on their positions at stage k and their velocities of stage k-1, so the H problems of one stage are
*independent* small square systems (the smoothed KKT conditions of one ORCA problem, 4 + m unknowns), and
the positions of stage k+1 follow explicitly. :class:`StagedRestoration` solves them in that order:

1. the robot rollout (explicit);
2. per stage, damped Newton on all H KKT systems at once (one CasADi call evaluates every residual and
   Jacobian of the stage; the steps are a batched dense solve, each problem with its own line search), from
   the guess in ``w`` (e.g. the previous solution shifted);
3. a problem Newton cannot solve from its guess (its step cut below :data:`MIN_STEP`, or out of
   iterations) is solved exactly instead (:func:`sm2ith.humans.solve_orca_qp`, Clarabel), then refined by
   Newton onto the smoothed root the NLP embeds; measured, that happens for humans pressed together
   (multipliers of 1e2-1e4, far from any shifted guess).

Every smoothed ORCA problem has exactly one root (it is the central-path point of a strictly convex
QCQP), so this finds the same point as a Newton method on the whole block would, but it cannot stall on
a bad guess of one problem, which the whole-block Newton (one step length for all problems, a max-norm
merit) does near branch switches of the Fischer-Burmeister kinks: measured with 8 humans, it failed on
15 of 45 level solves (each then an IPOPT fallback of ~0.5 s), the staged restoration on none. The line
search here is Armijo on ``1/2 ||F||^2`` per problem, whose descent direction the Newton step is.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from sm2ith.backends.reduced import BufferedFunction

REFINE_ITER = 20
"""Newton iterations refining an exact ORCA solution onto the smoothed root (a few are needed)."""
MIN_STEP = 1.0 / 32
"""A problem whose Newton step must be cut below this is stalled (far from its root): it is solved exactly."""


def _indices(block, rows: np.ndarray | int, cols: np.ndarray | int) -> np.ndarray:
    """Indices into the stacked vector of the entries (rows, cols) of a column-major block."""
    return block.start + np.asarray(rows)[:, None] + block.shape[0] * np.asarray(cols)[None, :]


class StagedRestoration:
    """Solves the equalities of one level stage by stage (see the module docstring).

    ``level`` is a :class:`~sm2ith.formulation.LevelFormulation` with ``stages`` set; its human block, if
    any, must be :class:`~sm2ith.humans.InteractiveHumans` (fixed predictions have no equalities).
    """

    def __init__(self, level, tol: float = 1e-10, max_iter: int = 12) -> None:
        from sm2ith.humans import InteractiveHumans

        if level.stages is None:
            raise ValueError("StagedRestoration: the level has no stage functions")
        nlp = level.nlp
        self.tol, self.max_iter = float(tol), int(max_iter)
        self.rollout = BufferedFunction(level.stages.rollout)
        xb, ub = nlp.variables["x"], nlp.variables["u"]
        self.nx, self.N = xb.shape
        self.x_idx = np.arange(xb.start, xb.start + xb.size)
        self.u_idx = np.arange(ub.start, ub.start + ub.size)
        x0 = nlp.parameters["x0"]
        self.x0_idx = np.arange(x0.start, x0.start + x0.size)
        block = level.humans if isinstance(level.humans, InteractiveHumans) else None
        self.block = block
        self.n_humans = 0 if block is None else block.n_humans
        if self.n_humans:
            self.base_motion = BufferedFunction(level.stages.base_motion)
            self._init_humans(nlp, block)

    # ------------------------------------------------------------------ set-up
    def _init_humans(self, nlp, block) -> None:
        from sm2ith.humans.model import block_context, kkt_newton

        H, O, K, m = block.n_humans, block.n_obstacles, block.N, block.n_rows
        nm = block.names
        self.K, self.nb, self.params = K, 4 + m, block.params
        var = {k: nlp.variables[nm[k]] for k in ("z", "zeta", "lam", "p")}
        par = {k: nlp.parameters[nm[k]] for k in ("p0", "v0", "v_des", "active", "radii", "obstacles", "robot_on")}
        self.par_idx = {k: np.arange(b.start, b.start + b.size) for k, b in par.items()}
        cols = [np.arange(H) * K + k for k in range(K)]  # column j*K + k: human j, stage k
        self.stage_idx = [np.vstack([_indices(var["z"], np.arange(2), c), _indices(var["zeta"], np.arange(2), c),
                                     _indices(var["lam"], np.arange(m), c)]) for c in cols]
        self.pos_idx = [_indices(var["p"], np.arange(2), c) for c in cols]  # positions of stage k+1

        Xk, Pk, Vk, vdes = (ca.SX.sym(n, r, H) for n, r in (("X", self.nb), ("P", 2), ("V", 2), ("vdes", 2)))
        active, radii, obst = ca.SX.sym("active", H), ca.SX.sym("radii", H), ca.SX.sym("obst", 3, O)
        R = len(block.robot_radii)
        rp, rv = ca.SX.sym("rp", 2 * R), ca.SX.sym("rv", 2 * R)
        robot_on = ca.SX.sym("robot_on", R, H)
        args = [Xk, Pk, Vk, vdes, active, radii, obst, rp, rv, robot_on]

        def evaluators(params):
            newton = kkt_newton(block.n_agents, O, params)
            Fs, Js = [], []
            for j in range(H):
                ctx = block_context(j, Pk, Vk, vdes, active, radii, obst, params, rp, rv, block.robot_radii,
                                    robot_on[:, j])
                F, J = newton(Xk[:, j], *ctx)
                Fs.append(F)
                Js.append(ca.densify(J))
            return (BufferedFunction(ca.Function("orca_stage", args, [ca.horzcat(*Fs), ca.horzcat(*Js)])),
                    BufferedFunction(ca.Function("orca_stage_res", args, [ca.horzcat(*Fs)])))

        self.stage = evaluators(block.params)
        self.counters = {"exact_solves": 0}

    # ------------------------------------------------------------------ solving
    def restore(self, w: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, bool]:
        """``w`` with its dependent variables solved for (inputs and slacks held); (w, success)."""
        w = np.array(w, dtype=float, copy=True)
        x0 = p[self.x0_idx]
        X = self.rollout(x0, w[self.u_idx])[0].reshape(self.nx, self.N + 1, order="F")
        if not np.all(np.isfinite(X)):
            return w, False
        w[self.x_idx] = X[:, 1:].ravel(order="F")
        if not self.n_humans:
            return w, True
        xy, vel = (a.copy() for a in self.base_motion(X.ravel(order="F")))
        rows = 2 * len(self.block.robot_radii)
        xy, vel = xy.reshape(rows, -1, order="F"), vel.reshape(rows, -1, order="F")
        H = self.n_humans
        pv = {k: p[idx] for k, idx in self.par_idx.items()}
        Pk, Vk = pv["p0"].reshape(2, H, order="F"), pv["v0"].reshape(2, H, order="F")
        for k in range(self.K):
            fixed = [Pk, Vk, pv["v_des"], pv["active"], pv["radii"], pv["obstacles"], xy[:, k], vel[:, k],
                     pv["robot_on"]]
            Xk, ok = self._solve_stage(w[self.stage_idx[k]], fixed)
            if not ok:
                return w, False
            w[self.stage_idx[k]] = Xk
            Pk = Pk + self.params.dt * Xk[0:2]
            Vk = Xk[0:2].copy()
            w[self.pos_idx[k]] = Pk
        return w, True

    def _flat(self, arrays) -> list[np.ndarray]:
        return [np.asarray(a, dtype=float).ravel(order="F") for a in arrays]

    def _solve_stage(self, Xk: np.ndarray, fixed: list) -> tuple[np.ndarray, bool]:
        """Batched damped Newton on the stage's H problems; the ones it cannot solve from their guess are
        solved exactly."""
        fixed = self._flat(fixed)
        Xk, bad = self._newton(np.array(Xk, dtype=float), fixed, self.stage, np.arange(self.n_humans), self.tol)
        if bad.size:
            Xk = self._exact(Xk, bad, fixed)
            F = self.stage[1](Xk.ravel(order="F"), *fixed)[0]
            return Xk, bool(np.max(np.abs(F)) <= self.tol)
        return Xk, True

    def _newton(self, Xk: np.ndarray, fixed: list, fns, cols: np.ndarray, tol: float, max_iter: int | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Damped Newton on the problems ``cols`` of one stage (``fns``: evaluators of residual and Jacobian,
        and of the residual alone); each problem has its own step length. Returns (X, unsolved columns)."""
        nb, H = self.nb, self.n_humans
        full, residual = fns
        Xk = Xk.copy()
        todo = np.asarray(cols, dtype=int)
        stalled: list[np.ndarray] = []
        for _ in range(self.max_iter if max_iter is None else max_iter):
            F, J = full(Xk.ravel(order="F"), *fixed)
            F = F.reshape(nb, H, order="F").copy()
            res = np.max(np.abs(F), axis=0)
            todo = todo[~(res[todo] <= tol)]
            if todo.size == 0:
                break
            J3 = J.reshape(nb, nb, H, order="F").transpose(2, 0, 1)[todo]  # [j, row, col]
            try:
                dX = np.linalg.solve(J3, -F[:, todo].T[..., None])[..., 0].T
            except np.linalg.LinAlgError:
                break
            # Armijo on the smooth merit 1/2 ||F||^2 (the Newton step is a descent direction of it)
            merit = np.sum(F[:, todo] ** 2, axis=0)
            alpha = np.ones(todo.size)
            accepted = np.zeros(todo.size, dtype=bool)
            trial = Xk.copy()
            while True:
                pending = ~accepted
                trial[:, todo[pending]] = Xk[:, todo[pending]] + alpha[pending] * dX[:, pending]
                Ft = residual(trial.ravel(order="F"), *fixed)[0].reshape(nb, H, order="F")[:, todo]
                merit_t = np.sum(Ft ** 2, axis=0)
                ok = np.isfinite(merit_t) & ((merit_t <= (1 - 2e-4 * alpha) * merit)
                                             | (np.max(np.abs(Ft), axis=0) <= tol))
                accepted |= ok & pending
                if accepted.all() or np.all(alpha[~accepted] <= MIN_STEP):
                    break
                alpha[~accepted] *= 0.5
            Xk[:, todo[accepted]] = trial[:, todo[accepted]]
            stalled.append(todo[~accepted])  # no step helps a stalled problem: leave it to the caller
            todo = todo[accepted]
        F = residual(Xk.ravel(order="F"), *fixed)[0].reshape(nb, H, order="F")
        left = np.concatenate([todo] + stalled).astype(int)
        return Xk, np.sort(left[~(np.max(np.abs(F[:, left]), axis=0) <= tol)])

    def _exact(self, Xk: np.ndarray, humans: np.ndarray, fixed: list) -> np.ndarray:
        """The problems ``humans`` of the stage solved exactly (the ORCA QP, Clarabel), then refined by Newton
        onto the smoothed root the NLP embeds."""
        from sm2ith.humans.reference import Scene, kkt_slot_vector, solve_orca_qp

        H, O, P = self.n_humans, self.block.n_obstacles, self.params
        Pk, Vk, vdes, active, radii, obst, rp, rv, robot_on = fixed
        R = len(self.block.robot_radii)
        scene = Scene(Pk.reshape(2, H, order="F"), Vk.reshape(2, H, order="F"), vdes.reshape(2, H, order="F"),
                      active.copy(), radii.copy(), obst.reshape(3, O, order="F"), robot_on.reshape(R, H, order="F"))
        Xk = Xk.copy()
        for j in humans:
            sol = None
            if scene.active[j]:
                others = [(scene.p0[:, l], scene.v0[:, l], scene.radii[j] + scene.radii[l], P.responsibility_human)
                          for l in range(H) if l != j and scene.active[l]]
                for i, r_disc in ((i, r) for i, r in enumerate(self.block.robot_radii) if scene.robot_disc_on(i, j)):
                    others.append((rp[2 * i:2 * i + 2], rv[2 * i:2 * i + 2], scene.radii[j] + r_disc,
                                   P.responsibility_robot))
                obstacles = [(scene.obstacles[0:2, o], scene.radii[j] + scene.obstacles[2, o])
                             for o in range(O) if scene.obstacles[2, o] > 0]
                sol = solve_orca_qp(scene.p0[:, j], scene.v0[:, j], scene.v_des[:, j], others, obstacles, P)
            Xk[:, j] = kkt_slot_vector(sol, j, scene, self.block.n_agents, len(self.block.robot_radii))
        self.counters["exact_solves"] += int(len(humans))
        return self._newton(Xk, fixed, self.stage, np.asarray(humans, dtype=int), self.tol, REFINE_ITER)[0]
