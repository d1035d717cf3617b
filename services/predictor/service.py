"""The predictor service: answers each ``HumanTracks`` with ``HumanPredictions`` stamped alike.

The model (:mod:`services.predictor.models`) is chosen at start-up with ``--model``; to swap models
while the stack runs, stop this process and start another (the liveliness token is always
``predictor``, which the controller watches; it falls back on its own while none is alive).

Tracks are predicted on a worker thread, newest first: a tracks message that is superseded by a
newer one before the worker gets to it is skipped (counted in the heartbeat detail), so the service
never falls behind, and the last message of a burst (in lockstep: the one stamped ``t_k``) is always
answered. The ``orca`` model also follows ``RobotState`` (the robot base as a disc, from the robot
model; it waits up to ``--robot-wait-s`` for a state stamped no earlier than the tracks, then
extrapolates the newest one) and ``StaticObstacles``. If a roll-out fails, that message is answered
with the constant-velocity prediction (``model: cvmm``) and the failure is logged.
"""

from __future__ import annotations

import argparse
import logging
import threading
from collections.abc import Sequence

from schemas import HumanPrediction, HumanPredictions, HumanTracks, RobotState, StaticObstacles
from services.predictor.models import MODEL_NAMES, ConstantVelocity, RobotDisc, TrackedHuman, make_model
from services.runtime import Node, Topic, run_node, service_parser
from services.runtime.cli import non_negative_float, positive_float, positive_int
from services.runtime.pubsub import RateLimitedLog
from services.world.robot_base import RobotBaseReader

SERVICE = "predictor"


