"""(1) The full stack — router, world, driver, tracker, predictor, sequencer, controller, evaluator,
each its own process, started by the launcher from deploy/scenarios/default.yaml — completes a
pick-and-place in lockstep for each robot, with no collision as the world's ground truth tells it.

Ridgeback-UR10: the paper's Fig. 6 scene with one person (fig6_ridgeback_1h), its own mission.
Stretch 3: the Fig. 6 scene with its stock mission (deploy/missions/pick_place_stretch3.yaml: a base
line to a standoff above each EE reach) and one person crossing the robot's first leg.
"""

from __future__ import annotations

import time

import pytest
import yaml

from schemas import Plan, RobotState
from tests.integration.stack_kit import REPO, Observer, dump_logs, full_stack, read_summary

SCENES = REPO / "deploy" / "scenes"
#: The person crosses the room in front of the robot's first leg, about when the robot gets there.
STRETCH_WALKER = {"kind": "reactive", "start": [0.0, 2.5], "waypoints": [[0.0, -2.5]], "route": "once",
                  "speed": 0.6, "start_delay_s": 8.0}  # fmt: skip
RUN_TIMEOUT_S = 840.0  # wall s: a hang guard for a lockstep mission (428 s here for the Stretch at a load of ~10)


def stretch_scene(folder) -> str:
    scene = folder / "stretch_pick_place_scene.yaml"
    scene.write_text(yaml.safe_dump({"extends": str(SCENES / "fig6_stretch_1h.yaml"),
                                     "world": {"walkers": {"h1": STRETCH_WALKER}}}, sort_keys=False))  # fmt: skip
    return str(scene)


@pytest.mark.slow
@pytest.mark.timeout(RUN_TIMEOUT_S + 120)
@pytest.mark.parametrize("robot", ["ridgeback_ur10", "stretch3"])
def test_full_stack_completes_a_pick_and_place_without_collisions(robot, tmp_path):
    scene = "fig6_ridgeback_1h" if robot == "ridgeback_ur10" else stretch_scene(tmp_path)
    run_dir = tmp_path / "run"
    stack, port = full_stack(run_dir, SCENE=scene)
    started = time.monotonic()
    with stack:
        observer = Observer(port, [RobotState, Plan])
        try:
            code = stack.run(RUN_TIMEOUT_S)
            pids = {name: stack.children[name].proc.pid for name in stack.selected}
        finally:
            observer.close()
    wall = time.monotonic() - started
    summary = read_summary(run_dir)
    logs = dump_logs(stack, ["sequencer", "controller", "world", "driver"])
    print(f"\n{robot}: mission {summary['mission_status']} in {summary['mission_time_s']} s simulated, {wall:.0f} s "
          f"wall; min distance {summary['min_human_distance_m']} m, intimate {summary['time_in_intimate_space_s']} s,"
          f" solver p50 {summary['solver_p50_ms']} ms p95 {summary['solver_p95_ms']} ms over "
          f"{summary['solver_steps']} steps, driver interventions {summary['driver_interventions']}")
    assert stack.exit_reason.startswith("sequencer exited"), f"{stack.exit_reason}\n{logs}"
    assert code == 0 and summary["mission_status"] == "done", f"{summary['mission_reason']}\n{logs}"
    assert [e["event"] for e in summary["mission_events"] if e["event"] in ("picked", "placed", "done")] == [
        "picked", "placed", "done"]
    # safety, from the world's ground truth
    assert summary["ground_truth_samples"] > 100
    assert summary["collisions"] == 0 and summary["collision_time_s"] == 0
    assert summary["obstacle_collisions"] == 0
    assert summary["min_human_distance_m"] is not None and summary["min_human_distance_m"] > 0
    # one process per service, the controller planned every step with the real solver
    assert len(set(pids.values())) == len(pids) and {"world", "driver", "controller", "sequencer"} <= set(pids)
    assert summary["solver_steps"] > 100 and summary["max_command_gap_s"] <= 0.1 + 1e-6
    assert {p.robot_name for p in observer.messages(Plan)} == {robot}
    assert all(stack.restarts(name) == 0 for name in stack.selected)
