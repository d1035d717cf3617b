"""Fault injection during full-stack runs: every service of ``make run`` (deploy/scenarios/default.yaml,
viz and recorder included) is killed with SIGKILL, frozen with SIGSTOP (then SIGCONT) and restarted
(SIGTERM, started again) in turn while the Ridgeback-UR10 patrols the room (base legs along y = 0.5)
and a person paces along y = -1.3 (:func:`bench.soak.write_patrol_scene`).

Settings: real time at ``RATE=1`` (the driver's watchdog then acts on the same clock as the faults),
``METHOD=react`` (the cheapest real solver), one person. Two runs:

- the control chain (controller, predictor, tracker, driver, router): a controller killed, frozen or
  restarted stops the robot — ``SafetyStatus`` ``stopping`` within 0.5 s of the last command's stamp
  (a frozen process counts as dead: the watchdog only sees silence); a router fault cuts the sim
  driver's clock too, so its stop is reported when the clock is back; a restarted sim driver resumes
  the robot where it was; then the mission completes;
- the periphery and the mission owner (recorder, viz, evaluator, world, sequencer): the control chain
  keeps commanding the robot while they are down or frozen (the world excepted: it owns simulated
  time, so freezing it freezes the simulation); killing the sequencer (``exit_with``) ends the run,
  which says so.

After every fault: each other service keeps its PID, a killed service is brought back by its restart
policy (the driver has none: it stays down and is started again by hand), the injected one is live
again and commands flow. Ground truth (the world's, through the evaluator's own clearance code, on
the test's own subscription so that an evaluator restart loses nothing) shows no collision.
"""

from __future__ import annotations

import re
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from bench.soak import WALKERS, write_patrol_scene
from schemas import (
    HumanPredictions, HumanTracks, MissionEvent, RobotCommand, RobotState, SafetyStatus, StaticObstacles,
    TaskHierarchy, WorldGroundTruth,
)  # fmt: skip
from services.evaluator.metrics import SafetyLog
from services.recorder.reading import TruncatedRecording, read_file
from services.recorder.recover import recover
from tests.integration.stack_kit import Observer, dump_logs, full_stack, read_summary

NS = 1e9
#: How long a process stays frozen (longer than the driver's 0.3 s watchdog) ...
FREEZE_S = 1.0
#: ... and, off the command path, for as long as it takes (at most this) for MIN_WHILE_DOWN commands to arrive
#: without it: on a loaded machine a 1 s freeze may hold fewer, which says nothing about a dependency.
FREEZE_MAX_S, MIN_WHILE_DOWN = 30.0, 2
#: Commands are counted over at least this long from the start of a fault (wall s).
WINDOW_S = 1.0
#: Wall seconds a faulted service gets to be back and the commands to flow again: a bound for a hung recovery,
#: not a speed check (the times are printed). CI, sharing 2 cores, saw the controller back in 37.6 s.
RECOVERY_S = 120.0
WATCHDOG_S, STOP_WITHIN_S = 0.3, 0.5
#: Faults that cut the robot off its commands: the controller's (the driver's watchdog must stop the robot
#: within 0.5 s of the last command), the router's (everything is cut, the sim driver's clock too).
COMMAND_PATH = ("controller", "router")
FAULTS = ("kill", "stop", "restart")
#: The services the first run faults, in turn.
CONTROL_CHAIN = ("controller", "predictor", "tracker", "driver", "router")
#: A patrol leg's timeout (simulated s = wall s in real time): every fault of a run may fall into one leg, each
#: taking up to RECOVERY_S to recover (at a load of ~8 here the controller came back after 29 and 64 s, and the
#: stock 60 s leg failed the mission while the predictor's faults were still to come).
LEG_TIMEOUT_S = 60.0 + len(CONTROL_CHAIN) * len(FAULTS) * RECOVERY_S
#: The driver's log line for a watchdog stop (services/driver/service.py logs every safety transition).
DRIVER_STOP_LOG = re.compile(r"safety \w+ -> (?P<state>stopping|stopped): no fresh command for (?P<age>[0-9.]+) s")
OBSERVED = [RobotCommand, RobotState, SafetyStatus, WorldGroundTruth, StaticObstacles, MissionEvent, HumanTracks,
            HumanPredictions, TaskHierarchy]  # fmt: skip


