"""``Stack``: start, supervise and tear down the child processes of a scenario.

Usable from the command line (:mod:`services.launcher`) and from tests::

    with Stack("deploy/scenarios/default.yaml", {"ROUTER_PORT": "17447"}) as stack:
        stack.wait_for_log("demo_listener", "received RobotState", timeout_s=5)
        stack.kill("demo_talker", signal.SIGKILL)     # restarted if its policy says so
        stack.wait_exit("demo_talker", timeout_s=2)

Each child runs in its own process group (so a terminal's Ctrl-C reaches only the launcher, and
teardown reaches grandchildren too). Teardown sends SIGTERM to every group, waits ``grace_s``, then
SIGKILLs whatever is left.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from services.launcher.output import LineSink, make_sink
from services.launcher.scenario import Scenario, ServiceSpec, load_scenario

LAUNCHER = "launcher"
#: Env set in every child (see services.runtime.cli.setup_logging).
CHILD_ENV = {"PYTHONUNBUFFERED": "1", "SM2ITH_UNDER_LAUNCHER": "1"}
#: The project root (holding ``services/``): put on the children's PYTHONPATH so ``-m services.x``
#: works from any working directory, installed or not.
PROJECT_ROOT = str(Path(__file__).resolve().parents[2])
POLL_S = 0.05


class LaunchError(RuntimeError):
    """A service could not be started (unknown name, readiness timeout...)."""


@dataclass
class Child:
    """The launcher's record of one service."""

    spec: ServiceSpec
    proc: subprocess.Popen | None = None
    starts: int = 0
    restarts: int = 0
    returncodes: list[int] = field(default_factory=list)
    stopping: bool = False  # a deliberate stop: do not restart
    handled: bool = True  # the current process's exit has been dealt with
    failed: bool = False
    next_restart: float | None = None
    lines: deque[str] = field(default_factory=lambda: deque(maxlen=5000))
    reader: threading.Thread | None = None

    @property
    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


