"""Where each service of the default scenario runs as a container: the deployment half of the compose file.

The scenario (``deploy/scenarios/default.yaml``) says *what* runs: module, arguments, dependencies,
restart policy. This table says *where*: which machine (robot or workstation), which compose profile,
and the wiring that differs between local processes and containers (Zenoh config file, connect
endpoint, published ports, volumes). :mod:`services.launcher.compose` joins the two into
``docker-compose.yml`` and ``deploy/compose/secure.yml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

ROBOT, WORKSTATION = "robot", "workstation"
#: Scenario env keys that only wire a process to the router: containers get theirs from the placement.
WIRING_ENV = frozenset({"SM2ITH_CONNECT", "SM2ITH_LISTEN", "SM2ITH_ZENOH_CONFIG"})
ZENOH_DIR = "/app/deploy/zenoh"
CERTS_DIR = "/app/deploy/certs/generated"
ROUTER_PORT = 7447
#: The router's port is published on this host address only (127.0.0.1 unless ROUTER_PUBLISH says otherwise),
#: on the same port number unless ROUTER_HOST_PORT names another (two stacks on one host).
ROUTER_PUBLISH = f"${{ROUTER_PUBLISH:-127.0.0.1}}:${{ROUTER_HOST_PORT:-{ROUTER_PORT}}}:{ROUTER_PORT}"
ROBOT_CONNECT = f"router:{ROUTER_PORT}"
WORKSTATION_CONNECT = "${SM2ITH_ROBOT_ENDPOINT:-%s/router:7447}"  # % the protocol: tcp or tls
#: Where the runs (summaries, recordings) land on the host: ./runs unless RUNS_HOST_DIR names another folder.
RUNS_VOLUME = "${RUNS_HOST_DIR:-./runs}:/app/runs"


@dataclass(frozen=True)
class Placement:
    """One service's container: its machine, compose profile and wiring."""

    machine: str
    profile: str
    ports: tuple[str, ...] = ()
    volumes: tuple[str, ...] = ()
    network_mode: str | None = None  # "host": reaches the router through its published port on 127.0.0.1
    extras: str = ""  # pyproject extras of this service's image (build argument EXTRAS)

    def __post_init__(self) -> None:
        if self.machine not in (ROBOT, WORKSTATION):
            raise ValueError(f"machine {self.machine!r} is not {ROBOT!r} or {WORKSTATION!r}")

    def connect(self, proto: str) -> str:
        """The router endpoint this container connects to (``proto``: tcp or tls)."""
        if self.network_mode == "host":
            return f"{proto}/127.0.0.1:{ROUTER_PORT}"
        return f"{proto}/{ROBOT_CONNECT}" if self.machine == ROBOT else WORKSTATION_CONNECT % proto


@dataclass(frozen=True)
class ExtraService:
    """A service only deployments have (no simulation scenario runs it); args in compose syntax."""

    name: str
    module: str
    args: tuple[str, ...]
    placement: Placement
    restart: str = "on-failure:3"
    depends_on: tuple[str, ...] = field(default=())


PLACEMENTS: dict[str, Placement] = {
    "router": Placement(ROBOT, "robot", ports=(ROUTER_PUBLISH,)),
    "driver": Placement(ROBOT, "robot"),
    "controller": Placement(ROBOT, "robot"),
    "world": Placement(ROBOT, "sim"),  # the simulated people and clock: never on hardware
    "tracker": Placement(WORKSTATION, "workstation"),
    "predictor": Placement(WORKSTATION, "workstation"),
    "sequencer": Placement(WORKSTATION, "workstation"),
    "evaluator": Placement(WORKSTATION, "workstation", volumes=(RUNS_VOLUME,)),
    "recorder": Placement(WORKSTATION, "workstation", volumes=(RUNS_VOLUME,)),
    "viz": Placement(WORKSTATION, "workstation", volumes=(RUNS_VOLUME,)),
}

#: Motion capture for the real people (services.mocap), on the robot's side: natnet and ros2 sources
#: arrive by multicast, which a bridge network does not pass, hence host networking.
EXTRA_SERVICES: tuple[ExtraService, ...] = (
    ExtraService("mocap", "services.mocap", ("--config", "/app/deploy/mocap/${MOCAP_SOURCE:-natnet}.yaml"),
                 Placement(ROBOT, "hardware", network_mode="host", extras="mocap"), depends_on=("router",)),
)  # fmt: skip


def zenoh_config(name: str, placement: Placement, secure: bool) -> str:
    """The container path of ``name``'s Zenoh config (secure: the file scripts/make-certs.sh renders)."""
    if not secure:
        return f"{ZENOH_DIR}/robot.json5" if name == "router" else \
            f"{ZENOH_DIR}/{'local' if placement.machine == ROBOT else 'workstation'}.json5"  # fmt: skip
    suffix = "" if placement.machine == ROBOT or name == "router" else "-workstation"
    return f"{CERTS_DIR}/zenoh/{name}{suffix}.json5"


def wiring(name: str, placement: Placement, secure: bool = False) -> dict[str, str]:
    """The env that connects ``name``'s container to the router."""
    env = {"SM2ITH_ZENOH_CONFIG": zenoh_config(name, placement, secure)}
    if name != "router":
        env["SM2ITH_CONNECT"] = placement.connect("tls" if secure else "tcp")
    return env
