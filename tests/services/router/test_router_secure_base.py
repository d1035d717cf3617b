"""The secured router lets the driver drive the Ridgeback base over zenoh-bridge-ros2dds, and no one else.

A real ``python -m services.router`` process with the rendered ``deploy/zenoh/secure/router.json5``
(TLS, client certificates, user/password, deny-by-default ACL; certificates from the real
``scripts/make-certs.sh``); the driver side is the driver's own :class:`ZenohRosBase` on a session
with the driver's identity, the bridge a session with the ``ros2_bridge`` identity, the intruder an
admitted ``viz`` session (which has no rule for the base keys).

A message that must not arrive is checked against a marker the same session puts right after it on
a key it may publish: both travel the same link in order, so once the marker is in, the refused
message would have been in before it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from services.driver.backends.ridgeback_ur10 import ZenohRosBase
from services.driver.backends.ros2_cdr import encode_twist
from services.runtime import load_config, zenoh_config
from tests.hardening.hardening_router import RouterProcess, run_quietly
from tests.services.driver.test_driver_backends import odometry_payload
from tests.testkit import Inbox, wait_for

REPO = Path(__file__).resolve().parents[3]
IDENTITIES = ("driver", "ros2_bridge", "viz")
MARKER_KEY = "sm2ith/r1/status/viz"  # viz may publish its own status
TIMEOUT_S = 15.0
TWIST = encode_twist((0.3, -0.1, 0.0), (0.0, 0.0, 0.2))
ODOM = odometry_payload(1.0, 2.0, 0.5, 0.1, 0.0, 0.0)


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("secure-base") / "certs"
    run_quietly(["bash", str(REPO / "scripts" / "make-certs.sh"), "-o", str(out), *IDENTITIES])
    return out


@pytest.fixture(scope="module")
def router(certs: Path) -> Iterator[RouterProcess]:
    with RouterProcess("--zenoh-config", str(certs / "zenoh" / "router.json5"), proto="tls") as proc:
        yield proc


@pytest.fixture
def open_session(certs: Path, router: RouterProcess) -> Iterator:
    sessions: list[zenoh.Session] = []

    def open_as(identity: str) -> zenoh.Session:
        cfg = load_config(identity, {"zenoh_config": str(certs / "zenoh" / f"{identity}.json5"),
                                     "connect": (router.endpoint_as("localhost"),)}, env={})  # fmt: skip
        sessions.append(zenoh.open(zenoh_config(cfg)))
        return sessions[-1]

    yield open_as
    for session in sessions:
        session.close()


def keep_putting(put, arrived, what: str) -> None:
    """Put until ``arrived()`` (declarations take a moment to propagate through the router)."""
    assert wait_for(lambda: put() or arrived(), TIMEOUT_S, 0.05), f"{what} never arrived"


def payloads(inbox: Inbox) -> list[bytes]:
    return [sample.payload.to_bytes() for sample in inbox.snapshot()]


def test_the_driver_commands_the_base_and_reads_its_odometry(open_session, router: RouterProcess) -> None:
    base = ZenohRosBase(open_session("driver"))  # the driver's keys: cmd_vel out, odom in
    bridge = open_session("ros2_bridge")
    commands = Inbox()
    bridge.declare_subscriber("cmd_vel", commands)

    keep_putting(lambda: bridge.put("odom", ODOM), lambda: base.wait_for_odometry(0), "the bridge's odometry")
    odom = base.latest_odometry()
    assert (odom.x, odom.y) == pytest.approx((1.0, 2.0)) and base.bad_odometry == 0
    keep_putting(lambda: base.send_twist(TWIST), lambda: len(commands) > 0, "the driver's cmd_vel")
    assert payloads(commands)[0] == TWIST
    assert not any("WITHOUT authentication" in line for line in router.lines), "the secured router is not open"


def test_an_identity_without_the_rule_can_neither_command_nor_fake_the_base(open_session) -> None:
    driver, bridge, viz = open_session("driver"), open_session("ros2_bridge"), open_session("viz")
    at_bridge, at_driver = Inbox(), Inbox()
    for key in ("cmd_vel", MARKER_KEY):
        bridge.declare_subscriber(key, lambda sample: at_bridge((str(sample.key_expr), sample.payload.to_bytes())))
    for key in ("odom", MARKER_KEY):
        driver.declare_subscriber(key, lambda sample: at_driver((str(sample.key_expr), sample.payload.to_bytes())))
    # The routes exist: the driver's command reaches the bridge, the bridge's odometry the driver.
    keep_putting(lambda: driver.put("cmd_vel", b"driver"), lambda: ("cmd_vel", b"driver") in at_bridge.snapshot(),
                 "the driver's cmd_vel")  # fmt: skip
    keep_putting(lambda: bridge.put("odom", b"bridge"), lambda: ("odom", b"bridge") in at_driver.snapshot(),
                 "the bridge's odometry")  # fmt: skip

    def intrude() -> None:
        viz.put("cmd_vel", b"viz")
        viz.put("odom", b"viz")
        viz.put(MARKER_KEY, b"marker")

    def marker_in_both() -> bool:
        return all((MARKER_KEY, b"marker") in inbox.snapshot() for inbox in (at_bridge, at_driver))

    keep_putting(intrude, marker_in_both, "viz's own status (the marker)")
    assert ("cmd_vel", b"viz") not in at_bridge.snapshot(), "viz commanded the base"
    assert ("odom", b"viz") not in at_driver.snapshot(), "viz faked the base's odometry"