def patrol_scene(folder: Path, legs: int) -> str:
    """fig6_ridgeback_1h, the robot patrolling ``legs`` legs along y = 0.5, one person pacing along y = -1.3
    (one task level: the cheapest solves, so that the real-time loop keeps up on a loaded machine). A leg may
    last as long as its faults' recoveries may (:data:`LEG_TIMEOUT_S`)."""
    return str(write_patrol_scene(folder, legs, walkers={"h1": WALKERS["h1"]}, base_scene="fig6_ridgeback_1h.yaml",
                                  leg_timeout_s=LEG_TIMEOUT_S))  # fmt: skip


@dataclass
class Fault:
    """One injected fault and what the stack did."""

    service: str
    kind: str
    started: float  # wall (monotonic)
    pid_before: int
    cut: float = 0.0  # when the process was known dead or frozen
    pid_after: int | None = None
    others_changed: dict[str, tuple[int | None, int | None]] = field(default_factory=dict)
    recovered_s: float | None = None
    stop_s: float | None = None  # command path: stopping stamp - last command stamp (simulated = wall time)
    stop_wall_s: float | None = None  # the same by arrival times at the observer
    stop_state: str = ""
    stop_age_s: float | None = None  # the driver's own view: its last command's age in that status
    stop_seen_by: str = ""  # "observer" (its SafetyStatus) or "driver log" (the observer reconnected too late)
    commands_during: int = 0  # commands that arrived in the fault's first WINDOW_S (or while it lasted)
    commands_while_down: int = 0  # commands that arrived from the process's cut until it was live again (>= WINDOW_S)
    driver_log_from: int = 0  # the driver's output lines before the fault
    fault_s: float = 0.0  # how long the fault lasted (wall)

    @property
    def window_s(self) -> float:
        return max(self.fault_s, WINDOW_S)

    def line(self) -> str:
        stop = ""
        if self.stop_s is not None:
            stop = (f", {self.stop_state} {self.stop_s:.3f} s after the last command ({self.stop_wall_s:.3f} s wall; "
                    f"the driver's last command {self.stop_age_s:.3f} s old)")  # fmt: skip
        elif self.stop_seen_by:
            stop = f", {self.stop_state} with its last command {self.stop_age_s:.3f} s old ({self.stop_seen_by})"
        back = f"back in {self.recovered_s:.1f} s" if self.recovered_s is not None else "NOT BACK"
        return (f"{self.service:<10} {self.kind:<7} pid {self.pid_before} -> {self.pid_after}: {back}, "
                f"{self.commands_during} commands in its first {self.window_s:.1f} s "
                f"({self.commands_while_down} from its cut){stop}")  # fmt: skip


