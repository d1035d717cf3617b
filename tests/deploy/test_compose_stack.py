"""The whole stack as containers, as two machines: docker-compose.yml's robot (+ sim) and workstation profiles as
two compose projects (podman-compose) on two isolated networks joined only through the robot's router
(:mod:`tests.deploy.compose_kit`), a lockstep mission run to the end.

1. A clean run: the sequencer ends the mission ``done``, the evaluator's summary.json (on the workstation's
   volume) says so with zero collisions, the recorder's MCAP holds the robot's and the people's topics; a
   workstation container cannot reach the robot's network except through the router.
2. The link is cut mid-mission (``podman network disconnect``) and restored: the controller (robot side)
   loses the tracks (tracker on the workstation), must hold the robot still and never plan with tracks
   older than its ``--tracks-max-age-s``; once the link is back it plans again and the mission ends ``done``.
   The times (cut -> held -> stopped, reconnect -> tracks -> commands planned again, mission end) are printed.

Minutes (a cold image build is most of it; deploy/README.md has the numbers): ``make compose-test`` runs it
(SM2ITH_TEST_COMPOSE=1, as root, podman and podman-compose installed by the target).
"""

from __future__ import annotations

import importlib.util
import json
import os
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from schemas import HumanTracks, MissionEvent, RobotCommand, RobotState, WorldGroundTruth
from schemas.keys import key_for
from services.controller.planner import DEFAULT_TRACKS_MAX_AGE_S
from services.launcher.compose import Generator
from services.recorder.reading import read_messages, topic_counts
from tests.deploy.compose_kit import Link, Project, robot_override, workstation_override
from tests.deploy.podman_kit import Podman, build_image, podman_or_fail
from tests.deploy.stack_probe import Seen, StackProbe, is_hold, is_stopped, sim_s
from tests.testkit import free_port, wait_for

TAG = "localhost/sm2ith:latest"  # docker-compose.yml's image: sm2ith:latest
SCENE = "fig6_ridgeback_1h"  # one person, pick and place: ~20 s simulated
ROBOT_ID = "r1"
#: Wall seconds for the router to accept connections, and for a mission (lockstep, solvers built first).
START_S, MISSION_S = 300.0, 1800.0
#: The link is cut once the simulated time reaches this (the robot is on its way to the hat).
CUT_AT_SIM_S = 5.0
#: The cut lasts until the robot has stood still for this many further control periods (0.1 s each).
HELD_PERIODS = 5
#: Start-up and link-loss limits, lengthened from the scenario's (override commands): on 2 loaded cores the
#: controller's solver build in a container took 4-7 min, past the world's 60 s start timeout (a lockstep world
#: then advances without answers, degraded: the robot stands while the person walks) and the sequencer's 60 s
#: wait for the first RobotState (the mission fails). The sequencer also fails a mission after 30 s wall without
#: a RobotState (--state-timeout-s): a safe end, but a loaded cut could last that long, and this test checks
#: that the mission resumes.
START_TIMEOUT_S, STATE_TIMEOUT_S = 1200, 300
CUT_EVENT_S = 180.0  # wall seconds allowed for each step of the cut (lockstep waits 1 s per tick for tracks)

pytestmark = [
    pytest.mark.skipif(os.environ.get("SM2ITH_TEST_COMPOSE") != "1",
                       reason="builds the image and runs two missions for minutes: `make compose-test`"),
    pytest.mark.timeout(3600),
]  # fmt: skip


@pytest.fixture(scope="module")
def podman(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Podman]:
    kit = podman_or_fail(tmp_path_factory.mktemp("compose"), "the compose test", "compose-test",
                         [] if _has_podman_compose() else ["podman-compose"])
    yield kit
    kit.cleanup()


def _has_podman_compose() -> bool:
    return importlib.util.find_spec("podman_compose") is not None


@pytest.fixture(scope="module")
def image(podman: Podman) -> str:
    return build_image(podman, TAG, "compose-test")


@dataclass
class Run:
    """One mission through both projects; ``folder``: the evaluator's and recorder's output on the host."""

    robot: Project
    workstation: Project
    link: Link
    probe: StackProbe
    folder: Path
    started: float

    def summary(self) -> dict:
        return json.loads((self.folder / "summary.json").read_text())

    def finish(self) -> tuple[int, float]:
        """Wait for the sequencer's exit, then stop the workstation (the summary and MCAP are final then)."""
        code = self.workstation.wait_exit("sequencer", MISSION_S)
        ended = time.monotonic()
        self.workstation.stop()
        return code, ended


