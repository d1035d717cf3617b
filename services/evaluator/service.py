"""The evaluator service (see :mod:`services.evaluator`): CLI, subscriptions, writing the summary."""

from __future__ import annotations

import argparse
import json
import os
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import robots
from schemas import MissionEvent, Plan, RobotCommand, RobotState, SafetyStatus, StaticObstacles, WorldGroundTruth
from services.driver.scene import SceneError, robot_section
from services.evaluator import __doc__ as EVALUATOR_DOC
from services.evaluator.metrics import RunMetrics
from services.runtime import Node, Topic, run_node, service_parser
from services.runtime.cli import positive_float
from services.sequencer.history import HISTORY_SUFFIX, fetch_history

SERVICE = "evaluator"
SUMMARY_FILE = "summary.json"
#: Everything the evaluator accumulated, next to the summary: a restarted evaluator goes on from it.
STATE_FILE = "evaluator_state.json"
#: How long one query of the sequencer's event history waits for answers, s.
HISTORY_TIMEOUT_S = 1.0


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` to ``path`` atomically (a reader never sees half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def parse_label(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE")
    return key.strip(), value


class Evaluator:
    """Feeds :class:`RunMetrics` from the subscriptions; thread-safe."""

    def __init__(self, metrics: RunMetrics) -> None:
        self.metrics = metrics
        self.lock = threading.Lock()

    def _locked(self, method):
        def call(msg):
            with self.lock:
                method(msg)

        return call

    def subscribe(self, node: Node) -> None:
        m = self.metrics
        node.subscribe(WorldGroundTruth, self._locked(m.safety.on_ground_truth))
        node.subscribe(StaticObstacles, self._locked(m.safety.on_obstacles))
        node.subscribe(Plan, self._locked(m.solver.on_plan))
        node.subscribe(RobotCommand, self._locked(m.solver.on_command))
        node.subscribe(SafetyStatus, self._locked(m.on_safety))
        node.subscribe(MissionEvent, self._locked(m.on_event))
        node.subscribe(RobotState, self._locked(self._on_state))

    def _on_state(self, state: RobotState) -> None:
        if self.metrics.safety.robot is None and state.robot_name in robots.ROBOT_NAMES:
            self.metrics.safety.set_robot(state.robot_name)
        self.metrics.on_state(state)

    def summary(self) -> dict[str, Any]:
        with self.lock:
            return self.metrics.summary()

    def state(self) -> dict[str, Any]:
        with self.lock:
            return self.metrics.state()

    @property
    def has_start(self) -> bool:
        with self.lock:
            return self.metrics.mission.has_start

    def catch_up(self, node: Node) -> tuple[int, int]:
        """Ask the sequencer for the events published so far (a late subscription misses them);
        (events answered, how many of them were new)."""
        events = fetch_history(node.session, node.key(MissionEvent, HISTORY_SUFFIX), HISTORY_TIMEOUT_S)
        with self.lock:
            return len(events), sum(self.metrics.on_event(ev) for ev in events)


def supervisor() -> dict[str, Any]:
    """Who started this process: a restart by the same launcher has the same parent."""
    return {"ppid": os.getppid(), "under_launcher": os.environ.get("SM2ITH_UNDER_LAUNCHER") == "1"}


def restored_metrics(out: Path, robot: str | None, labels: dict[str, str], mode: str,
                     log) -> RunMetrics:  # fmt: skip
    """Fresh metrics, or (``mode`` always, or auto when this is a restart by the same launcher) those
    of the state the previous evaluator of this run left in ``out``."""
    fresh = RunMetrics(robot, labels)
    path = out / STATE_FILE
    if mode == "never" or not path.is_file():
        return fresh
    try:
        saved = json.loads(path.read_text())
        if mode == "auto" and not (supervisor()["under_launcher"] and saved.get("supervisor") == supervisor()):
            log.info("%s is from another run (not a restart by the same launcher): starting afresh", path)
            return fresh
        restored = RunMetrics(robot, labels)
        restored.restore(saved.get("metrics"))
    except (OSError, ValueError) as exc:
        log.warning("cannot go on from %s (%s): starting afresh", path, exc)
        return fresh
    m = restored.mission
    log.info("restarted: going on from %s (mission %s, %d event(s), %d ground-truth sample(s))", path, m.status,
             len(m.events), restored.safety.samples)  # fmt: skip
    return restored


def evaluate(node: Node, args: argparse.Namespace) -> int:
    robot = args.robot
    if args.scene:
        try:
            robot = robot_section(args.scene).name
        except SceneError as exc:
            node.log.error("%s", exc)
            return 2
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        node.log.error("cannot create %s: %s", out, exc)
        return 2
    labels = dict(args.label or [])
    evaluator = Evaluator(restored_metrics(out, robot, labels, args.restore, node.log))
    evaluator.subscribe(node)
    path = out / SUMMARY_FILE
    node.log.info("evaluating %s into %s", robot or "the robot of the first RobotState", path)
    node.set_state("running", f"writing {path}")

    def save() -> dict[str, Any]:
        write_json(out / STATE_FILE, {"supervisor": supervisor(), "metrics": evaluator.state()})
        summary = evaluator.summary()
        write_json(path, summary)
        return summary

    answered = False  # once the sequencer's history answered, the subscription has everything after it

    def catch_up() -> None:
        nonlocal answered
        try:
            got, new = evaluator.catch_up(node)
        except Exception as exc:  # noqa: BLE001 - a failed query must not end the evaluation
            node.log.warning("querying the mission's event history failed: %s", exc)
            return
        answered |= got > 0
        if new:
            node.log.info("%d mission event(s) from the sequencer's history (missed live)", new)

    catch_up()
    while not node.stop_event.wait(args.write_s):
        if not (answered and evaluator.has_start):
            catch_up()
        save()
    if not evaluator.has_start:
        catch_up()
    summary = save()
    node.log.info("mission %s in %s s; collisions %d; min distance %s m; intimate %s s; solver p50 %s / p95 %s ms; "
                  "steps %s, %d held by the separation monitor", summary["mission_status"], summary["mission_time_s"],
                  summary["collisions"], summary["min_human_distance_m"], summary["time_in_intimate_space_s"],
                  summary["solver_p50_ms"], summary["solver_p95_ms"],
                  ", ".join(f"{k} {n}" for k, n in summary["steps"].items() if n) or "none",
                  summary["steps_held_by_monitor"])  # fmt: skip
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        SERVICE, EVALUATOR_DOC,
        inputs=[Topic(WorldGroundTruth, note="collisions, distances"), Topic(StaticObstacles), Topic(Plan),
                Topic(RobotCommand), Topic(SafetyStatus), Topic(MissionEvent),
                Topic(RobotState, note="robot name, watchdog mode")],
    )  # fmt: skip
    e = parser.add_argument_group("evaluator options")
    e.add_argument("--out", required=True, metavar="DIR", help=f"directory of {SUMMARY_FILE}")
    e.add_argument("--robot", choices=robots.ROBOT_NAMES, help="robot model (default: the scene's, else the states')")
    e.add_argument("--scene", help="scene name or file: its robot section gives the robot")
    e.add_argument("--label", action="append", type=parse_label, metavar="KEY=VALUE",
                   help="a field copied into the summary, e.g. method=sm2ith (repeatable)")  # fmt: skip
    e.add_argument("--write-s", type=positive_float, default=2.0, help="rewrite the summary this often, wall s (2)")
    e.add_argument("--restore", choices=("auto", "always", "never"), default="auto",
                   help=f"go on from the {STATE_FILE} a previous evaluator left in --out: auto (default) when "
                        "restarted by the same launcher, always, or never")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(build_parser(), SERVICE, evaluate, argv)
