"""The controller service (see :mod:`services.controller`): CLI, Zenoh wiring, the two stepping loops."""

from __future__ import annotations

import argparse
import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

import robots

from schemas import HumanPredictions, HumanTracks, Plan, RobotCommand, RobotState, StaticObstacles, TaskHierarchy
from schemas import WorldClock
from services.controller import __doc__ as CONTROLLER_DOC
from services.controller.inputs import InputBook
from services.controller.planner import DEFAULT_TRACKS_MAX_AGE_S, Planner, StepInputs, StepResult
from services.driver.scene import SceneError, robot_section
from services.runtime import Node, Topic, run_node, service_parser
from services.runtime.cli import non_negative_float, non_negative_int, positive_float, positive_int
from services.runtime.clock import NS_PER_S
from services.runtime.pubsub import RateLimitedLog
from sm2ith.backends import available_backends
from sm2ith.config import METHODS, REALTIME_STEP_BUDGET_S, ControllerConfig, DetourConfig, SafetyConfig
from sm2ith.humans import HumanModelParams

SERVICE = "controller"
PREDICTOR = "predictor"
EXIT_BAD_INPUT = 2
#: Real time: predictions are used when stamped at most this long before the newest tracks.
PREDICTION_LAG_NS = 100_000_000
#: Lockstep default per-level solver wall-time budget: effectively none, so that iterations, not
#: wall time, end every solve (the same run twice gives the same trajectory).
LOCKSTEP_TIME_LIMIT_S = 60.0
REALTIME_TIME_LIMIT_S = 0.15


@dataclass(frozen=True)
class Tick:
    t_ns: int
    step: int


class TickInbox:
    """The newest ``WorldClock`` tick, and whether one arrived since the planning loop last looked."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._tick: Tick | None = None
        self._count = 0
        self._seen = 0
        self.realtime_seen = False

    def on_clock(self, msg: WorldClock) -> None:
        with self._cond:
            if not msg.lockstep:
                self.realtime_seen = True
                return
            self._tick = Tick(msg.sim_time_ns, msg.step)
            self._count += 1
            self._cond.notify_all()

    def next(self, timeout_s: float) -> Tick | None:
        """The newest tick if one (even a repeat) arrived since the last call, waiting up to ``timeout_s``."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._count > self._seen, timeout_s):
                return None
            self._seen = self._count
            return self._tick


