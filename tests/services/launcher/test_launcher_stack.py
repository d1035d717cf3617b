"""Stack: restart policy, exit_with, deliberate stops, teardown without orphans, and the CLI.

The children here are small ``python -c`` programs (fast, no Zenoh), except the end-to-end run of
deploy/scenarios/demo.yaml through the launcher's command line (``make run`` runs the full stack,
deploy/scenarios/default.yaml: see tests/integration).
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from services.launcher import LaunchError, Stack, parse_scenario

REPO = Path(__file__).resolve().parents[3]
SLEEPER = "import time; print('up', flush=True); time.sleep(60)"
#: Ignores SIGTERM and starts a grandchild in its process group, printing the grandchild's pid.
STUBBORN = (
    "import signal, subprocess, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); "
    "p = subprocess.Popen(['sleep', '60']); print('grandchild', p.pid, flush=True); time.sleep(60)"
)


def py(name: str, code: str, **fields) -> dict:
    return {"name": name, "command": [sys.executable, "-c", code], **fields}


def stack(*services: dict, **kwargs) -> Stack:
    return Stack(parse_scenario({"name": "t", "services": list(services)}, source="t", env={}),
                 sink=lambda name, line: None, **kwargs)  # fmt: skip


def gone(pid: int) -> bool:
    """The process no longer runs (absent, or a zombie awaiting a reaper)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def wait_until(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return bool(predicate())


def test_on_failure_restarts_with_backoff_then_gives_up():
    restart = {"policy": "on-failure", "max_restarts": 2, "backoff_s": 0.05}
    with stack(py("crasher", "import sys; print('crash'); sys.exit(3)", restart=restart)) as s:
        assert wait_until(lambda: len(s.returncodes("crasher")) == 3 and s.children["crasher"].failed)
        time.sleep(0.2)
        assert s.returncodes("crasher") == [3, 3, 3], "1 start + 2 restarts, then no more"
        assert s.restarts("crasher") == 2
        assert s.final_code() == 1
        assert s.logs("crasher").count("crash") == 3


def test_on_failure_does_not_restart_a_clean_exit():
    restart = {"policy": "on-failure", "max_restarts": 5, "backoff_s": 0.01}
    with stack(py("done", "print('bye')", restart=restart)) as s:
        assert wait_until(lambda: s.returncodes("done") == [0])
        time.sleep(0.2)
        assert s.restarts("done") == 0 and s.final_code() == 0


def test_kill_9_is_a_failure_and_gets_restarted_but_a_deliberate_stop_does_not():
    restart = {"policy": "on-failure", "max_restarts": 3, "backoff_s": 0.05}
    with stack(py("worker", SLEEPER, restart=restart)) as s:
        first = s.pid("worker")
        s.kill("worker", signal.SIGKILL)
        assert s.wait_exit("worker", 5) == -signal.SIGKILL
        assert s.wait_restarted("worker", 1, 5)
        assert s.pid("worker") not in (None, first)
        assert s.stop("worker", grace_s=2) == -signal.SIGTERM
        time.sleep(0.3)
        assert not s.is_running("worker") and s.restarts("worker") == 1
        s.start("worker")
        assert s.is_running("worker")
        with pytest.raises(LaunchError, match="already running"):
            s.start("worker")


def test_exit_with_ends_the_run_with_its_code():
    s = stack(py("mission", "import time; time.sleep(0.3); raise SystemExit(4)", exit_with=True), py("other", SLEEPER))
    with s:
        code = s.run(duration_s=30)
        other = s.children["other"].proc.pid
    assert code == 4 and "mission exited" in s.exit_reason
    assert gone(other)


def test_teardown_sigkills_a_stubborn_child_and_its_grandchildren():
    with stack(py("stubborn", STUBBORN), py("polite", SLEEPER), grace_s=0.5) as s:
        line = s.wait_for_log("stubborn", r"grandchild \d+", 10)
        assert line is not None
        grandchild = int(line.split()[1])
        pids = [s.pid("stubborn"), s.pid("polite"), grandchild]
    assert s.returncodes("stubborn") == [-signal.SIGKILL]
    assert s.returncodes("polite") == [-signal.SIGTERM]
    assert wait_until(lambda: all(gone(pid) for pid in pids), 3), "no orphans left"


def test_dependents_wait_for_readiness_and_unknown_names_are_errors(free_port):
    port = free_port()
    server = (f"import socket, time; s = socket.socket(); time.sleep(0.3); "
              f"s.bind(('127.0.0.1', {port})); s.listen(); time.sleep(60)")  # fmt: skip
    client = f"import socket; socket.create_connection(('127.0.0.1', {port})); print('connected', flush=True)"
    with stack(py("server", server, ready_tcp=f"127.0.0.1:{port}"), py("client", client, depends_on=["server"])) as s:
        assert s.wait_for_log("client", "connected", 5)
        assert wait_until(lambda: s.returncodes("client") == [0])
        with pytest.raises(LaunchError, match="no service 'ghost'"):
            s.kill("ghost")
    with pytest.raises(LaunchError, match="exited before"):
        with stack(py("dud", "pass", ready_tcp=f"127.0.0.1:{free_port()}"), py("x", SLEEPER, depends_on=["dud"])):
            pass


def test_only_starts_the_named_services():
    with stack(py("a", SLEEPER), py("b", SLEEPER, depends_on=["a"]), only=["b"]) as s:
        assert s.is_running("b") and not s.is_running("a")
        assert "a  not started" in s.summary()


def run_launcher(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "services.launcher", *args, "--no-color"], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO)  # fmt: skip


