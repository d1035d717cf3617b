"""Podman for the image tests (``make test-images``): the machine's quirks, a base image without a registry,
builds, and containers that are removed afterwards.

- ``containers.conf``: ulimits this machine can set, runc (crun refuses hybrid cgroups), cgroupfs;
- base image: ``SM2ITH_BASE_IMAGE`` if given (e.g. ``python:3.11-slim`` where a registry is reachable),
  else one made from Debian packages (debootstrap + python3, python3-venv, ca-certificates), once;
- the host's CA bundle is mounted into the build and given to pip (``PIP_CERT``), so pip reaches the
  package index the way the host does.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CONTAINERS_CONF = """\
[containers]
default_ulimits = ["nofile=16384:16384", "nproc=16384:16384"]
[engine]
runtime = "runc"
cgroup_manager = "cgroupfs"
events_logger = "file"
"""
DEBIAN_BASE = "localhost/sm2ith-base:bookworm"
CA_BUNDLE = "/etc/ssl/certs/ca-certificates.crt"
TOOLS = ("podman", "debootstrap")
_COMPOSE_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*):-([^}]*)\}")


def compose_value(value: str, variables: Mapping[str, str]) -> str:
    """A compose value as compose interpolates it: ``${VAR:-default}`` from ``variables`` or its default,
    ``$$`` unescaped."""
    return _COMPOSE_VAR.sub(lambda m: variables.get(m.group(1)) or m.group(2), value).replace("$$", "$")


def debian_mirror() -> str:
    """The Debian mirror apt uses here (``SM2ITH_DEBIAN_MIRROR`` overrides)."""
    if os.environ.get("SM2ITH_DEBIAN_MIRROR"):
        return os.environ["SM2ITH_DEBIAN_MIRROR"]
    for sources in sorted(Path("/etc/apt/sources.list.d").glob("*.sources")):
        for line in sources.read_text().splitlines():
            if line.startswith("URIs:") and line.rstrip("/").endswith("/debian"):
                return line.split(":", 1)[1].strip()
    return "http://deb.debian.org/debian"


class Podman:
    """``podman`` with this machine's config; remembers what it started, and :meth:`cleanup` removes it."""

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        conf = workdir / "containers.conf"
        conf.write_text(CONTAINERS_CONF)
        self.env = dict(os.environ, CONTAINERS_CONF=str(conf))
        self.containers: list[str] = []
        self.networks: list[str] = []

    def __call__(self, *args: str, timeout_s: float = 120.0, check: bool = True) -> subprocess.CompletedProcess:
        result = subprocess.run(["podman", *args], capture_output=True, text=True, timeout=timeout_s, env=self.env)
        if check and result.returncode != 0:
            raise RuntimeError(f"podman {' '.join(args[:3])} ... failed ({result.returncode}):\n{result.stderr[-3000:]}")
        return result

    def has_image(self, name: str) -> bool:
        return self("image", "exists", name, check=False).returncode == 0

    def ensure_debian_base(self) -> float | None:
        """Import :data:`DEBIAN_BASE` unless it exists; the seconds it took (None: it existed)."""
        if self.has_image(DEBIAN_BASE):
            return None
        start, rootfs = time.monotonic(), self.workdir / "rootfs"
        steps: Sequence[Sequence[str]] = (
            ("debootstrap", "--variant=minbase", "bookworm", str(rootfs), debian_mirror()),
            ("chroot", str(rootfs), "apt-get", "install", "-y", "--no-install-recommends", "python3", "python3-venv",
             "python3-pip", "ca-certificates"),
            ("chroot", str(rootfs), "apt-get", "clean"),
        )  # fmt: skip
        for step in steps:
            subprocess.run(step, check=True, capture_output=True, timeout=900)
        tar = subprocess.Popen(["tar", "-C", str(rootfs), "-c", "."], stdout=subprocess.PIPE)
        subprocess.run(["podman", "import", "--change", 'CMD ["/bin/bash"]', "-", DEBIAN_BASE], stdin=tar.stdout,
                       check=True, capture_output=True, env=self.env, timeout=900)  # fmt: skip
        tar.wait()
        subprocess.run(["rm", "-rf", str(rootfs)], check=True)
        return time.monotonic() - start

    def build(self, tag: str, base_image: str, extras: str = "") -> float:
        """``podman build`` of deploy/Dockerfile; the seconds it took."""
        start = time.monotonic()
        args = ["build", "-f", "deploy/Dockerfile", "-t", tag, "--build-arg", f"BASE_IMAGE={base_image}"]
        if extras:
            args += ["--build-arg", f"EXTRAS={extras}"]
        if Path(CA_BUNDLE).is_file():
            args += ["-v", f"{CA_BUNDLE}:{CA_BUNDLE}:ro", "--build-arg", f"PIP_CERT={CA_BUNDLE}"]
        result = subprocess.run(["podman", *args, str(REPO)], capture_output=True, text=True, timeout=3600,
                                env=self.env, cwd=REPO)  # fmt: skip
        if result.returncode != 0:
            raise RuntimeError(f"podman build failed ({result.returncode}):\n{(result.stdout + result.stderr)[-5000:]}")
        return time.monotonic() - start

    def network(self, name: str, isolate: bool = False) -> str:
        """``podman network create`` (``isolate``: no route to any other network)."""
        self("network", "create", *(("--opt", "isolate=true") if isolate else ()), name)
        self.networks.append(name)
        return name

    def start(self, name: str, image: str, command: Sequence[str], env: Mapping[str, str], network: str,
              publish: Sequence[str] = ()) -> str:  # fmt: skip
        """``podman run -d --init`` (compose's ``init: true``), reachable as ``name`` on ``network``."""
        args = ["run", "-d", "--init", "--name", name, "--network", network, "--network-alias", name]
        for key, value in env.items():
            args += ["-e", f"{key}={value}"]
        for port in publish:
            args += ["-p", port]
        cid = self(*args, image, *command).stdout.strip()
        self.containers.append(cid)
        return cid

    def logs(self, cid: str) -> str:
        result = self("logs", cid, check=False)
        return result.stdout + result.stderr

    def stop(self, cid: str, grace_s: int) -> int:
        """``podman stop -t grace_s``; the container's exit code."""
        self("stop", "-t", str(grace_s), cid, timeout_s=grace_s + 60)
        return int(self("inspect", "--format", "{{.State.ExitCode}}", cid).stdout.strip())

    def cleanup(self) -> None:
        for cid in reversed(self.containers):
            self("rm", "-f", "-t", "2", cid, check=False)
        for network in self.networks:
            self("network", "rm", "-f", network, check=False)


