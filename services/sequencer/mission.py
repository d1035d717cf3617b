"""Missions: typed models, the presets (banner, cup, pick-and-place, randomized) and loading.

A **mission** is a sequence of phases. Each **phase** is

- ``levels``: a task hierarchy, highest priority first. Each level is a task spec of
  :mod:`schemas.tasks` (``kind``, ``name``, ``weight``, ``tolerance``...) whose targets may be
  *references*, resolved while the mission runs: ``{object: hat, offset: [0, 0, 0.05]}`` (the
  object's position on ``world/objects``), ``start`` (the base position when the mission started),
  ``here`` (a base line's start: the base position when the phase started), ``home`` (the robot's home
  arm posture);
- ``complete_when``: the levels that must be within tolerance, ``{level name: tolerance}`` (m for
  positions, the Euclidean error; rad for ``arm_posture``, the largest joint error);
- ``hold_s``: how long they must stay within tolerance together;
- ``event``: what the phase emits when it completes (``task_switched``, ``picked``, ``placed``;
  ``done`` for the last phase);
- ``timeout_s``: after this long the mission fails, with a reason.

A mission file (``deploy/missions/<name>.yaml``) or a scene's ``mission`` section holds one mission:
either a preset, which expands to phases with per-robot defaults::

    robot: stretch3
    kind: banner               # banner | cup | pick_and_place | random_pick_and_place
    goal: [4.0, 0.0]

or the phases themselves (``kind: phases``). In a scene, ``mission: {file: NAME, ...}`` takes the
mission file ``deploy/missions/NAME.yaml`` with the given fields overriding it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

import robots
from schemas.base import FieldValueError, JointVector, NonEmptyName, NonNegativeFloat, PositiveFloat, Vec2, Vec3
from schemas.tasks import ArmPostureTask, BaseLineTask, BasePositionTask, EEPositionTask

MISSIONS_DIR = Path(__file__).resolve().parents[2] / "deploy" / "missions"
PhaseEvent = Literal["task_switched", "picked", "placed", "done"]


class MissionError(ValueError):
    """A mission that cannot be used; the message names the file, the field and what is wrong."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ObjectRef(_Strict):
    """The position of a ``world/objects`` object (plus ``offset``, world frame), looked up at run time."""

    object: NonEmptyName
    offset: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0])


# ------------------------------------------------------------------ levels: task specs with references
class EELevel(EEPositionTask):
    target: Vec3 | ObjectRef  # type: ignore[assignment]


class BasePositionLevel(BasePositionTask):
    target: Vec2 | ObjectRef | Literal["start"]  # type: ignore[assignment]


class BaseLineLevel(BaseLineTask):
    start: Vec2 | Literal["here", "start"] = "here"  # type: ignore[assignment]
    goal: Vec2 | ObjectRef | Literal["start"]  # type: ignore[assignment]
    timed_from_ns: None = Field(default=None, exclude=True)  # type: ignore[assignment]  # set by time_indexed
    time_indexed: bool = Field(
        default=False, description="the reference point leaves the line's start when the phase starts and moves "
                                   "on at cruise_speed whatever the base does (a path-following task: a base held "
                                   "back falls behind); false: it restarts at the base's projection (HTMPC)")


class ArmPostureLevel(ArmPostureTask):
    target: JointVector | Literal["home"] = "home"  # type: ignore[assignment]


Level = Annotated[Union[EELevel, BasePositionLevel, BaseLineLevel, ArmPostureLevel], Field(discriminator="kind")]


