"""Scene files: a tabletop, the Panda, objects, RGB-D cameras, a task, and what a seed randomises.

    {"format": "omniguide.scene", "version": 1, "name": "tabletop",
     "table": {"centre": [0.5, 0.0, -0.02], "size": [1.0, 1.2, 0.04], "colour": [r, g, b, a]},
     "robot": {"position": [0, 0, 0], "yaw": 0.0, "start_q": [7 radians], "gripper": 0.04},
     "objects": [{"name": "red_cube", "shape": "box", "size": [0.05, 0.05, 0.05],
                  "position": [x, y, z], "yaw": 0.0, "colour": [r, g, b, a], "role": "candidate",
                  "mass": 0.1},
                 {"name": "post", "shape": "cylinder", "radius": 0.03, "height": 0.3, ...},
                 {"name": "ball", "shape": "sphere", "radius": 0.03, ...},
                 {"name": "cabinet", "shape": "urdf", "urdf": "studio:two_drawer_cabinet.urdf",
                  "scale": 1.0, ...}],
     "cameras": [{"name": "left", "position": [x, y, z], "target": [x, y, z], "fov_deg": 60,
                  "width": 320, "height": 240, "near": 0.05, "far": 3.0}],
     "task": {"kind": "pick", "instruction": "pick up the {colour} cube", "target": "red_cube",
              "lift": 0.05},
     "randomise": {"placements": [{"object": "red_cube", "x": [lo, hi], "y": [lo, hi],
                                   "yaw": [lo, hi]},
                                  {"object": "post", "relative_to": "red_cube",
                                   "x": [lo, hi], "y": [lo, hi]}],
                   "target_from": ["red_cube", "blue_cube"], "drawer_from": ["top", "bottom"]},
     "dynamic": {"object": "intruder", "appear_at_step": 20, "position": [x, y, z]},
     "generator": {...}}

Roles: obstacle (static clutter the robot must not touch), furniture (static, also counted for
safety), candidate (a graspable object an instruction may name), target (the named one), articulated
(drawers). Static bodies are every obstacle and furniture, the table and articulated bodies' frames.
Tasks: pick (target lifted by `lift` metres), drawer (drawer `drawer` of the target opened by
`open_distance`), reach (end effector within `tolerance` of the target's position).
URDFs: "pybullet:<path>" from pybullet_data, "studio:<file>" from studio/assets/urdf.
Instructions may hold {colour} (the target's name up to its first '_') and {drawer}.
Positions are metres in the world frame (z up, table top at z = 0); yaw in radians about z.
A placement with `relative_to` draws x and y as offsets from that object's position after the
placements before it (so clutter keeps its distance to a randomised target); yaw stays absolute.
A dynamic object with a placement appears at the placement's x and y and the dynamic block's z.
A scene with a "generator" is a family (studio.sim.scene_family): each seed draws the target's place
and a new set of obstacles and distractor cubes around it; `load_named` keeps only layouts the
obstacle-aware expert solves (studio.sim.families).
"""

from __future__ import annotations

import math
import os
import random
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any, Literal

from annotated_types import Ge, Le, Len
from pydantic import Strict
from pydantic.types import AllowInfNan

from energies.validation import (
    NOTHING,
    ConfigError,
    Count,
    FieldError,
    Form,
    NonNegative,
    Number,
    OneOf,
    Positive,
    Range,
    Text,
    Vec3,
    check_ordered,
    dump,
    envelope,
    read,
    read_envelope,
    read_json_file,
)
from studio import paths
from studio.sim.scene_family import Generator, KeptDraws, draw

FORMAT = "omniguide.scene"
VERSION = 1
ASSET_URDF_DIR = Path(__file__).resolve().parents[1] / "assets" / "urdf"  # studio/assets

Role = Literal["obstacle", "furniture", "candidate", "target", "articulated"]
Shape = Literal["box", "cylinder", "sphere", "urdf"]
TaskKind = Literal["pick", "drawer", "reach"]
ROLES = ("obstacle", "furniture", "candidate", "target", "articulated")
SHAPES = ("box", "cylinder", "sphere", "urdf")
STATIC_ROLES = ("obstacle", "furniture", "articulated")
DRAWERS = ("top", "bottom")

