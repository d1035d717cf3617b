"""(c) docker-compose.yml is the launcher scenario as containers, and the compose files are valid.

``docker-compose.yml`` and ``deploy/compose/secure.yml`` are generated from
``deploy/scenarios/default.yaml`` (:mod:`services.launcher.compose`); these tests fail when a
committed file is stale, and, independently of the generator, when the compose file as Debian's
``docker-compose`` reads it (variables interpolated) disagrees with the scenario as the launcher
reads it (same variables): every service, its module and arguments, its dependencies on the same
machine, its restart policy, its env.

Needs Debian's ``docker-compose`` (validates without a Docker engine). Skipped if it is missing,
unless SM2ITH_REQUIRE_COMPOSE=1 (then the missing tool is a failure).
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
import zenoh

from services.launcher.compose import ComposeError, Generator, compose_string
from services.launcher.placement import EXTRA_SERVICES, PLACEMENTS, WIRING_ENV
from services.launcher.scenario import Scenario, load_scenario

REPO = Path(__file__).resolve().parents[2]
COMPOSE_FILE = REPO / "docker-compose.yml"
SECURE_FILE = REPO / "deploy" / "compose" / "secure.yml"
SCENARIO = REPO / "deploy" / "scenarios" / "default.yaml"
PROFILES = {
    "robot": {"router", "driver", "controller"},
    "sim": {"world"},
    "workstation": {"viz", "recorder", "sequencer", "tracker", "predictor", "evaluator"},
    "hardware": {"mocap"},
}
ALL_PROFILES = [arg for profile in PROFILES for arg in ("--profile", profile)]
STRETCH = ["--env-file", "deploy/compose/stretch.env", "-f", "docker-compose.yml", "-f", "deploy/compose/stretch.yml"]
UR10 = ["--env-file", "deploy/compose/ur10.env", "-f", "docker-compose.yml", "-f", "deploy/compose/ur10.yml"]
SECURE = ["-f", "docker-compose.yml", "-f", "deploy/compose/secure.yml"]


@pytest.fixture(scope="module")
def compose() -> str:
    tool = shutil.which("docker-compose")
    if tool is None:
        if os.environ.get("SM2ITH_REQUIRE_COMPOSE") == "1":
            pytest.fail("docker-compose is not installed and SM2ITH_REQUIRE_COMPOSE=1")
        pytest.skip("docker-compose is not installed (apt-get install docker-compose; "
                    "set SM2ITH_REQUIRE_COMPOSE=1 to make this a failure)")  # fmt: skip
    return tool


def config(compose: str, *args: str, file: Path | None = COMPOSE_FILE, env: dict[str, str] | None = None):
    """``docker-compose [-f FILE] ARGS config`` in an environment holding only ``env`` (and PATH, HOME)."""
    clean = {"PATH": os.environ["PATH"], "HOME": os.environ.get("HOME", "/root")} | (env or {})
    files = ["-f", str(file)] if file else []
    return subprocess.run([compose, *files, *args, "config"], capture_output=True, text=True, timeout=60, cwd=REPO,
                          env=clean)  # fmt: skip


def services_of(result: subprocess.CompletedProcess) -> dict:
    assert result.returncode == 0, result.stderr
    return yaml.safe_load(result.stdout)["services"]


def expected_restart(scenario: Scenario, name: str) -> str:
    policy = scenario.service(name).restart
    return {"no": "no", "always": "always", "on-failure": f"on-failure:{policy.max_restarts}"}[policy.policy]


def unescape(value: str) -> str:
    """A value as the container gets it: ``docker-compose config`` prints ``$`` still escaped as ``$$``."""
    return value.replace("$$", "$")


def differences(scenario: Scenario, services: dict) -> list[str]:
    """Where the compose services (as ``docker-compose config`` prints them) disagree with ``scenario``."""
    found = []
    extra = {e.name for e in EXTRA_SERVICES}
    if set(services) != set(scenario.names()) | extra:
        found.append(f"services: compose {sorted(services)} != scenario {sorted(scenario.names())} + {sorted(extra)}")
    for spec in scenario.services:
        svc = services.get(spec.name)
        if svc is None:
            continue
        argv = ["python" if i == 0 and a == sys.executable else a for i, a in enumerate(spec.argv)]
        command = [unescape(a) for a in svc["command"]]
        if command != argv:
            found.append(f"{spec.name}: command {command} != scenario {argv}")
        machine = PLACEMENTS[spec.name].machine
        local = {d for d in spec.depends_on if PLACEMENTS[d].machine == machine}
        if set(svc.get("depends_on", {})) != local:
            found.append(f"{spec.name}: depends_on {sorted(svc.get('depends_on', {}))} != scenario's on {machine}: {sorted(local)}")
        if svc.get("restart") != expected_restart(scenario, spec.name):
            found.append(f"{spec.name}: restart {svc.get('restart')!r} != {expected_restart(scenario, spec.name)!r}")
        env = {k: v for k, v in (dict(scenario.env) | dict(spec.env)).items() if k not in WIRING_ENV}
        got = {k: unescape(str(svc.get("environment", {}).get(k))) for k in env}
        if got != env:
            found.append(f"{spec.name}: environment {got} != scenario {env}")
    return found


# --------------------------------------------------------------------------- one description
def test_the_committed_compose_files_are_what_the_generator_writes():
    for rel, text in Generator().files().items():
        assert (REPO / rel).read_text() == text, f"{rel} is stale: run `python -m services.launcher.compose`"


@pytest.mark.parametrize("variables", [{}, {"SCENE": "fig6_stretch_1h", "MODE": "realtime", "MONITOR": "off",
                                            "MISSION": "cup_stretch3", "BACKEND": "ipopt", "CLOCK": "real"}])  # fmt: skip
def test_every_compose_service_runs_what_the_scenario_runs(compose, variables):
    scenario = load_scenario(SCENARIO, {"PYTHON": "python"} | variables)
    services = services_of(config(compose, *ALL_PROFILES, env=variables))
    assert differences(scenario, services) == []
    assert services["world"]["command"][-2:] == ["--start-after", "controller"]
    assert services["controller"]["command"][services["controller"]["command"].index("--backend") + 1] == \
        variables.get("BACKEND", "sqp")  # fmt: skip
    assert "--safety-monitor" in services["driver"]["command"]


def test_a_drifted_compose_file_is_reported(compose):
    scenario = load_scenario(SCENARIO, {"PYTHON": "python"})
    drifted = copy.deepcopy(services_of(config(compose, *ALL_PROFILES)))
    drifted["world"]["command"] = drifted["world"]["command"][:-2]  # no --start-after controller
    drifted["driver"]["restart"] = "on-failure"
    del drifted["controller"]["depends_on"]
    drifted["tracker"]["environment"]["SM2ITH_CLOCK"] = "real"
    del drifted["evaluator"]
    problems = "\n".join(differences(scenario, drifted))
    for needle in ("world: command", "driver: restart", "controller: depends_on", "tracker: environment", "services:"):
        assert needle in problems, problems


def test_the_generator_writes_compose_syntax_and_refuses_what_compose_cannot_say(tmp_path):
    defaults = {"SCENE": "s1", "EMPTY": ""}
    assert compose_string('--scene "${SCENE}" "$0" ${PYTHON} ${X:-y}', defaults, "t") == \
        '--scene "${SCENE:-s1}" "$$0" python ${X:-y}'  # fmt: skip
    assert compose_string("${EMPTY}", defaults, "t") == "${EMPTY:-}"
    with pytest.raises(ComposeError, match=r"\$\{NOPE\} has no default"):
        compose_string("${NOPE}", defaults, "t")
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump({"services": [{"name": "router", "module": "services.router"},
                                                     {"name": "newcomer", "module": "services.tracker"}]}))
    with pytest.raises(ComposeError, match=r"without a placement \['newcomer'\].*placement.py"):
        Generator(scenario)


# --------------------------------------------------------------------------- validity and deployment parts
@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_each_profile_is_accepted_and_holds_its_services(compose, profile):
    services = services_of(config(compose, "--profile", profile))
    in_profile = {name for name, svc in services.items() if profile in svc.get("profiles", [])}
    assert in_profile == PROFILES[profile]
    for name in in_profile:
        assert services[name]["command"][:3] in (["python", "-m", f"services.{name}"], ["sh", "-c", services[name]["command"][2]])
        path = services[name]["environment"]["SM2ITH_ZENOH_CONFIG"]
        assert (REPO / path.removeprefix("/app/")).is_file(), path


def test_the_router_is_published_on_loopback_unless_told_otherwise(compose):
    def published(env):  # docker-compose 1.29 prints "HOST:PUBLISHED:TARGET/tcp", compose v2 a mapping
        ports = services_of(config(compose, "--profile", "robot", env=env))["router"]["ports"]
        return [p if isinstance(p, str) else f"{p['host_ip']}:{p['published']}:{p['target']}/{p['protocol']}" for p in ports]

    assert published({}) == ["127.0.0.1:7447:7447/tcp"]
    assert published({"ROUTER_PUBLISH": "192.168.1.10"}) == ["192.168.1.10:7447:7447/tcp"]
    router = services_of(config(compose, "--profile", "robot"))["router"]
    assert router["environment"]["SM2ITH_ZENOH_CONFIG"].endswith("/robot.json5")


def test_the_stretch_override_gives_the_driver_its_devices_and_parameters(compose):
    services = services_of(config(compose, *STRETCH, "--profile", "robot", file=None, env={"HELLO_FLEET_ID": "stretch-se3-3001"}))
    driver = services["driver"]
    assert driver["command"][driver["command"].index("--backend") + 1] == "stretch"
    assert driver["build"]["args"]["EXTRAS"] == "stretch" and driver["image"] == "sm2ith:stretch"
    devices = {d.split(":")[0] for d in driver["devices"]}
    assert {"/dev/hello-pimu", "/dev/hello-wacc", "/dev/hello-motor-lift", "/dev/hello-motor-arm", "/dev/hello-lrf",
            "/dev/hello-motor-left-wheel", "/dev/hello-motor-right-wheel"} <= devices  # fmt: skip
    assert driver["environment"]["HELLO_FLEET_ID"] == "stretch-se3-3001"
    assert driver["environment"]["HELLO_FLEET_PATH"] == "/stretch_user"
    assert driver["environment"]["SM2ITH_CLOCK"] == "real"
    assert [v for v in driver["volumes"] if v.endswith(":/stretch_user:ro")]
    assert "--realtime" in services["controller"]["command"]
    missing = config(compose, *STRETCH, "--profile", "robot", file=None)
    assert missing.returncode != 0 and "HELLO_FLEET_ID" in missing.stderr


def test_the_ur10_override_builds_the_driver_with_ur_rtde(compose):
    driver = services_of(config(compose, *UR10, "--profile", "robot", file=None))["driver"]
    assert driver["command"][driver["command"].index("--backend") + 1] == "ridgeback_ur10"
    assert driver["build"]["args"]["EXTRAS"] == "ur" and driver["image"] == "sm2ith:ur"


def test_mocap_runs_only_in_the_hardware_profile(compose):
    mocap = services_of(config(compose, "--profile", "hardware", env={"MOCAP_SOURCE": "vicon"}))["mocap"]
    assert mocap["profiles"] == ["hardware"] and mocap["build"]["args"]["EXTRAS"] == "mocap"
    assert mocap["command"] == ["python", "-m", "services.mocap", "--config", "/app/deploy/mocap/vicon.yaml"]
    assert not any("hardware" in PROFILES[p] for p in ("robot", "sim", "workstation"))


def test_the_secured_variant_gives_every_service_its_own_identity(compose):
    services = services_of(config(compose, *SECURE, *ALL_PROFILES, file=None))
    acl = json.loads(zenoh.Config.from_file(str(REPO / "deploy/zenoh/secure/router.json5")).get_json("access_control"))
    identities = {subject["id"] for subject in acl["subjects"]}
    for name in PLACEMENTS:
        env, volumes = services[name]["environment"], services[name]["volumes"]
        assert env["SM2ITH_ZENOH_CONFIG"].startswith("/app/deploy/certs/generated/zenoh/" + name), env
        assert name == "router" or env["SM2ITH_CONNECT"].startswith("tls/"), env
        assert name == "router" or name in identities, f"{name} has no ACL identity"
        assert "./deploy/certs/generated:/app/deploy/certs/generated:ro" in [v.replace(str(REPO), ".") for v in volumes]


def test_the_validator_rejects_a_broken_file(compose, tmp_path):
    broken = tmp_path / "docker-compose.yml"
    broken.write_text("services:\n  router:\n    image: x\n    ports: 7447\n    no_such_key: 1\n")
    assert config(compose, file=broken).returncode != 0