class Phase(_Strict):
    """One step of a mission (see the module docstring)."""

    name: NonEmptyName
    levels: Annotated[list[Level], Field(min_length=1)]
    complete_when: dict[str, PositiveFloat] = Field(min_length=1)
    hold_s: float = Field(default=0.5, ge=0)
    event: PhaseEvent = "task_switched"
    timeout_s: PositiveFloat = 120.0

    @model_validator(mode="after")
    def _names(self) -> Phase:
        labels = [level.label for level in self.levels]
        for i, label in enumerate(labels):
            if label in labels[:i]:
                raise FieldValueError(f"levels.{i}.name", f"two levels are called {label!r}: name them apart")
        for name in self.complete_when:
            if name not in labels:
                raise FieldValueError("complete_when", f"{name!r} is not a level of phase {self.name!r} ({labels})")
        return self


class Mission(_Strict):
    """The expanded mission the sequencer runs: phases in order, for one robot."""

    id: NonEmptyName
    robot: str
    phases: Annotated[list[Phase], Field(min_length=1)]
    #: Targets drawn by a randomized preset (for logs and the ``started`` event).
    drawn: list[str] = Field(default_factory=list)

    @model_validator(mode="after")
    def _events(self) -> Mission:
        if self.robot not in robots.ROBOT_NAMES:
            raise FieldValueError("robot", f"unknown robot {self.robot!r}; known: {', '.join(robots.ROBOT_NAMES)}")
        last = len(self.phases) - 1
        for i, phase in enumerate(self.phases):
            if (phase.event == "done") != (i == last):
                raise FieldValueError(f"phases.{i}.event", "the last phase, and only it, must emit 'done'")
        return self


# ------------------------------------------------------------------ per-robot defaults
class RobotDefaults(_Strict):
    """Targets and speeds that suit one robot (its EE heights, reach and base speed differ)."""

    cruise_speed: float  # m/s, base line tasks
    carry_ee_base: list[float]  # banner/cup: EE in the base frame, arm extended away from the base
    reach_tolerance: float  # m: EE within this of a pick/place target
    base_tolerance: float  # m: base within this of its goal
    phase_timeout_s: float


ROBOT_DEFAULTS: dict[str, RobotDefaults] = {
    # Stretch 3: 0.3 m/s top speed; the arm telescopes sideways (-y of the base) at the lift's height:
    # lift 0.8 m, arm 0.4 m out -> EE about 0.81 m beside the base, 0.91 m up.
    "stretch3": RobotDefaults(cruise_speed=0.2, carry_ee_base=[-0.02, -0.81, 0.91], reach_tolerance=0.05,
                              base_tolerance=0.1, phase_timeout_s=120.0),
    # Ridgeback-UR10: holonomic base up to 1.1 m/s; the arm reaches forward: EE 1.1 m ahead, 1.2 m up.
    "ridgeback_ur10": RobotDefaults(cruise_speed=0.5, carry_ee_base=[1.1, 0.0, 1.2], reach_tolerance=0.05,
                                    base_tolerance=0.1, phase_timeout_s=60.0),
}  # fmt: skip


# ------------------------------------------------------------------ presets
class _Preset(_Strict):
    robot: str | None = None
    id: NonEmptyName | None = None
    hold_s: float = Field(default=0.5, ge=0)
    timeout_s: PositiveFloat | None = None

    def defaults(self, robot: str) -> RobotDefaults:
        return ROBOT_DEFAULTS[robot]

    def timeout(self, robot: str) -> float:
        return self.timeout_s or self.defaults(robot).phase_timeout_s


