"""``python -m services.viz [sinks]`` draws the live robot; ``... convert FILE.mcap --save OUT.rrd`` a recording."""

from __future__ import annotations

import argparse
import sys
import threading
from collections import Counter
from collections.abc import Sequence
from dataclasses import replace

from schemas import (
    DecodeError,
    HumanDetections,
    HumanPredictions,
    HumanTracks,
    MissionEvent,
    Plan,
    RobotState,
    SafetyStatus,
    ServiceHeartbeat,
    StaticObstacles,
    TaskHierarchy,
    WorldGroundTruth,
    decode,
    model_for_key,
)
from services.recorder.reading import RecordingError, read_messages
from services.recorder.selection import ALL_KEYS, KeySelection
from services.runtime import Node, Topic, run_node, service_parser
from services.runtime.cli import non_negative_float, positive_float, positive_int, setup_logging
from services.viz import __doc__ as VIZ_DOC
from services.viz.logger import DEFAULT_MAX_RATE_HZ, DEFAULT_QUEUE, THINNED, VizLogger
from services.viz.sinks import (
    DEFAULT_ROTATE_MB, DEFAULT_VIEWER_PORT, FileRotation, SinkOptions, close_recording, open_recording, unused_path,
)
from services.viz.web import DEFAULT_WEB_PORT, web_spec

SERVICE = "viz"
#: What the viz subscribes to (heartbeats of every service: ``status/*``).
DRAWN = (RobotState, Plan, HumanTracks, HumanPredictions, HumanDetections, WorldGroundTruth, StaticObstacles,
         TaskHierarchy, MissionEvent, SafetyStatus)  # fmt: skip


def _add_sink_options(parser: argparse.ArgumentParser) -> None:
    sinks = parser.add_argument_group("Rerun sinks (combine freely; at least one)")
    sinks.add_argument("--spawn", action="store_true", help="start a Rerun viewer on this machine and stream to it")
    sinks.add_argument("--connect-viewer", dest="connect_viewer", metavar="URL",
                       help="stream to a running viewer, e.g. rerun+http://workstation:9876/proxy "
                            "(--connect is the Zenoh endpoint)")  # fmt: skip
    sinks.add_argument("--serve-web", nargs="?", const="on", default="off", type=web_spec, metavar="on|off|WEB[:GRPC]",
                       help="host the Rerun web viewer: a gRPC server (default port 9876) that keeps the data and "
                            "serves it to every browser, and the viewer's page (default port 9090); open the URL "
                            "it logs, http://HOST:9090/?url=<the gRPC address, URL-encoded>. "
                            "A value sets the ports in one word (for scenario files: --serve-web 9090:9876); "
                            "off (the default) serves nothing")  # fmt: skip
    sinks.add_argument("--web-port", type=positive_int, help=f"web viewer port (default {DEFAULT_WEB_PORT})")
    sinks.add_argument("--grpc-port", type=positive_int,
                       help=f"gRPC port of --spawn / --serve-web (default {DEFAULT_VIEWER_PORT})")
    sinks.add_argument("--save", metavar="FILE.rrd", help="write the recording to a file")


def _sink_options(args: argparse.Namespace) -> SinkOptions:
    web = args.serve_web
    for flag, given, in_spec in (("--web-port", args.web_port, web.web_port), ("--grpc-port", args.grpc_port,
                                                                               web.grpc_port)):  # fmt: skip
        if given is not None and in_spec is not None and given != in_spec:
            raise ValueError(f"{flag} {given} contradicts --serve-web's port {in_spec}")
    return SinkOptions(spawn=args.spawn, connect=args.connect_viewer, serve_web=web.enabled,
                       web_port=args.web_port or web.web_port, grpc_port=args.grpc_port or web.grpc_port,
                       save=args.save)  # fmt: skip


def live_parser() -> argparse.ArgumentParser:
    parser = service_parser(SERVICE, VIZ_DOC, inputs=[Topic(m) for m in DRAWN] + [Topic(ServiceHeartbeat, "*")])
    _add_sink_options(parser)
    parser.add_argument("--rotate-mb", type=positive_float, default=DEFAULT_ROTATE_MB,
                        help=f"--save alone: continue in FILE.1.rrd, FILE.2.rrd... once a part holds this many MB "
                             f"(default {DEFAULT_ROTATE_MB:g}; bounds the memory of a long session — Rerun keeps a "
                             "per-chunk index until a file is closed); the parts are one recording")  # fmt: skip
    parser.add_argument("--queue", type=positive_int, default=DEFAULT_QUEUE,
                        help=f"messages buffered for drawing (default {DEFAULT_QUEUE}); "
                             "overflow is dropped and counted")  # fmt: skip
    parser.add_argument("--max-rate-hz", type=non_negative_float, default=DEFAULT_MAX_RATE_HZ,
                        help=f"draw each of {', '.join(m.__name__ for m in THINNED)} at most this often, by its "
                             f"stamps (default {DEFAULT_MAX_RATE_HZ:g}: the control rate; 0: every message). Drawing "
                             "the 50-100 Hz streams in full costs most of the viz's CPU; the recorder keeps them all")  # fmt: skip
    return parser


