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
     "dynamic": {"object": "intruder", "appear_at_step": 20, "position": [x, y, z]}}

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
"""

from __future__ import annotations

import math
import os
import random
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from energies.validation import ConfigError, JsonReader, Vec3, read_json_file
from studio import paths

FORMAT = "omniguide.scene"
VERSION = 1
ASSET_URDF_DIR = Path(__file__).resolve().parent / "assets" / "urdf"

Role = Literal["obstacle", "furniture", "candidate", "target", "articulated"]
Shape = Literal["box", "cylinder", "sphere", "urdf"]
TaskKind = Literal["pick", "drawer", "reach"]
ROLES = ("obstacle", "furniture", "candidate", "target", "articulated")
SHAPES = ("box", "cylinder", "sphere", "urdf")
STATIC_ROLES = ("obstacle", "furniture", "articulated")
Colour = tuple[float, float, float, float]


@dataclass(frozen=True)
class SceneObject:
    name: str
    shape: Shape
    position: Vec3
    role: Role
    yaw: float = 0.0
    size: Vec3 = (0.05, 0.05, 0.05)  # box edges
    radius: float = 0.03  # cylinder, sphere
    height: float = 0.1  # cylinder
    urdf: str = ""
    scale: float = 1.0
    colour: Colour = (0.6, 0.6, 0.6, 1.0)
    mass: float = 0.0  # 0: fixed in the world

    @property
    def colour_name(self) -> str:
        return self.name.split("_")[0]


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking from `position` at `target` with z up; fov is vertical."""

    name: str
    position: Vec3
    target: Vec3
    fov_deg: float = 60.0
    width: int = 320
    height: int = 240
    near: float = 0.05
    far: float = 3.0


@dataclass(frozen=True)
class Task:
    kind: TaskKind
    instruction: str
    target: str
    lift: float = 0.05
    drawer: str = "top"
    open_distance: float = 0.08
    tolerance: float = 0.03


@dataclass(frozen=True)
class Placement:
    object: str
    x: tuple[float, float]
    y: tuple[float, float]
    yaw: tuple[float, float] = (0.0, 0.0)
    relative_to: str = ""  # x and y are offsets from this object's (already drawn) position


@dataclass(frozen=True)
class Dynamic:
    """An obstacle that is out of the scene until `appear_at_step` control steps have passed."""

    object: str
    appear_at_step: int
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

    def randomised(self, seed: int) -> Scene:
        """The scene with placements drawn uniformly and the target drawn from `target_from`."""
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


def _read_object(r: JsonReader) -> SceneObject:
    r.unknown(
        {
            "name",
            "shape",
            "position",
            "role",
            "yaw",
            "size",
            "radius",
            "height",
            "urdf",
            "scale",
            "colour",
            "mass",
        }
    )
    shape = r.choice("shape", SHAPES)
    obj = SceneObject(
        name=r.text("name"),
        shape=shape,
        position=r.vec3("position"),
        role=r.choice("role", ROLES),
        yaw=r.number("yaw", 0.0),
        size=r.vec3("size", [0.05, 0.05, 0.05]),
        radius=r.number("radius", 0.03, positive=True),
        height=r.number("height", 0.1, positive=True),
        urdf=r.text("urdf") if shape == "urdf" else "",
        scale=r.number("scale", 1.0, positive=True),
        colour=_colour(r, "colour", [0.6, 0.6, 0.6, 1.0]),
        mass=r.number("mass", 0.0, minimum=0.0),
    )
    if any(s <= 0 for s in obj.size):
        r.fail(f"{r.where}.size", "must be three edge lengths > 0 (metres)", list(obj.size))
    if shape == "urdf":
        resolve_urdf(obj.urdf, f"{r.source}: {r.where}.urdf")
    return obj


def _colour(r: JsonReader, key: str, default: list[float]) -> Colour:
    rgba = r.vector(key, 4, default, form="[r, g, b, a] with each in [0, 1]")
    if not all(0.0 <= c <= 1.0 for c in rgba):
        r.fail(f"{r.where}.{key}", "must be [r, g, b, a] with each in [0, 1]", list(rgba))
    return (rgba[0], rgba[1], rgba[2], rgba[3])


def resolve_urdf(reference: str, where: str = "urdf") -> str:
    """'pybullet:<path>' or 'studio:<file>' -> an existing file path."""
    if reference.startswith("pybullet:"):
        import pybullet_data

        path = Path(pybullet_data.getDataPath()) / reference.removeprefix("pybullet:")
    elif reference.startswith("studio:"):
        path = ASSET_URDF_DIR / reference.removeprefix("studio:")
    else:
        raise ConfigError(f"{where}: must start with 'pybullet:' or 'studio:', got {reference!r}")
    if not path.is_file():
        raise ConfigError(f"{where}: no such URDF {reference!r} ({path})")
    return str(path)


def _range(r: JsonReader, key: str, default: list[float] | None = None) -> tuple[float, float]:
    lo, hi = r.vector(key, 2, default if default is not None else ..., form="[low, high]")
    if hi < lo:
        r.fail(f"{r.where}.{key}", "must be [low, high] with low <= high", [lo, hi])
    return (lo, hi)