class FaultRun:
    """A started stack, an observer on its router, and the fault injectors."""

    def __init__(self, stack, port: int) -> None:
        self.stack = stack
        self.observer = Observer(port, OBSERVED)
        self.alive_events: list[tuple[float, str, bool]] = []
        self.observer.node.watch_alive(lambda name, alive: self.alive_events.append((time.monotonic(), name, alive)))
        self.faults: list[Fault] = []

    # ------------------------------------------------------------------ what the observer saw
    def arrivals(self, cls: type, since: float) -> list:
        return [msg for t, msg in self.observer.timed(cls) if t > since]

    def commands_flow(self, since: float, n: int = 5) -> bool:
        return len(self.arrivals(RobotCommand, since)) >= n

    def driving(self) -> bool:
        """The robot moves on fresh commands: its last 5 states faster than 0.2 m/s, the newest command
        stamped within 0.2 s of the newest state, no watchdog stop in the last second."""
        states = self.observer.messages(RobotState)[-5:]
        commands = self.observer.messages(RobotCommand)[-1:]
        statuses = self.observer.messages(SafetyStatus)[-12:]
        if len(states) < 5 or not commands or not statuses or statuses[-1].state not in ("ok", "slowing"):
            return False
        recent = [st for st in statuses if st.stamp_ns > statuses[-1].stamp_ns - NS]
        return (all(np.hypot(*st.nu[:2]) > 0.2 for st in states)
                and commands[0].stamp_ns >= states[-1].stamp_ns - 0.2 * NS
                and not any(st.reason.startswith("no fresh command") for st in recent))  # fmt: skip

    def came_back(self, name: str, since: float) -> bool:
        return any(t > since and n == name and alive for t, n, alive in self.alive_events)

    def recovered(self, fault: Fault, since: float) -> bool:
        """The faulted service is live again (new process: a new liveliness token) and does its job."""
        name, kind = fault.service, fault.kind
        if kind != "stop" and name != "router" and not self.came_back(name, since):
            return False
        output = {"tracker": HumanTracks, "predictor": HumanPredictions, "sequencer": TaskHierarchy,
                  "driver": RobotState, "world": WorldGroundTruth}.get(name)  # fmt: skip
        if output is not None and not self.arrivals(output, since):
            return False
        return self.commands_flow(since)

    # ------------------------------------------------------------------ faults
    def inject(self, name: str, kind: str) -> Fault:
        stack = self.stack
        if name in COMMAND_PATH:  # so that the stop is a real stop, from speed
            assert self.observer.wait_for(self.driving, RECOVERY_S), f"the robot never drove before {name} {kind}"
        before = dict(stack.pids)
        fault = Fault(name, kind, time.monotonic(), before[name], driver_log_from=len(stack.logs("driver")))
        if kind == "kill":
            restarts = stack.restarts(name)
            stack.kill(name, signal.SIGKILL)
            assert stack.wait_exit(name, 10) == -signal.SIGKILL
            fault.cut = time.monotonic()
            if stack.children[name].spec.restart.policy == "no":  # the driver: stays down
                time.sleep(1.0)
                assert not stack.is_running(name) and stack.restarts(name) == restarts, f"{name} was restarted"
                stack.start(name)
            else:
                assert stack.wait_restarted(name, restarts + 1, RECOVERY_S), (
                    f"the restart policy did not bring {name} back within {RECOVERY_S} s\n{stack.summary()}\n"
                    + dump_logs(stack, tail=25))
        elif kind == "stop":
            stack.kill(name, signal.SIGSTOP)
            fault.cut = time.monotonic()
            time.sleep(FREEZE_S)
            if name not in COMMAND_PATH + ("world",):  # the world frozen, simulated time stands still
                self.observer.wait_for(lambda: len(self.arrivals(RobotCommand, fault.cut)) >= MIN_WHILE_DOWN,
                                       FREEZE_MAX_S - FREEZE_S)  # fmt: skip
            stack.kill(name, signal.SIGCONT)
        else:
            stack.stop(name, grace_s=5.0)
            fault.cut = time.monotonic()
            stack.start(name)
        ended = time.monotonic()
        fault.fault_s = ended - fault.started
        window_end = fault.started + fault.window_s
        assert self.observer.wait_for(lambda: self.recovered(fault, ended), RECOVERY_S), (
            f"{name} {kind}: no recovery within {RECOVERY_S} s\n" + dump_logs(self.stack, tail=25))  # fmt: skip
        fault.recovered_s = time.monotonic() - ended
        # down from the cut until the new process is live (kill, restart) or thawed (stop), WINDOW_S at least
        back = [t for t, n, alive in self.alive_events if t > fault.cut and n == name and alive]
        down_end = fault.cut + max((back[0] if back and kind != "stop" else ended) - fault.cut, WINDOW_S)
        self.observer.wait_for(lambda: time.monotonic() > max(window_end, down_end), 2 * WINDOW_S)
        arrived = [t for t, _ in self.observer.timed(RobotCommand)]
        fault.commands_during = sum(1 for t in arrived if fault.started < t <= window_end)
        fault.commands_while_down = sum(1 for t in arrived if fault.cut < t <= down_end)
        fault.pid_after = stack.pid(name)
        after = dict(stack.pids)
        fault.others_changed = {n: (before.get(n), after.get(n)) for n in set(before) | set(after)
                                if n != name and before.get(n) != after.get(n)}  # fmt: skip
        if name in COMMAND_PATH:
            self.measure_stop(fault)
        self.faults.append(fault)
        print(fault.line(), flush=True)
        return fault

    def measure_stop(self, fault: Fault) -> None:
        """The watchdog's first status after the last command the faulted process sent (it arrived at
        most 50 ms after the process was dead or frozen: in flight), against that command.

        A router fault cuts the observer off too, and every session reconnects on its own retry schedule
        (up to 1 s apart): the driver may report the stop, and the controller's commands resume, before
        the observer is back. Then the driver's own log (it logs every safety transition with its reason)
        is the witness."""
        sent = [(t, c) for t, c in self.observer.timed(RobotCommand) if t <= fault.cut + 0.05]
        last_t, last = max(sent, key=lambda tc: tc[1].stamp_ns)
        statuses = [(t, s) for t, s in self.observer.timed(SafetyStatus)
                    if s.stamp_ns > last.stamp_ns and s.reason.startswith("no fresh command")]  # fmt: skip
        if statuses:
            stop_t, stop = min(statuses, key=lambda ts: ts[1].stamp_ns)
            fault.stop_s = (stop.stamp_ns - last.stamp_ns) / NS
            fault.stop_wall_s = stop_t - last_t
            fault.stop_state, fault.stop_age_s, fault.stop_seen_by = stop.state, stop.last_command_age_s, "observer"
            return
        logged = DRIVER_STOP_LOG.search("\n".join(self.stack.logs("driver")[fault.driver_log_from:]))
        assert fault.service == "router" and logged, (
            f"{fault.service} {fault.kind}: the driver never reported the missing commands\n"
            + dump_logs(self.stack, ("driver",), tail=25))  # fmt: skip
        fault.stop_state, fault.stop_age_s, fault.stop_seen_by = logged["state"], float(logged["age"]), "driver log"

    # ------------------------------------------------------------------ checks
    def ground_truth_log(self) -> SafetyLog:
        log = SafetyLog("ridgeback_ur10")
        obstacles = self.observer.messages(StaticObstacles)
        if obstacles:
            log.on_obstacles(obstacles[-1])
        for gt in sorted(self.observer.messages(WorldGroundTruth), key=lambda g: g.sim_time_ns):
            log.on_ground_truth(gt)
        return log

    def check_faults(self) -> None:
        for f in self.faults:
            what = f"{f.service} {f.kind}"
            assert not f.others_changed, f"{what}: other services changed PID {f.others_changed}"
            if f.kind == "stop":
                assert f.pid_after == f.pid_before, what
            else:
                assert f.pid_after not in (None, f.pid_before), what
            if f.service == "controller":
                # the watchdog (0.3 s) stops the robot from speed within 0.5 s of the last command
                assert f.stop_state == "stopping", (what, f.stop_state)
                assert WATCHDOG_S <= f.stop_s <= STOP_WITHIN_S, (what, f.stop_s)
            elif f.service == "router":
                # the sim driver's ticks (the world's clock) come through the router too: it integrates the
                # outage at the first tick after it, braking from 0.3 s after its last command on
                assert f.stop_state in ("stopping", "stopped") and f.stop_age_s >= WATCHDOG_S, (what, f.stop_age_s)

    def close(self) -> None:
        self.observer.close()


