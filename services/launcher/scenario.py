"""Scenario files: which services to start, how, in what order, and how to restart them.

A scenario is YAML::

    name: default
    duration_s: 10                  # optional: stop the run after this long (--duration overrides)
    vars: {ROUTER_PORT: "7447"}     # defaults for ${VAR} substitution
    env: {SM2ITH_CONNECT: "tcp/127.0.0.1:${ROUTER_PORT}"}   # for every child
    services:
      - name: router
        module: services.router     # run as `python -m services.router` (or `command: [argv...]`)
        args: [--listen, "tcp/127.0.0.1:${ROUTER_PORT}"]
        ready_tcp: "127.0.0.1:${ROUTER_PORT}"   # dependents wait until this port accepts
      - name: tracker
        module: services.tracker
        depends_on: [router]
        start_delay_s: 0.2
        restart: {policy: on-failure, max_restarts: 3, backoff_s: 0.5}
        exit_with: false            # true: when it exits, the whole run ends

``${VAR}`` and ``${VAR:-default}`` are replaced in every string, looking ``VAR`` up in the overrides
(``--set VAR=value``), then the environment, then ``vars``; ``${PYTHON}`` is the current interpreter.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

RESTART_POLICIES = ("no", "on-failure", "always")
_NAME = re.compile(r"[A-Za-z0-9_-]+")
VAR_PATTERN = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")
_HOST_PORT = re.compile(r"[^\s:]+:\d{1,5}")


class ScenarioError(ValueError):
    """The scenario file is invalid; the message names the file and the field at fault."""


@dataclass(frozen=True)
class RestartPolicy:
    """When the launcher restarts a service that exited on its own."""

    policy: str = "no"
    max_restarts: int = 3
    backoff_s: float = 0.5
    backoff_max_s: float = 5.0

    def should_restart(self, returncode: int, restarts_so_far: int) -> bool:
        """Whether to restart after an exit with ``returncode`` (negative: killed by that signal)."""
        if self.policy == "no" or restarts_so_far >= self.max_restarts:
            return False
        return self.policy == "always" or returncode != 0

    def delay_s(self, restarts_so_far: int) -> float:
        """Backoff before the next restart: ``backoff_s * 2**restarts_so_far``, capped."""
        return min(self.backoff_s * (2**restarts_so_far), self.backoff_max_s)


@dataclass(frozen=True)
class ServiceSpec:
    """One child process of a scenario."""

    name: str
    argv: tuple[str, ...]
    env: Mapping[str, str] = field(default_factory=dict)
    restart: RestartPolicy = RestartPolicy()
    depends_on: tuple[str, ...] = ()
    start_delay_s: float = 0.0
    ready_tcp: str | None = None
    ready_timeout_s: float = 10.0
    exit_with: bool = False


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario: services in start order (dependencies first)."""

    name: str
    services: tuple[ServiceSpec, ...]
    env: Mapping[str, str] = field(default_factory=dict)
    duration_s: float | None = None
    source: str = "<memory>"

    def service(self, name: str) -> ServiceSpec:
        for spec in self.services:
            if spec.name == name:
                return spec
        raise KeyError(f"scenario {self.name!r} has no service {name!r} (it has {self.names()})")

    def names(self) -> list[str]:
        return [spec.name for spec in self.services]


def split_names(text: str) -> list[str]:
    """``"router, tracker"`` -> ``["router", "tracker"]`` (for ``--only``)."""
    names = [part.strip() for part in text.split(",") if part.strip()]
    if not names:
        raise ValueError(f"{text!r} names no service")
    return names


def substitute(text: str, lookup: Mapping[str, str], where: str) -> str:
    """Replace ``${VAR}`` / ``${VAR:-default}`` in ``text``; an unknown ``VAR`` without default is an error."""

    def replace(match: re.Match[str]) -> str:
        name, default = match.group(1), match.group(2)
        if name in lookup:
            return str(lookup[name])
        if default is not None:
            return default
        raise ScenarioError(f"{where}: ${{{name}}} is not set (give --set {name}=..., an env var, or vars:)")

    return VAR_PATTERN.sub(replace, text)


