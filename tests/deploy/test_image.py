"""The image for real: deploy/Dockerfile built with podman, docker-compose.yml's router and driver as two
containers talking over Zenoh, and this test's own session reaching them through the published port.

Minutes, not seconds (a cold build downloads ~2.5 GB of wheels; deploy/README.md has the numbers), so it
is not part of ``make test``: ``make test-images`` runs it (SM2ITH_TEST_IMAGES=1, as root, with podman
and debootstrap, which the target installs from Debian if missing).
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

from schemas import RobotState
from services.launcher.compose import Generator
from services.runtime import Node, load_config
from tests.deploy.podman_kit import Podman, build_image, compose_value, podman_or_fail
from tests.testkit import Inbox, free_port, wait_for

TAG = "localhost/sm2ith:test-images"
#: Seconds for a container's service to come up (imports pinocchio and CasADi on 2 loaded cores).
START_S = 180.0

pytestmark = [
    pytest.mark.skipif(os.environ.get("SM2ITH_TEST_IMAGES") != "1", reason="builds the image for minutes: `make test-images`"),
    pytest.mark.timeout(3600),
]  # fmt: skip


@pytest.fixture(scope="module")
def podman(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Podman]:
    kit = podman_or_fail(tmp_path_factory.mktemp("podman"), "the image tests", "test-images")
    yield kit
    kit.cleanup()


@pytest.fixture(scope="module")
def image(podman: Podman) -> str:
    return build_image(podman, TAG, "test-images")


#: Compose variables of the run: no world here, so the driver keeps real time (as on hardware).
VARIABLES = {"CLOCK": "real"}


def service(name: str) -> tuple[list[str], dict[str, str]]:
    """docker-compose.yml's command and environment of ``name``, interpolated with :data:`VARIABLES`."""
    svc = Generator().base()["services"][name]
    return ([compose_value(a, VARIABLES) for a in svc["command"]],
            {k: compose_value(v, VARIABLES) for k, v in svc["environment"].items()})  # fmt: skip


def test_the_compose_router_and_driver_talk_over_zenoh_in_two_containers(podman: Podman, image: str) -> None:
    network = podman.network(f"sm2ith-test-{os.getpid()}")
    port = free_port()
    router_cmd, router_env = service("router")
    router = podman.start("router", image, router_cmd, router_env, network, publish=[f"127.0.0.1:{port}:7447"])
    driver_cmd, driver_env = service("driver")
    assert driver_env["SM2ITH_CONNECT"] == "tcp/router:7447"  # by its compose service name, across containers
    assert driver_env["SM2ITH_CLOCK"] == "real"
    driver = podman.start("driver", image, driver_cmd, driver_env, network)

    states = Inbox()
    probe = Node(load_config("probe", {"connect": (f"tcp/127.0.0.1:{port}",)}, env={}), handle_signals=False)
    with probe:
        probe.subscribe(RobotState, states)
        alive = probe.wait_for_services({"router", "driver"}, START_S)
        assert alive, f"router:\n{podman.logs(router)}\ndriver:\n{podman.logs(driver)}"
        assert wait_for(lambda: len(states) > 0, START_S, 0.1), podman.logs(driver)
    state = states.snapshot()[0]
    assert state.robot_name == "ridgeback_ur10" and len(state.q) == 9

    logs = podman.logs(router)
    assert logs.count("session connected: client") >= 2, logs  # the driver container and this test
    assert "WITHOUT authentication" in logs and "tcp/0.0.0.0:7447" in logs, "the open router must say so"
    assert podman.stop(driver, grace_s=10) == 0, podman.logs(driver)
    assert podman.stop(router, grace_s=10) == 0, logs  # init: true: SIGTERM reaches the Python router
    assert "router stopping" in podman.logs(router)


def test_the_image_holds_the_code_and_the_configs(podman: Podman, image: str) -> None:
    out = podman("run", "--rm", image, "python", "-c",
                 "import pinocchio, casadi, zenoh, services.driver, pathlib; "
                 "print(sorted(p.name for p in pathlib.Path('/app/deploy/zenoh').glob('*.json5')))").stdout  # fmt: skip
    assert out.strip() == "['local.json5', 'robot.json5', 'workstation.json5']"
    listing = podman("run", "--rm", image, "sh", "-c", "ls /app/deploy/certs").stdout.split()
    assert listing == ["README.md"], "generated keys must never end up in the image (.dockerignore)"