def from_json(data: object, source: str = "<scene>") -> Scene:
    top = JsonReader(data, "", source)
    if top.raw("format", None) != FORMAT:
        top.fail("format", f"must be {FORMAT!r}", top.raw("format", None))
    version = top.raw("version", None)
    if not isinstance(version, int) or isinstance(version, bool) or version != VERSION:
        top.fail("version", f"this build reads version {VERSION}", version)
    top.unknown(
        {
            "format",
            "version",
            "name",
            "table",
            "robot",
            "objects",
            "cameras",
            "task",
            "randomise",
            "dynamic",
        }
    )
    table = JsonReader(top.raw("table", {}), "table", source)
    table.unknown({"centre", "size", "colour"})
    robot = JsonReader(top.raw("robot", {}), "robot", source)
    robot.unknown({"position", "yaw", "start_q", "gripper"})
    objects = tuple(_read_object(o) for o in top.objects("objects"))
    names = [o.name for o in objects]
    for i, name in enumerate(names):
        if name in names[:i]:
            top.fail(f"objects[{i}].name", "must be unique among the objects", name)
    cameras = []
    for c in top.objects("cameras"):
        c.unknown({"name", "position", "target", "fov_deg", "width", "height", "near", "far"})
        camera = Camera(
            name=c.text("name"),
            position=c.vec3("position"),
            target=c.vec3("target"),
            fov_deg=c.number("fov_deg", 60.0, positive=True),
            width=c.integer("width", 320, minimum=8),
            height=c.integer("height", 240, minimum=8),
            near=c.number("near", 0.05, positive=True),
            far=c.number("far", 3.0, positive=True),
        )
        if camera.far <= camera.near or camera.fov_deg >= 180:
            c.fail(c.where, "needs far > near and fov_deg < 180", [camera.near, camera.far])
        if math.dist(camera.position, camera.target) < 1e-6:
            c.fail(f"{c.where}.target", "must differ from the camera position", list(camera.target))
        cameras.append(camera)
    t = JsonReader(top.raw("task"), "task", source)
    t.unknown({"kind", "instruction", "target", "lift", "drawer", "open_distance", "tolerance"})
    task = Task(
        kind=t.choice("kind", ("pick", "drawer", "reach")),
        instruction=t.text("instruction"),
        target=t.text("target"),
        lift=t.number("lift", 0.05, positive=True),
        drawer=t.choice("drawer", ("top", "bottom"), "top"),
        open_distance=t.number("open_distance", 0.08, positive=True),
        tolerance=t.number("tolerance", 0.03, positive=True),
    )
    if task.target not in names:
        t.fail("task.target", f"must name an object (one of {names})", task.target)
    rand = JsonReader(top.raw("randomise", {}), "randomise", source)
    rand.unknown({"placements", "target_from", "drawer_from"})
    placements: list[Placement] = []
    readers = rand.objects("placements")
    for p in readers:
        p.unknown({"object", "x", "y", "yaw", "relative_to"})
        placement = Placement(
            p.text("object"),
            _range(p, "x"),
            _range(p, "y"),
            _range(p, "yaw", [0, 0]),
            p.text("relative_to") if p.has("relative_to") else "",
        )
        if placement.object not in names:
            p.fail(f"{p.where}.object", f"must name an object (one of {names})", placement.object)
        placements.append(placement)
    for i, (p, placement) in enumerate(zip(readers, placements, strict=True)):
        reference = placement.relative_to
        if not reference:
            continue
        if reference not in names or reference == placement.object:
            p.fail(
                f"{p.where}.relative_to", f"must name another object (one of {names})", reference
            )
        if reference in {q.object for q in placements[i:]}:
            p.fail(
                f"{p.where}.relative_to",
                "must name an object placed by an earlier placement or by none",
                reference,
            )
    target_from = rand.raw("target_from", [])
    if not isinstance(target_from, list) or not all(n in names for n in target_from):
        rand.fail(
            "randomise.target_from", f"must be a list of object names from {names}", target_from
        )
    drawer_from = rand.raw("drawer_from", [])
    if not isinstance(drawer_from, list) or not all(d in ("top", "bottom") for d in drawer_from):
        rand.fail("randomise.drawer_from", "must be a list of 'top' and 'bottom'", drawer_from)
    dynamic = None
    if top.has("dynamic"):
        d = JsonReader(top.raw("dynamic"), "dynamic", source)
        d.unknown({"object", "appear_at_step", "position"})
        dynamic = Dynamic(
            d.text("object"), d.integer("appear_at_step", minimum=0), d.vec3("position")
        )
        if dynamic.object not in names:
            d.fail("dynamic.object", f"must name an object (one of {names})", dynamic.object)
    start_q = robot.vector("start_q", 7, list(Scene.start_q))
    return Scene(
        name=top.text("name"),
        objects=objects,
        cameras=tuple(cameras),
        task=task,
        robot_position=robot.vec3("position", [0.0, 0.0, 0.0]),
        robot_yaw=robot.number("yaw", 0.0),
        start_q=start_q,
        start_gripper=robot.number("gripper", 0.04, minimum=0.0),
        table_centre=table.vec3("centre", list(Scene.table_centre)),
        table_size=table.vec3("size", list(Scene.table_size)),
        table_colour=_colour(table, "colour", list(Scene.table_colour)),
        placements=tuple(placements),
        target_from=tuple(target_from),
        drawer_from=tuple(drawer_from),
        dynamic=dynamic,
        source=source,
    )


def load(path: str | os.PathLike[str]) -> Scene:
    return from_json(read_json_file(path), str(path))


GUIDANCE_SUFFIX = ".guidance.json"  # a guidance config saved beside its scene, not a scene


def shipped_scenes() -> list[str]:
    """The scene names: the user's scenes folder's and the shipped ones (studio.paths)."""
    return paths.names("scenes", ".json", exclude=GUIDANCE_SUFFIX)


def load_named(name: str, seed: int | None = None) -> Scene:
    """A scene by name (NAME.json in the user's scenes folder, else the shipped scenes/),
    randomised by `seed` when given."""
    path = paths.find("scenes", f"{name}.json") if name in shipped_scenes() else None
    if path is None:
        raise ConfigError(f"no scene {name!r}; shipped scenes are {shipped_scenes()}")
    scene = load(path)
    return scene if seed is None else scene.randomised(seed)