@contextmanager
def patrol_under_faults(tmp_path: Path, legs: int) -> Iterator[tuple[Path, object, FaultRun]]:
    """The full stack in real time (``RATE=1``, ``react``) on a patrol of ``legs`` legs, commands flowing:
    ``(run_dir, stack, run)``; the stack is torn down on exit."""
    run_dir = tmp_path / "run"
    stack, port = full_stack(run_dir, without=(), SCENE=patrol_scene(tmp_path, legs=legs), MODE="realtime",
                             METHOD="react", RATE="1")  # fmt: skip
    with stack:
        run = FaultRun(stack, port)
        try:
            assert run.observer.wait_for(lambda: run.commands_flow(0.0), 90), dump_logs(stack)
            yield run_dir, stack, run
        finally:
            run.close()


def check_no_collision(run: FaultRun, stack) -> SafetyLog:
    log = run.ground_truth_log()
    print(f"ground truth: {log.samples} samples, min clearance to the person {log.min_human:.3f} m, to obstacles "
          f"{log.min_obstacle:.3f} m, {log.collisions} collision(s)")  # fmt: skip
    assert log.samples > 100
    assert log.collisions == 0 and log.collision_time_s == 0 and log.obstacle_collisions == 0, dump_logs(stack)
    return log


@pytest.mark.slow
def test_faults_on_the_control_chain_stop_the_robot_and_the_mission_still_completes(tmp_path):
    started = time.monotonic()
    with patrol_under_faults(tmp_path, legs=7) as (run_dir, stack, run):
        for name in CONTROL_CHAIN:
            for kind in FAULTS:
                run.inject(name, kind)
        faults_done = time.monotonic()
        code = stack.run(240)
    summary = read_summary(run_dir)
    print(f"faults over {faults_done - started:.0f} s wall; mission {summary['mission_status']} "
          f"{summary['mission_reason']} in {summary['mission_time_s']} s; {time.monotonic() - started:.0f} s in all")
    run.check_faults()
    # a restarted sim driver resumes the robot where the world has it, not at the scene's start pose
    for fault in (f for f in run.faults if f.service == "driver" and f.kind != "stop"):
        states, restarted_at = run.observer.timed(RobotState), fault.started + fault.fault_s
        old = [s for t, s in states if t <= restarted_at][-1]  # the old process's last state
        new = next(s for t, s in states if t > restarted_at)
        assert np.hypot(new.base_pose[0] - old.base_pose[0], new.base_pose[1] - old.base_pose[1]) < 0.05, (
            fault.kind, old.base_pose, new.base_pose)  # fmt: skip
    check_no_collision(run, stack)
    assert summary["collisions"] == 0  # the evaluator, never faulted in this run, agrees
    assert stack.exit_reason == "sequencer exited (code 0)" and code == 0, stack.summary()
    assert summary["mission_status"] == "done", summary["mission_reason"]
    events = [e["event"] for e in summary["mission_events"]]
    assert events.count("task_switched") == 6 and events[-1] == "done"
    restarted = {"controller", "predictor", "tracker", "router"}  # kill -9: their restart policy
    assert {n for n in stack.selected if stack.restarts(n)} == restarted
    assert all(stack.restarts(n) == 1 for n in restarted)
    assert not any(c.failed for c in stack.children.values())  # the driver, started again by hand, is not FAILED