def _router_listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1.0):
            return True
    except OSError:
        return False


def patient_commands() -> dict[str, list[str]]:
    """docker-compose.yml's world and sequencer commands with :data:`START_TIMEOUT_S`, :data:`STATE_TIMEOUT_S`."""
    services = Generator().base()["services"]
    world = [*services["world"]["command"], "--start-timeout-s", str(START_TIMEOUT_S)]
    sequencer = list(services["sequencer"]["command"])  # sh -c SCRIPT ...: both branches exec the sequencer
    module = "-m services.sequencer"
    assert sequencer[:2] == ["sh", "-c"] and sequencer[2].count(module) == 2, sequencer
    sequencer[2] = sequencer[2].replace(module, f"{module} --start-timeout-s {START_TIMEOUT_S} "
                                                f"--state-timeout-s {STATE_TIMEOUT_S}")  # fmt: skip
    return {"world": world, "sequencer": sequencer}


@pytest.fixture(scope="module")
def machines(podman: Podman, image: str, tmp_path_factory: pytest.TempPathFactory):
    tag = str(os.getpid())
    robot_net = podman.network(f"sm2ith-robot-{tag}", isolate=True)
    lan_net = podman.network(f"sm2ith-lan-{tag}", isolate=True)
    runs_dir, logs_dir = tmp_path_factory.mktemp("runs"), tmp_path_factory.mktemp("logs")
    commands = patient_commands()

    @contextmanager
    def run(name: str) -> Iterator[Run]:
        port = free_port()
        env = {"SCENE": SCENE, "ROBOT_ID": ROBOT_ID, "RUN_DIR": f"runs/{name}", "RUNS_HOST_DIR": str(runs_dir),
               "ROUTER_HOST_PORT": str(port)}  # fmt: skip
        robot_files = robot_override(robot_net, lan_net, {"world": commands["world"]})
        robot = Project(podman, f"sm2ith-robot-{name}-{tag}", ("robot", "sim"), robot_files, env)
        ws_files = workstation_override(lan_net, {"sequencer": commands["sequencer"]})
        workstation = Project(podman, f"sm2ith-ws-{name}-{tag}", ("workstation",), ws_files, env)
        started = time.monotonic()
        try:
            robot.up()
            assert wait_for(lambda: _router_listening(port), START_S, 0.2), "the router never listened"
            with StackProbe(port) as probe:
                workstation.up()
                link = Link(podman, lan_net, robot.container("router"))
                yield Run(robot, workstation, link, probe, runs_dir / name, started)
        finally:
            for project in (workstation, robot):
                if project.started:
                    logs = project.save_logs(logs_dir)
                    print(f"[compose-test] {project.name} logs: {logs_dir}/{project.name}.*.log ({len(logs)} files)")
                    project.down()

    return run


def test_a_mission_runs_to_the_end_across_two_compose_projects(machines) -> None:
    with machines("clean") as run:
        tracker = run.workstation.container("tracker")
        robot_side_ip = run.link.router_ip(run.robot.override["networks"]["default"]["name"])
        reach = "import socket, sys; socket.create_connection((sys.argv[1], 7447), timeout=3)"
        assert run.robot.podman("exec", tracker, "python", "-c", reach, "router").returncode == 0
        isolated = run.robot.podman("exec", tracker, "python", "-c", reach, robot_side_ip, check=False)
        assert isolated.returncode != 0, "the workstation network must reach the robot's only through the router"
        code, ended = run.finish()
        world_log = run.robot.podman.logs(run.robot.container("world"))
        summary = run.summary()
        print(f"\n[compose-test] clean run: mission {summary['mission_status']} in {summary['mission_time_s']} s "
              f"simulated, {ended - run.started:.0f} s wall from `up` to the sequencer's exit")  # fmt: skip
    assert code == 0
    assert "advancing anyway" not in world_log, "a lockstep step went on without the controller's answer"
    assert summary["mission_status"] == "done", summary
    assert summary["collisions"] == 0 and summary["obstacle_collisions"] == 0, summary
    recording = run.folder / "recording"
    counts = topic_counts([recording])
    for model in (RobotState, RobotCommand, HumanTracks, WorldGroundTruth, MissionEvent):
        assert counts[key_for(model, ROBOT_ID)] > 0, f"{model.__name__} missing from the recording: {counts}"
    events = [MissionEvent.model_validate_json(m.data).event
              for m in read_messages([recording], lambda k: k == key_for(MissionEvent, ROBOT_ID))]  # fmt: skip
    assert events[0] == "started" and events[-1] == "done", events
    assert counts[key_for(RobotState, ROBOT_ID)] >= summary["sim_time_s"] / 0.1 * 0.9, "states missing (lockstep)"