class RobotWatch:
    """The newest ``RobotState`` and the base disc of its robot (readers cached per robot name)."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self._cond = threading.Condition()
        self._state: RobotState | None = None
        self._arriving = 0  # states being checked (the first one loads its robot's model: slow)
        self._readers: dict[str, RobotBaseReader] = {}
        self._reject_log = RateLimitedLog(node.log, node.config.reject_log_s)

    def on_state(self, state: RobotState, key: str) -> None:
        with self._cond:
            self._arriving += 1
        try:
            self._accept(state, key)
        finally:
            with self._cond:
                self._arriving -= 1
                self._cond.notify_all()

    def _accept(self, state: RobotState, key: str) -> None:
        try:
            reader = self._reader(state.robot_name)
            reader.check(state)
        except ValueError as exc:
            n = self.node.stats.count_rejected(key)
            self._reject_log.log(logging.WARNING, key, f"rejected RobotState on {key} (#{n}): {exc}")
            return
        with self._cond:
            if self._state is None or state.stamp_ns >= self._state.stamp_ns:
                self._state = state

    def _is_new(self, stamp_ns: int) -> bool:
        if self._state is not None:
            return self._state.stamp_ns >= stamp_ns
        return not self._arriving  # the first state was rejected: nothing to wait for

    def _reader(self, name: str) -> RobotBaseReader:
        if name not in self._readers:
            self._readers[name] = RobotBaseReader(name)  # UnknownRobotError is a ValueError
        return self._readers[name]

    def disc_at(self, stamp_ns: int, wait_s: float, stop: threading.Event) -> RobotDisc | None:
        """The base disc at ``stamp_ns``: waits up to ``wait_s`` for a state stamped >= it, then
        extrapolates the newest state. None if no state has arrived and none is being checked, or if the
        first one is still being checked after ``wait_s``."""
        with self._cond:
            if self._state is None and not self._arriving:
                return None
            self._cond.wait_for(lambda: self._is_new(stamp_ns) or stop.is_set(), timeout=wait_s)
            state = self._state
        if state is None:
            return None
        motion = self._reader(state.robot_name).motion(state)
        return RobotDisc(tuple(motion.position_at(stamp_ns)), tuple(motion.velocity), motion.radius)


class PredictorService:
    """Predicts each tracks message with one model (see the module docstring)."""

    def __init__(self, node: Node, model, horizon: int, dt: float, robot_wait_s: float = 0.2) -> None:
        self.node = node
        self.model = model
        self.horizon = horizon
        self.dt = dt
        self.robot_wait_s = robot_wait_s
        self.answered = 0
        self.skipped = 0
        self.fallbacks = 0
        self._fallback = ConstantVelocity()
        self._pending: HumanTracks | None = None
        self._wake = threading.Condition()
        self._obstacles: list[tuple[float, float, float]] = []
        self._pub = node.publisher(HumanPredictions, reliable=True)  # a lockstep controller waits for its stamp
        self.robot: RobotWatch | None = None
        if model.name == "orca":
            self.robot = RobotWatch(node)
            node.subscribe(RobotState, self.robot.on_state, with_key=True)
            node.subscribe(StaticObstacles, self._on_obstacles)
        node.subscribe(HumanTracks, self._on_tracks)
        self._worker = threading.Thread(target=self._work, name="predictor-worker", daemon=True)

    def _on_obstacles(self, msg: StaticObstacles) -> None:
        self._obstacles = [(o.center[0], o.center[1], o.radius) for o in msg.obstacles]

    def _on_tracks(self, msg: HumanTracks) -> None:
        with self._wake:
            if self._pending is not None:
                if msg.stamp_ns < self._pending.stamp_ns:
                    return  # older than what is waiting: the waiting one wins
                self.skipped += 1
            self._pending = msg
            self._wake.notify()

    def start(self) -> None:
        self._worker.start()

    def join(self) -> None:
        with self._wake:
            self._wake.notify_all()
        self._worker.join(timeout=2.0)

    def _work(self) -> None:
        stop = self.node.stop_event
        while not stop.is_set():
            with self._wake:
                self._wake.wait_for(lambda: self._pending is not None or stop.is_set(), timeout=0.2)
                msg, self._pending = self._pending, None
            if msg is not None:
                try:
                    self._pub.put(self.predict(msg))
                    self.answered += 1
                except Exception:  # noqa: BLE001 - a bad message must not stop the worker
                    self.node.log.exception("could not predict tracks stamped %d", msg.stamp_ns)
                if self.answered % 500 == 1 or self.skipped or self.fallbacks:
                    self._update_detail()

    def _update_detail(self) -> None:
        self.node.set_state(self.node.state if self.node.state != "starting" else "running",
                            f"model {self.model.name}: answered {self.answered}, skipped {self.skipped}, "
                            f"fallbacks {self.fallbacks}")  # fmt: skip

    def predict(self, tracks: HumanTracks) -> HumanPredictions:
        """The predictions for one tracks message (same stamp)."""
        humans = [TrackedHuman(t.track_id, tuple(t.position), tuple(t.velocity), t.radius) for t in tracks.tracks]
        model = self.model
        try:
            robot = None
            if self.robot is not None:
                robot = self.robot.disc_at(tracks.stamp_ns, self.robot_wait_s, self.node.stop_event)
            predictions = model.predict(humans, self.horizon, self.dt, robot=robot, obstacles=list(self._obstacles))
        except Exception as exc:  # noqa: BLE001 - e.g. a roll-out QP that fails: fall back, say so
            if model is self._fallback:
                raise
            self.fallbacks += 1
            self.node.log.warning("%s prediction failed at stamp %d (%r): answered with cvmm", model.name,
                                  tracks.stamp_ns, exc)  # fmt: skip
            model = self._fallback
            predictions = model.predict(humans, self.horizon, self.dt)
        return HumanPredictions(
            stamp_ns=tracks.stamp_ns, model=model.name, dt=self.dt, horizon=self.horizon,
            predictions=[
                HumanPrediction(track_id=p.track_id, desired_velocity=p.desired_velocity.tolist(),
                                trajectory=p.trajectory.tolist())
                for p in predictions
            ],
        )  # fmt: skip


def serve(node: Node, args: argparse.Namespace) -> int:
    orca = {name: getattr(args, name) for name in ("tau", "v_max", "a_max", "responsibility_robot")
            if getattr(args, name) is not None}  # fmt: skip
    try:
        model = make_model(args.model, args.dt, **(orca if args.model == "orca" else {}))
    except ValueError as exc:
        node.log.error("bad predictor settings: %s", exc)
        return 2
    service = PredictorService(node, model, args.horizon, args.dt, args.robot_wait_s)
    service.start()
    node.log.info("predicting with %s: horizon %d x %.3f s", model.name, args.horizon, args.dt)
    node.run_forever()
    service.join()
    node.log.info("answered %d tracks message(s), skipped %d superseded, %d fallback(s)", service.answered,
                  service.skipped, service.fallbacks)  # fmt: skip
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        SERVICE, __doc__,
        inputs=[Topic(HumanTracks), Topic(RobotState, note="orca only"), Topic(StaticObstacles, note="orca only")],
        outputs=[Topic(HumanPredictions, note="one per tracks message, same stamp")],
    )  # fmt: skip
    p = parser.add_argument_group("predictor options")
    p.add_argument("--model", choices=MODEL_NAMES, default="cvmm", help="prediction model (default cvmm)")
    p.add_argument("--horizon", type=positive_int, default=10, help="prediction steps N (default 10)")
    p.add_argument("--dt", type=positive_float, default=0.1, help="time between prediction points, s (default 0.1)")
    p.add_argument("--robot-wait-s", dest="robot_wait_s", type=non_negative_float, default=0.2,
                   help="orca: wall s to wait for a robot state as new as the tracks (default 0.2)")  # fmt: skip
    p.add_argument("--tau", type=positive_float, help="orca: time horizon against agents, s (default 2)")
    p.add_argument("--v-max", dest="v_max", type=positive_float, help="orca: human top speed, m/s (default 1.5)")
    p.add_argument("--a-max", dest="a_max", type=positive_float, help="orca: human acceleration limit (default 2)")
    p.add_argument("--responsibility-robot", dest="responsibility_robot", type=positive_float,
                   help="orca: share of the avoidance a human takes against the robot, (0, 1] (default 0.5)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(build_parser(), SERVICE, serve, argv)