class ControllerService:
    """Feeds the :class:`Planner` and publishes its commands and plans (see :mod:`services.controller`)."""

    def __init__(self, node: Node, planner: Planner, args: argparse.Namespace) -> None:
        self.node = node
        self.planner = planner
        self.args = args
        self.lockstep = bool(args.lockstep)
        self.book = InputBook()
        self.ticks = TickInbox()
        self.predictor_alive = threading.Event()
        self.command_pub = node.publisher(RobotCommand, reliable=self.lockstep)
        self.plan_pub = node.publisher(Plan)
        self.log = node.log
        self._hold_log = RateLimitedLog(node.log, 2.0)
        self._last_hold = ""
        self._last_source = ""
        self._answered: tuple[int, RobotCommand] | None = None
        self._last_solve_ms = 0.0
        node.subscribe(RobotState, self.book.put_state)
        node.subscribe(HumanTracks, self.book.put_tracks)
        node.subscribe(HumanPredictions, self.book.put_predictions)
        node.subscribe(TaskHierarchy, self.book.put_hierarchy)
        node.subscribe(StaticObstacles, self.book.put_obstacles)
        if self.lockstep:
            node.subscribe(WorldClock, self.ticks.on_clock, max_age_s=None, max_future_s=None)
        node.watch_alive(self._on_alive)

    # ------------------------------------------------------------------ liveliness
    def _on_alive(self, service: str, alive: bool) -> None:
        if service != PREDICTOR:
            return
        if alive:
            self.predictor_alive.set()
            self.log.info("predictor alive: using its predictions")
        else:
            self.predictor_alive.clear()
            self.log.warning("predictor gone: constant velocity from the tracks until one is back")

    # ------------------------------------------------------------------ publishing
    def publish(self, result: StepResult) -> RobotCommand | None:
        command = result.command
        if result.plan is not None and command is not None:
            plan = self.plan_pub.put(result.plan)
            command = command.model_copy(update={"plan_seq": plan.seq})
        if command is not None:
            command = self.command_pub.put(command)
        self._report(result)
        return command

    def _report(self, result: StepResult) -> None:
        if result.held and result.held != self._last_hold:
            self._hold_log.log(logging.WARNING, "hold", f"holding the robot still: {result.held}")
        elif not result.held and self._last_hold:
            self.log.info("planning again (was holding: %s)", self._last_hold)
        self._last_hold = result.held
        if result.command is not None and result.prediction_source != self._last_source:
            self.log.info("humans' desired velocities from: %s", result.prediction_source)
            self._last_source = result.prediction_source
        if result.plan is not None:
            self._last_solve_ms = result.solve_ms
        c = self.planner.counters
        fallbacks = ", ".join(f"{k} {v}" for k, v in sorted(c.fallbacks.items()) if k != "none") or "none"
        self.node.set_state(
            "degraded" if result.held and result.held != "no task hierarchy yet" else "running",
            f"{'lockstep' if self.lockstep else 'real time'} {self.planner.config.method}: step {c.steps}, solved "
            f"{c.solved}, holds {c.holds}, rejected {c.rejected}, fallbacks {fallbacks}, predictions "
            f"{result.prediction_source}, last solve {self._last_solve_ms:.0f} ms",
        )  # fmt: skip

    # ------------------------------------------------------------------ start-up
    def prepare(self) -> None:
        """Build the standard solvers; in lockstep also wait for the services and the first hierarchy."""
        if self.args.prebuild:
            for line in self.planner.prebuild():
                self.log.info("solvers: %s", line)
        if not self.lockstep:
            return
        wait = self.args.start_wait_s
        names = [n for n in self.args.wait_for.split(",") if n.strip()] if self.args.wait_for else []
        if names and not self.node.wait_for_services([n.strip() for n in names], wait):
            missing = sorted(set(n.strip() for n in names) - self.node.alive_services())
            self.log.warning("still not alive after %.0f s: %s; going on without them", wait, ", ".join(missing))
        if not self.book.wait_any_hierarchy(wait, self.node.stop_event) and not self.node.stopped:
            self.log.warning("no task hierarchy after %.0f s: holding the robot still until one arrives", wait)

    # ------------------------------------------------------------------ lockstep
    def run_lockstep(self) -> None:
        stop = self.node.stop_event
        while not stop.is_set():
            tick = self.ticks.next(0.2)
            if tick is None:
                if self.ticks.realtime_seen:
                    self._hold_log.log(logging.WARNING, "mode", "the world runs in real time but this controller "
                                       "is --lockstep: no command is sent")  # fmt: skip
                continue
            if self._answered is not None:
                t_done, command = self._answered
                if tick.t_ns == t_done:  # a repeated tick: answer again, never solve twice
                    self.command_pub.put(command)
                    continue
                if tick.t_ns < t_done:
                    self.log.warning("the world went back from t = %.2f s to %.2f s (restarted?): planning afresh",
                                     t_done / NS_PER_S, tick.t_ns / NS_PER_S)  # fmt: skip
                    self.planner.reset()
                    self.book.drop_after(tick.t_ns)
            result = self.step_at(tick.t_ns)
            if result is None:
                continue  # no state stamped t_k yet: the world re-sends the tick
            command = self.publish(result)
            if command is not None:
                self._answered = (tick.t_ns, command)

    def step_at(self, t_ns: int) -> StepResult | None:
        """One lockstep step for the tick at ``t_ns`` (None: no robot state stamped ``t_ns`` arrived)."""
        a, book, stop = self.args, self.book, self.node.stop_event
        state = book.wait_state(t_ns, a.state_wait_s, stop)
        if state is None:
            self._hold_log.log(logging.WARNING, "state", f"no RobotState stamped t = {t_ns / NS_PER_S:.2f} s "
                               f"within {a.state_wait_s:g} s: waiting for the tick again")  # fmt: skip
            return None
        tracks = book.wait_tracks(t_ns, a.tracks_wait_s, stop)
        if tracks is None:
            tracks = book.newest_tracks()
            self._hold_log.log(logging.WARNING, "tracks", f"no HumanTracks stamped t = {t_ns / NS_PER_S:.2f} s "
                               f"within {a.tracks_wait_s:g} s: using the newest"
                               + (f" (t = {tracks.stamp_ns / NS_PER_S:.2f} s)" if tracks else " (none)"))
        predictions = None
        if tracks is not None:
            predictions = book.predictions_at(tracks.stamp_ns)
            if predictions is None and self.predictor_alive.is_set():
                predictions = book.wait_predictions(tracks.stamp_ns, a.prediction_wait_s, stop)
        inputs = StepInputs(state, tracks, predictions, book.obstacles_now(), book.hierarchy_for(t_ns))
        return self.planner.step(inputs, stamp_ns=t_ns)

    # ------------------------------------------------------------------ real time
    def step_now(self) -> None:
        """One real-time step on the newest inputs (skipped while no fresh robot state is there)."""
        state, _, hierarchy, obstacles = self.book.latest()
        if state is None:
            return
        age_s = (self.node.clock.now_ns() - state.stamp_ns) / NS_PER_S
        if age_s > self.args.state_max_age_s:
            self._hold_log.log(logging.WARNING, "stale", f"newest RobotState is {age_s:.2f} s old "
                               f"(limit {self.args.state_max_age_s:g} s): no command")  # fmt: skip
            return
        tracks, predictions = self._realtime_humans()
        inputs = StepInputs(state, tracks, predictions, obstacles, hierarchy)
        result = self.planner.step(inputs, stamp_ns=state.stamp_ns)
        self.publish(result)

    def _realtime_humans(self) -> tuple[HumanTracks | None, HumanPredictions | None]:
        """The newest tracks, with their predictions if the predictor answered them (or a very recent
        tracks message it did answer)."""
        book = self.book
        newest = book.newest_tracks()
        if newest is None:
            return None, None
        predictions = book.predictions_at(newest.stamp_ns)
        if predictions is None and self.predictor_alive.is_set():
            predictions = book.wait_predictions(newest.stamp_ns, self.args.realtime_prediction_wait_s)
        if predictions is not None:
            return newest, predictions
        answered = book.newest_answered_tracks(PREDICTION_LAG_NS)
        return answered if answered is not None else (newest, None)

    def run_realtime(self) -> None:
        self.node.periodic(1.0 / self.args.rate_hz, self.step_now, "control")
        self.node.run_forever()


