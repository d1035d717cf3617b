"""One valid example of every wire message type (shared by the schema tests)."""

from __future__ import annotations

from schemas import (
    ArmPostureTask,
    BaseLineTask,
    BasePositionTask,
    Detection,
    EEPositionTask,
    GroundTruthHuman,
    HumanDetections,
    HumanPrediction,
    HumanPredictions,
    HumanTracks,
    HumanTrajectory,
    LevelStats,
    Message,
    MissionEvent,
    MocapBasePose,
    Plan,
    RobotCommand,
    RobotState,
    SafetyStatus,
    ServiceHeartbeat,
    SolverStats,
    StaticObstacle,
    StaticObstacles,
    TaskHierarchy,
    Track,
    WorldClock,
    WorldGroundTruth,
    WorldObject,
    WorldObjects,
)

STAMP = 1_700_000_000_000_000_000
COV = [[0.01, 0.001, 0.0, 0.0], [0.001, 0.02, 0.0, 0.0], [0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.1]]
N = 3


def _line(n: int, start: float = 0.0) -> list[list[float]]:
    return [[start + 0.1 * k, -0.5 * k] for k in range(n)]


def examples() -> dict[str, Message]:
    """A fresh valid instance of every message type, by class name."""
    return {
        "RobotState": RobotState(
            stamp_ns=STAMP, seq=7, robot_name="ridgeback_ur10",
            q=[0.0, 1.0, 0.5, 0.1, -1.2, 1.4, 0.0, 0.3, -0.2],
            nu=[0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            joint_names=["base_x", "base_y", "base_yaw", "shoulder_pan", "shoulder_lift", "elbow",
                         "wrist_1", "wrist_2", "wrist_3"],
            ee_position=[0.8, 1.1, 1.2], base_pose=[0.0, 1.0, 0.5], mode="running",
        ),
        "RobotCommand": RobotCommand(
            stamp_ns=STAMP, robot_name="stretch3", dt=0.1,
            nu=[[0.2, 0.1, 0.0], [0.25, 0.1, 0.0]], u=[[0.5, 0.0, 0.0], [0.5, 0.0, -0.1]],
            valid_for_s=0.3, source="sm2ith/gn-sqp-piqp", plan_seq=41,
        ),
        "SafetyStatus": SafetyStatus(
            stamp_ns=STAMP, state="slowing", reason="command 0.25 s old", last_command_age_s=0.25, interventions=2
        ),
        "HumanDetections": HumanDetections(
            stamp_ns=STAMP, detections=[Detection(position=[1.0, 2.0], id_hint=3), Detection(position=[-1.0, 0.5])]
        ),
        "HumanTracks": HumanTracks(
            stamp_ns=STAMP,
            tracks=[Track(track_id=1, status="confirmed", position=[1.0, 2.0], velocity=[0.3, -0.1],
                          covariance=COV, radius=0.3, last_seen_ns=STAMP - 10)],
        ),
        "HumanPredictions": HumanPredictions(
            stamp_ns=STAMP, model="orca", dt=0.1, horizon=N,
            predictions=[HumanPrediction(track_id=1, desired_velocity=[0.3, 0.0], trajectory=_line(N + 1))],
        ),
        "WorldGroundTruth": WorldGroundTruth(
            stamp_ns=STAMP, sim_time_ns=12_300_000_000,
            humans=[GroundTruthHuman(human_id=0, position=[1.0, 1.0], velocity=[0.0, 1.2], radius=0.3)],
            robot_q=[0.0, 0.0, 0.0, 0.1, 0.2],
        ),
        "WorldClock": WorldClock(stamp_ns=STAMP, sim_time_ns=12_300_000_000, lockstep=True, step=123),
        "StaticObstacles": StaticObstacles(
            stamp_ns=STAMP, obstacles=[StaticObstacle(obstacle_id="pillar-1", center=[2.0, -1.0], radius=0.25)]
        ),
        "WorldObjects": WorldObjects(
            stamp_ns=STAMP, objects=[WorldObject(object_id="cup", position=[1.5, 0.2, 0.8], held=False)]
        ),
        "TaskHierarchy": TaskHierarchy(
            stamp_ns=STAMP, mission_id="cup-delivery",
            levels=[
                EEPositionTask(name="hold cup", target=[1.0, 0.0, 1.0], frame="base", tolerance=0.02),
                BaseLineTask(start=[0.0, 0.0], goal=[5.0, 0.0], cruise_speed=0.5, weight=2.0),
                BasePositionTask(target=[5.0, 0.0]),
                ArmPostureTask(target=[0.0, -1.57, 1.57, 0.0, 0.0, 0.0]),
            ],
        ),
        "Plan": Plan(
            stamp_ns=STAMP, robot_name="ridgeback_ur10", method="sm2ith", dt=0.1, horizon=N,
            times=[0.1 * k for k in range(N + 1)],
            base_trajectory=[[0.1 * k, 0.0, 0.0] for k in range(N + 1)],
            ee_trajectory=[[0.1 * k + 0.8, 0.0, 1.0] for k in range(N + 1)],
            q_trajectory=[[0.1 * k, 0.0, 0.0, 0.1, 0.2] for k in range(N + 1)],
            human_trajectories=[HumanTrajectory(track_id=1, trajectory=_line(N + 1, 2.0))],
            stats=SolverStats(
                backend="gn-sqp-piqp", status="ok", step_kind="solved", total_ms=31.5, step=10,
                levels=[LevelStats(level=0, task="ee_position", status="Solve_Succeeded", iterations=2,
                                   solve_ms=14.0, cost=1.3e-4)],
            ),
        ),
        "MissionEvent": MissionEvent(
            stamp_ns=STAMP, mission_id="cup-delivery", event="task_switched",
            active_level_names=["hold cup", "base_line"], detail="base line reached",
        ),
        "ServiceHeartbeat": ServiceHeartbeat(
            stamp_ns=STAMP, service="tracker", pid=4242, state="running", uptime_s=12.5,
            rx_ok={"humans/detections": 120}, rx_rejected={"humans/detections": 1},
        ),
        "MocapBasePose": MocapBasePose(stamp_ns=STAMP, body="stretch", pose=[1.0, -0.5, 0.3], height=1.1),
    }  # fmt: skip
