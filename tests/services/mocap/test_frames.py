"""Frames, selection and the config: the pure core of the mocap service, and Vicon's boundary.

A Vicon server cannot be run here: its source is tested at the boundary, from what
pyvicon-datastream returns (global translation in mm, quaternion w, x, y, z) to the world pose.
"""

from __future__ import annotations

import math

import pytest

from services.mocap.config import MocapConfigError, load_mocap_config
from services.mocap.frames import Body, BodyFrame, Selector, WorldTransform, convert
from services.mocap.sources import SourceError

SIN, COS = math.sin(math.radians(22.5)), math.cos(math.radians(22.5))
Y_UP_45 = (0.0, SIN, 0.0, COS)  # +45 deg about Motive's y (up)
Z_UP_45 = (0.0, 0.0, SIN, COS)


def test_y_up_positions_and_headings_become_z_up():
    t = WorldTransform("y")
    assert t.point((1.0, 1.7, -2.0)) == pytest.approx([1.0, 2.0, 1.7])
    assert t.heading(Y_UP_45) == pytest.approx(math.radians(45))
    assert t.heading((0.0, 0.0, 0.0, 1.0), forward_yaw=math.radians(90)) == pytest.approx(math.radians(90))
    assert WorldTransform("z").heading(Z_UP_45) == pytest.approx(math.radians(45))


def test_the_mocap_origin_is_placed_in_the_world():
    t = WorldTransform("z", yaw=math.radians(90), translation=(10.0, 0.0, 0.0))
    assert t.point((1.0, 0.0, 0.5)) == pytest.approx([10.0, 1.0, 0.5])
    assert t.heading((0.0, 0.0, 0.0, 1.0)) == pytest.approx(math.radians(90))


def test_people_and_robot_are_selected_by_name_and_unusable_bodies_dropped():
    selector = Selector({"rigid_body": ("person*",), "skeleton": ("*",)}, robot="stretch")
    frame = BodyFrame((
        Body("person_a", "rigid_body", (1.0, 1.7, -2.0), body_id=3),
        Body("person_b", "rigid_body", (0.0, 0.0, 0.0), tracked=False, body_id=4),
        Body("person_c", "rigid_body", (math.nan, 1.0, 1.0), body_id=5),
        Body("walker", "skeleton", (3.0, 1.0, 0.5), body_id=7),
        Body("chair", "rigid_body", (5.0, 0.0, 5.0), body_id=8),
        Body("stretch", "rigid_body", (-1.0, 0.1, 2.0), Y_UP_45, body_id=9),
    ))  # fmt: skip
    out = convert(frame, selector, WorldTransform("y"))
    assert out.people == [pytest.approx((1.0, 2.0, 3)), pytest.approx((3.0, -0.5, 7))]
    assert out.robot == pytest.approx((-1.0, -2.0, math.radians(45), 0.1))
    assert out.dropped == {"not tracked (occluded)": 1, "non-finite position": 1, "not selected": 1}


def test_a_robot_body_without_a_usable_orientation_is_dropped():
    selector = Selector({}, robot="stretch")
    frame = BodyFrame((Body("stretch", "rigid_body", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)),))
    out = convert(frame, selector, WorldTransform("z"))
    assert out.robot is None and out.dropped == {"robot without a finite orientation": 1}


def test_vicon_subjects_in_mm_become_world_poses_in_m():
    from services.mocap.vicon_source import subject_body

    selector = Selector({"subject": ("person*",)}, robot="stretch")
    bodies = (
        subject_body("person1", [1500.0, -250.0, 1700.0], [1.0, 0.0, 0.0, 0.0]),
        subject_body("person2", None, None),  # occluded: the SDK returns no pose
        subject_body("stretch", [-2000.0, 500.0, 300.0], [COS, 0.0, 0.0, SIN]),  # w, x, y, z
    )
    out = convert(BodyFrame(bodies), selector, WorldTransform("z"))
    assert out.people == [pytest.approx((1.5, -0.25, None))]
    assert out.robot == pytest.approx((-2.0, 0.5, math.radians(45), 0.3))
    assert out.dropped == {"not tracked (occluded)": 1}
    with pytest.raises(ValueError, match="translation has 2 values"):
        subject_body("bad", [1.0, 2.0], None)


def test_the_vicon_source_without_its_package_says_how_to_install_it():
    try:
        import pyvicon_datastream  # noqa: F401
    except ImportError:
        pass
    else:
        pytest.skip("pyvicon-datastream is installed here")
    from services.mocap.config import ViconSettings
    from services.mocap.vicon_source import ViconSource

    with pytest.raises(SourceError, match=r"pip install \.\[mocap\]"):
        ViconSource(ViconSettings())


def test_the_deploy_configs_load():
    for name, up in (("natnet", "y"), ("vicon", "z"), ("ros2", "z")):
        config = load_mocap_config(f"deploy/mocap/{name}.yaml")
        assert config.source == name and config.up_axis == up


def test_overrides_win_over_the_file(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("source: natnet\nnatnet: {server: 10.0.0.1}\n")
    config = load_mocap_config(path, {"robot": {"body": "r"}}, {"server": "10.0.0.2", "multicast": None})
    assert config.natnet.server == "10.0.0.2" and config.natnet.multicast is None and config.robot.body == "r"
    assert config.up_axis == "y"  # NatNet's default: Motive streams y-up


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("natnet: {}\n", "source: Field required"),
        ("source: kinect\n", "source: Input should be 'natnet', 'vicon' or 'ros2'"),
        ("source: natnet\nnatnet: {sever: x}\n", "natnet.sever: Extra inputs are not permitted"),
        ("source: natnet\nnatnet: {data_port: 70000}\n", "natnet.data_port: Input should be less than"),
        ("source: natnet\nnatnet: {version: '4'}\n", "natnet.version: String should match pattern"),
        ("source: ros2\nrobot: {body: stretch}\n", "robot.body: a ROS 2 PoseArray carries people only"),
        ("source: natnet\nmax_rate_hz: 0\n", "max_rate_hz: Input should be greater than 0"),
        ("- source\n", "the top level must be a mapping"),
        ("source: [natnet\n", "not valid YAML"),
    ],
)  # fmt: skip
def test_bad_configs_are_rejected_naming_the_field(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(MocapConfigError, match=message.replace("[", r"\[").replace(".", r"\.")):
        load_mocap_config(path)
