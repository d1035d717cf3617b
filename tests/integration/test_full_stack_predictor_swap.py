"""(2) Swapping the predictor while the full stack runs in lockstep: the cvmm predictor is stopped
mid-run and an orca predictor started as a separate process. The controller keeps commanding every
step (no gap between command stamps, in simulated time, above the driver's 0.3 s watchdog; the
world never advances without an answer), plans with constant velocity from the tracks while no
predictor is alive, then with the orca predictor's answers; no other service restarts.
"""

from __future__ import annotations

import pytest

from schemas import HumanPredictions, Plan, RobotCommand, WorldClock
from tests.integration.stack_kit import Observer, dump_logs, full_stack, spawn
from tests.testkit import stop_process as stop

NS = 1e9
WATCHDOG_S = 0.3
#: Steps to see with each prediction source before moving on.
STEPS_PER_PHASE = 15


def sources_after(observer: Observer, start: int) -> list[str]:
    return [c.source.rsplit(":", 1)[-1] for c in observer.messages(RobotCommand)[start:]]


@pytest.mark.slow
def test_predictor_swap_keeps_the_controller_commanding(tmp_path):
    # a short grace: a controller that blocked on the vanished predictor would show as degraded world steps
    stack, port = full_stack(tmp_path / "run", without=("viz", "recorder", "evaluator"), SCENE="fig6_ridgeback_1h",
                             PREDICTOR="cvmm", GRACE_S="3")  # fmt: skip
    orca = None
    with stack:
        observer = Observer(port, [RobotCommand, WorldClock, HumanPredictions, Plan])
        try:
            n = lambda source, start=0: sources_after(observer, start).count(source)  # noqa: E731
            assert observer.wait_for(lambda: n("cvmm") >= STEPS_PER_PHASE, 120), dump_logs(stack)
            pids = stack.pids
            stop_at = len(observer.messages(RobotCommand))
            world_from = len(stack.logs("world"))  # the swap from here (a cold start's first solves may exceed 3 s)
            stack.stop("predictor", grace_s=0.0)  # SIGTERM and SIGKILL at once: gone, not restarted
            assert observer.wait_for(lambda: n("tracks", stop_at) >= STEPS_PER_PHASE, 60), dump_logs(stack)
            orca_at = len(observer.messages(RobotCommand))
            orca = spawn(port, "services.predictor", "--model", "orca", "--clock", "sim")
            assert observer.wait_for(lambda: n("orca", orca_at) >= STEPS_PER_PHASE, 90), dump_logs(stack)
            after = stack.pids
            commands = observer.messages(RobotCommand)
            clocks = observer.messages(WorldClock)
            predictions = observer.messages(HumanPredictions)
        finally:
            observer.close()
            orca_out = stop(orca) if orca is not None else ""
    assert "Traceback" not in orca_out, orca_out[-2000:]

    # every step answered: consecutive command stamps, one control period apart
    stamps = sorted({c.stamp_ns for c in commands})
    gaps = [(b - a) / NS for a, b in zip(stamps, stamps[1:])]
    print(f"\n{len(stamps)} steps commanded, largest gap {max(gaps):.3f} s of simulated time; sources in order: "
          f"{_runs([c.source for c in commands])}")
    assert max(gaps) <= 0.1 + 1e-6 < WATCHDOG_S
    ticks = sorted({c.sim_time_ns for c in clocks if stamps[0] <= c.sim_time_ns <= stamps[-1]})
    assert ticks == stamps  # the world advanced only on the controller's answers
    assert "advancing anyway" not in "\n".join(stack.logs("world")[world_from:])

    # cvmm, then constant velocity from the tracks, then orca: never back (the first step or two, while
    # the predictor's subscription comes up, may already plan with the tracks)
    order = _runs([c.source.rsplit(":", 1)[-1] for c in commands if c.source != "hold"])
    assert order[order.index("cvmm"):] == ["cvmm", "tracks", "orca"], order
    assert any(p.model == "orca" for p in predictions) and any(p.model == "cvmm" for p in predictions)
    # the plans of the orca phase come with the humans' coupled predictions
    last_plans = [p for p in observer.messages(Plan) if p.stamp_ns >= commands[-1].stamp_ns - int(NS)]
    assert last_plans and all(p.human_trajectories for p in last_plans)
    # nothing else restarted: same processes before and after
    del pids["predictor"]
    assert {name: after.get(name) for name in pids} == pids
    assert all(stack.restarts(name) == 0 for name in stack.selected)


def _runs(items: list[str]) -> list[str]:
    """``a a b b a`` -> ``[a, b, a]``."""
    out: list[str] = []
    for item in items:
        if not out or out[-1] != item:
            out.append(item)
    return out
