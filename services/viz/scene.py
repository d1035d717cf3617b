"""Wire messages -> Rerun log items: what the viz draws for each message. Pure: no Zenoh, no logging.

:class:`SceneConverter` turns one message into a list of :class:`LogItem` (entity path, Rerun
archetype). It keeps a little state (the robot's base trail, the last safety state, the latest
task hierarchy) so that, e.g., a changed safety state becomes a log line. Entity layout::

    world/robot/{spheres,base,ee,trail}        RobotState (collision spheres from the robot model)
    world/plan/{base,ee,humans}                Plan: base/EE plans, humans as the controller predicts them
    world/humans/{tracks,covariance,intimate_space,velocity,predictions,detections}
    world/ground_truth/humans                  WorldGroundTruth (evaluation only)
    world/obstacles                            StaticObstacles (cylinders)
    world/tasks/{targets,lines}                TaskHierarchy (level 0, the active task, highlighted)
    plots/solver_ms/*, plots/iterations/*, plots/status/*, plots/safety/*, plots/humans/*
    log/{solver,tasks,mission,safety,services}
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr

from schemas import (
    HumanDetections,
    HumanPredictions,
    HumanTracks,
    Message,
    MissionEvent,
    Plan,
    RobotState,
    SafetyStatus,
    ServiceHeartbeat,
    StaticObstacles,
    TaskHierarchy,
    WorldGroundTruth,
)
from services.viz.robot_models import RobotModelCache, default_robot_loader

#: Radius of a human's intimate space (Hall), m: the paper counts the time the robot spends inside it.
INTIMATE_SPACE_M = 0.45
#: Covariance ellipses are drawn at this many standard deviations.
COVARIANCE_SIGMA = 2.0
TIMELINE = "stamp"
#: Stamps at or after this are wall-clock (Unix) times; earlier ones are simulated durations.
WALL_CLOCK_MIN_NS = 10**17  # 1973
#: The plan's ``stats.status`` as a plotted number (the codes of the first statuses kept; newer ones after).
SOLVE_STATUS_CODE = {"ok": 0, "fallback_shifted": 1, "fallback_brake": 2, "failed": 3, "fallback_partial": 4,
                     "fallback_unconverged": 5, "fallback_rescue": 6, "fallback_hold": 7}  # fmt: skip
SAFETY_STATE_CODE = {"ok": 0, "slowing": 1, "stopping": 2, "stopped": 3}
CIRCLE_SEGMENTS = 32
#: Spacing of the points of the robot's base trail, m.
TRAIL_STEP_M = 0.02

PLAN_Z = 0.02  # planar paths are lifted a little above the floor so that they stay visible
HUMAN_Z = 0.05
ROBOT_COLOR = (70, 130, 180, 160)
PLAN_BASE_COLOR = (30, 144, 255)
PLAN_EE_COLOR = (255, 140, 0)
HUMAN_COLOR = (220, 20, 60)
PREDICTION_COLOR = (255, 105, 180)
PLAN_HUMAN_COLOR = (148, 0, 211)
INTIMATE_COLOR = (255, 0, 0, 120)
OBSTACLE_COLOR = (128, 128, 128, 200)
TASK_COLOR = (46, 139, 87)
ACTIVE_TASK_COLOR = (255, 215, 0)
GROUND_TRUTH_COLOR = (169, 169, 169)


@dataclass(frozen=True)
class LogItem:
    """One ``rr.log(path, archetype, static=static)`` call."""

    path: str
    archetype: Any
    static: bool = False


def circle(center: tuple[float, float], radius: float, z: float = 0.0, segments: int = CIRCLE_SEGMENTS) -> np.ndarray:
    """A closed polyline (segments + 1, 3) around ``center``."""
    angles = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    return np.stack(
        [center[0] + radius * np.cos(angles), center[1] + radius * np.sin(angles), np.full(segments + 1, z)], axis=1
    )


def lift(points_xy, z: float) -> np.ndarray:
    """(n, 2) planar points -> (n, 3) at height ``z``."""
    xy = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    return np.hstack([xy, np.full((xy.shape[0], 1), z)])


def covariance_ellipse(cov_xy, sigma: float = COVARIANCE_SIGMA) -> tuple[tuple[float, float], float]:
    """Half-axes (a >= b) at ``sigma`` standard deviations and the angle of ``a`` (rad) of a 2x2 covariance."""
    cov = np.asarray(cov_xy, dtype=float).reshape(2, 2)
    cov = 0.5 * (cov + cov.T)
    values, vectors = np.linalg.eigh(cov)  # ascending
    values = np.clip(values, 0.0, None)
    a, b = sigma * math.sqrt(values[1]), sigma * math.sqrt(values[0])
    angle = math.atan2(vectors[1, 1], vectors[0, 1])
    return (a, b), angle


def base_to_world(base_pose, point) -> list[float]:
    """A base-frame point (x, y, z) in the world frame, for the base at (x, y, yaw)."""
    x, y, yaw = base_pose
    c, s = math.cos(yaw), math.sin(yaw)
    return [x + c * point[0] - s * point[1], y + s * point[0] + c * point[1], point[2]]


def yaw_quaternion(angle: float) -> rr.Quaternion:
    return rr.Quaternion(xyzw=[0.0, 0.0, math.sin(angle / 2.0), math.cos(angle / 2.0)])


class TimeMapper:
    """Message stamps -> the ``stamp`` timeline: a duration for simulated time, a timestamp for wall time.

    The kind is the viz's own clock when it is given (``wall_clock``), else that of the first stamp
    seen; it is kept (a Rerun timeline has one type). A stamp of the other kind comes from a service on
    another clock (in a simulation the router runs on real time, and its heartbeats would stretch the
    timeline over 50 years, the view showing nothing): it is drawn at the latest stamp of the timeline's
    kind (the start, or for wall time now, before there is one) and counted in ``foreign``.
    """

    def __init__(self, wall_clock: bool | None = None) -> None:
        self.wall_clock = wall_clock
        self.foreign = 0
        self._latest_ns: int | None = None

    def kwargs(self, stamp_ns: int) -> dict[str, float]:
        wall = stamp_ns >= WALL_CLOCK_MIN_NS
        if self.wall_clock is None:
            self.wall_clock = wall
        if wall == self.wall_clock:
            self._latest_ns = stamp_ns if self._latest_ns is None else max(self._latest_ns, stamp_ns)
        else:
            self.foreign += 1
            stamp_ns = self._latest_ns if self._latest_ns is not None else (time.time_ns() if self.wall_clock else 0)
        return {"timestamp": stamp_ns * 1e-9} if self.wall_clock else {"duration": stamp_ns * 1e-9}


class SceneConverter:
    """Turns wire messages into :class:`LogItem` lists (see the module docstring)."""

    def __init__(
        self,
        robot_loader: Callable[[str], Any] | None = default_robot_loader,
        *,
        trail_points: int = 500,
        sigma: float = COVARIANCE_SIGMA,
    ) -> None:
        self.robots = RobotModelCache(robot_loader)
        self.sigma = sigma
        self._warned_nq: set[str] = set()
        self._trail: deque[tuple[float, float, float]] = deque(maxlen=trail_points)
        self._base_xy: np.ndarray | None = None
        self._base_pose: tuple[float, float, float] | None = None
        self._safety_state: str | None = None
        self._hierarchy: tuple | None = None
        self._service_states: dict[str, str] = {}
        self._handlers: dict[type, Callable[[Any], list[LogItem]]] = {
            RobotState: self._robot_state,
            Plan: self._plan,
            HumanTracks: self._tracks,
            HumanPredictions: self._predictions,
            HumanDetections: self._detections,
            WorldGroundTruth: self._ground_truth,
            StaticObstacles: self._obstacles,
            TaskHierarchy: self._tasks,
            MissionEvent: self._mission_event,
            SafetyStatus: self._safety,
            ServiceHeartbeat: self._heartbeat,
        }

    def handles(self, model_cls: type) -> bool:
        return model_cls in self._handlers

    def convert(self, msg: Message) -> list[LogItem]:
        """The log items of one message (empty for message types the viz does not draw)."""
        handler = self._handlers.get(type(msg))
        return handler(msg) if handler is not None else []

    # ------------------------------------------------------------------ robot
    def _robot_state(self, msg: RobotState) -> list[LogItem]:
        x, y, yaw = msg.base_pose
        self._base_xy = np.array([x, y])
        self._base_pose = (x, y, yaw)
        items = [
            LogItem("world/robot/base", rr.Arrows3D(
                origins=[[x, y, 0.1]], vectors=[[0.5 * math.cos(yaw), 0.5 * math.sin(yaw), 0.0]],
                colors=[ROBOT_COLOR[:3]], labels=[msg.robot_name])),  # fmt: skip
            LogItem("world/robot/ee", rr.Points3D([msg.ee_position], radii=[0.04], colors=[PLAN_EE_COLOR])),
        ]
        # The trail gets a point (and is logged again) only once the base moved TRAIL_STEP_M.
        if not self._trail or math.dist(self._trail[-1][:2], (x, y)) >= TRAIL_STEP_M:
            self._trail.append((x, y, PLAN_Z))
            items.append(LogItem("world/robot/trail", rr.LineStrips3D([list(self._trail)], colors=[ROBOT_COLOR[:3]],
                                                                      radii=[0.01])))  # fmt: skip
        spheres = self.robots.spheres(msg.robot_name, msg.q)
        if spheres is not None:
            centers, radii = spheres
            items.append(LogItem("world/robot/spheres", rr.Ellipsoids3D(
                centers=centers, half_sizes=np.repeat(radii[:, None], 3, axis=1), colors=[ROBOT_COLOR],
                fill_mode="Solid")))  # fmt: skip
        elif self.robots.model(msg.robot_name) is not None and msg.robot_name not in self._warned_nq:
            self._warned_nq.add(msg.robot_name)
            items.append(LogItem("log/robot", rr.TextLog(
                f"robot state has {len(msg.q)} joints, the {msg.robot_name} model "
                f"{self.robots.model(msg.robot_name).nq}: spheres not drawn", level="WARN")))  # fmt: skip
        return items

    # ------------------------------------------------------------------ plan
    def _plan(self, msg: Plan) -> list[LogItem]:
        base = np.asarray(msg.base_trajectory, float)
        items = [
            LogItem("world/plan/base", rr.LineStrips3D([lift(base[:, :2], PLAN_Z)], colors=[PLAN_BASE_COLOR],
                                                       radii=[0.02])),  # fmt: skip
            LogItem("world/plan/ee", rr.LineStrips3D([msg.ee_trajectory], colors=[PLAN_EE_COLOR], radii=[0.015])),
            LogItem("world/plan/humans", rr.LineStrips3D(
                [lift(h.trajectory, HUMAN_Z) for h in msg.human_trajectories], colors=[PLAN_HUMAN_COLOR],
                radii=[0.015], labels=[f"plan #{h.track_id}" for h in msg.human_trajectories])),  # fmt: skip
        ]
        stats = msg.stats
        items.append(LogItem("plots/solver_ms/total", rr.Scalars([stats.total_ms])))
        items.append(LogItem("plots/status/solve", rr.Scalars([SOLVE_STATUS_CODE[stats.status]])))
        items.append(LogItem("plots/iterations/total", rr.Scalars([sum(lv.iterations for lv in stats.levels)])))
        for lv in stats.levels:
            items.append(LogItem(f"plots/solver_ms/level_{lv.level}", rr.Scalars([lv.solve_ms])))
            items.append(LogItem(f"plots/iterations/level_{lv.level}", rr.Scalars([lv.iterations])))
        if stats.status != "ok":
            level = "ERROR" if stats.status == "failed" else "WARN"
            failing = ", ".join(f"L{lv.level} {lv.task}: {lv.status}" for lv in stats.levels)
            text = f"step {stats.step}: {stats.status}, executed {stats.step_kind} ({failing})"
            items.append(LogItem("log/solver", rr.TextLog(text, level=level)))
        return items

    # ------------------------------------------------------------------ humans
    def _tracks(self, msg: HumanTracks) -> list[LogItem]:
        tracks = [t for t in msg.tracks if t.status != "lost"]
        positions = [t.position for t in tracks]
        labels = [f"#{t.track_id}" + ("?" if t.status == "tentative" else "") for t in tracks]
        halves, quats = [], []
        for t in tracks:
            (a, b), angle = covariance_ellipse([row[:2] for row in t.covariance[:2]], self.sigma)
            halves.append([max(a, 1e-3), max(b, 1e-3), 0.005])
            quats.append(yaw_quaternion(angle))
        items = [
            LogItem("world/humans/tracks", rr.Points3D(lift(positions, HUMAN_Z) if tracks else np.zeros((0, 3)),
                                                       radii=[t.radius for t in tracks], colors=[HUMAN_COLOR],
                                                       labels=labels)),  # fmt: skip
            LogItem("world/humans/covariance", rr.Ellipsoids3D(
                centers=lift(positions, HUMAN_Z) if tracks else np.zeros((0, 3)), half_sizes=halves or np.zeros((0, 3)),
                quaternions=quats, colors=[(*HUMAN_COLOR, 90)], fill_mode="Solid")),  # fmt: skip
            LogItem("world/humans/intimate_space", rr.LineStrips3D(
                [circle(tuple(p), INTIMATE_SPACE_M, PLAN_Z) for p in positions], colors=[INTIMATE_COLOR],
                radii=[0.008])),  # fmt: skip
            LogItem("world/humans/velocity", rr.Arrows3D(
                origins=lift(positions, HUMAN_Z) if tracks else np.zeros((0, 3)),
                vectors=lift([t.velocity for t in tracks], 0.0) if tracks else np.zeros((0, 3)), colors=[HUMAN_COLOR])),
        ]
        if self._base_xy is not None and tracks:
            gaps = [float(np.linalg.norm(np.asarray(t.position) - self._base_xy)) for t in tracks]
            items.append(LogItem("plots/humans/nearest_base_distance_m", rr.Scalars([min(gaps)])))
            items.append(LogItem("plots/humans/intimate_space_m", rr.Scalars([INTIMATE_SPACE_M])))
        return items

    def _predictions(self, msg: HumanPredictions) -> list[LogItem]:
        return [LogItem("world/humans/predictions", rr.LineStrips3D(
            [lift(p.trajectory, HUMAN_Z) for p in msg.predictions], colors=[PREDICTION_COLOR], radii=[0.012],
            labels=[f"{msg.model} #{p.track_id}" for p in msg.predictions]))]  # fmt: skip

    def _detections(self, msg: HumanDetections) -> list[LogItem]:
        points = [d.position for d in msg.detections]
        return [LogItem("world/humans/detections", rr.Points3D(lift(points, HUMAN_Z) if points else np.zeros((0, 3)),
                                                               radii=[0.03], colors=[(0, 0, 0)]))]  # fmt: skip

    def _ground_truth(self, msg: WorldGroundTruth) -> list[LogItem]:
        points = [h.position for h in msg.humans]
        return [LogItem("world/ground_truth/humans", rr.Points3D(
            lift(points, 0.0) if points else np.zeros((0, 3)), radii=[h.radius for h in msg.humans],
            colors=[GROUND_TRUTH_COLOR], labels=[f"gt {h.human_id}" for h in msg.humans]))]  # fmt: skip

    # ------------------------------------------------------------------ world, tasks
    def _obstacles(self, msg: StaticObstacles) -> list[LogItem]:
        obstacles = msg.obstacles
        return [LogItem("world/obstacles", rr.Cylinders3D(
            centers=[[o.center[0], o.center[1], 0.5] for o in obstacles], radii=[o.radius for o in obstacles],
            lengths=[1.0] * len(obstacles), colors=[OBSTACLE_COLOR], labels=[o.obstacle_id for o in obstacles],
            fill_mode="Solid"))]  # fmt: skip

    def _tasks(self, msg: TaskHierarchy) -> list[LogItem]:
        points, colors, labels, lines = [], [], [], []
        for i, task in enumerate(msg.levels):
            color = ACTIVE_TASK_COLOR if i == 0 else TASK_COLOR
            label = f"L{i} {task.label}" + (" (active)" if i == 0 else "")
            if task.kind == "ee_position":
                if task.frame == "world":
                    points.append(task.target)
                elif self._base_pose is not None:
                    points.append(base_to_world(self._base_pose, task.target))
                else:  # a base-frame target before any robot state: nowhere to draw it
                    continue
                labels.append(label + ("" if task.frame == "world" else " [base frame]"))
                colors.append(color)
            elif task.kind == "base_position":
                points.append([*task.target, PLAN_Z])
                labels.append(label)
                colors.append(color)
            elif task.kind == "base_line":
                lines.append(([[*task.start, PLAN_Z], [*task.goal, PLAN_Z]], color, label))
                points.append([*task.goal, PLAN_Z])
                labels.append(label + " goal")
                colors.append(color)
        items = [
            LogItem("world/tasks/targets", rr.Points3D(points or np.zeros((0, 3)), colors=colors or None,
                                                       radii=[0.06 if c == ACTIVE_TASK_COLOR else 0.04 for c in colors],
                                                       labels=labels)),  # fmt: skip
            LogItem("world/tasks/lines", rr.LineStrips3D([ln[0] for ln in lines], colors=[ln[1] for ln in lines],
                                                         labels=[ln[2] for ln in lines], radii=[0.01])),  # fmt: skip
        ]
        signature = (msg.mission_id, tuple(t.model_dump_json() for t in msg.levels))
        if signature != self._hierarchy:
            self._hierarchy = signature
            chain = " > ".join(f"L{i} {t.label} ({t.kind})" for i, t in enumerate(msg.levels))
            items.append(LogItem("log/tasks", rr.TextLog(f"mission {msg.mission_id}: {chain}")))
        return items

    def _mission_event(self, msg: MissionEvent) -> list[LogItem]:
        level = "ERROR" if msg.event == "failed" else "INFO"
        text = f"{msg.mission_id}: {msg.event}; active: {', '.join(msg.active_level_names) or '-'}"
        if msg.detail:
            text += f" ({msg.detail})"
        if msg.reason:
            text += f": {msg.reason}"
        return [LogItem("log/mission", rr.TextLog(text, level=level))]

    def _safety(self, msg: SafetyStatus) -> list[LogItem]:
        items = [LogItem("plots/safety/state", rr.Scalars([SAFETY_STATE_CODE[msg.state]]))]
        if msg.state != self._safety_state:
            self._safety_state = msg.state
            level = "INFO" if msg.state == "ok" else "WARN"
            items.append(LogItem("log/safety", rr.TextLog(f"safety {msg.state}: {msg.reason or '-'}", level=level)))
        return items

    def _heartbeat(self, msg: ServiceHeartbeat) -> list[LogItem]:
        if self._service_states.get(msg.service) == msg.state:
            return []
        self._service_states[msg.service] = msg.state
        level = "WARN" if msg.state == "degraded" else "INFO"
        return [LogItem("log/services", rr.TextLog(f"{msg.service}: {msg.state} {msg.detail}".strip(), level=level))]