class CarryPreset(_Preset):
    """banner (E >= B) or cup (B >= E): an EE task in the base frame and a base line to ``goal``."""

    kind: Literal["banner", "cup"]
    goal: Vec2
    cruise_speed: PositiveFloat | None = None
    ee_target: Vec3 | None = Field(default=None, description="EE in the base frame (default: per robot)")
    goal_tolerance: PositiveFloat | None = None
    time_indexed: bool = Field(default=False, description="the base line as a time-indexed path (BaseLineLevel)")
    ee_slack: NonNegativeFloat | None = Field(
        default=None, description="lexicographic slack of the EE level, m per axis and stage (default: the "
                                  "schema's, 0: the hard constraint (2c)); how far a lower level may move the EE "
                                  "off its optimum")

    def expand(self, robot: str) -> list[Phase]:
        d = self.defaults(robot)
        ee = EELevel(name=self.kind, target=self.ee_target or d.carry_ee_base, frame="base",
                     **({"tolerance": self.ee_slack} if self.ee_slack is not None else {}))
        line = BaseLineLevel(name="to_goal", start="here", goal=self.goal, cruise_speed=self.cruise_speed or d.cruise_speed,
                             time_indexed=self.time_indexed)
        levels = [ee, line] if self.kind == "banner" else [line, ee]
        return [Phase(name="carry", levels=levels, complete_when={"to_goal": self.goal_tolerance or d.base_tolerance},
                      hold_s=self.hold_s, event="done", timeout_s=self.timeout(robot))]  # fmt: skip


def _reach_levels(target: Vec3 | ObjectRef, standoff: Vec2 | None, cruise_speed: float) -> list:
    """The EE reach, below a base line to ``standoff`` (its top priority) when one is given."""
    reach = EELevel(name="reach", target=target)
    if standoff is None:
        return [reach]
    return [BaseLineLevel(name="approach", start="here", goal=standoff, cruise_speed=cruise_speed), reach]


def _pick_place_phases(pick: Vec3 | ObjectRef, place: Vec3, tol: float, hold_s: float, timeout: float,
                       suffix: str = "", standoffs: tuple[Vec2 | None, Vec2 | None] = (None, None),
                       cruise_speed: float = 0.0) -> list[Phase]:  # fmt: skip
    """Go and pick (EE at ``pick``: ``picked``), then place (EE at ``place``: ``placed``)."""
    return [
        Phase(name=f"pick{suffix}", levels=_reach_levels(pick, standoffs[0], cruise_speed),
              complete_when={"reach": tol}, hold_s=hold_s, event="picked", timeout_s=timeout),
        Phase(name=f"place{suffix}", levels=_reach_levels(place, standoffs[1], cruise_speed),
              complete_when={"reach": tol}, hold_s=hold_s, event="placed", timeout_s=timeout),
    ]  # fmt: skip


def _return_phase(tol: float, hold_s: float, timeout: float) -> Phase:
    """Bring the base back to where the mission started, arm at home (lower priority): ``done``."""
    return Phase(name="return", levels=[BasePositionLevel(name="return", target="start"),
                                        ArmPostureLevel(name="stow", target="home")],
                 complete_when={"return": tol}, hold_s=hold_s, event="done", timeout_s=timeout)  # fmt: skip


class PickPlacePreset(_Preset):
    """The paper's Fig. 6: pick ``object`` with the EE, place it at ``place``, return to the start."""

    kind: Literal["pick_and_place"]
    object: NonEmptyName | None = Field(default=None, description="world/objects id to pick")
    pick: Vec3 | None = Field(default=None, description="pick point, if no object is given")
    pick_offset: Vec3 = Field(default_factory=lambda: [0.0, 0.0, 0.0], description="EE target relative to the object")
    place: Vec3
    tolerance: PositiveFloat | None = None
    pick_standoff: Vec2 | None = Field(default=None, description="base position to drive to (top priority) for the pick")
    place_standoff: Vec2 | None = Field(default=None, description="base position to drive to for the place")
    cruise_speed: PositiveFloat | None = Field(default=None, description="m/s along the standoff lines")

    @model_validator(mode="after")
    def _one_pick(self) -> PickPlacePreset:
        if (self.object is None) == (self.pick is None):
            raise FieldValueError("object", "give exactly one of object (a world/objects id) and pick (a point)")
        return self

    def expand(self, robot: str) -> list[Phase]:
        d = self.defaults(robot)
        tol = self.tolerance or d.reach_tolerance
        pick = ObjectRef(object=self.object, offset=self.pick_offset) if self.object else self.pick
        standoffs = (self.pick_standoff, self.place_standoff)
        return _pick_place_phases(pick, self.place, tol, self.hold_s, self.timeout(robot), standoffs=standoffs,
                                  cruise_speed=self.cruise_speed or d.cruise_speed) + [
            _return_phase(d.base_tolerance, self.hold_s, self.timeout(robot))
        ]