class Stack:
    """The running services of one scenario (see the module docstring).

    ``only``: start just these services (their dependencies outside the set are not waited for).
    ``sink``: receives ``(name, line)`` for every output line (default: prefixed lines on stdout).
    """

    def __init__(
        self,
        scenario: Scenario | str | Path,
        overrides: Mapping[str, str] | None = None,
        *,
        only: Iterable[str] | None = None,
        sink: LineSink | None = None,
        color: bool | None = None,
        grace_s: float = 5.0,
        cwd: str | Path | None = None,
    ) -> None:
        if isinstance(scenario, Scenario):
            if overrides:
                raise ValueError("overrides apply when loading a scenario file; pass them to parse_scenario instead")
            self.scenario = scenario
        else:
            self.scenario = load_scenario(scenario, overrides)
        self.children = {spec.name: Child(spec) for spec in self.scenario.services}
        self.selected = list(self.children) if only is None else list(only)
        for name in self.selected:
            self._child(name)
        names = self.scenario.names() + [LAUNCHER]
        self.sink = sink or make_sink(names, color=color)
        self.grace_s = grace_s
        self.cwd = None if cwd is None else str(cwd)
        self.exit_code: int | None = None
        self.exit_reason = ""
        self.stop_event = threading.Event()
        self._lock = threading.RLock()
        self._new_line = threading.Condition(self._lock)
        self._monitor: threading.Thread | None = None
        self._tearing_down = False
        self._stop_requested = False
        self._started_at = time.monotonic()

    # ------------------------------------------------------------------ info
    def _child(self, name: str) -> Child:
        try:
            return self.children[name]
        except KeyError:
            raise LaunchError(f"no service {name!r} in scenario {self.scenario.name!r} "
                              f"(it has {self.scenario.names()})") from None  # fmt: skip

    @property
    def pids(self) -> dict[str, int]:
        """Pids of the services running now."""
        with self._lock:
            return {name: c.proc.pid for name, c in self.children.items() if c.running and c.proc}

    def pid(self, name: str) -> int | None:
        child = self._child(name)
        return child.proc.pid if child.running and child.proc else None

    def is_running(self, name: str) -> bool:
        return self._child(name).running

    def restarts(self, name: str) -> int:
        return self._child(name).restarts

    def returncodes(self, name: str) -> list[int]:
        """Exit codes of every process of ``name`` so far (negative: killed by that signal)."""
        with self._lock:
            return list(self._child(name).returncodes)

    def logs(self, name: str) -> list[str]:
        """The output lines of ``name`` so far (all its processes)."""
        with self._lock:
            return list(self._child(name).lines)

    def wait_for_log(self, name: str, pattern: str, timeout_s: float) -> str | None:
        """The first line of ``name`` matching the regex ``pattern`` (waiting up to ``timeout_s``)."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        with self._new_line:
            while True:
                for line in self._child(name).lines:
                    if regex.search(line):
                        return line
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._new_line.wait(min(left, 0.1))

    def say(self, message: str) -> None:
        """A line from the launcher itself."""
        self.sink(LAUNCHER, message)

    # ------------------------------------------------------------- starting
    def start_all(self) -> None:
        """Start the selected services in dependency order, waiting for readiness where asked."""
        self._ensure_monitor()
        for spec in self.scenario.services:
            if spec.name not in self.selected or self.stop_event.is_set():
                continue
            for dep in spec.depends_on:
                if dep in self.selected:
                    self._wait_ready(self.children[dep].spec)
            if spec.start_delay_s:
                self.stop_event.wait(spec.start_delay_s)
            self.start(spec.name)
        for name in self.selected:
            self._wait_ready(self.children[name].spec)

    def _wait_ready(self, spec: ServiceSpec) -> None:
        if spec.ready_tcp is None:
            return
        host, _, port = spec.ready_tcp.rpartition(":")
        deadline = time.monotonic() + spec.ready_timeout_s
        while not self.stop_event.is_set():
            try:
                with socket.create_connection((host, int(port)), timeout=0.2):
                    return
            except OSError:
                pass
            if not self.is_running(spec.name) and self._child(spec.name).handled and not self._pending(spec.name):
                raise LaunchError(f"{spec.name} exited before {spec.ready_tcp} accepted connections")
            if time.monotonic() > deadline:
                raise LaunchError(f"{spec.name} not ready: {spec.ready_tcp} refused connections for "
                                  f"{spec.ready_timeout_s} s")  # fmt: skip
            time.sleep(POLL_S)

    def _pending(self, name: str) -> bool:
        return self._child(name).next_restart is not None

    def start(self, name: str) -> int:
        """Start ``name`` (again); returns its pid. It must not be running."""
        with self._lock:
            child = self._child(name)
            if child.running:
                raise LaunchError(f"{name} is already running (pid {child.proc.pid})")  # type: ignore[union-attr]
            self._spawn(child)
            return child.proc.pid  # type: ignore[union-attr]

    def _spawn(self, child: Child) -> None:
        spec = child.spec
        env = dict(os.environ) | dict(self.scenario.env) | dict(spec.env) | CHILD_ENV
        env["PYTHONPATH"] = os.pathsep.join(p for p in (PROJECT_ROOT, env.get("PYTHONPATH", "")) if p)
        try:
            proc = subprocess.Popen(
                list(spec.argv), env=env, cwd=self.cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT, text=True, errors="replace", bufsize=1, start_new_session=True,
            )  # fmt: skip
        except OSError as exc:
            raise LaunchError(f"{spec.name}: cannot run {spec.argv[0]!r}: {exc.strerror}") from None
        child.proc, child.stopping, child.handled, child.next_restart = proc, False, False, None
        child.failed = False  # running again (e.g. started by hand after it failed): no longer failed for good
        child.starts += 1
        child.reader = threading.Thread(target=self._pump, args=(child, proc), name=f"out-{spec.name}", daemon=True)
        child.reader.start()
        shown = spec.argv[1:] if spec.argv[0] == sys.executable else spec.argv
        self.say(f"started {spec.name} (pid {proc.pid}): {' '.join(shown)}")

    def _pump(self, child: Child, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            line = raw.rstrip("\n")
            with self._new_line:
                child.lines.append(line)
                self._new_line.notify_all()
            self.sink(child.spec.name, line)
        proc.stdout.close()

    # ------------------------------------------------------------ supervising
    def _ensure_monitor(self) -> None:
        if self._monitor is None:
            self._monitor = threading.Thread(target=self._supervise, name="launcher-monitor", daemon=True)
            self._monitor.start()

    def _supervise(self) -> None:
        while not self._tearing_down:
            with self._lock:
                for child in self.children.values():
                    self._check(child)
            time.sleep(POLL_S)

    def _check(self, child: Child) -> None:
        now = time.monotonic()
        if child.proc is not None and not child.handled and child.proc.poll() is not None:
            child.handled = True
            self._on_exit(child, child.proc.returncode)
        if child.next_restart is not None and now >= child.next_restart and not self.stop_event.is_set():
            child.restarts += 1
            self.say(f"restarting {child.spec.name} (restart {child.restarts}/{child.spec.restart.max_restarts})")
            try:
                self._spawn(child)
            except LaunchError as exc:
                self.say(str(exc))
                child.next_restart, child.failed = None, True

    def _on_exit(self, child: Child, code: int) -> None:
        child.returncodes.append(code)
        name, policy = child.spec.name, child.spec.restart
        self.say(f"{name} exited with {_describe(code)}")
        if child.stopping or self._tearing_down or self.stop_event.is_set():
            return
        if child.spec.exit_with:
            self.exit_code, self.exit_reason = (code if code >= 0 else 128 - code), f"{name} exited ({_describe(code)})"
            self.say(f"{name} is exit_with: ending the run")
            self.stop_event.set()
        elif policy.should_restart(code, child.restarts):
            delay = policy.delay_s(child.restarts)
            child.next_restart = time.monotonic() + delay
            self.say(f"will restart {name} in {delay:.2f} s (policy {policy.policy})")
        elif code != 0:
            child.failed = True
            tried = f"; giving up after {child.restarts} restart(s)" if policy.policy != "no" else ""
            self.say(f"{name} failed{tried}")

    def kill(self, name: str, sig: int = signal.SIGTERM) -> None:
        """Send ``sig`` to the service's process (not a deliberate stop: the restart policy applies)."""
        pid = self.pid(name)
        if pid is None:
            raise LaunchError(f"{name} is not running")
        os.kill(pid, sig)

    def wait_exit(self, name: str, timeout_s: float) -> int | None:
        """Wait until the current process of ``name`` exits; its exit code, or None on timeout."""
        child = self._child(name)
        proc = child.proc
        if proc is None:
            return None
        try:
            code = proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None
        with self._lock:
            self._check(child)
        return code

    def wait_restarted(self, name: str, restarts: int, timeout_s: float) -> bool:
        """Wait until ``name`` has been restarted ``restarts`` times and is running."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._child(name).restarts >= restarts and self.is_running(name):
                return True
            time.sleep(POLL_S)
        return False

    def stop(self, name: str, grace_s: float | None = None) -> int | None:
        """Deliberately stop ``name``: SIGTERM its group, SIGKILL after the grace period; its exit code."""
        child = self._child(name)
        with self._lock:
            child.stopping, child.next_restart = True, None
        return self._terminate([child], self.grace_s if grace_s is None else grace_s).get(name)

    # -------------------------------------------------------------- running
    def run(self, duration_s: float | None = None) -> int:
        """Block until ``duration_s`` passed, :meth:`request_stop`, or an ``exit_with`` service exited.

        Returns the exit code for the whole run (see :meth:`final_code`).
        """
        duration_s = self.scenario.duration_s if duration_s is None else duration_s
        if duration_s is not None:
            self.say(f"running for {duration_s:g} s")
        self.stop_event.wait(duration_s)
        if not self.exit_reason:
            self.exit_reason = "duration elapsed" if duration_s is not None and not self._stop_requested else "stopped"
        return self.final_code()

    def request_stop(self, reason: str = "stop requested") -> None:
        """End :meth:`run` (signal handlers call this)."""
        self._stop_requested = True
        if not self.exit_reason:
            self.exit_reason = reason
        self.stop_event.set()

    def final_code(self) -> int:
        """An ``exit_with`` service's code if it ended the run; else 1 if a service failed for good, else 0."""
        if self.exit_code is not None:
            return self.exit_code
        return 1 if any(c.failed for c in self.children.values()) else 0

    def teardown(self) -> None:
        """Stop every child, dependents before what they depend on. Idempotent.

        Each dependency level gets SIGTERM, then up to ``grace_s`` to exit, before the next level
        (so e.g. the router outlives the services' last heartbeats); then SIGKILL for what is left.
        """
        with self._lock:
            self._tearing_down = True
            self.stop_event.set()
            for child in self.children.values():
                child.next_restart = None
                child.stopping = True
        if self._monitor is not None:
            self._monitor.join(timeout=1.0)
        for wave in self._teardown_waves():
            self._terminate([self.children[name] for name in wave], self.grace_s, kill=False)
        self._terminate([c for c in self.children.values() if c.proc is not None], 0.0)

    def _teardown_waves(self) -> list[list[str]]:
        """Service names grouped by depth: first those nothing depends on, last the deepest dependencies."""
        dependents: dict[str, list[str]] = {name: [] for name in self.children}
        for spec in self.scenario.services:
            for dep in spec.depends_on:
                dependents[dep].append(spec.name)
        depth: dict[str, int] = {}
        for spec in reversed(self.scenario.services):  # dependents come later in start order
            depth[spec.name] = 1 + max((depth[d] for d in dependents[spec.name]), default=-1)
        waves: dict[int, list[str]] = {}
        for name, level in depth.items():
            waves.setdefault(level, []).append(name)
        return [waves[level] for level in sorted(waves)]

    def _terminate(self, children: list[Child], grace_s: float, kill: bool = True) -> dict[str, int | None]:
        """SIGTERM the groups of ``children``, wait up to ``grace_s``, then (if ``kill``) SIGKILL them."""
        procs = [(c, c.proc) for c in children if c.proc is not None]
        for child, proc in procs:
            if proc.poll() is None:
                _signal_group(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for child, proc in procs:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.say(f"{child.spec.name} did not stop within {grace_s:g} s" + (": SIGKILL" if kill else ""))
        for child, proc in procs:
            if kill:
                _signal_group(proc.pid, signal.SIGKILL)  # the leader, if still there, and any grandchildren
                proc.wait()
            if proc.poll() is not None:
                self._reap(child, proc)
        return {child.spec.name: proc.poll() for child, proc in procs}

    def _reap(self, child: Child, proc: subprocess.Popen) -> None:
        """Record the exit of ``proc`` once its output has been read."""
        if child.reader is not None:
            child.reader.join(timeout=1.0)
        with self._lock:
            if child.proc is proc and not child.handled:
                child.handled = True
                self._on_exit(child, proc.returncode)

    def summary(self) -> str:
        """A short table: each service, its last pid, restarts and exit codes."""
        width = max(len(n) for n in self.children)
        lines = [f"summary of {self.scenario.name!r} ({time.monotonic() - self._started_at:.1f} s, "
                 f"{self.exit_reason or 'running'}):"]  # fmt: skip
        for name, child in self.children.items():
            if child.starts == 0:
                lines.append(f"  {name:<{width}}  not started")
                continue
            codes = ", ".join(_describe(c) for c in child.returncodes) or "running"
            flag = "  FAILED" if child.failed else ""
            pid = child.proc.pid if child.proc else "-"
            lines.append(f"  {name:<{width}}  pid {pid:<7} restarts {child.restarts}  exit {codes}{flag}")
        return "\n".join(lines)

    def __enter__(self) -> Stack:
        try:
            self.start_all()
        except BaseException:
            self.teardown()
            raise
        return self

    def __exit__(self, *_exc: object) -> None:
        self.teardown()


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _describe(code: int) -> str:
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return f"code {code}"

