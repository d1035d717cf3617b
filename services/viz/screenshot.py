"""``python -m services.viz.screenshot --out docs/live-view.png``: the live view as a user opens it.

Starts a simulated run of the whole stack through the launcher (deploy/scenarios/default.yaml, on
free ports, in a temporary run folder) with the viz serving the Rerun web viewer (``--set
VIZ_WEB=WEB:GRPC``), waits on the viz's heartbeats until it has drawn the robot, the people, the plan
and the predictions, opens the viewer's URL in headless Chromium (:mod:`services.viz.cdp`) and
captures until two captures in a row show all four in the 3D view (:mod:`services.viz.visible`),
then stops the browser and the launcher it started. Exit 1 if they never show.

Known limit (measured 2026-12-20, 2 cores at a load of 15): the software-rendered viewer ingests the
live stream far slower than the stack produces it (~500 s behind), and still showed only t = 0 (the
robot, the pillar, the first task target) when the run ended; the script then exits 1 and says so.
"""

from __future__ import annotations

import argparse
import logging
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from schemas import HumanPredictions, HumanTracks, Plan, RobotState, ServiceHeartbeat
from services.runtime import Node, load_config
from services.viz.cdp import CdpError, HeadlessChromium, free_port
from services.viz.visible import color_counts, missing
from services.viz.web import viewer_url

log = logging.getLogger("sm2ith.viz.screenshot")
REPO = Path(__file__).resolve().parents[2]
#: What must have reached the viz before the browser opens (drawn: its queue is empty).
NEEDED = {"robot": RobotState, "people": HumanTracks, "plan": Plan, "predictions": HumanPredictions}


class VizWatch:
    """The viz's latest heartbeat; ``wait(pred, timeout)`` until a heartbeat satisfies it."""

    def __init__(self, node: Node) -> None:
        self.node, self.latest = node, None
        self._cond = threading.Condition()
        node.subscribe(ServiceHeartbeat, self._on, "viz")

    def _on(self, hb: ServiceHeartbeat) -> None:
        with self._cond:
            self.latest = hb
            self._cond.notify_all()

    def wait(self, predicate, timeout_s: float, alive) -> ServiceHeartbeat:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.latest is None or not predicate(self.latest):
                if time.monotonic() > deadline or not alive():
                    raise TimeoutError(f"the viz did not get there; its last heartbeat: {self.latest}")
                self._cond.wait(0.2)
            return self.latest

    def drawn_all(self, hb: ServiceHeartbeat) -> bool:
        keys = {name: self.node.key(model) for name, model in NEEDED.items()}
        return all(hb.rx_ok.get(key, 0) > 0 for key in keys.values()) and "queued 0," in hb.detail


def capture_when_visible(browser: HeadlessChromium, out: Path, every_s: float, timeout_s: float,
                         stack_running) -> int:
    """Capture every ``every_s`` until two captures in a row show every subject (:mod:`services.viz.visible`)."""
    deadline, seen_before, n = time.monotonic() + timeout_s, False, 0
    while True:
        time.sleep(every_s)
        browser.screenshot(str(out))
        n += 1
        counts = color_counts(out.read_bytes())
        lacking = missing(counts)
        log.info("capture %d (the stack %s): pixels in the 3D view %s%s", n,
                 "running" if stack_running() else "has ended; the viewer keeps what it received", counts,
                 f"; not seen yet: {', '.join(lacking)}" if lacking else "; all seen")  # fmt: skip
        if not lacking and seen_before:
            return n
        if time.monotonic() > deadline:
            raise TimeoutError(f"after {timeout_s:.0f} s the view still lacks {', '.join(lacking) or 'a second look'}"
                               f" (the last capture is in {out})")  # fmt: skip
        seen_before = not lacking