def build_image(podman: Podman, tag: str, label: str) -> str:
    """``tag`` built from deploy/Dockerfile on ``SM2ITH_BASE_IMAGE`` or the Debian base (made if missing); the times
    printed under ``label``."""
    base = os.environ.get("SM2ITH_BASE_IMAGE") or DEBIAN_BASE
    base_s = None if base != DEBIAN_BASE else podman.ensure_debian_base()
    build_s = podman.build(tag, base)
    print(f"\n[{label}] base image: {'existed' if base_s is None else f'{base_s:.0f} s'}; build: {build_s:.0f} s")
    return tag


def podman_or_fail(folder: Path, what: str, target: str, missing_extra: Sequence[str] = ()) -> Podman:
    """A :class:`Podman` working in ``folder``; fails ``what`` (naming ``make target``, which installs them) when not
    root or a tool of :data:`TOOLS` (or one of ``missing_extra``, found missing by the caller) is missing."""
    missing = [tool for tool in TOOLS if shutil.which(tool) is None] + list(missing_extra)
    if missing or os.geteuid() != 0:
        tools = ", ".join((*TOOLS, *missing_extra))
        pytest.fail(f"{what} needs root and {tools} (missing: {missing or 'root'}); `make {target}` installs them")
    return Podman(folder)
