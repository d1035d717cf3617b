"""Running experiment runs: each one a launch of the full simulated stack, then its metrics.

One run = ``deploy/scenarios/default.yaml`` (lockstep, every service its own process) through the
launcher's :class:`~services.launcher.Stack` on its own free router port, with ``SCENE``, ``METHOD``,
``SEED``, ``MAX_HUMANS`` and ``RUN_DIR`` set, without the viewer. The run ends when the sequencer
exits (mission done or failed) or after the wall-clock cap. Its folder ``<study>/runs/<run_id>/``
then holds ``summary.json`` (the evaluator's), ``recording/`` (the recorder's MCAP), ``logs/`` and
``metrics.json``: the summary's numbers plus those computed here from the recording
(:mod:`experiments.measure`). :func:`run_all` runs many in parallel, ``jobs`` at a time.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import socket
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any, TextIO

import yaml

from experiments.measure import measure
from experiments.recorded import TraceError, kinematics, load_trace
from experiments.scenario import DEFAULT_BACKEND, write_scenario
from experiments.studies import RunSpec
from schemas.plan import STEP_KINDS
from services.launcher import Stack
from services.launcher.scenario import ScenarioError
from services.launcher.stack import LaunchError

REPO = Path(__file__).resolve().parents[1]
#: Services of the scenario not started for experiment runs (the viewer costs CPU and writes a large file).
WITHOUT = ("viz",)
METRICS_FILE = "metrics.json"
#: The evaluator's summary fields copied into each run's metrics.
SUMMARY_FIELDS = (
    "mission_status", "mission_time_s", "mission_reason", "collisions", "collision_time_s",
    "obstacle_collisions", "min_human_distance_m", "min_obstacle_distance_m", "time_in_intimate_space_s",
    "solver_p50_ms", "solver_p95_ms", "solver_max_ms", "solver_steps", "holds", "driver_interventions",
    "sim_time_s", "steps_held_by_monitor", "monitor_time_share",
)  # fmt: skip


class ActiveStacks:
    """The stacks running now, so that Ctrl-C / SIGTERM can end them all (their teardown kills the processes)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._stacks: set[Stack] = set()
        self.stopping = threading.Event()

    def add(self, stack: Stack) -> None:
        with self._lock:
            self._stacks.add(stack)
        if self.stopping.is_set():
            stack.request_stop("experiments interrupted")

    def discard(self, stack: Stack) -> None:
        with self._lock:
            self._stacks.discard(stack)

    def stop_all(self, reason: str = "experiments interrupted") -> None:
        self.stopping.set()
        with self._lock:
            stacks = list(self._stacks)
        for stack in stacks:
            stack.request_stop(reason)


ACTIVE = ActiveStacks()


class PortPool:
    """Free loopback TCP ports, never the same one twice in this process (runs in parallel)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._given: set[int] = set()

    def take(self) -> int:
        with self._lock:
            for _ in range(100):
                with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
                    sock.bind(("127.0.0.1", 0))
                    port = sock.getsockname()[1]
                if port not in self._given:
                    self._given.add(port)
                    return port
        raise RuntimeError("no free loopback port found")


class FileSink:
    """The launcher's line sink: each service's output into ``logs/<service>.log``."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.folder.mkdir(parents=True, exist_ok=True)
        self.files: dict[str, TextIO] = {}
        self.lock = threading.Lock()

    def __call__(self, name: str, line: str) -> None:
        with self.lock:
            handle = self.files.get(name)
            if handle is None:
                path = self.folder / f"{name}.log"
                handle = self.files[name] = open(path, "a", encoding="utf-8", buffering=1)  # noqa: SIM115
            handle.write(line + "\n")

    def close(self) -> None:
        with self.lock:
            for handle in self.files.values():
                handle.close()
            self.files.clear()


def run_folder(study_dir: Path, spec: RunSpec) -> Path:
    return study_dir / "runs" / spec.run_id


