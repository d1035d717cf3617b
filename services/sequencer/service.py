"""The sequencer service (see :mod:`services.sequencer`): loading, Zenoh wiring, exit codes.

Time: the mission runs on the stamps of the robot states it receives (the driver's clock: simulated
time in simulation, wall time on hardware), so hold periods and timeouts mean the same in real time
and in lockstep; outgoing messages carry the latest state's stamp.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import robots
from schemas import MissionEvent, RobotState, TaskHierarchy, WorldObjects
from services.driver.scene import robot_section
from services.runtime import Node, Topic, run_node, service_parser
from services.runtime.cli import non_negative_float, positive_float
from services.scene import SceneError, load_scene
from services.sequencer import __doc__ as SEQUENCER_DOC
from services.sequencer.history import HISTORY_SUFFIX, EventHistory
from services.sequencer.mission import (
    EELevel, Mission, MissionError, ObjectRef, load_mission_file, mission_from_section,
)
from services.sequencer.runner import MissionRunner, Output, check_object_heights, within_reach_errors

SERVICE = "sequencer"
EXIT_DONE, EXIT_FAILED, EXIT_BAD_MISSION = 0, 1, 2


def scene_objects(scene: dict[str, Any]) -> dict[str, list[float]]:
    """Object positions of a scene's ``world.objects`` (``{id: {position: [x, y, z]}}`` or a list of
    ``{object_id|id|name, position}``), where they can be read: the world validates that section."""
    world = scene.get("world")
    objects = world.get("objects") if isinstance(world, dict) else None
    if isinstance(objects, dict):
        items = [{"id": k, **v} for k, v in objects.items() if isinstance(v, dict)]
    else:
        items = [item for item in objects if isinstance(item, dict)] if isinstance(objects, list) else []
    found: dict[str, list[float]] = {}
    for item in items:
        name = item.get("object_id", item.get("id", item.get("name")))
        position = item.get("position")
        if isinstance(name, str) and isinstance(position, list) and len(position) == 3:
            try:
                found[name] = [float(v) for v in position]
            except (TypeError, ValueError):
                continue
    return found


def referenced_objects(mission: Mission) -> set[str]:
    """The ids of the ``world/objects`` objects the mission's levels refer to."""
    return {level.target.object for phase in mission.phases for level in phase.levels
            if isinstance(level, EELevel) and isinstance(level.target, ObjectRef)}  # fmt: skip


def load_mission(args: argparse.Namespace) -> tuple[Mission, dict[str, list[float]]]:
    """The mission to run, checked against the robot's reach; :class:`MissionError` says what is wrong."""
    if bool(args.scene) == bool(args.mission):
        raise MissionError("give exactly one of --scene NAME and --mission FILE")
    objects: dict[str, list[float]] = {}
    scene: dict[str, Any] = {}
    if args.mission:
        mission = load_mission_file(args.mission, robot=args.robot)
    else:
        try:
            scene = load_scene(args.scene)
            robot = robot_section(args.scene).name if "robot" in scene else args.robot
        except SceneError as exc:
            raise MissionError(str(exc)) from None
        if args.robot and robot != args.robot:
            raise MissionError(f"--robot {args.robot} but scene {args.scene} is for {robot}")
        if "mission" not in scene:
            raise MissionError(f"scene {args.scene}: no 'mission' section (has: {', '.join(scene) or 'nothing'})")
        mission = mission_from_section(scene["mission"], scene=Path(args.scene).stem, robot=robot)
        objects = scene_objects(scene)
    problems = within_reach_errors(mission) + check_object_heights(mission, objects)
    if args.scene and "world" in scene:
        problems += [f"object {name!r} is not among the scene's world.objects ({', '.join(objects) or 'none'})"
                     for name in sorted(referenced_objects(mission) - set(objects))]  # fmt: skip
    if problems:
        raise MissionError(f"mission {mission.id} cannot be done by {mission.robot}: " + "; ".join(problems))
    return mission, objects