class _Reader:
    """Typed access to one mapping of the YAML, with errors naming the field path."""

    def __init__(self, data: Any, where: str, lookup: Mapping[str, str]) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(f"{where}: expected a mapping, got {type(data).__name__}")
        self.data, self.where, self.lookup = data, where, lookup

    def fail(self, key: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.where}.{key}: {message}")

    def string(self, key: str, default: str | None = None, required: bool = False) -> str | None:
        value = self.data.get(key, default)
        if value is None:
            if required:
                raise self.fail(key, "is required")
            return None
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            raise self.fail(key, f"expected a string, got {type(value).__name__}")
        return substitute(str(value), self.lookup, f"{self.where}.{key}")

    def strings(self, key: str) -> tuple[str, ...]:
        value = self.data.get(key, [])
        if not isinstance(value, list):
            raise self.fail(key, f"expected a list, got {type(value).__name__}")
        out = []
        for i, item in enumerate(value):
            if not isinstance(item, (str, int, float)) or isinstance(item, bool):
                raise self.fail(f"{key}.{i}", f"expected a string, got {type(item).__name__}")
            out.append(substitute(str(item), self.lookup, f"{self.where}.{key}.{i}"))
        return tuple(out)

    def mapping(self, key: str) -> dict[str, str]:
        value = self.data.get(key, {}) or {}
        if not isinstance(value, dict):
            raise self.fail(key, f"expected a mapping, got {type(value).__name__}")
        return {str(k): substitute(str(v), self.lookup, f"{self.where}.{key}.{k}") for k, v in value.items()}

    def number(self, key: str, default: float | None, minimum: float = 0.0) -> float | None:
        value = self.data.get(key, default)
        if value is None:
            return None
        if isinstance(value, str):
            value = substitute(value, self.lookup, f"{self.where}.{key}")
        try:
            number = float(value)
        except (TypeError, ValueError):
            raise self.fail(key, f"expected a number, got {value!r}") from None
        if number < minimum:
            raise self.fail(key, f"must be >= {minimum}, got {number}")
        return number

    def boolean(self, key: str, default: bool) -> bool:
        value = self.data.get(key, default)
        if not isinstance(value, bool):
            raise self.fail(key, f"expected true or false, got {value!r}")
        return value

    def unknown_keys(self, allowed: set[str]) -> None:
        extra = sorted(set(self.data) - allowed)
        if extra:
            raise ScenarioError(f"{self.where}: unknown field(s) {extra} (allowed: {sorted(allowed)})")


def _restart_policy(raw: Any, where: str, lookup: Mapping[str, str]) -> RestartPolicy:
    if raw is None or isinstance(raw, (str, bool)):
        policy = "no" if raw in (None, False, "no") else str(raw)
        raw = {"policy": policy}
    reader = _Reader(raw, where, lookup)
    reader.unknown_keys({"policy", "max_restarts", "backoff_s", "backoff_max_s"})
    policy = reader.string("policy", "no")
    if policy not in RESTART_POLICIES:
        raise reader.fail("policy", f"{policy!r} is not one of {RESTART_POLICIES}")
    max_restarts = reader.number("max_restarts", 3)
    if max_restarts != int(max_restarts):
        raise reader.fail("max_restarts", f"expected an integer, got {max_restarts}")
    return RestartPolicy(
        policy=policy,
        max_restarts=int(max_restarts),
        backoff_s=reader.number("backoff_s", 0.5),
        backoff_max_s=reader.number("backoff_max_s", 5.0),
    )


_SERVICE_KEYS = {"name", "module", "command", "args", "env", "restart", "depends_on", "start_delay_s",
                 "ready_tcp", "ready_timeout_s", "exit_with"}  # fmt: skip