# The file's schema is the dataclasses below (and SceneFile, the file's layout of a Scene):
# their annotations are what `load` checks, their check() methods what a type cannot say.
_Unit = Annotated[float, Strict(), AllowInfNan(False), Ge(0.0), Le(1.0)]
Colour = Annotated[tuple[_Unit, _Unit, _Unit, _Unit], Form("[r, g, b, a] with each in [0, 1]")]
Drawer = Annotated[str, OneOf(DRAWERS)]
Pixels = Annotated[int, Strict(), Ge(8)]


@dataclass(frozen=True)
class SceneObject:
    name: Text
    shape: Shape
    position: Vec3
    role: Role
    yaw: Number = 0.0
    size: Vec3 = (0.05, 0.05, 0.05)  # box edges
    radius: Positive = 0.03  # cylinder, sphere
    height: Positive = 0.1  # cylinder
    urdf: Text = ""  # shape urdf: "pybullet:<path>" or "studio:<file>"
    scale: Positive = 1.0
    colour: Colour = (0.6, 0.6, 0.6, 1.0)
    mass: NonNegative = 0.0  # 0: fixed in the world

    @property
    def colour_name(self) -> str:
        return self.name.split("_")[0]

    def check(self) -> None:
        if any(s <= 0 for s in self.size):
            raise FieldError("size", "must be three edge lengths > 0 (metres)", list(self.size))
        if self.shape == "urdf" and not self.urdf:
            raise FieldError("urdf", "is required for shape urdf")
        if self.shape == "urdf":
            problem = _urdf_problem(self.urdf)
            if problem is not None:
                raise FieldError("urdf", *problem)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking from `position` at `target` with z up; fov is vertical."""

    name: Text
    position: Vec3
    target: Vec3
    fov_deg: Positive = 60.0
    width: Pixels = 320
    height: Pixels = 240
    near: Positive = 0.05
    far: Positive = 3.0

    def check(self) -> None:
        if self.far <= self.near or self.fov_deg >= 180:
            raise FieldError("", "needs far > near and fov_deg < 180", [self.near, self.far])
        if math.dist(self.position, self.target) < 1e-6:
            raise FieldError("target", "must differ from the camera position", list(self.target))


@dataclass(frozen=True)
class Task:
    kind: TaskKind
    instruction: Text
    target: Text
    lift: Positive = 0.05
    drawer: Drawer = "top"
    open_distance: Positive = 0.08
    tolerance: Positive = 0.03


@dataclass(frozen=True)
class Placement:
    object: Text
    x: Range
    y: Range
    yaw: Range = (0.0, 0.0)
    relative_to: Text = ""  # x and y are offsets from this object's (already drawn) position

    def check(self) -> None:
        for key in ("x", "y", "yaw"):
            check_ordered(key, getattr(self, key))


@dataclass(frozen=True)
class Dynamic:
    """An obstacle that is out of the scene until `appear_at_step` control steps have passed."""

    object: Text
    appear_at_step: Count
    position: Vec3


@dataclass(frozen=True)
class Scene:
    name: str
    objects: tuple[SceneObject, ...]
    cameras: tuple[Camera, ...]
    task: Task
    robot_position: Vec3 = (0.0, 0.0, 0.0)
    robot_yaw: float = 0.0
    start_q: tuple[float, ...] = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
    start_gripper: float = 0.04
    table_centre: Vec3 = (0.5, 0.0, -0.02)
    table_size: Vec3 = (1.0, 1.2, 0.04)
    table_colour: Colour = (0.55, 0.42, 0.3, 1.0)
    placements: tuple[Placement, ...] = ()
    target_from: tuple[str, ...] = ()
    drawer_from: tuple[str, ...] = ()
    dynamic: Dynamic | None = None
    generator: Generator | None = None
    kept: KeptDraws | None = None
    source: str = "<scene>"

    def object(self, name: str) -> SceneObject:
        for obj in self.objects:
            if obj.name == name:
                return obj
        raise KeyError(f"{self.source}: no object named {name!r}")

    @property
    def target(self) -> SceneObject:
        return self.object(self.task.target)

    def candidates(self) -> tuple[SceneObject, ...]:
        return tuple(o for o in self.objects if o.role in ("candidate", "target"))

    def randomised(self, seed: int, attempt: int = 0) -> Scene:
        """The scene with placements drawn uniformly and the target drawn from `target_from`;
        a family's layout for (seed, attempt) from its generator."""
        if self.generator is not None:
            return self._drawn(seed, attempt)
        rng = random.Random(seed)
        moved = {o.name: o for o in self.objects}
        for p in self.placements:
            obj = moved[p.object]
            x0, y0 = moved[p.relative_to].position[:2] if p.relative_to else (0.0, 0.0)
            x = x0 + rng.uniform(*p.x)
            y = y0 + rng.uniform(*p.y)
            moved[p.object] = replace(
                obj, position=(x, y, obj.position[2]), yaw=rng.uniform(*p.yaw)
            )
        dynamic = self.dynamic
        if dynamic is not None and any(p.object == dynamic.object for p in self.placements):
            # A placed dynamic obstacle appears where its placement put it (at its own height).
            x, y, _ = moved[dynamic.object].position
            dynamic = replace(dynamic, position=(x, y, dynamic.position[2]))
        task = self.task
        if self.target_from:
            name = rng.choice(self.target_from)
            task = replace(task, target=name)
            for other in self.target_from:
                moved[other] = replace(
                    moved[other], role="target" if other == name else "candidate"
                )
        if self.drawer_from:
            task = replace(task, drawer=rng.choice(self.drawer_from))
        instruction = task.instruction.format(
            colour=moved[task.target].colour_name, drawer=task.drawer
        )
        task = replace(task, instruction=instruction)
        objects = tuple(moved[o.name] for o in self.objects)
        return replace(self, objects=objects, task=task, dynamic=dynamic)

    def _drawn(self, seed: int, attempt: int) -> Scene:
        assert self.generator is not None
        target = self.target
        layout = draw(
            self.generator,
            f"{self.name}:{seed}:{attempt}",
            (self.robot_position[0], self.robot_position[1]),
            self.table_centre,
            self.table_size,
            target.position[2],
        )
        placed = replace(
            target,
            name=layout.target_name,
            colour=layout.target_colour,
            position=layout.target_position,
            yaw=layout.target_yaw,
        )
        others = tuple(o for o in self.objects if o.name != target.name)
        drawn = tuple(SceneObject(**kwargs) for kwargs in layout.objects)
        task = replace(self.task, target=placed.name)
        task = replace(task, instruction=task.instruction.format(colour=placed.colour_name))
        return replace(self, objects=(placed, *others, *drawn), task=task)