def cv_guard_stages(text: str) -> int | None:
    """``--cv-guard``: a number of stages (0: off) or ``auto`` (None: the robot's stopping time + 1)."""
    if text.strip().lower() == "auto":
        return None
    return non_negative_int(text)


def level_weights(text: str) -> tuple[float, ...]:
    """``--weights``: comma-separated positive level weights of the ``weighted`` method, highest priority first."""
    try:
        weights = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated numbers, e.g. 1,0.1") from None
    if not weights or not all(np.isfinite(w) and w > 0 for w in weights):
        raise argparse.ArgumentTypeError(f"{text!r}: every weight must be a positive number")
    return weights


def controller_config(args: argparse.Namespace, robot_name: str) -> ControllerConfig:
    """The core's configuration from the command line."""
    time_limit = args.time_limit_s or (LOCKSTEP_TIME_LIMIT_S if args.lockstep else REALTIME_TIME_LIMIT_S)
    human_model = None if abs(args.dt - HumanModelParams().dt) < 1e-12 else HumanModelParams(dt=args.dt)
    defaults = ControllerConfig()
    margin = defaults.safety.human_margin if args.human_margin is None else args.human_margin
    safety = replace(defaults.safety, human_margin=margin, reaction_steps=args.cv_guard)
    return ControllerConfig(robot=robot_name, method=args.method, N=args.N, dt=args.dt, max_humans=args.max_humans,
                            max_obstacles=args.max_obstacles, backend=args.backend, time_limit=time_limit,
                            human_model=human_model, safety=safety, human_kkt_stages=args.kkt_stages,
                            step_budget=None if args.lockstep else REALTIME_STEP_BUDGET_S,
                            detour=replace(defaults.detour, enabled=args.detour),
                            weighted_weights=args.weights or defaults.weighted_weights)  # fmt: skip


