"""A base line whose base is stuck at its end beside the goal re-anchors (the line then starts at the
base and points at the goal); the banner's EE level gets a tight lexicographic slack."""

from __future__ import annotations

import pytest

from schemas.tasks import BaseLineTask
from services.sequencer.mission import expand_mission, load_mission_file
from services.sequencer.runner import REANCHOR_S, MissionRunner
from tests.services.sequencer.test_sequencer_runner import base_q, state_at


def line_mission(timeout_s: float = 60.0):
    return expand_mission({
        "robot": "stretch3", "kind": "phases", "id": "line",
        "phases": [{"name": "go", "levels": [{"kind": "base_line", "name": "to_goal", "goal": [3.0, 0.0],
                                               "cruise_speed": 0.2}],
                    "complete_when": {"to_goal": 0.1}, "hold_s": 0.5, "event": "done", "timeout_s": timeout_s}],
    }, source="test")  # fmt: skip


def line_of(runner: MissionRunner) -> BaseLineTask:
    (line,) = runner.hierarchy
    assert isinstance(line, BaseLineTask)
    return line


def drive(runner: MissionRunner, xy, t0: float, seconds: float, dt: float = 0.1):
    outs, t = [], t0
    while t < t0 + seconds - 1e-9:
        outs.append(runner.update(int(round(t * 1e9)), state=state_at(base_q(*xy), t)))
        t += dt
    return outs, t


def test_a_base_stuck_beside_the_goal_at_the_lines_end_re_anchors_the_line_there():
    runner = MissionRunner(line_mission())
    drive(runner, (-3.0, 0.0), 0.0, 0.2)
    assert line_of(runner).start == [-3.0, 0.0]
    # dodged people, ended parallel to the line 0.15 m beside the goal: at the line's end, out of tolerance
    outs, t = drive(runner, (3.0, 0.15), 0.2, REANCHOR_S - 0.2)
    assert all(o.hierarchy is None for o in outs) and line_of(runner).start == [-3.0, 0.0]
    outs, t = drive(runner, (3.0, 0.15), t, 0.5)
    changed = [o.hierarchy for o in outs if o.hierarchy is not None]
    assert len(changed) == 1 and changed[0][0].start == pytest.approx([3.0, 0.15])
    assert changed[0][0].goal == [3.0, 0.0] and runner.reanchored and "0.150 m beside" in runner.reanchored[0]
    # then it gets there and the mission completes as usual
    outs, _ = drive(runner, (3.0, 0.02), t, 1.0)
    assert any(e.kind == "done" for o in outs for e in o.events)


def test_a_base_beside_the_line_but_short_of_its_end_or_within_tolerance_keeps_the_line():
    runner = MissionRunner(line_mission())
    drive(runner, (-3.0, 0.0), 0.0, 0.2)
    drive(runner, (1.0, 0.3), 0.2, 3 * REANCHOR_S)  # still on its way (people in the way): not stuck
    assert line_of(runner).start == [-3.0, 0.0] and not runner.reanchored
    runner = MissionRunner(line_mission())
    drive(runner, (-3.0, 0.0), 0.0, 0.2)
    outs, _ = drive(runner, (3.0, 0.05), 0.2, 3 * REANCHOR_S)  # within tolerance: the mission just completes
    assert line_of(runner).start == [-3.0, 0.0] and any(e.kind == "done" for o in outs for e in o.events)


def test_every_level_has_the_hard_lexicographic_constraint_by_default_and_a_mission_may_relax_one():
    banner = load_mission_file("banner_stretch3").phases[0].levels
    cup = load_mission_file("cup_stretch3").phases[0].levels
    assert [(lvl.kind, lvl.tolerance) for lvl in banner] == [("ee_position", 0.0), ("base_line", 0.0)]
    assert [(lvl.kind, lvl.tolerance) for lvl in cup] == [("base_line", 0.0), ("ee_position", 0.0)]
    custom = expand_mission({"robot": "stretch3", "kind": "cup", "goal": [3.0, 0.0], "ee_slack": 0.004},
                            source="test").phases[0].levels  # fmt: skip
    assert custom[1].tolerance == 0.004
