"""A minimal lockstep partner for the world: answers each ``WorldClock`` tick ``k`` with a
``RobotState`` and a zero ``RobotCommand`` stamped ``t_k``, as driver and controller together would.

The robot stands still at a given configuration. It lets the world, tracker and predictor run in
lockstep without a driver or controller (tests, perception-only runs)::

    python -m services.world.standin --scene fig3_banner_1h

One stand-in may serve several robot ids at once (``robot_ids``); each tick is answered once even
when the world re-publishes it.
"""

from __future__ import annotations

import argparse
import threading
from collections.abc import Callable, Sequence

from schemas import RobotCommand, RobotState, WorldClock
from schemas.keys import ROOT, key_for
from services.runtime import Node, Topic, run_node, service_parser
from services.world.config import RobotStart
from services.world.robot_base import RobotBaseReader

SERVICE = "standin"


class LockstepStandIn:
    """Answers every tick of the worlds of ``robot_ids`` (default: the node's robot id).

    ``answer(robot_id, step)`` decides whether to answer a tick (default: always). ``ticks[rid]``
    lists the ``(step, sim_time_ns)`` of every distinct tick seen, ``answered[rid]`` the steps answered.
    """

    def __init__(self, node: Node, robot_name: str, q: Sequence[float], *, robot_ids: Sequence[str] | None = None,
                 answer: Callable[[str, int], bool] | None = None) -> None:  # fmt: skip
        self.node = node
        reader = RobotBaseReader(robot_name)
        self.model = reader.model
        self.q = [float(v) for v in q]
        if len(self.q) != self.model.nq:
            raise ValueError(f"q has {len(self.q)} entries, {robot_name} has nq = {self.model.nq}")
        self.ee = [float(v) for v in self.model.ee_position(self.q).full().ravel()]
        self.robot_ids = list(robot_ids or [node.robot_id])
        self.answer = answer or (lambda _rid, _step: True)
        self.ticks: dict[str, list[tuple[int, int]]] = {rid: [] for rid in self.robot_ids}
        self.answered: dict[str, list[int]] = {rid: [] for rid in self.robot_ids}
        self._lock = threading.Lock()
        self._pubs = {
            rid: (node.publisher(RobotState, key_expr=key_for(RobotState, rid), reliable=True),
                  node.publisher(RobotCommand, key_expr=key_for(RobotCommand, rid), reliable=True))
            for rid in self.robot_ids
        }  # fmt: skip
        node.subscribe(WorldClock, self._on_clock, key_expr=f"{ROOT}/*/{WorldClock.topic}", with_key=True,
                       max_age_s=None, max_future_s=None)  # fmt: skip

    def _on_clock(self, tick: WorldClock, key: str) -> None:
        rid = key.split("/")[1]
        if rid not in self._pubs or not tick.lockstep:
            return
        with self._lock:
            seen = self.ticks[rid]
            repeat = bool(seen) and seen[-1] == (tick.step, tick.sim_time_ns)
            if not repeat:
                seen.append((tick.step, tick.sim_time_ns))
            if not self.answer(rid, tick.step):
                return
            if not repeat:
                self.answered[rid].append(tick.step)
        # a re-published tick is answered again, as the real services do: the first answer may have been lost
        state_pub, command_pub = self._pubs[rid]
        t = tick.sim_time_ns
        state_pub.put(RobotState(
            stamp_ns=t, robot_name=self.model.name, q=self.q, nu=[0.0] * self.model.nv,
            joint_names=self.model.joint_names, ee_position=self.ee, base_pose=self.q[:3], mode="running",
        ))  # fmt: skip
        zeros = [[0.0] * self.model.nv]
        command_pub.put(RobotCommand(stamp_ns=t, robot_name=self.model.name, dt=0.1, nu=zeros, u=zeros,
                                     valid_for_s=0.2, source=SERVICE, plan_seq=tick.step))  # fmt: skip


def serve(node: Node, args: argparse.Namespace) -> int:
    from services.scene import SceneError, scene_section

    try:
        start = scene_section(args.scene, "robot", RobotStart)
        reader = RobotBaseReader(start.name)
    except (SceneError, ValueError) as exc:
        node.log.error("cannot start: %s", exc)
        return 2
    LockstepStandIn(node, start.name, reader.start_q(start.start))
    node.log.info("answering lockstep ticks for %s standing at %s", start.name, list(start.start))
    node.run_forever()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = service_parser(SERVICE, __doc__, inputs=[Topic(WorldClock)],
                            outputs=[Topic(RobotState), Topic(RobotCommand)])  # fmt: skip
    parser.add_argument("--scene", required=True, help="scene whose robot section gives the robot and its start")
    return run_node(parser, SERVICE, serve, argv)


if __name__ == "__main__":
    import sys

    sys.exit(main())