class SequencerService:
    """Feeds the :class:`MissionRunner` and publishes what it produces."""

    def __init__(self, node: Node, runner: MissionRunner, args: argparse.Namespace) -> None:
        self.node = node
        self.runner = runner
        self.args = args
        self.mission_id = runner.mission.id
        self.hierarchy_pub = node.publisher(TaskHierarchy)
        # events are rare and each one matters (a mission time needs `started`): block, never drop them
        self.event_pub = node.publisher(MissionEvent, reliable=True)
        self.history = EventHistory(node.session, node.key(MissionEvent, HISTORY_SUFFIX))
        self.lock = threading.Lock()
        self.finished = threading.Event()
        self.t_ns: int | None = None  # stamp of the latest robot state
        self.last_state_wall = time.monotonic()
        self.started_wall = time.monotonic()
        self._objects_checked = False
        self._warned_robot = False

    def stamp(self) -> int:
        return self.t_ns if self.t_ns is not None else self.node.clock.now_ns()

    # ------------------------------------------------------------------ inputs
    def on_state(self, msg: RobotState) -> None:
        if msg.robot_name != self.runner.robot.name:
            if not self._warned_robot:
                self.node.log.warning("ignoring RobotState of %s: the mission is for %s", msg.robot_name,
                                      self.runner.robot.name)  # fmt: skip
                self._warned_robot = True
            return
        with self.lock:
            self.t_ns = msg.stamp_ns
            self.last_state_wall = time.monotonic()
            self.emit(self.runner.update(msg.stamp_ns, state=msg))

    def on_objects(self, msg: WorldObjects) -> None:
        objects = {o.object_id: list(o.position) for o in msg.objects}
        with self.lock:
            if not self._objects_checked:
                self._objects_checked = True
                problems = check_object_heights(self.runner.mission, objects)
                if problems:
                    self.emit(self.runner.fail("; ".join(problems)))
                    return
            if self.t_ns is None:
                self.runner.objects = objects
                return
            self.emit(self.runner.update(self.t_ns, objects=objects))

    def on_timer(self) -> None:
        """Wall-time housekeeping: republish the hierarchy, notice silence, time out phases."""
        with self.lock:
            if self.finished.is_set():
                return
            now = time.monotonic()
            if self.runner.state is None:
                if self.args.start_timeout_s and now - self.started_wall > self.args.start_timeout_s:
                    self.emit(self.runner.fail(f"no RobotState on {self.node.key(RobotState)} within "
                                               f"{self.args.start_timeout_s:g} s: is the driver running?"))  # fmt: skip
                return
            if self.args.state_timeout_s and now - self.last_state_wall > self.args.state_timeout_s:
                self.emit(self.runner.fail(f"no RobotState for {now - self.last_state_wall:.1f} s "
                                           f"(limit {self.args.state_timeout_s:g} s)"))  # fmt: skip
                return
            self.emit(self.runner.check_timeout(self.t_ns))
            if self.runner.hierarchy is not None and not self.finished.is_set():
                self.publish_hierarchy()

    # ------------------------------------------------------------------ outputs
    def publish_hierarchy(self) -> None:
        self.hierarchy_pub.put(TaskHierarchy(stamp_ns=self.stamp(), mission_id=self.mission_id,
                                             levels=self.runner.hierarchy))  # fmt: skip

    def emit(self, out: Output) -> None:
        for line in self.runner.reanchored:
            self.node.log.info("re-anchored base line %s", line)
        self.runner.reanchored.clear()
        if out.hierarchy is not None:
            self.publish_hierarchy()
            self.node.log.info("hierarchy: %s", " > ".join(f"{s.label} [{s.kind}]" for s in out.hierarchy))
        for event in out.events:
            sent = self.event_pub.put(MissionEvent(stamp_ns=self.stamp(), mission_id=self.mission_id,
                                                   event=event.kind, active_level_names=event.levels,
                                                   detail=event.detail[:4096],
                                                   reason=event.reason[:4096] if event.reason else None))  # fmt: skip
            self.history.add(sent)
            log = self.node.log.error if event.kind == "failed" else self.node.log.info
            log("event %s: %s%s", event.kind, event.detail, f" - reason: {event.reason}" if event.reason else "")
        if self.runner.finished and not self.finished.is_set():
            self.finished.set()


def sequence(node: Node, args: argparse.Namespace) -> int:
    """Run the mission; exit 0 when done, 1 when failed, 2 if it cannot be loaded."""
    try:
        mission, _ = load_mission(args)
    except MissionError as exc:
        node.log.error("%s", exc)
        return EXIT_BAD_MISSION
    runner = MissionRunner(mission)
    service = SequencerService(node, runner, args)
    node.subscribe(RobotState, service.on_state)
    node.subscribe(WorldObjects, service.on_objects)
    node.log.info("mission %s for %s: %s", mission.id, mission.robot,
                  " -> ".join(f"{p.name} ({p.event})" for p in mission.phases))  # fmt: skip
    for line in mission.drawn:
        node.log.info("drawn: %s", line)
    node.set_state("running", f"mission {mission.id}")

    def housekeeping() -> None:
        while not node.stop_event.wait(args.republish_s):
            try:
                service.on_timer()
            except Exception:
                node.log.exception("sequencer housekeeping failed")

    threading.Thread(target=housekeeping, name="sequencer-housekeeping", daemon=True).start()
    while not node.stopped and not service.finished.wait(0.05):
        pass
    if not service.finished.is_set():  # stopped by a signal
        return 130
    node.wait(args.linger_s)  # let the final event reach the network
    node.stop()
    return EXIT_DONE if runner.finished == "done" else EXIT_FAILED


def build_parser() -> argparse.ArgumentParser:
    parser = service_parser(
        SERVICE, SEQUENCER_DOC,
        inputs=[Topic(RobotState), Topic(WorldObjects, note="positions of the objects to pick")],
        outputs=[Topic(TaskHierarchy, note="on change and every --republish-s"), Topic(MissionEvent),
                 Topic(MissionEvent, HISTORY_SUFFIX, note="queryable: every event so far, for late joiners")],
    )  # fmt: skip
    opts = parser.add_argument_group("sequencer options")
    opts.add_argument("--scene", help="scene name or file (its robot and mission sections)")
    opts.add_argument("--mission", metavar="FILE", help="mission file or name in deploy/missions/")
    opts.add_argument("--robot", choices=robots.ROBOT_NAMES, help="robot, for a mission file that does not name one")
    opts.add_argument("--republish-s", type=positive_float, default=0.5,
                      help="republish the hierarchy this often, wall s (default 0.5)")  # fmt: skip
    opts.add_argument("--start-timeout-s", type=non_negative_float, default=60.0,
                      help="fail if no robot state arrives within this, wall s (default 60, 0: wait forever)")  # fmt: skip
    opts.add_argument("--state-timeout-s", type=non_negative_float, default=30.0,
                      help="fail if robot states stop for this long, wall s (default 30, 0: never)")  # fmt: skip
    opts.add_argument("--linger-s", type=non_negative_float, default=0.3,
                      help="stay this long after the final event before exiting, wall s (default 0.3)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    return run_node(build_parser(), SERVICE, sequence, argv)