def prepare(spec: RunSpec, folder: Path) -> str:
    """A fresh run folder; the scene argument (a generated scene is written into the folder)."""
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    if spec.scene_data is None:
        return spec.scene
    data = copy.deepcopy(spec.scene_data)
    mission = data.get("mission")
    if isinstance(mission, dict) and "kind" in mission:
        # an inline mission replaces the extended scene's `mission: {file: ...}` (a merge would keep `file`)
        mission_path = folder / "mission.yaml"
        mission_path.write_text(yaml.safe_dump(mission, sort_keys=False))
        data["mission"] = {"file": str(mission_path)}
    path = folder / f"{spec.scene}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def overrides_for(spec: RunSpec, scene: str, folder: Path, port: int,
                  backend: str = DEFAULT_BACKEND) -> dict[str, str]:  # fmt: skip
    """The scenario variables of one run."""
    values = {"ROUTER_PORT": str(port), "RUN_DIR": str(folder), "SCENE": scene, "METHOD": spec.method,
              "SEED": str(spec.seed), "MAX_HUMANS": str(spec.max_humans), "BACKEND": backend,
              "MONITOR": spec.monitor}  # fmt: skip
    if spec.weight_ratio is not None:
        values["WEIGHTS"] = f"1,{1 / spec.weight_ratio:g}"  # the top task weighs 1, as in SM²ITH
    return values


def launch(scenario: Path, overrides: dict[str, str], folder: Path, timeout_s: float) -> dict[str, Any]:
    """Run ``scenario`` once; how it ended (``exit_reason``, ``exit_code``, ``launch_wall_s``, ``error``)."""
    sink = FileSink(folder / "logs")
    started = time.monotonic()
    out: dict[str, Any] = {"error": ""}
    try:
        stack = Stack(scenario, overrides, sink=sink, grace_s=5.0, cwd=REPO)
    except (ScenarioError, OSError, ValueError) as exc:
        sink.close()
        return out | {"error": f"scenario: {exc}", "exit_reason": "not started", "exit_code": None, "launch_wall_s": 0.0}
    stack.selected = [name for name in stack.scenario.names() if name not in WITHOUT]
    code = None
    ACTIVE.add(stack)
    try:
        stack.start_all()
        code = stack.run(timeout_s)
    except LaunchError as exc:
        out["error"] = f"launch: {exc}"
    finally:
        stack.teardown()
        ACTIVE.discard(stack)
        sink.close()
    wall = round(time.monotonic() - started, 1)
    return out | {"exit_reason": stack.exit_reason, "exit_code": code, "launch_wall_s": wall}


def _read_summary(folder: Path) -> dict[str, Any]:
    try:
        return json.loads((folder / "summary.json").read_text())
    except (OSError, ValueError):
        return {}


def outcome(summary: dict[str, Any], launched: dict[str, Any], timeout_s: float) -> dict[str, Any]:
    """``status`` (done | failed: why | timeout | error: what), ``success`` and ``ended`` of a run.

    ``ended``: the mission itself ended (done, or failed with a stated reason).
    """
    mission = summary.get("mission_status")
    if mission == "done":
        status = "done"
    elif mission == "failed":
        status = f"failed: {summary.get('mission_reason') or 'no reason given'}"
    elif launched.get("error"):
        status = f"error: {launched['error']}"
    elif str(launched.get("exit_reason", "")).startswith("duration"):
        status = f"timeout: the mission did not end within {timeout_s:g} s of wall time"
    elif not summary:
        status = "error: no summary.json (the evaluator did not write one)"
    else:
        status = f"error: the run ended ({launched.get('exit_reason')}) with the mission {mission!r}"
    return {"status": status, "success": mission == "done", "ended": mission in ("done", "failed")}


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def recorded_metrics(folder: Path, robot: str) -> dict[str, Any]:
    """The metrics computed from the run's recording (or ``trace_error`` saying why there are none)."""
    try:
        trace = load_trace(folder / "recording")
        return {k: _clean(v) for k, v in measure(trace, kinematics(trace, robot)).items()} | {"trace_error": ""}
    except (TraceError, OSError) as exc:
        return {"trace_error": str(exc)}


def remeasure(record: dict[str, Any]) -> dict[str, Any]:
    """``record`` with its recording-based metrics computed again, if its run folder still has the recording."""
    folder = Path(str(record.get("run_dir") or ""))
    if not record.get("run_dir") or not (folder / "recording").is_dir() or not record.get("robot"):
        return record
    fresh = recorded_metrics(folder, str(record["robot"]))
    if fresh.get("trace_error"):
        return record
    record = record | fresh
    return record | {"nav_time_s": nav_time(record)}


def nav_time(record: dict[str, Any]) -> float | None:
    """Navigation time of a completed run: the evaluator's mission time, else the recording's (an
    evaluator without the sequencer's event history, or whose history query got no answer, has no
    ``started`` when it subscribed after the sequencer sent it)."""
    if not record.get("success"):
        return None
    return record.get("mission_time_s") if record.get("mission_time_s") is not None else record.get(
        "recorded_mission_time_s")