def _urdf_problem(reference: str) -> tuple[str, Any] | None:
    """(what is wrong, the value to show) for a URDF reference that does not resolve."""
    if not reference.startswith(("pybullet:", "studio:")):
        return "must start with 'pybullet:' or 'studio:'", reference
    path = _urdf_path(reference)
    if not path.is_file():
        return f"no such URDF {reference!r} ({path})", NOTHING
    return None


def _urdf_path(reference: str) -> Path:
    if reference.startswith("pybullet:"):
        import pybullet_data

        return Path(pybullet_data.getDataPath()) / reference.removeprefix("pybullet:")
    return ASSET_URDF_DIR / reference.removeprefix("studio:")


def resolve_urdf(reference: str, where: str = "urdf") -> str:
    """'pybullet:<path>' or 'studio:<file>' -> an existing file path."""
    problem = _urdf_problem(reference)
    if problem is not None:
        expected, got = problem
        raise ConfigError(str(FieldError(where, expected, got)))
    return str(_urdf_path(reference))


@dataclass(frozen=True)
class Table:
    centre: Vec3 = Scene.table_centre
    size: Vec3 = Scene.table_size
    colour: Colour = Scene.table_colour


@dataclass(frozen=True)
class Robot:
    position: Vec3 = Scene.robot_position
    yaw: Number = Scene.robot_yaw
    start_q: Annotated[
        tuple[Number, ...], Len(7, 7), Form("a list of 7 finite numbers (radians)")
    ] = Scene.start_q
    gripper: NonNegative = Scene.start_gripper


@dataclass(frozen=True)
class Randomise:
    placements: tuple[Placement, ...] = ()
    target_from: tuple[Text, ...] = ()
    drawer_from: tuple[Drawer, ...] = ()


