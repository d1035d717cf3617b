"""docker-compose.yml as two machines (``make compose-test``): the robot project and the workstation project
on two isolated podman networks, joined only through the robot's router, run with podman-compose.

- ``robot`` network: router, driver, controller, world (profiles robot + sim);
- ``lan`` network: the workstation's (profile workstation) and the router's second interface, where it
  answers to ``router``, as it would on the robot's LAN address: the workstation containers keep the
  compose file's default endpoint ``tcp/router:7447``;
- both networks are created with ``isolate=true``: no route between them but the router process.

Cutting the link is ``podman network disconnect LAN ROUTER`` (the workstation loses its only way to the
robot; both sides keep running); :meth:`Link.restore` reconnects the router under the same alias.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from tests.deploy.podman_kit import REPO, Podman

COMPOSE_FILE = REPO / "docker-compose.yml"
#: The router's name on the workstation's network (the compose file's default SM2ITH_ROBOT_ENDPOINT host).
ROUTER_ALIAS = "router"


def robot_override(robot_net: str, lan_net: str, commands: Mapping[str, list[str]]) -> dict:
    """The robot project on ``robot_net``, its router also on ``lan_net`` as :data:`ROUTER_ALIAS`;
    ``commands``: services whose command is replaced (compose syntax)."""
    services = {name: {"command": command} for name, command in commands.items()}
    return {
        "networks": {"default": {"name": robot_net, "external": True}, "lan": {"name": lan_net, "external": True}},
        "services": services | {"router": {"networks": {"default": {}, "lan": {"aliases": [ROUTER_ALIAS]}}}},
    }


def workstation_override(lan_net: str, commands: Mapping[str, list[str]]) -> dict:
    return {"networks": {"default": {"name": lan_net, "external": True}},
            "services": {name: {"command": command} for name, command in commands.items()}}  # fmt: skip


@dataclass
class Project:
    """One compose project: ``podman-compose -p NAME -f docker-compose.yml -f OVERRIDE --profile ...``."""

    podman: Podman
    name: str
    profiles: Sequence[str]
    override: dict
    env: Mapping[str, str]
    started: bool = field(default=False, init=False)

    def compose(self, *args: str, timeout_s: float = 600.0) -> subprocess.CompletedProcess:
        path = self.podman.workdir / f"{self.name}.override.yml"
        path.write_text(yaml.safe_dump(self.override, sort_keys=False))
        profiles = [arg for p in self.profiles for arg in ("--profile", p)]
        cmd = [sys.executable, "-m", "podman_compose", "-p", self.name, "-f", str(COMPOSE_FILE), "-f", str(path),
               *profiles, *args]  # fmt: skip
        result = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, cwd=REPO,
                                env={**self.podman.env, **self.env})  # fmt: skip
        if result.returncode != 0:
            raise RuntimeError(f"podman-compose -p {self.name} {' '.join(args)} failed ({result.returncode}):\n"
                               f"{(result.stdout + result.stderr)[-4000:]}")  # fmt: skip
        return result

    def up(self) -> None:
        self.started = True
        self.compose("up", "-d", "--no-build")

    def container(self, service: str) -> str:
        """The name of ``service``'s container (from podman-compose's labels)."""
        out = self.podman("ps", "-a", "--filter", f"label=io.podman.compose.project={self.name}",
                          "--filter", f"label=com.docker.compose.service={service}", "--format", "{{.Names}}").stdout
        names = out.split()
        if len(names) != 1:
            raise RuntimeError(f"project {self.name}: {len(names)} containers for service {service}: {names}")
        return names[0]

    def services(self) -> list[str]:
        out = self.podman("ps", "-a", "--filter", f"label=io.podman.compose.project={self.name}",
                          "--format", '{{index .Labels "com.docker.compose.service"}}').stdout  # fmt: skip
        return sorted(out.split())

    def wait_exit(self, service: str, timeout_s: float) -> int:
        """Block until ``service``'s container exits (``podman wait``); its exit code."""
        out = self.podman("wait", self.container(service), timeout_s=timeout_s).stdout
        return int(out.strip().splitlines()[-1])

    def exit_codes(self) -> dict[str, int]:
        return {s: int(self.podman("inspect", "--format", "{{.State.ExitCode}}", self.container(s)).stdout) for s in
                self.services()}  # fmt: skip

    def save_logs(self, folder: Path) -> dict[str, Path]:
        """Every container's log into ``folder/<project>.<service>.log``."""
        folder.mkdir(parents=True, exist_ok=True)
        paths = {}
        for service in self.services():
            result = self.podman("logs", self.container(service), check=False)
            paths[service] = folder / f"{self.name}.{service}.log"
            paths[service].write_text(result.stdout + result.stderr)
        return paths

    def stop(self) -> None:
        self.compose("stop")

    def down(self) -> None:
        if self.started:
            self.compose("down", "-t", "5", timeout_s=300)
            self.started = False


@dataclass
class Link:
    """The workstation's only way to the robot: the router's interface on the LAN network."""

    podman: Podman
    lan_net: str
    router: str

    def cut(self) -> float:
        """Disconnect; the monotonic time just before the call."""
        start = time.monotonic()
        self.podman("network", "disconnect", self.lan_net, self.router)
        return start

    def restore(self) -> float:
        """Reconnect under :data:`ROUTER_ALIAS`; the monotonic time just before the call."""
        start = time.monotonic()
        self.podman("network", "connect", "--alias", ROUTER_ALIAS, self.lan_net, self.router)
        return start

    def router_ip(self, network: str) -> str:
        fmt = "{{(index .NetworkSettings.Networks \"%s\").IPAddress}}" % network
        return self.podman("inspect", "--format", fmt, self.router).stdout.strip()