def test_launcher_cli_runs_the_demo_scenario(free_port):
    # Stopped by SIGINT once the first message went through (an event, not a duration: on a loaded machine
    # the services can take longer to start than any fixed --duration).
    argv = [sys.executable, "-m", "services.launcher", "deploy/scenarios/demo.yaml", "--duration", "600", "--set",
            f"ROUTER_PORT={free_port()}", "--no-color"]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True, cwd=REPO)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if re.search(r"\[demo_listener\] .*received RobotState #1 ", line):
                proc.send_signal(signal.SIGINT)
                break
        out = "".join(lines) + proc.communicate(timeout=60)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, out
    assert re.search(r"\[demo_listener\] .*received RobotState #1 ", out), out
    assert re.search(r"\[demo_listener\] .*summary: received \d+ RobotState", out)
    assert "summary of 'demo'" in out and "SIGINT received" in out
    for name in ("router", "demo_listener", "demo_talker"):
        assert re.search(rf"\n  {name} +pid \d+ +restarts 0  exit code 0", out), f"{name} exited cleanly"


def test_launcher_cli_errors_and_sigint(tmp_path):
    bad = run_launcher(str(tmp_path / "nope.yaml"))
    assert bad.returncode == 2 and "cannot read scenario" in bad.stderr
    scenario = tmp_path / "s.yaml"
    scenario.write_text(
        f"services:\n  - name: worker\n    command: [{sys.executable!r}, -c, {STUBBORN!r}]\n"
    )
    unknown = run_launcher(str(scenario), "--only", "ghost")
    assert unknown.returncode == 2 and "no service 'ghost'" in unknown.stderr
    proc = subprocess.Popen([sys.executable, "-m", "services.launcher", str(scenario), "--grace", "0.5"],
                            stdout=subprocess.PIPE, text=True, cwd=REPO)  # fmt: skip
    grandchild = None
    for line in proc.stdout:
        match = re.match(r"\[worker\]\s+grandchild (\d+)", line)
        if match:
            grandchild = int(match.group(1))
            break
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert "SIGINT received" in out and "SIGKILL" in out
    assert grandchild is not None and wait_until(lambda: gone(grandchild), 3)
    child_pid = int(re.search(r"worker +pid (\d+)", out).group(1))
    assert gone(child_pid)