def resolve_robot_name(args: argparse.Namespace) -> str:
    """The robot from ``--robot`` or the scene's robot section (they must agree if both are given)."""
    name = args.robot
    if args.scene:
        scene_robot = robot_section(args.scene).name
        if name and name != scene_robot:
            raise SceneError(f"--robot {name} but scene {args.scene} is for {scene_robot}")
        name = scene_robot
    if not name:
        raise SceneError("give --robot (stretch3 | ridgeback_ur10) or a --scene with a robot section")
    return name


def serve(node: Node, args: argparse.Namespace) -> int:
    try:
        config = controller_config(args, resolve_robot_name(args))
        planner = Planner(config, tracks_max_age_s=args.tracks_max_age_s)
    except (SceneError, ValueError) as exc:
        node.log.error("cannot start the controller: %s", exc)
        return EXIT_BAD_INPUT
    service = ControllerService(node, planner, args)
    c = config
    node.log.info("controller for %s: method %s, backend %s, N %d x %.2f s, up to %d humans / %d obstacles, %s",
                  c.robot, c.method, c.backend, c.N, c.dt, c.max_humans, c.max_obstacles,
                  "lockstep" if args.lockstep else f"real time at {args.rate_hz:g} Hz")  # fmt: skip
    options = c.method_options()
    node.log.info("%s as the paper states it%s", c.method,
                  f", plus (not in the paper): {', '.join(options)}" if options else "")
    node.set_state("starting", "building solvers")
    service.prepare()
    if node.stopped:
        return 0
    node.set_state("running", "waiting for inputs")
    if args.lockstep:
        service.run_lockstep()
    else:
        service.run_realtime()
    cnt = planner.counters
    node.log.info("stopped after %d step(s): %d solved, %d hold(s), %d rejected input(s), fallbacks %s", cnt.steps,
                  cnt.solved, cnt.holds, cnt.rejected, dict(cnt.fallbacks))  # fmt: skip
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        SERVICE, CONTROLLER_DOC,
        inputs=[Topic(RobotState), Topic(HumanTracks), Topic(HumanPredictions, note="desired velocities"),
                Topic(TaskHierarchy), Topic(StaticObstacles), Topic(WorldClock, note="--lockstep: one step per tick")],
        outputs=[Topic(RobotCommand, note="stamped with the state's time"),
                 Topic(Plan, note="robot plan, coupled human predictions, solver stats")],
    )  # fmt: skip
    c = parser.add_argument_group("controller options")
    c.add_argument("--robot", choices=robots.ROBOT_NAMES, help="robot model (default: the scene's)")
    c.add_argument("--scene", help="scene name or file: its robot section gives the robot")
    c.add_argument("--method", choices=METHODS, default="sm2ith",
                   help="sm2ith (ORCA-KKT humans), cvmm / react (fixed predictions), weighted (one weighted NLP)")
    mode = c.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="one step per WorldClock tick (deterministic)")
    mode.add_argument("--realtime", action="store_true", help="a step every 1/--rate-hz of the node clock (default)")
    c.add_argument("--weights", type=level_weights, default=None, metavar="W1,W2",
                   help="weighted: the level weights, highest priority first, the last one repeating (default "
                        f"{','.join(f'{w:g}' for w in ControllerConfig().weighted_weights)}; the paper's W_ee, W_base)")
    c.add_argument("--rate-hz", type=positive_float, default=10.0, help="real time: steps per second (default 10)")
    c.add_argument("--backend", choices=available_backends(), default="ipopt", help="solver backend (default ipopt)")
    c.add_argument("--N", type=positive_int, default=10, help="horizon, steps (default 10)")
    c.add_argument("--kkt-stages", type=positive_int, default=None, metavar="K",
                   help="sm2ith/weighted: embed the people's ORCA-KKT problems on the first K stages only, constant "
                        "velocity after (default: the whole horizon; K 5 measured ~0.75x the step time, predictions "
                        "within 8 cm — python -m bench.solver --kkt-stages 2 3 5)")
    c.add_argument("--dt", type=positive_float, default=0.1, help="step of the plan, s (default 0.1)")
    c.add_argument("--max-humans", type=non_negative_int, default=3, help="humans planned with, nearest first (3)")
    c.add_argument("--max-obstacles", type=non_negative_int, default=2, help="static obstacles planned with (2)")
    c.add_argument("--human-margin", type=non_negative_float, default=None,
                   help="clearance the plan's DT-CBF keeps beyond each person's cylinder, m (default "
                        f"{SafetyConfig().human_margin:g}: the tracker's 99 %% position bound; the driver's separation "
                        "monitor keeps its own, larger distances for people it cannot monitor)")
    c.add_argument("--cv-guard", type=cv_guard_stages, default=0, metavar="STAGES",
                   help="not in the paper, off by default: the interactive methods' plan must also keep the DT-CBF "
                        "against every person carrying on at constant velocity on the first STAGES stages (as if "
                        "they did not react; 'auto': the robot's stopping time + 1 stage). Reported in the plan's "
                        "options and the start-up log")
    c.add_argument("--time-limit-s", type=positive_float, default=None,
                   help=f"solver wall-time budget per level, s (default: {REALTIME_TIME_LIMIT_S} in real time; "
                        f"{LOCKSTEP_TIME_LIMIT_S:g} in lockstep, where iterations bound each solve)")  # fmt: skip
    c.add_argument("--no-detour", dest="detour", action="store_false",
                   help="never send the base around a person standing (or an obstacle) in its way; by default it "
                        f"goes round one within {DetourConfig().lookahead:g} m ahead, which the 1 s horizon alone "
                        "does not (sm2ith.detour)")
    c.add_argument("--no-prebuild", dest="prebuild", action="store_false",
                   help="do not build the standard mission solvers before the first step")  # fmt: skip
    w = parser.add_argument_group("waiting for inputs")
    w.add_argument("--wait-for", default="", metavar="SERVICES",
                   help="lockstep: before the first answer, wait for these services to be alive, e.g. "
                        "tracker,predictor,sequencer (default: none)")  # fmt: skip
    w.add_argument("--start-wait-s", type=non_negative_float, default=30.0,
                   help="lockstep: wall s to wait for --wait-for and the first task hierarchy (default 30)")
    w.add_argument("--state-wait-s", type=positive_float, default=2.0,
                   help="lockstep: wall s to wait for the state stamped t_k (default 2)")  # fmt: skip
    w.add_argument("--tracks-wait-s", type=positive_float, default=1.0,
                   help="lockstep: wall s to wait for the tracks stamped t_k, then take the newest (default 1)")
    w.add_argument("--prediction-wait-s", type=non_negative_float, default=0.5,
                   help="lockstep: wall s to wait for a live predictor's answer, then constant velocity (0.5)")
    w.add_argument("--realtime-prediction-wait-s", type=non_negative_float, default=0.02,
                   help="real time: the same, s (default 0.02)")  # fmt: skip
    w.add_argument("--tracks-max-age-s", type=positive_float, default=DEFAULT_TRACKS_MAX_AGE_S,
                   help="hold the robot while the newest human tracks are older than this vs the robot state, s "
                        f"(default {DEFAULT_TRACKS_MAX_AGE_S:g}): it does not drive on where people were")
    w.add_argument("--state-max-age-s", type=positive_float, default=0.3,
                   help="real time: no command from a state older than this, s of the node clock (0.3)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not (args.robot or args.scene):
        parser.exit(2, f"{parser.prog}: error: give --robot NAME or --scene NAME\n")
    if args.scene:
        try:
            resolve_robot_name(args)
        except SceneError as exc:
            parser.exit(2, f"{parser.prog}: error: {exc}\n")
    return run_node(parser, SERVICE, serve, argv)