def _service(raw: Any, where: str, lookup: Mapping[str, str]) -> ServiceSpec:
    reader = _Reader(raw, where, lookup)
    reader.unknown_keys(_SERVICE_KEYS)
    name = reader.string("name", required=True)
    if not _NAME.fullmatch(name):
        raise reader.fail("name", f"{name!r} is invalid: use A-Z a-z 0-9 _ -")
    reader.where = f"{where}({name})"
    module = reader.string("module")
    command = reader.strings("command")
    if bool(module) == bool(command):
        raise ScenarioError(f"{reader.where}: give exactly one of module: or command:")
    argv = (sys.executable, "-m", module) if module else command
    ready_tcp = reader.string("ready_tcp")
    if ready_tcp is not None and not _HOST_PORT.fullmatch(ready_tcp):
        raise reader.fail("ready_tcp", f"{ready_tcp!r} is not host:port")
    return ServiceSpec(
        name=name,
        argv=tuple(argv) + reader.strings("args"),
        env=reader.mapping("env"),
        restart=_restart_policy(raw.get("restart"), f"{reader.where}.restart", lookup),
        depends_on=reader.strings("depends_on"),
        start_delay_s=reader.number("start_delay_s", 0.0),
        ready_tcp=ready_tcp,
        ready_timeout_s=reader.number("ready_timeout_s", 10.0),
        exit_with=reader.boolean("exit_with", False),
    )


def _in_dependency_order(specs: list[ServiceSpec], where: str) -> tuple[ServiceSpec, ...]:
    """``specs`` sorted so every service comes after what it depends on (stable otherwise)."""
    by_name = {spec.name: spec for spec in specs}
    for spec in specs:
        for dep in spec.depends_on:
            if dep not in by_name:
                raise ScenarioError(f"{where}.services({spec.name}).depends_on: unknown service {dep!r}")
    ordered: list[ServiceSpec] = []
    state: dict[str, str] = {}

    def visit(spec: ServiceSpec, chain: tuple[str, ...]) -> None:
        if state.get(spec.name) == "done":
            return
        if state.get(spec.name) == "visiting":
            raise ScenarioError(f"{where}.services: dependency cycle {' -> '.join(chain + (spec.name,))}")
        state[spec.name] = "visiting"
        for dep in spec.depends_on:
            visit(by_name[dep], chain + (spec.name,))
        state[spec.name] = "done"
        ordered.append(spec)

    for spec in specs:
        visit(spec, ())
    return tuple(ordered)


def parse_scenario(data: Any, overrides: Mapping[str, str] | None = None, source: str = "<memory>",
                   env: Mapping[str, str] | None = None) -> Scenario:  # fmt: skip
    """Build a :class:`Scenario` from parsed YAML ``data``; ``overrides`` win over env and ``vars``."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a mapping at the top, got {type(data).__name__}")
    raw_vars = data.get("vars", {}) or {}
    if not isinstance(raw_vars, dict):
        raise ScenarioError(f"{source}.vars: expected a mapping")
    lookup = {str(k): str(v) for k, v in raw_vars.items()}
    lookup |= dict(os.environ if env is None else env)
    lookup |= {"PYTHON": sys.executable}
    lookup |= {str(k): str(v) for k, v in (overrides or {}).items()}
    top = _Reader(data, source, lookup)
    top.unknown_keys({"name", "description", "duration_s", "vars", "env", "services"})
    raw_services = data.get("services")
    if not isinstance(raw_services, list) or not raw_services:
        raise ScenarioError(f"{source}.services: expected a non-empty list of services")
    specs = [_service(raw, f"{source}.services.{i}", lookup) for i, raw in enumerate(raw_services)]
    names = [spec.name for spec in specs]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ScenarioError(f"{source}.services: duplicate name(s) {duplicates}")
    return Scenario(
        name=top.string("name", Path(source).stem),
        services=_in_dependency_order(specs, source),
        env=top.mapping("env"),
        duration_s=top.number("duration_s", None),
        source=source,
    )


def load_scenario(path: str | Path, overrides: Mapping[str, str] | None = None) -> Scenario:
    """Read and parse a scenario YAML file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {str(path)!r}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: invalid YAML: {exc}") from None
    return parse_scenario(data, overrides, str(path))