def launcher_command(args: argparse.Namespace, router: int, web: int, grpc: int, run_dir: str) -> list[str]:
    # GRACE_S: on a loaded machine the controller may take minutes to build its solvers; the people
    # must not walk through the room meanwhile (lockstep waits this long for each answer).
    sets = [f"ROUTER_PORT={router}", f"RUN_DIR={run_dir}", f"VIZ_WEB={web}:{grpc}", f"STEPS={args.steps}",
            "GRACE_S=300", *args.set]  # fmt: skip
    return [sys.executable, "-m", "services.launcher", args.scenario, "--duration", str(args.timeout_s),
            "--no-color", *[part for s in sets for part in ("--set", s)]]  # fmt: skip


def run(args: argparse.Namespace) -> int:
    router, web, grpc = free_port(), free_port(), free_port()
    run_dir = tempfile.mkdtemp(prefix="sm2ith-live-view-")
    out = Path(args.out).resolve()
    launcher_log = Path(run_dir) / "launcher.log"
    cmd = launcher_command(args, router, web, grpc, run_dir)
    log.info("starting the stack (output in %s): %s", launcher_log, " ".join(cmd))
    with open(launcher_log, "w") as sink:
        stack = subprocess.Popen(cmd, stdout=sink, stderr=subprocess.STDOUT, cwd=REPO)
    try:
        config = load_config("live-view", {"connect": (f"tcp/127.0.0.1:{router}",)}, env={}, clock="sim")  # stamps
        # on the world's clock, as every service's: a wall stamp in the viz would stretch its timeline
        with Node(config, handle_signals=False) as node:
            watch = VizWatch(node)
            running = lambda: stack.poll() is None  # noqa: E731
            watch.wait(lambda hb: hb.state != "starting", args.timeout_s, running)  # its sinks are open
            url = viewer_url("localhost", web, grpc)
            with HeadlessChromium(args.width, args.height) as browser:
                # Opened now, the page loads while the controller builds its solvers (minutes when loaded).
                log.info("the viz serves the viewer: opening %s in headless Chromium", url)
                browser.navigate(url)
                hb = watch.wait(watch.drawn_all, args.timeout_s, running)
                log.info("the viz has drawn the robot, the people, the plan and the predictions: %s", hb.detail)
                n = capture_when_visible(browser, out, args.every_s, args.settle_timeout_s, running)
            log.info("wrote %s (%d bytes, after %d captures)", out, out.stat().st_size, n)
            return 0
    except (TimeoutError, CdpError) as exc:
        log.error("%s (the stack's output: %s)", exc, launcher_log)
        return 1
    finally:
        if stack.poll() is None:
            stack.send_signal(signal.SIGINT)  # the launcher stops its children and prints a summary
            try:
                stack.wait(60)
            except subprocess.TimeoutExpired:
                log.error("the launcher (pid %d) did not stop within 60 s: killing it", stack.pid)
                stack.kill()
        log.info("the stack stopped (exit %s); its run folder: %s", stack.returncode, run_dir)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.viz.screenshot", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("--out", default="docs/live-view.png", help="the PNG to write (default docs/live-view.png)")
    parser.add_argument("--scenario", default="deploy/scenarios/default.yaml", help="the launcher's scenario")
    parser.add_argument("--steps", type=int, default=60,
                        help="control periods the world runs (default 60: 6 s, the people crossing in front of "
                             "the robot); then the data stops and a slow software-rendered viewer catches up "
                             "(the sequencer ends the run 30 s later)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="more scenario variables, e.g. --set SCENE=fig6_stretch_1h")
    parser.add_argument("--width", type=int, default=1400, help="browser window width (default 1400)")
    parser.add_argument("--height", type=int, default=900, help="browser window height (default 900)")
    parser.add_argument("--every-s", type=float, default=10.0, help="seconds between captures (default 10)")
    parser.add_argument("--settle-timeout-s", type=float, default=400.0,
                        help="give up waiting for the view to show everything after this long (default 400; "
                             "the viewer blocks while it ingests, minutes on a busy machine)")
    parser.add_argument("--timeout-s", type=float, default=900.0,
                        help="the stack's cap, and how long to wait for the viz to draw (default 900)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
