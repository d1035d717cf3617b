"""The scene's world section: defaults, derived rates, clear errors, and every shipped scene file."""

import numpy as np
import pytest
import yaml

from services.scene import SCENES_DIR, SceneError, load_scene
from services.world.config import WorldSection, load_world
from services.world.crowd import Crowd, CrowdConfig
from services.world.sim import WorldSim

WALKER = {"start": [0.0, 0.0], "waypoints": [[1.0, 0.0]]}


def section(**fields) -> WorldSection:
    return WorldSection.model_validate({"walkers": {"h1": WALKER}} | fields)


def test_defaults_give_five_mocap_frames_of_two_physics_steps_per_period():
    world = section()
    assert world.physics_steps_per_frame == 2 and world.frames_per_period == 5
    assert world.physics_steps_per_period == 10 and world.physics_dt_ns == 10_000_000
    spec = world.walker_specs()[0]
    assert spec.name == "h1" and spec.waypoints == ((1.0, 0.0),) and spec.kind == "scripted"


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"mocap": {"rate_hz": 30}}, "must divide physics_hz"),
        ({"mocap": {"rate_hz": 50}, "control_period_s": 0.04}, None),
        ({"mocap": {"rate_hz": 50}, "control_period_s": 0.05}, "whole number of mocap frames"),
        ({"mocap": {"rate_hz": 20}, "control_period_s": 0.125}, "whole number of mocap frames"),
        ({"mocap": {"dropout": 1.0}}, "less than 1"),
        ({"walkers": {"h1": {"start": [0, 0], "kind": "reactive"}}}, "needs at least one waypoint"),
        ({"walkers": {"h 1": WALKER}}, "is invalid"),
        ({"walkers": {"h1": WALKER | {"speed": 0}}}, "greater than 0"),
        ({"walkers": {"h1": WALKER | {"colour": "red"}}}, "Extra inputs"),
        ({"room": {"size": [2, 2]}, "walkers": {"h1": {"start": [0, 0], "waypoints": [[3, 0]]}}},
         r"walkers.h1.waypoints.0 \[3.0, 0.0\] lies outside the room"),
        ({"room": {"size": [2, 2]}, "objects": {"hat": {"position": [0, 5, 1]}}}, "objects.hat.position"),
    ],
)  # fmt: skip
def test_bad_sections_are_rejected_with_the_field(fields, message):
    if message is None:
        section(**fields)
        return
    with pytest.raises(ValueError, match=message):
        section(**fields)


def test_scene_errors_name_the_file_and_section(tmp_path):
    path = tmp_path / "bad.yaml"
    walkers = {"h1": {"start": [0, 0], "kind": "reactive"}}
    path.write_text(yaml.safe_dump({"robot": {"name": "stretch3"}, "world": {"walkers": walkers}}))
    with pytest.raises(SceneError, match=r"bad.yaml.*world\.walkers\.h1"):
        load_world(path)


SCENES = sorted(p.stem for p in SCENES_DIR.glob("*.yaml"))


@pytest.mark.parametrize("scene", SCENES)
def test_every_shipped_scene_builds_a_world(scene):
    world, robot = load_world(scene)
    assert robot.name in ("stretch3", "ridgeback_ur10")
    sim = WorldSim(world, robot, seed=0)
    assert len(sim.advance(world.physics_steps_per_period)) == world.frames_per_period
    assert {"robot", "world"} <= set(load_scene(scene))


def test_the_paper_variants_differ_in_their_people():
    for task in ("banner", "cup"):
        counts = [len(load_world(f"fig3_{task}_{n}h")[0].enabled_walkers()) for n in (1, 2, 3)]
        assert counts == [1, 2, 3]
    for robot in ("stretch", "ridgeback"):
        worlds = [load_world(f"fig6_{robot}_{n}h") for n in (1, 2)]
        assert [len(w.enabled_walkers()) for w, _ in worlds] == [1, 2]
        assert all(w.walkers["h1"].route == "on_event" and "hat" in w.objects for w, _ in worlds)
    assert {r.name for _, r in (load_world("fig6_stretch_1h"), load_world("fig6_ridgeback_1h"))} == {
        "stretch3", "ridgeback_ur10"}
    adversary = load_world("fig8_adversarial")[0].enabled_walkers()
    assert [w.kind for _, w in adversary] == ["adversarial"]


def _closest_approaches(scene: str, seconds: float = 30.0) -> dict[str, tuple[float, float]]:
    """Each person's closest approach (m, between bodies) to the Stretch 3 driving its Fig. 3 reference,
    x = -3 + 0.2 t along y = 0 (base disc 0.3 m; arm held out to -y, a 0.1 m disc at y = -0.81), and when."""
    world, _ = load_world(scene)
    crowd = Crowd(world.walker_specs(), robot_radius=0.3, footprint_radii=(0.1,), config=CrowdConfig(dt=0.05))
    names = [name for name, _ in world.enabled_walkers()]
    best = {name: (np.inf, np.nan) for name in names}
    for k in range(int(seconds / 0.05)):
        t = k * 0.05
        base = np.array([-3.0 + 0.2 * t, 0.0])
        arm = base + (0.0, -0.81)
        crowd.step(base, (0.2, 0.0), (arm[None], np.array([[0.2, 0.0]])))
        for name, xy in zip(names, crowd.positions()):
            gap = min(np.linalg.norm(xy - base) - 0.3, np.linalg.norm(xy - arm) - 0.1) - 0.3
            if gap < best[name][0]:
                best[name] = (gap, t)
    return best


def test_the_fig3_people_meet_the_robot_on_its_way():
    # without meeting it there is no conflict between the two tasks (a Study A without one measures nothing):
    # everyone comes within 0.3 m of the robot driving its reference (their own avoidance included: they
    # keep 0.15 m of personal space), h1 first
    approaches = _closest_approaches("fig3_cup_3h")
    assert all(gap < 0.3 for gap, _ in approaches.values()), approaches
    assert approaches["h1"][1] < min(approaches["h2"][1], approaches["h3"][1]), approaches
    assert _closest_approaches("fig3_banner_3h") == approaches  # the same people in both tasks