@dataclass(frozen=True, kw_only=True)
class SceneFile:
    """The scene file's schema (what follows "format" and "version"): a Scene as the file lays
    it out, with the checks that tie its parts together."""

    name: Text
    table: Table = field(default_factory=Table)
    robot: Robot = field(default_factory=Robot)
    objects: tuple[SceneObject, ...] = ()
    cameras: tuple[Camera, ...] = ()
    task: Task
    randomise: Randomise = field(default_factory=Randomise)
    dynamic: Dynamic | None = None
    generator: Generator | None = None
    kept: KeptDraws | None = None

    def check(self) -> None:
        names = [o.name for o in self.objects]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise FieldError(f"objects[{i}].name", "must be unique among the objects", name)
        one_of = f"(one of {names})"
        if self.task.target not in names:
            raise FieldError("task.target", f"must name an object {one_of}", self.task.target)
        placements = self.randomise.placements
        for i, p in enumerate(placements):
            if p.object not in names:
                where = f"randomise.placements[{i}].object"
                raise FieldError(where, f"must name an object {one_of}", p.object)
        for i, p in enumerate(placements):
            where = f"randomise.placements[{i}].relative_to"
            if p.relative_to and (p.relative_to not in names or p.relative_to == p.object):
                raise FieldError(where, f"must name another object {one_of}", p.relative_to)
            if p.relative_to and p.relative_to in {q.object for q in placements[i:]}:
                expected = "must name an object placed by an earlier placement or by none"
                raise FieldError(where, expected, p.relative_to)
        if not all(n in names for n in self.randomise.target_from):
            expected = f"must be a list of object names from {names}"
            raise FieldError("randomise.target_from", expected, list(self.randomise.target_from))
        if self.dynamic is not None and self.dynamic.object not in names:
            where = "dynamic.object"
            raise FieldError(where, f"must name an object {one_of}", self.dynamic.object)
        if self.generator is not None and (self.randomise != Randomise() or self.dynamic):
            expected = "is a family's: its layouts come from it, not from randomise or dynamic"
            raise FieldError("generator", expected, NOTHING)
        if self.kept is not None and self.generator is None:
            raise FieldError("kept", "is for a family: it needs a generator", NOTHING)


def from_json(data: object, source: str = "<scene>") -> Scene:
    _, body = read_envelope(data, source, FORMAT, (VERSION,))
    file = read(SceneFile, body, source, also_known=("format", "version"))
    return Scene(
        name=file.name,
        objects=file.objects,
        cameras=file.cameras,
        task=file.task,
        robot_position=file.robot.position,
        robot_yaw=file.robot.yaw,
        start_q=file.robot.start_q,
        start_gripper=file.robot.gripper,
        table_centre=file.table.centre,
        table_size=file.table.size,
        table_colour=file.table.colour,
        placements=file.randomise.placements,
        target_from=file.randomise.target_from,
        drawer_from=file.randomise.drawer_from,
        dynamic=file.dynamic,
        generator=file.generator,
        kept=file.kept,
        source=source,
    )


def to_json(scene: Scene) -> dict[str, Any]:
    """The scene file's document for `scene` (from_json(to_json(s), s.source) == s)."""
    file = SceneFile(
        name=scene.name,
        table=Table(scene.table_centre, scene.table_size, scene.table_colour),
        robot=Robot(scene.robot_position, scene.robot_yaw, scene.start_q, scene.start_gripper),
        objects=scene.objects,
        cameras=scene.cameras,
        task=scene.task,
        randomise=Randomise(scene.placements, scene.target_from, scene.drawer_from),
        dynamic=scene.dynamic,
        generator=scene.generator,
        kept=scene.kept,
    )
    return envelope(FORMAT, VERSION, dump(SceneFile, file, omit_defaults=True))


def load(path: str | os.PathLike[str]) -> Scene:
    return from_json(read_json_file(path), str(path))


GUIDANCE_SUFFIX = ".guidance.json"  # a guidance config saved beside its scene, not a scene


def shipped_scenes() -> list[str]:
    """The scene names: the user's scenes folder's and the shipped ones (studio.paths)."""
    return paths.names("scenes", ".json", exclude=GUIDANCE_SUFFIX)


def load_named(name: str, seed: int | None = None) -> Scene:
    """A scene by name (NAME.json in the user's scenes folder, else the shipped scenes/),
    randomised by `seed` when given; a family's seed gives its first layout that the
    obstacle-aware expert solves."""
    path = paths.find("scenes", f"{name}.json") if name in shipped_scenes() else None
    if path is None:
        raise ConfigError(f"no scene {name!r}; shipped scenes are {shipped_scenes()}")
    scene = load(path)
    if seed is None:
        return scene
    if scene.generator is not None:
        # Imported here: the check runs the expert in a World, which is built on this module.
        from studio.sim.families import fair_layout

        return fair_layout(scene, seed)
    return scene.randomised(seed)