@pytest.mark.slow
def test_faults_on_the_periphery_leave_the_control_chain_running_and_a_killed_sequencer_ends_the_run(tmp_path):
    started = time.monotonic()
    with patrol_under_faults(tmp_path, legs=30) as (run_dir, stack, run):
        for name in ("recorder", "viz", "evaluator"):
            for kind in FAULTS:
                run.inject(name, kind)
        run.inject("world", "stop")
        run.inject("sequencer", "stop")
        run.inject("sequencer", "restart")
        missions = sum(1 for m in run.observer.messages(MissionEvent) if m.event == "started")
        pid = stack.pid("sequencer")
        stack.kill("sequencer", signal.SIGKILL)
        code = stack.run(30)
    print(f"{time.monotonic() - started:.0f} s in all; run ended: {stack.exit_reason} (exit {code})")
    run.check_faults()
    # the control chain never waits for the periphery: commands keep arriving while the faulted process is
    # dead or frozen (10 Hz nominal; how many depends on the machine's load -- a restarted process's imports
    # share the 2 cores -- so only a chain that stalls, one command in flight at most, fails), except while
    # simulated time stood still
    for f in run.faults:
        if f.service != "world":
            assert f.commands_while_down >= MIN_WHILE_DOWN, f.line()
    check_no_collision(run, stack)
    # a restarted sequencer starts its mission over (its progress lives in its memory)
    assert missions == 2
    # the sequencer is the run's exit_with service: killed, it ends the run and the launcher says why
    assert stack.exit_reason == "sequencer exited (SIGKILL)" and code == 128 + signal.SIGKILL
    assert stack.returncodes("sequencer")[-1] == -signal.SIGKILL and stack.pid("sequencer") is None and pid
    assert {n for n in stack.selected if stack.restarts(n)} == {"recorder", "viz", "evaluator"}
    # the evaluator restarted twice still wrote its summary; the killed recorder's file is recoverable
    assert read_summary(run_dir)["ground_truth_samples"] > 0
    files = sorted((run_dir / "recording").glob("*.mcap"))
    assert len(files) == 3  # one per recorder process
    truncated = []
    for path in files:
        try:
            assert sum(1 for _ in read_file(path)) > 0
        except TruncatedRecording:
            truncated.append(path)
    assert len(truncated) == 1  # the one of the SIGKILLed recorder
    report = recover(truncated[0], tmp_path / "recovered.mcap")
    assert sum(1 for _ in read_file(tmp_path / "recovered.mcap")) > 0, report
    # a restarted viz does not truncate the recording of the process before it
    assert sorted(p.name for p in run_dir.glob("viz*.rrd")) == ["viz.1.rrd", "viz.2.rrd", "viz.rrd"]
    assert all(p.stat().st_size > 0 for p in run_dir.glob("viz*.rrd"))
