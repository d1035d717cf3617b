"""The NatNet parser against packets built from the spec (tests/services/mocap/natnet_kit.py).

Bitstreams 3.0, 4.0 and 4.1 (4.1 adds per-section byte sizes, assets and precision timestamps);
malformed packets are rejected with a reason that names what is wrong.
"""

from __future__ import annotations

import struct

import pytest

from services.mocap.natnet_frame import parse_frame, parse_modeldef
from services.mocap.natnet_wire import (
    NAT_CONNECT,
    NAT_FRAMEOFDATA,
    NatNetError,
    connect_request,
    parse_server_info,
    split_packet,
)
from tests.services.mocap.natnet_kit import RB, FrameSpec, Marker, frame_packet, modeldef_payload, server_info_packet

VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1)]


def spec() -> FrameSpec:
    return FrameSpec(
        number=4711,
        rigid_bodies=[RB(1, (1.0, 1.7, -2.0), (0.0, 0.3826834, 0.0, 0.9238795)), RB(2, (0.0, 0.0, 0.0), tracked=False)],
        skeletons={7: [RB(0x70001, (3.0, 1.0, 0.5)), RB(0x70002, (3.0, 1.3, 0.5))]},
        markersets={"helmet": [(0.5, 1.8, 0.5), (0.7, 1.8, 0.5)], "all": [(9.0, 9.0, 9.0)]},
        other_markers=[(4.0, 0.1, 4.0)],
        labeled=[Marker(0x10002, (0.5, 1.8, 0.5)), Marker(3, (5.0, 0.1, 5.0), unlabeled=True),
                 Marker(0x10003, (0.0, 0.0, 0.0), occluded=True)],
        force_plate_channels=[[1.0, 2.0], [3.0]],
        timestamp=123.25,
        models_changed=True,
    )  # fmt: skip


@pytest.mark.parametrize("version", VERSIONS)
def test_a_frame_of_each_version_is_read_back(version):
    message_id, payload = split_packet(frame_packet(version, spec()))
    assert message_id == NAT_FRAMEOFDATA
    frame = parse_frame(payload, version)
    assert frame.frame_number == 4711 and frame.timestamp == 123.25 and frame.models_changed
    first, second = frame.rigid_bodies
    assert first.body_id == 1 and first.tracked and first.position == pytest.approx((1.0, 1.7, -2.0))
    assert first.orientation == pytest.approx((0.0, 0.3826834, 0.0, 0.9238795))
    assert second.body_id == 2 and not second.tracked
    assert list(frame.skeletons) == [7] and frame.skeletons[7][0].position == pytest.approx((3.0, 1.0, 0.5))
    assert frame.markersets["helmet"] == [pytest.approx((0.5, 1.8, 0.5)), pytest.approx((0.7, 1.8, 0.5))]
    assert frame.other_markers == 1
    assert [(m.marker_id, m.occluded, m.unlabeled) for m in frame.labeled_markers] == [
        (0x10002, False, False), (3, False, True), (0x10003, True, False)]  # fmt: skip


@pytest.mark.parametrize("version", VERSIONS)
def test_data_descriptions_name_rigid_bodies_skeletons_and_marker_sets(version):
    payload = modeldef_payload(version, {1: "person_a", 2: "stretch"}, {7: "walker"}, {"helmet": ["m1", "m2"]})
    models = parse_modeldef(payload, version)
    assert models.rigid_bodies == {1: "person_a", 2: "stretch"}
    assert models.skeletons == {7: "walker"} and models.markersets == ["helmet"]


def test_the_handshake_messages():
    info = parse_server_info(split_packet(server_info_packet((4, 1, 0, 0), "Motive", 1511, True))[1])
    assert info.app_name == "Motive" and info.version == (4, 1) and info.data_port == 1511 and info.multicast
    message_id, payload = split_packet(connect_request(natnet_version=(4, 1)))
    assert message_id == NAT_CONNECT and len(payload) == 264 and payload[-4:-2] == bytes((4, 1))


def _corrupt_count(version):
    packet = bytearray(frame_packet(version, spec()))
    packet[8:12] = struct.pack("<i", 1_000_000)  # marker set count
    return bytes(packet)


def _wrong_size(version):
    packet = bytearray(frame_packet(version, spec()))
    packet[12:16] = struct.pack("<i", struct.unpack_from("<i", packet, 12)[0] + 4)  # marker set section size
    return bytes(packet)


@pytest.mark.parametrize(
    ("version", "make", "reason"),
    [
        ((4, 1), lambda v: frame_packet(v, spec())[:-9], "header says"),
        ((4, 1), lambda v: b"\x07\x00", "shorter than the 4-byte header"),
        ((3, 0), lambda v: frame_packet(v, spec())[:4] + frame_packet(v, spec())[4:-4] + b"\x01\x00\x00\x00",
         "end-of-data tag is 1"),
        ((4, 0), _corrupt_count, "marker sets count 1000000 does not fit"),
        ((4, 1), _wrong_size, "marker sets: section says"),
        ((4, 0), lambda v: frame_packet((4, 1), spec()), "does not fit|ends at byte"),  # 4.1 read as 4.0
    ],
)  # fmt: skip
def test_malformed_frames_are_rejected_with_the_reason(version, make, reason):
    with pytest.raises(NatNetError, match=reason):
        message_id, payload = split_packet(make(version))
        parse_frame(payload, version)


def test_a_truncated_payload_with_a_matching_header_is_rejected():
    payload = frame_packet((3, 0), spec())[4:]
    for cut in (3, 20, len(payload) // 2, len(payload) - 1):
        with pytest.raises(NatNetError):
            parse_frame(payload[:cut], (3, 0))


def test_an_unsupported_version_is_refused():
    with pytest.raises(NatNetError, match="NatNet 2.10 is not supported"):
        parse_frame(frame_packet((3, 0), spec())[4:], (2, 10))


def test_a_name_without_its_nul_is_rejected():
    payload = struct.pack("<ii", 1, 1) + b"x" * 300
    with pytest.raises(NatNetError, match="no NUL within 256 bytes"):
        parse_modeldef(payload, (3, 0))