def step_counts(summary: dict[str, Any]) -> dict[str, Any]:
    """The run's control steps by what they executed (``steps_<kind>``), ``control_steps`` (all of them)
    and ``fallback_steps``: every step that was not ``solved`` (a partial, unconverged, rescue, shifted or
    braking plan, or a hold without a solve). A summary without per-kind counts (an evaluator from before
    them): the kinds unknown (None) and ``fallback_steps`` its plans whose status was not ``ok``."""
    steps = summary.get("steps")
    if isinstance(steps, dict):
        counts = {f"steps_{kind}": int(steps.get(kind) or 0) for kind in STEP_KINDS}
        total = sum(counts.values())
        return counts | {"control_steps": total, "fallback_steps": total - counts["steps_solved"]}
    statuses = summary.get("solver_statuses") or {}
    return {f"steps_{kind}": None for kind in STEP_KINDS} | {
        "control_steps": None, "fallback_steps": sum(n for s, n in statuses.items() if s != "ok")}


def run_one(spec: RunSpec, study_dir: Path, ports: PortPool, timeout_s: float,
            backend: str = DEFAULT_BACKEND) -> dict[str, Any]:  # fmt: skip
    """Run ``spec`` (the controller on ``backend``); its metrics record (also ``<run folder>/metrics.json``)."""
    folder = run_folder(study_dir, spec)
    started = time.monotonic()
    scene = prepare(spec, folder)
    scenario = write_scenario(folder, backend)
    launched = launch(scenario, overrides_for(spec, scene, folder, ports.take(), backend), folder, timeout_s)
    summary = _read_summary(folder)
    record: dict[str, Any] = spec.labels() | {"backend": backend} | outcome(summary, launched, timeout_s)
    record |= {k: summary.get(k) for k in SUMMARY_FIELDS}
    record |= step_counts(summary)
    record |= recorded_metrics(folder, spec.robot)
    record["nav_time_s"] = nav_time(record)
    record |= {"exit_reason": launched.get("exit_reason"), "wall_time_s": round(time.monotonic() - started, 1),
               "run_dir": str(folder)}  # fmt: skip
    (folder / METRICS_FILE).write_text(json.dumps(record, indent=2) + "\n")
    return record


def load_record(study_dir: Path, spec: RunSpec) -> dict[str, Any] | None:
    """The metrics of a finished earlier run of ``spec`` (for ``--resume``), if it ended."""
    try:
        record = json.loads((run_folder(study_dir, spec) / METRICS_FILE).read_text())
    except (OSError, ValueError):
        return None
    return record if record.get("ended") else None


def run_all(
    specs: Iterable[RunSpec],
    out: Path,
    *,
    jobs: int,
    timeout_s: float,
    resume: bool = False,
    on_done: Callable[[RunSpec, dict[str, Any]], None] | None = None,
    backend: str = DEFAULT_BACKEND,
) -> list[dict[str, Any]]:
    """Run ``specs`` (``jobs`` at a time, the controller on ``backend``) under ``out/<study>/``; their
    records, in the order given."""
    specs = list(specs)
    ports = PortPool()
    records: dict[str, dict[str, Any]] = {}
    todo = []
    for spec in specs:
        old = load_record(out / spec.study, spec) if resume else None
        if old is not None:
            records[spec.run_id] = old
            if on_done:
                on_done(spec, old)
        else:
            todo.append(spec)
    pool = ThreadPoolExecutor(max_workers=max(1, jobs), thread_name_prefix="run")
    futures = {pool.submit(run_one, spec, out / spec.study, ports, timeout_s, backend): spec for spec in todo}
    try:
        for future in as_completed(futures):
            spec = futures[future]
            try:
                record = future.result()
            except Exception as exc:  # noqa: BLE001 - one broken run must not lose the others
                record = spec.labels() | {"status": f"error: {type(exc).__name__}: {exc}", "success": False,
                                          "ended": False}  # fmt: skip
            records[spec.run_id] = record
            if on_done:
                on_done(spec, record)
    except BaseException:
        # Ctrl-C / SIGTERM: no new runs; the running ones stop and tear their processes down
        pool.shutdown(wait=False, cancel_futures=True)
        ACTIVE.stop_all()
        pool.shutdown(wait=True)
        raise
    pool.shutdown(wait=True)
    return [records[spec.run_id] for spec in specs]