class Region(_Strict):
    """An axis-aligned box, world frame: ``min`` and ``max`` corners (x, y, z)."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Region:
        for i, axis in enumerate("xyz"):
            if self.min[i] > self.max[i]:
                raise FieldValueError("min", f"min {axis} {self.min[i]} is above max {axis} {self.max[i]}")
        return self

    def draw(self, rng: np.random.Generator) -> list[float]:
        return [round(float(v), 4) for v in rng.uniform(self.min, self.max)]


class RandomPickPlacePreset(_Preset):
    """``cycles`` pick-and-place cycles with pick and place points drawn (seeded) in their regions."""

    kind: Literal["random_pick_and_place"]
    seed: int = Field(ge=0)
    cycles: int = Field(default=1, ge=1, le=50)
    pick_region: Region
    place_region: Region
    tolerance: PositiveFloat | None = None

    def draw(self) -> list[tuple[list[float], list[float]]]:
        """The (pick, place) points, the same for the same seed."""
        rng = np.random.default_rng(self.seed)
        return [(self.pick_region.draw(rng), self.place_region.draw(rng)) for _ in range(self.cycles)]

    def expand(self, robot: str) -> list[Phase]:
        d = self.defaults(robot)
        tol = self.tolerance or d.reach_tolerance
        phases: list[Phase] = []
        for i, (pick, place) in enumerate(self.draw()):
            phases += _pick_place_phases(pick, place, tol, self.hold_s, self.timeout(robot), suffix=f"_{i + 1}")
        return phases + [_return_phase(d.base_tolerance, self.hold_s, self.timeout(robot))]


class PhasesSpec(_Strict):
    """A mission written out phase by phase."""

    kind: Literal["phases"]
    robot: str | None = None
    id: NonEmptyName | None = None
    phases: Annotated[list[Phase], Field(min_length=1)]

    def expand(self, robot: str) -> list[Phase]:
        return list(self.phases)


MissionSpec = Annotated[
    Union[CarryPreset, PickPlacePreset, RandomPickPlacePreset, PhasesSpec], Field(discriminator="kind")
]
MISSION_KINDS = ("banner", "cup", "pick_and_place", "random_pick_and_place", "phases")


class _Wrapper(_Strict):
    mission: MissionSpec


def _field_path(loc: tuple, data: Any) -> list[str]:
    """``loc`` without pydantic's union tags, found by walking the input along it: at a mapping, its
    ``kind`` (once) and names that cannot be fields (``ObjectRef``, ``list[float]``...) are tags."""
    path: list[str] = []
    node, tag_done = data, False
    for part in loc:
        if isinstance(node, dict):
            if not tag_done and isinstance(part, str) and part == node.get("kind"):
                tag_done = True
                continue
            if isinstance(part, str) and part not in node and (part[:1].isupper() or not part.isidentifier()):
                continue
            path.append(str(part))
            node, tag_done = node.get(part), False
        elif isinstance(node, list) and isinstance(part, int):
            path.append(str(part))
            node, tag_done = (node[part] if 0 <= part < len(node) else None), False
        elif isinstance(part, int) or node is None:
            path.append(str(part))
    return path


def _validation_message(exc: ValidationError, data: Any) -> str:
    err = exc.errors(include_url=False)[0]
    loc = _field_path(tuple(err["loc"])[1:], data)  # [1:]: the wrapper's "mission"
    cause = (err.get("ctx") or {}).get("error")
    if isinstance(cause, FieldValueError):
        loc.append(cause.field)
        msg = cause.reason
    else:
        msg = err["msg"]
    if err["type"] in ("union_tag_invalid", "union_tag_not_found"):
        loc.append("kind")
    return f"{'.'.join(loc) or '<mission>'}: {msg}"


def expand_mission(data: dict[str, Any], *, source: str, robot: str | None = None, mission_id: str | None = None) -> Mission:
    """Validate a mission mapping and expand it into a :class:`Mission`; :class:`MissionError` names the field.

    ``robot``: the scene's robot (the mission's own ``robot``, if given, must agree).
    """
    if not isinstance(data, dict):
        raise MissionError(f"{source}: a mission must be a mapping, got {type(data).__name__}")
    if "kind" not in data:
        raise MissionError(f"{source}: kind: missing (one of {', '.join(MISSION_KINDS)})")
    try:
        spec = _Wrapper.model_validate({"mission": data}).mission
    except ValidationError as exc:
        raise MissionError(f"{source}: {_validation_message(exc, data)}") from None
    name = robot or spec.robot
    if name is None:
        raise MissionError(f"{source}: robot: missing (stretch3 | ridgeback_ur10), and no scene robot section gives it")
    if spec.robot is not None and robot is not None and spec.robot != robot:
        raise MissionError(f"{source}: robot: the mission is for {spec.robot}, the scene's robot is {robot}")
    if name not in robots.ROBOT_NAMES:
        raise MissionError(f"{source}: robot: unknown robot {name!r}; known: {', '.join(robots.ROBOT_NAMES)}")
    drawn = []
    if isinstance(spec, RandomPickPlacePreset):
        drawn = [f"cycle {i + 1}: pick {p}, place {q}" for i, (p, q) in enumerate(spec.draw())]
    try:
        phases = spec.expand(name)
        return Mission(id=spec.id or mission_id or Path(source).stem, robot=name, phases=phases, drawn=drawn)
    except (ValidationError, FieldValueError) as exc:
        raise MissionError(f"{source}: {exc}") from None


def resolve_mission_file(name_or_path: str | Path) -> Path:
    """A path as given, or a bare name in ``deploy/missions/`` (``.yaml`` optional)."""
    path = Path(name_or_path)
    for candidate in (path, MISSIONS_DIR / path, MISSIONS_DIR / f"{path}.yaml"):
        if candidate.is_file():
            return candidate
    known = ", ".join(sorted(p.stem for p in MISSIONS_DIR.glob("*.yaml"))) or "none"
    raise MissionError(f"mission {str(name_or_path)!r} not found (known missions in {MISSIONS_DIR}: {known})")


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise MissionError(f"{path}: cannot be read as YAML: {exc}") from None
    if isinstance(data, dict) and set(data) == {"mission"}:
        data = data["mission"]
    return data


def load_mission_file(name_or_path: str | Path, robot: str | None = None) -> Mission:
    """The mission of a mission file (``deploy/missions/<name>.yaml`` or a path)."""
    path = resolve_mission_file(name_or_path)
    return expand_mission(_read_yaml(path), source=str(path), robot=robot, mission_id=path.stem)


def mission_from_section(section: dict[str, Any], *, scene: str, robot: str | None) -> Mission:
    """The mission of a scene's ``mission`` section: inline, or ``{file: NAME, ...overrides}``."""
    if not isinstance(section, dict):
        raise MissionError(f"scene {scene}: mission: must be a mapping")
    if "file" in section:
        overrides = {k: v for k, v in section.items() if k != "file"}
        path = resolve_mission_file(section["file"])
        data = _read_yaml(path)
        if not isinstance(data, dict):
            raise MissionError(f"{path}: a mission must be a mapping")
        return expand_mission({**data, **overrides}, source=f"scene {scene} (mission file {path.name})", robot=robot,
                              mission_id=Path(scene).stem)  # fmt: skip
    return expand_mission(section, source=f"scene {scene}: mission", robot=robot, mission_id=Path(scene).stem)