@dataclass(frozen=True)
class CutTimes:
    cut: float
    held: Seen  # the first hold command after the cut
    stopped: Seen  # the first still state after it
    restored: float
    tracks_back: Seen
    planned_back: Seen  # the first planned (not hold) command after the link is back

    def report(self, ended: float, stall_s: float) -> str:
        def line(what: str, seen: Seen, since: float) -> str:
            return f"  {what:<34} {seen.t - since:6.2f} s wall   (simulated t = {sim_s(seen):.1f} s)"

        return "\n".join([
            "[compose-test] link cut at simulated t >= %.1f s, restored after the robot stood still" % CUT_AT_SIM_S,
            line("cut -> controller holds", self.held, self.cut),
            line("cut -> robot stopped", self.stopped, self.cut),
            f"  {'cut -> link restored':<34} {self.restored - self.cut:6.2f} s wall",
            f"  {'longest gap between RobotStates':<34} {stall_s:6.2f} s wall while cut (robot side stalled)",
            line("reconnect -> tracks again", self.tracks_back, self.restored),
            line("reconnect -> planned commands", self.planned_back, self.restored),
            f"  {'reconnect -> mission end':<34} {ended - self.restored:6.2f} s wall",
        ])  # fmt: skip


def longest_gap(seen: list[Seen]) -> float:
    """The longest wall time between consecutive arrivals (0 for fewer than two)."""
    return max((b.t - a.t for a, b in zip(seen, seen[1:])), default=0.0)


def cut_and_restore(run: Run) -> CutTimes:
    timeline, probe = run.probe.timeline, run.probe
    moving = timeline.first("state", run.started, MISSION_S, lambda s: sim_s(s) >= CUT_AT_SIM_S)
    assert moving is not None, "the mission never reached the cut time"
    cut = run.link.cut()
    held = timeline.first("command", cut, CUT_EVENT_S, is_hold)
    assert held is not None, "the controller never held the robot after losing the workstation"
    stopped = timeline.first("state", held.t, CUT_EVENT_S, is_stopped)
    assert stopped is not None, "the robot never stopped after the hold"
    assert probe.alive_change("tracker", False, cut, CUT_EVENT_S), "the router never saw the tracker gone"
    still = timeline.first("state", stopped.t, CUT_EVENT_S, lambda s: sim_s(s) >= sim_s(stopped) + HELD_PERIODS * 0.1)
    assert still is not None, "the simulation did not go on while the link was cut"
    restored = run.link.restore()
    assert probe.alive_change("tracker", True, restored, CUT_EVENT_S), "the tracker never came back"
    tracks_back = timeline.first("tracks", restored, CUT_EVENT_S)
    planned_back = timeline.first("command", restored, CUT_EVENT_S, lambda s: not is_hold(s))
    assert tracks_back is not None and planned_back is not None, "no tracks / planned commands after the reconnect"
    return CutTimes(cut, held, stopped, restored, tracks_back, planned_back)


def test_cutting_the_workstation_off_holds_the_robot_and_the_mission_resumes(machines) -> None:
    with machines("cut") as run:
        times = cut_and_restore(run)
        code, ended = run.finish()
        summary = run.summary()
        timeline = run.probe.timeline
        print("\n" + times.report(ended, longest_gap(timeline.items("state", times.cut, times.restored))))
    assert code == 0
    assert summary["mission_status"] == "done", summary
    assert summary["collisions"] == 0, summary
    # Never planned with stale tracks: every planned command while the link was down is stamped within the
    # controller's tracks age limit of the last tracks the robot side had.
    last_tracks = max(sim_s(s) for s in timeline.items("tracks", before=times.restored))
    during = timeline.items("command", after=times.cut, before=times.planned_back.t)
    planned = [sim_s(s) for s in during if not is_hold(s)]
    assert all(t <= last_tracks + DEFAULT_TRACKS_MAX_AGE_S + 1e-6 for t in planned), (last_tracks, planned)
    assert all(is_hold(s) for s in during if s.t >= times.held.t), "drove again while the link was down"
    still = timeline.items("state", after=times.stopped.t, before=times.planned_back.t)
    assert still and all(is_stopped(s) for s in still), "the robot moved while it was held"