def serve(node: Node, args: argparse.Namespace) -> int:
    options = _sink_options(args)
    free = unused_path(options.save) if options.save else None
    if free != options.save:  # restarted: keep the recording of the process before
        node.log.warning("%s exists (written before a restart?): recording to %s instead", options.save, free)
        options = replace(options, save=free)
    name = f"{node.robot_id} live"
    try:
        recording = open_recording(options, recording_name=name)
    except (ValueError, RuntimeError, OSError) as exc:
        node.log.error("cannot open the Rerun recording: %s", exc)
        return 2
    rotation = None
    if options.save and options == SinkOptions(save=options.save):  # the file is the only sink
        rotation = FileRotation(recording, options.save, args.rotate_mb, recording_name=name)
    elif options.save:
        node.log.info("the file %s is not cut into parts (--rotate-mb needs --save as the only sink)", options.save)
    viz = VizLogger(recording, queue_size=args.queue, after_log=rotation.after_log if rotation else None,
                    wall_clock=node.config.clock == "real",  # the timeline's kind: the robot's clock, as the viz's
                    max_rate_hz=args.max_rate_hz)  # fmt: skip
    viz.start()
    for model in DRAWN:
        node.subscribe(model, viz.submit)
    node.subscribe(ServiceHeartbeat, viz.submit, key_expr=node.key(ServiceHeartbeat) + "/*")

    def report() -> None:
        while not node.stop_event.wait(node.config.heartbeat_s):
            node.set_state(*viz.status())

    threading.Thread(target=report, name="viz-status", daemon=True).start()
    try:
        node.run_forever()
    finally:
        viz.stop()
        close_recording(recording)
        node.log.info("viz stopped: %s", viz.status()[1])
    return 0


def convert_main(argv: Sequence[str]) -> int:
    """Draw a recording offline: every decodable message of the MCAP file(s), at its stamp."""
    parser = argparse.ArgumentParser(prog="python -m services.viz convert",
                                     description="Draw an MCAP recording into Rerun (offline).")  # fmt: skip
    parser.add_argument("inputs", nargs="+", metavar="FILE.mcap", help="recording files or directories")
    parser.add_argument("--keys", action="append", metavar="EXPR", help=f"key expressions to draw (default {ALL_KEYS})")
    parser.add_argument("--max-rate-hz", type=non_negative_float, default=0.0,
                        help="draw each high-rate stream at most this often, by stamp (default 0: every message)")
    _add_sink_options(parser)
    args = parser.parse_args(argv)
    log = setup_logging(SERVICE)
    try:
        recording = open_recording(_sink_options(args), recording_name="replayed recording")
    except (ValueError, RuntimeError, OSError) as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    viz = VizLogger(recording, max_rate_hz=args.max_rate_hz)
    selection = KeySelection(args.keys or [ALL_KEYS])
    skipped: Counter[str] = Counter()
    try:
        for message in read_messages(args.inputs, selection):
            model = model_for_key(message.key)
            if model is None or not viz.converter.handles(model):
                continue
            try:
                msg = decode(model, message.data)
            except DecodeError as exc:
                skipped[message.key] += 1
                if skipped[message.key] == 1:
                    log.warning("skipping invalid %s on %s: %s", model.__name__, message.key, exc)
                continue
            if not viz.thin(msg):
                viz.log_message(msg)
    except RecordingError as exc:
        log.error("%s", exc)
        return 1
    finally:
        close_recording(recording)
    print(f"drew {sum(viz.logged.values())} messages ({dict(viz.logged)}); thinned {viz.thinned}; skipped invalid: "
          f"{dict(skipped)}; draw errors: {viz.errors}")  # fmt: skip
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["convert"]:
        return convert_main(argv[1:])
    parser = live_parser()
    try:  # check the sinks before joining the network
        _sink_options(parser.parse_args(argv)).check()
    except ValueError as exc:
        parser.exit(2, f"{parser.prog}: error: {exc}\n")
    return run_node(parser, SERVICE, serve, argv)


if __name__ == "__main__":
    sys.exit(main())
