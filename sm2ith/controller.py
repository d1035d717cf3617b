"""The one entry point of the core: ``Controller(config).step(robot_state, humans, obstacles, tasks)``.

Each step: validate the inputs, pick the nearest humans/obstacles that fit the built problem, build
the parameters, warm-start from the previous step (shifted by one stage), run the hierarchy, and
return the command, the plan (robot and predicted humans) and statistics. A failed or timed-out
solve never yields an unsafe command. Fallbacks, in order: the previous plan shifted by one step and
re-checked against the current state (limits, self-collision, DT-CBF against constant-velocity
humans; at most ``config.max_plan_reuse`` times in a row); for the interactive methods, a re-plan of
the top-priority task with fixed predictions (``config.rescue_method``, a much easier problem); a
braking trajectory (decelerate within the input limits to rest). ``stats.fallback`` says which.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Sequence

import casadi as ca
import numpy as np

from sm2ith.backends import SolverBackend, get_backend
from sm2ith.config import ControllerConfig
from sm2ith.detour import Detour, blockers_from, plan_detour
from sm2ith.formulation import HUMAN_PREFIX, OBSTACLES_PARAM, orca_footprint, robot_footprint
from sm2ith.htmpc import Hierarchy, HierarchyResult, LevelOutcome, WarmStart, get_hierarchy
from sm2ith.nlp import Block, Nlp
from sm2ith.state import Command, ControllerOutput, LevelStats, Plan, RobotStateInput, StepStats
from sm2ith.tasks import Task
from sm2ith.trajectories import TrajectoryTools
from sm2ith.validation import (
    validate_humans,
    validate_obstacles,
    validate_robot_state,
    validate_tasks,
)


@dataclass
class _Memory:
    """What the next step warm-starts from."""

    x: np.ndarray  # nx x (N+1), the executed plan
    u: np.ndarray  # nu x N
    w: np.ndarray | None  # solver primal (None: the plan came from a fallback)
    lam_x: np.ndarray | None
    lam_g: np.ndarray | None  # multipliers of the shared constraints


def shift_blocks(vec: np.ndarray, blocks: dict[str, Block], N: int, limit: int | None = None,
                 human_stages: int | None = None) -> np.ndarray:
    """Shift every stage-indexed block of ``vec`` one stage ahead (last stage repeated).

    A block is stage-indexed when its column count is a multiple of its stage count: groups of that many
    columns, one stage each (e.g. ``x`` nx x N, or the human block's 2 x (H*K) with column j*K + k for
    human j, stage k). The stage count is N, or ``human_stages`` (K, the ORCA-KKT stages, default N) for
    the human block's variables and constraints (names starting with ``HUMAN_PREFIX``).
    """
    out = np.array(vec, dtype=float, copy=True)
    for name, blk in blocks.items():
        if limit is not None and blk.start + blk.size > limit:
            continue
        n = human_stages if human_stages is not None and name.startswith(HUMAN_PREFIX) else N
        rows, cols = blk.shape
        if n > 1 and cols % n == 0 and cols > 0:
            vals = blk.take(out).reshape(rows, n, cols // n, order="F")  # [row, stage, group]
            shifted = np.concatenate([vals[:, 1:, :], vals[:, -1:, :]], axis=1)
            out[blk.slice] = shifted.reshape(rows, cols, order="F").ravel(order="F")
    return out


class Controller:
    """SM2ITH controller core: no I/O; one :meth:`step` per control period."""

    def __init__(self, config: ControllerConfig | None = None, robot: Any = None,
                 backend: SolverBackend | None = None) -> None:
        self.config = config or ControllerConfig()
        if robot is None:
            import robots

            robot = robots.get_robot(self.config.robot)
        self.robot = robot
        self._backend_key = None if backend is None else ("custom", id(backend))
        self.backend = backend or get_backend(self.config.backend, self.config)
        c, r = self.config, robot
        self._traj = TrajectoryTools(r, c)
        self._ee_traj = r.ee_position.map(c.N + 1)
        self._base_traj = r.base_pose.map(c.N + 1)
        self._orca_footprint = orca_footprint(r, c)
        self._footprint = _footprint_function(r, self._orca_footprint, c.N)
        self._footprint_radius = robot_footprint(r)[1]
        self._memory: _Memory | None = None
        self._reuse = 0

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Forget the previous plan (the next step starts cold)."""
        self._memory = None
        self._reuse = 0

    def hierarchy(self, tasks: Sequence[Task]) -> Hierarchy:
        """The built (cached) solvers for this task structure (and its rescue re-plan); call once to build
        ahead of time."""
        hier = get_hierarchy(self.robot, self.config, tasks, self.backend, self._backend_key)
        if self._rescue_config is not None:
            get_hierarchy(self.robot, self._rescue_config, tasks, self.backend, self._backend_key)
        return hier

    @property
    def _rescue_config(self) -> ControllerConfig | None:
        c = self.config
        if c.rescue_method is None or c.method not in ("sm2ith", "weighted"):
            return None
        return c.replace(method=c.rescue_method)

    def step(self, robot_state: RobotStateInput, humans: Sequence[Any] = (), obstacles: Sequence[Any] = (),
             tasks: Sequence[Task] = ()) -> ControllerOutput:
        """One control step; raises :class:`~sm2ith.validation.InvalidInput` on bad input."""
        t_start = time.perf_counter()
        c, r = self.config, self.robot
        vcfg = c.validation
        state = validate_robot_state(r, robot_state, vcfg)
        humans = validate_humans(humans, vcfg)
        obst = validate_obstacles(obstacles, vcfg)
        tasks = validate_tasks(r, tasks, vcfg)
        x0 = state.x
        tasks, detour = self._detour(state, humans, obst, tasks)
        sel_humans, sel_obst = self._select(x0, humans, obst)
        stats = StepStats(humans_used=len(sel_humans), humans_dropped=len(humans) - len(sel_humans),
                          detour="" if detour is None else detour.describe())

        result = self._solve(self.hierarchy(tasks), c, state, sel_humans, sel_obst, tasks, stats)
        best = result.best
        if best is not None:
            plan = self._adopt(best, result, len(sel_humans), len(sel_obst), keep_duals=True)
            stats.fallback = "none" if result.complete else "partial"
            stats.source_level = best.level
            if not result.complete:
                failed = result.outcomes[-1]
                stats.message = f"level {failed.level} failed ({failed.result.status}); executing level {best.level}"
        else:
            failed = result.outcomes[0] if result.outcomes else None
            why = f"{failed.result.status} (violation {failed.violation:.3g})" if failed else "no level ran"
            plan, kind = self._fallback(state, sel_humans, sel_obst, tasks, stats, result)
            stats.fallback = kind
            stats.message = f"first level failed: {why}; {kind} plan executed"
        stats.slack_max, stats.min_cbf = self._plan_safety(plan)
        stats.total_ms = (time.perf_counter() - t_start) * 1e3
        command = Command(dt=c.dt, nu=plan.nu[1:].copy(), u=plan.u.copy())
        return ControllerOutput(command=command, plan=plan, stats=stats)

    def _solve(self, hier: Hierarchy, cfg: ControllerConfig, state: RobotStateInput, humans: list,
               obst: np.ndarray, tasks: list, stats: StepStats, max_levels: int | None = None,
               tag: str = "") -> HierarchyResult:
        """Parameters, bounds and warm start for ``hier``, then its level sequence; level stats appended."""
        r, x0 = self.robot, state.x
        first = hier.first
        human_values = self._human_parameter_values(first, humans, obst, cfg.method, x0)
        common = {"x0": x0, **self._obstacle_values(humans, obst), **human_values}
        task_values = [(t.references(r, state, cfg.N, cfg.dt), t.weights(r)) for t in tasks]
        tolerances = [cfg.lex_tolerance if t.lex_tolerance is None else float(t.lex_tolerance) for t in tasks]
        lbw, ubw = self._bounds(first.nlp, x0)
        warm = self._warm_start(first, x0, human_values, lbw, ubw, reuse_solution=cfg is self.config)
        result = hier.solve(common, task_values, tolerances, warm, lbw, ubw, cfg.time_limit,
                            cfg.max_constraint_violation, cfg.accept_unconverged, max_levels)
        for out in result.outcomes:
            lv = out.formulation
            stats.levels.append(LevelStats(
                level=out.level, task=tag + ("weighted" if lv.level is None else tasks[lv.level].describe()),
                status=out.result.status, success=out.usable, iterations=out.result.iterations,
                solve_ms=out.result.solve_ms, cost=out.result.cost, converged=out.result.success,
                violation=out.violation))
        return result

    def _adopt(self, best: LevelOutcome, result: HierarchyResult, n_humans: int, n_obst: int,
               keep_duals: bool) -> Plan:
        """The plan of a usable level; remember it (and, for the main problem, its solution) for warm starts.

        ``keep_duals``: the level belongs to the main problem, whose solution layout the next step reuses."""
        plan = self._plan_from_solution(best, n_humans, n_obst)
        x = np.vstack([plan.q.T, plan.nu.T])
        if keep_duals:
            lam_n = result.outcomes[0].formulation.n_shared_constraints
            self._memory = _Memory(x, plan.u.T, best.result.w.copy(), best.result.lam_x.copy(),
                                   best.result.lam_g[:lam_n].copy())
        else:
            self._memory = _Memory(x, plan.u.T, None, None, None)
        self._reuse = 0
        return plan

    def _detour(self, state: RobotStateInput, humans: list, obst: np.ndarray, tasks: list) -> tuple[list, Detour | None]:
        """This step's tasks: as given, or with the base sent around a still person or obstacle in its way."""
        c = self.config
        blockers = blockers_from(humans, obst, c.safety.human_radius, self._footprint_radius, c.safety.human_margin,
                                 c.safety.obstacle_margin, c.detour)
        pose = np.asarray(self.robot.base_pose(state.q), dtype=float).ravel()
        return plan_detour(tasks, pose, blockers, c.detour)

    # ------------------------------------------------------------------ parameters
    def _select(self, x0: np.ndarray, humans: list, obst: np.ndarray) -> tuple[list, np.ndarray]:
        """The nearest ``max_humans`` humans and ``max_obstacles`` obstacles to the base."""
        base = x0[:2]
        humans = sorted(humans, key=lambda h: float(np.linalg.norm(np.asarray(h.position, float) - base)))
        if obst.shape[0]:
            clearance = np.hypot(obst[:, 0] - base[0], obst[:, 1] - base[1]) - obst[:, 2]
            obst = obst[np.argsort(clearance)]
        return humans[: self.config.max_humans], obst[: self.config.max_obstacles]

    def _human_parameter_values(self, level, humans: list, obst: np.ndarray, method: str,
                                x0: np.ndarray) -> dict[str, np.ndarray]:
        block = level.humans
        if block is None:
            return {}
        obstacles = [tuple(row) for row in obst]
        if method in ("cvmm", "react"):
            return dict(block.parameter_values(humans, obstacles, mode=method))
        values = dict(block.parameter_values(humans, obstacles))
        name = block.names.get("robot_on")
        if name is not None and len(block.robot_radii) > 1:
            values[name] = self._nearest_discs(block, values, x0)
        return values

    def _nearest_discs(self, block, values: dict[str, np.ndarray], x0: np.ndarray) -> np.ndarray:
        """R×H: each human's ORCA problem avoids the one robot disc nearest to it now (base or arm).

        Several overlapping discs give a person nearly parallel half-planes, which makes the smoothed KKT
        system ill-conditioned (IPOPT's first step from a feasible warm start measured 2.5e3 long, then
        100 iterations without converging); the nearest part is the one a person steps around."""
        fp, nq = self._orca_footprint, self.robot.nq
        centres, _ = fp.at(self.robot, x0[:nq], x0[nq:])
        p0 = np.asarray(values[block.names["p0"]], dtype=float).reshape(2, -1).T
        mask = np.zeros((fp.n_discs, p0.shape[0]))
        mask[fp.nearest(centres, p0), np.arange(p0.shape[0])] = 1.0
        return mask

    def _obstacle_values(self, humans: list, obst: np.ndarray) -> dict[str, np.ndarray]:
        H, O = self.config.max_humans, self.config.max_obstacles
        table = np.zeros((3, O))
        table[:, : obst.shape[0]] = obst.T
        active = np.zeros(H + O)
        active[: len(humans)] = 1.0
        active[H: H + obst.shape[0]] = 1.0
        values = {OBSTACLES_PARAM: table}
        if H + O > 0:
            values["cbf_active"] = active
        return values

    def _bounds(self, nlp: Nlp, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds, the state rows widened around the measured state (see TrajectoryTools)."""
        lbw, ubw = nlp.lbw.copy(), nlp.ubw.copy()
        blk = nlp.variables["x"]
        lo, hi = self._traj.state_bounds(x0)
        lbw[blk.slice] = lo.ravel(order="F")
        ubw[blk.slice] = hi.ravel(order="F")
        return lbw, ubw

    # ------------------------------------------------------------------ warm start
    def _warm_start(self, level, x0: np.ndarray, human_values: dict, lbw, ubw, reuse_solution: bool) -> WarmStart:
        """Previous plan shifted one stage and rolled out from ``x0``; the previous solution's other variables
        and multipliers shifted too when it came from this same hierarchy (``reuse_solution``)."""
        c, nlp, mem = self.config, level.nlp, self._memory
        N = c.N
        if mem is not None:
            u = np.concatenate([mem.u[:, 1:], self._traj.braking_input(mem.x[:, -1])[:, None]], axis=1)
            xs = self._traj.rollout(x0, u)
        else:
            xs, u = self._traj.braking(x0)
        reuse = reuse_solution and mem is not None and mem.w is not None and mem.w.size == nlp.w0.size
        if reuse:
            K = c.kkt_stages()
            w = shift_blocks(mem.w, nlp.variables, N, human_stages=K)
            lam_x = shift_blocks(mem.lam_x, nlp.variables, N, human_stages=K)
            lam_g = shift_blocks(mem.lam_g, nlp.constraints, N, limit=mem.lam_g.size, human_stages=K)
        else:
            w, lam_x, lam_g = nlp.w0.copy(), None, None
        w = nlp.pack_variables({"x": xs[:, 1:], "u": u}, base=w)
        if "cbf_slack" in nlp.variables and not reuse:
            w = nlp.pack_variables({"cbf_slack": np.zeros(nlp.variables["cbf_slack"].shape)}, base=w)
        block = level.humans
        # A backend that re-solves the human block along the robot's warm start itself (the SQP's stage-wise
        # restoration does what the numeric ORCA rollout does, solving exactly only the problems its Newton
        # steps cannot) never needs the rollout, not even on cold steps (the first, and those after a
        # fallback). Measured (Ridgeback, 3 humans, 5 seeds, loaded box): cold steps 96-100 -> 63-70 ms median,
        # deadline misses 2.5-3.0 -> 1.3 %, the same goals and clearance.
        restores = getattr(self.backend, "handles_human_warm_start", False)
        rollout = c.human_warm_start == "rollout" and not restores
        cold = (not reuse and not restores) or rollout
        if block is not None and cold and hasattr(block, "warm_start"):
            pos, vel = (np.asarray(v) for v in self._footprint(xs))
            guesses = block.warm_start(human_values, pos, vel[:, :-1])
            w = nlp.pack_variables({k: v for k, v in guesses.items() if k in nlp.variables}, base=w)
        w = np.clip(w, lbw, ubw)
        return WarmStart(w=w, lam_x=lam_x, lam_g=lam_g)

    # ------------------------------------------------------------------ plans
    def _plan_from_solution(self, out: LevelOutcome, n_humans: int, n_obst: int) -> Plan:
        c = self.config
        X, U, hxy, hv, h, _slack = (np.asarray(v) for v in out.formulation.plan_fn(out.result.w, out.p))
        slack = _slack if out.formulation.nlp.variables.get("cbf_slack") is not None else None
        return self._make_plan(X, U, hxy.reshape(-1, 2, c.N + 1)[:n_humans].transpose(0, 2, 1),
                               hv.reshape(-1, 2, c.N)[:n_humans].transpose(0, 2, 1), h, n_humans, n_obst, slack)

    def _make_plan(self, X, U, humans_xy, humans_v, h, n_humans: int, n_obst: int, slack=None) -> Plan:
        r, c = self.robot, self.config
        Q = X[: r.nq]
        entities = self._entity_active(n_humans, n_obst)
        ns = len(np.asarray(r.sphere_radii))
        return Plan(dt=c.dt, q=Q.T.copy(), nu=X[r.nq:].T.copy(), u=np.asarray(U).T.copy(),
                    base=np.asarray(self._base_traj(Q)).T.copy(), ee=np.asarray(self._ee_traj(Q)).T.copy(),
                    humans=np.asarray(humans_xy), human_velocities=np.asarray(humans_v),
                    cbf_values=None if h is None else np.asarray(h), cbf_active=np.repeat(entities, ns),
                    cbf_slack=None if slack is None else np.asarray(slack), entity_active=entities)

    def _entity_active(self, n_humans: int, n_obst: int) -> np.ndarray:
        H, O = self.config.max_humans, self.config.max_obstacles
        ent = np.zeros(H + O, dtype=bool)
        ent[:n_humans] = True
        ent[H: H + n_obst] = True
        return ent

    def _pair_active(self, n_humans: int, n_obst: int) -> np.ndarray:
        return np.repeat(self._entity_active(n_humans, n_obst), self._traj.n_spheres)

    @staticmethod
    def _plan_safety(plan: Plan) -> tuple[float, float]:
        """(largest CBF slack of present entities, smallest h over the plan and present pairs)."""
        slack_max = 0.0
        if plan.cbf_slack is not None and plan.entity_active is not None and np.any(plan.entity_active):
            slack_max = float(np.max(plan.cbf_slack[plan.entity_active], initial=0.0))
        min_h = float("inf")
        if plan.cbf_values is not None and plan.cbf_active is not None and np.any(plan.cbf_active):
            min_h = float(np.min(plan.cbf_values[plan.cbf_active]))
        return slack_max, min_h

    def _fallback(self, state: RobotStateInput, humans: list, obst: np.ndarray, tasks: list,
                  stats: StepStats, main: HierarchyResult | None = None) -> tuple[Plan, str]:
        """The shifted previous plan if still admissible, else a re-plan of the top task with fixed
        (constant-velocity) predictions, else braking -- unless braking itself would violate the barrier
        against constant-velocity humans: then the first level's iterate that only the SQP's slack rule
        refused (every constraint met, some CBF slack), the one with the least slack ("unconverged").

        Measured before that last rule (8 humans, real-time budget): in a crowd every first-level iterate
        needs more slack than the rule's 5 mm, so the robot braked for 10-17 steps and the walkers walked
        into it (-0.65 m)."""
        c, r, tt = self.config, self.robot, self._traj
        x0 = state.x
        hum = tt.cvmm_positions(humans)
        radii = tt.human_radii(humans)
        active = self._pair_active(len(humans), obst.shape[0])
        zeros_v = np.zeros((len(humans), c.N, 2))
        pred = hum[: len(humans)].transpose(0, 2, 1)
        mem = self._memory
        if mem is not None and self._reuse < c.max_plan_reuse:
            u = np.concatenate([mem.u[:, 1:], tt.braking_input(mem.x[:, -1])[:, None]], axis=1)
            u = np.clip(u, r.u_min[:, None], r.u_max[:, None])
            X = tt.rollout(x0, u)
            h = tt.barrier_trajectory(X[: r.nq], hum, radii, obst)
            if tt.admissible(X, u, h, active):
                reuse = self._reuse + 1
                self._memory, self._reuse = _Memory(X, u, None, None, None), reuse
                return self._make_plan(X, u, pred, zeros_v, h, len(humans), obst.shape[0]), "shifted"
        rescue_cfg = self._rescue_config
        results = [] if main is None else [(main, True)]
        if rescue_cfg is not None:
            hier = get_hierarchy(r, rescue_cfg, tasks, self.backend, self._backend_key)
            result = self._solve(hier, rescue_cfg, state, humans, obst, tasks, stats, max_levels=1,
                                 tag="rescue:")
            if result.best is not None:
                return self._adopt(result.best, result, len(humans), obst.shape[0], keep_duals=False), "rescue"
            results.append((result, False))
        X, u = tt.braking(x0)
        h = tt.barrier_trajectory(X[: r.nq], hum, radii, obst)
        refused = [(res, is_main) for res, is_main in results
                   if res.outcomes and getattr(res.outcomes[0].result, "slack_refused", None) is not None]
        if refused and np.any(active) and float(np.min(h[active])) < 0.0:
            # the least slack; a tie goes to the main problem (listed first)
            res, is_main = min(refused, key=lambda item: item[0].outcomes[0].result.slack_refused)
            return self._adopt(res.outcomes[0], res, len(humans), obst.shape[0], keep_duals=is_main), "unconverged"
        self._memory = _Memory(X, u, None, None, None)
        self._reuse = c.max_plan_reuse  # keep braking until a solve succeeds
        return self._make_plan(X, u, pred, zeros_v, h, len(humans), obst.shape[0]), "braking"


def _footprint_function(robot, fp, N: int) -> ca.Function:
    """States nx x (N+1) -> (the footprint discs' centres 2R x (N+1), planar velocities 2R x (N+1)), as the
    human block sees the robot (the arm discs placed by the first column's configuration)."""
    X = ca.SX.sym("X", robot.nx, N + 1)
    motion = [fp.motion(robot, X[: robot.nq, k], X[robot.nq:, k], X[: robot.nq, 0]) for k in range(N + 1)]
    return ca.Function("footprint", [X], [ca.horzcat(*[m[0] for m in motion]), ca.horzcat(*[m[1] for m in motion])])
