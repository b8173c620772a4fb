"""Scene families: a scene file whose "generator" block draws a new layout for every seed.

    "generator": {
      "target": {"x": [0.45, 0.62], "y": [-0.2, 0.2], "yaw": [-0.8, 0.8]},
      "colours": ["red", "green", "blue", "yellow"],
      "variants": [
        [{"kind": "post", "count": [2, 4], "distance": [0.09, 0.18], "radius": [0.015, 0.03],
          "height": [0.08, 0.28]},
         {"kind": "cube", "count": [1, 2], "distance": [0.15, 0.25]}],
        [{"kind": "pen", "distance": [0.11, 0.15], "height": [0.04, 0.07]}]]}

A seed picks one variant, then draws each entry's `count` objects (an inclusive integer range).
Every range is [low, high], drawn uniformly. Distances are metres from the target's centre in the
table plane; bearings are radians about z measured from the direction towards the robot's base,
so bearing 0 puts an object on the straight line between the robot and the target. Kinds:

    post      upright cylinder (radius, height) at distance and bearing; with "between": true,
              between the target and one distractor cube instead, `distance` then its sideways
              offset from the line joining them
    crate     box (width × width × height) at distance and bearing, any yaw
    wall      box (thickness × length × height) at distance and bearing, its face towards the
              target
    pen       four walls (length 2·distance, height, thickness) around the target, `distance`
              the inner half-width
    platform  a box (width × width × height) the target stands on
    board     a shelf over the target: a board (width deep, length wide, thickness thick) whose
              underside is `height` above the table, on two side walls, open towards the robot
    cube      a distractor cube (a candidate the instruction does not name) at distance and
              bearing

The target and the distractor cubes take distinct colours from `colours`, their names
"<colour>_cube", so the instruction's {colour} names the target. Posts, crates, walls and
distractors are drawn again (up to PLACE_TRIES times) where they would overlap what is already
placed or leave the table; one that still does not fit is left out. Whether a layout is fair is
not decided here: studio.sim.families keeps only layouts the obstacle-aware expert solves, and a
family file may carry those findings as "kept": {"generator_sha256": ..., "draws": [[seed,
attempt], ...]} (written by `omniguide bench families`), valid while the generator is unchanged.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from energies.validation import (
    NOTHING,
    Count,
    FieldError,
    Flag,
    Form,
    Range,
    Text,
    check_ordered,
)

Kind = Literal["post", "crate", "wall", "pen", "platform", "board", "cube"]
CountRange = Annotated[tuple[Count, Count], Form("[low, high], whole numbers >= 0")]

PLACE_TRIES = 30
GAP = 0.015  # m: the least free space kept between footprints of drawn objects
CUBE_EDGE = 0.05
CUBE_MASS = 0.1
GREY = (0.5, 0.5, 0.55, 1.0)
WOOD = (0.6, 0.45, 0.3, 1.0)
COLOURS = {
    "red": (0.85, 0.15, 0.15, 1.0),
    "green": (0.15, 0.7, 0.2, 1.0),
    "blue": (0.15, 0.3, 0.85, 1.0),
    "yellow": (0.9, 0.8, 0.1, 1.0),
    "purple": (0.6, 0.2, 0.7, 1.0),
    "orange": (0.95, 0.5, 0.1, 1.0),
}
FULL_TURN = (-math.pi, math.pi)


@dataclass(frozen=True)
class Draw:
    """One entry of a variant: `count` objects of one kind (see the module's docstring)."""

    kind: Kind
    count: CountRange = (1, 1)
    distance: Range = (0.1, 0.2)
    bearing: Range = FULL_TURN
    radius: Range = (0.02, 0.02)
    height: Range = (0.1, 0.2)
    length: Range = (0.2, 0.3)
    width: Range = (0.05, 0.08)
    thickness: Range = (0.02, 0.02)
    between: Flag = False

    def check(self) -> None:
        for key in ("count", "distance", "bearing", "radius", "height", "length", "width"):
            check_ordered(key, getattr(self, key))
        check_ordered("thickness", self.thickness)
        for key in ("radius", "height", "length", "width", "thickness"):
            if getattr(self, key)[0] <= 0:
                raise FieldError(
                    key, "must be [low, high] with low > 0 (metres)", getattr(self, key)
                )
        if self.between and self.kind != "post":
            raise FieldError("between", "is for kind post only", self.between)


@dataclass(frozen=True)
class TargetRegion:
    x: Range
    y: Range
    yaw: Range = (0.0, 0.0)

    def check(self) -> None:
        for key in ("x", "y", "yaw"):
            check_ordered(key, getattr(self, key))


@dataclass(frozen=True)
class Generator:
    target: TargetRegion
    variants: tuple[tuple[Draw, ...], ...]
    colours: tuple[Text, ...] = ("red", "green", "blue", "yellow")

    def most_cubes(self, variant: int) -> int:
        """The most cubes besides the target that variant `variant` can draw."""
        return sum(d.count[1] for d in self.variants[variant] if d.kind == "cube")

    def check(self) -> None:
        if not self.variants:
            raise FieldError("variants", "must be a non-empty list of lists of draws", [])
        for i, colour in enumerate(self.colours):
            if colour not in COLOURS:
                raise FieldError(f"colours[{i}]", f"must be one of {sorted(COLOURS)}", colour)
        if len(set(self.colours)) != len(self.colours):
            raise FieldError("colours", "must not repeat a colour", list(self.colours))
        for v, variant in enumerate(self.variants):
            cubes = self.most_cubes(v)
            if 1 + cubes > len(self.colours):
                expected = f"needs a colour for the target and each of up to {cubes} cubes"
                raise FieldError(f"variants[{v}]", expected, list(self.colours))
            if any(d.between for d in variant) and cubes == 0:
                expected = "has a post between the target and a cube but no cube"
                raise FieldError(f"variants[{v}]", expected, NOTHING)


@dataclass(frozen=True)
class KeptDraws:
    """Which draw of each seed the expert solved, for the generator whose digest is given."""

    generator_sha256: Text
    draws: tuple[tuple[Count, Count], ...] = ()

    def check(self) -> None:
        seeds = [seed for seed, _ in self.draws]
        if len(set(seeds)) != len(seeds):
            raise FieldError("draws", "must list each seed once", sorted(seeds))


@dataclass
class Layout:
    """What a seed drew: the target's name, colour, position and yaw, and the other objects as
    SceneObject keyword arguments."""

    target_name: str
    target_colour: tuple[float, float, float, float]
    target_position: tuple[float, float, float]
    target_yaw: float
    objects: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class _Footprint:
    x: float
    y: float
    radius: float


def draw(
    generator: Generator,
    seed: str,
    robot_xy: tuple[float, float],
    table_centre: tuple[float, float, float],
    table_size: tuple[float, float, float],
    target_z: float,
) -> Layout:
    """The layout for `seed` (any string: the same string, the same layout)."""
    rng = random.Random(seed)
    region = generator.target
    tx, ty = rng.uniform(*region.x), rng.uniform(*region.y)
    tyaw = rng.uniform(*region.yaw)
    variant = generator.variants[rng.randrange(len(generator.variants))]
    counts = [rng.randint(*d.count) for d in variant]
    cubes = sum(n for d, n in zip(variant, counts, strict=True) if d.kind == "cube")
    colours = rng.sample(list(generator.colours), 1 + cubes)
    towards_robot = math.atan2(robot_xy[1] - ty, robot_xy[0] - tx)
    top = table_centre[2] + table_size[2] / 2
    half_x, half_y = table_size[0] / 2 - 0.03, table_size[1] / 2 - 0.03

    objects: list[dict[str, Any]] = []
    taken = [_Footprint(tx, ty, CUBE_EDGE * 0.75)]
    cube_xy: list[tuple[float, float]] = []
    raise_target = 0.0

    def fits(x: float, y: float, radius: float) -> bool:
        on_table = (
            abs(x - table_centre[0]) <= half_x - radius
            and abs(y - table_centre[1]) <= half_y - radius
        )
        clear_of_robot = math.dist((x, y), robot_xy) >= 0.22 + radius
        apart = all(math.dist((x, y), (f.x, f.y)) >= f.radius + radius + GAP for f in taken)
        return on_table and clear_of_robot and apart

    def around(d: Draw) -> tuple[float, float]:
        r, b = rng.uniform(*d.distance), towards_robot + rng.uniform(*d.bearing)
        return tx + r * math.cos(b), ty + r * math.sin(b)

    def box(
        name: str, size, x: float, y: float, z: float, yaw: float, colour=GREY, role="obstacle"
    ):
        objects.append(
            {"name": name, "shape": "box", "size": tuple(size), "position": (x, y, z),
             "yaw": yaw, "colour": colour, "role": role}
        )  # fmt: skip

    # Cubes first: posts "between" need them.
    order = sorted(range(len(variant)), key=lambda i: variant[i].kind != "cube")
    for i in order:
        d, n = variant[i], counts[i]
        for k in range(n):
            name = f"{d.kind}_{i}_{k}"
            if d.kind == "pen":
                inner, h = rng.uniform(*d.distance), rng.uniform(*d.height)
                t = rng.uniform(*d.thickness)
                yaw = towards_robot + rng.uniform(*d.bearing)
                c, s = math.cos(yaw), math.sin(yaw)
                for side, (ax, ay) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
                    off = inner + t / 2
                    x, y = tx + off * (ax * c - ay * s), ty + off * (ax * s + ay * c)
                    length = 2 * inner + 2 * t
                    wall_yaw = yaw if ax else yaw + math.pi / 2
                    box(f"{name}_{side}", (t, length, h), x, y, top + h / 2, wall_yaw)
                taken.append(_Footprint(tx, ty, inner + t))
            elif d.kind == "platform":
                w, h = rng.uniform(*d.width), rng.uniform(*d.height)
                box(name, (w, w, h), tx, ty, top + h / 2, tyaw, WOOD, "furniture")
                raise_target = max(raise_target, h)
            elif d.kind == "board":
                depth, span = rng.uniform(*d.width), rng.uniform(*d.length)
                under, t = rng.uniform(*d.height), rng.uniform(*d.thickness)
                yaw = towards_robot + math.pi  # local x points away from the robot
                c, s = math.cos(yaw), math.sin(yaw)
                box(f"{name}_top", (depth, span, t), tx, ty, top + under + t / 2, yaw, WOOD,
                    "furniture")  # fmt: skip
                for side in (1, -1):
                    off = span / 2 + t / 2
                    x, y = tx - side * off * s, ty + side * off * c
                    box(f"{name}_side{side:+d}", (depth, t, under), x, y, top + under / 2, yaw,
                        WOOD, "furniture")  # fmt: skip
                taken.append(_Footprint(tx, ty, span / 2 + t))
            else:
                _place_one(d, name, rng, fits, around, taken, objects, cube_xy, (tx, ty), top,
                           colours, box)  # fmt: skip
    z = target_z + raise_target
    return Layout(
        target_name=f"{colours[0]}_cube",
        target_colour=COLOURS[colours[0]],
        target_position=(tx, ty, z),
        target_yaw=tyaw,
        objects=objects,
    )


def _place_one(d, name, rng, fits, around, taken, objects, cube_xy, target_xy, top, colours, box):
    """A post, crate, wall or distractor cube, drawn until it fits (or left out)."""
    for _ in range(PLACE_TRIES):
        if d.kind == "post":
            radius, h = rng.uniform(*d.radius), rng.uniform(*d.height)
            if d.between:
                cx, cy = rng.choice(cube_xy)
                along, side = rng.uniform(0.4, 0.6), rng.uniform(*d.distance)
                dx, dy = cx - target_xy[0], cy - target_xy[1]
                norm = math.hypot(dx, dy) or 1.0
                x = target_xy[0] + along * dx - side * dy / norm
                y = target_xy[1] + along * dy + side * dx / norm
            else:
                x, y = around(d)
            if fits(x, y, radius):
                objects.append(
                    {"name": name, "shape": "cylinder", "radius": radius, "height": h,
                     "position": (x, y, top + h / 2), "colour": GREY, "role": "obstacle"}
                )  # fmt: skip
                taken.append(_Footprint(x, y, radius))
                return
        elif d.kind == "crate":
            w, h = rng.uniform(*d.width), rng.uniform(*d.height)
            x, y = around(d)
            if fits(x, y, w * 0.71):
                box(name, (w, w, h), x, y, top + h / 2, rng.uniform(*FULL_TURN))
                taken.append(_Footprint(x, y, w * 0.71))
                return
        elif d.kind == "wall":
            length, h, t = rng.uniform(*d.length), rng.uniform(*d.height), rng.uniform(*d.thickness)
            x, y = around(d)
            # The wall's face towards the target: its thin axis along the line to the target.
            yaw = math.atan2(y - target_xy[1], x - target_xy[0])
            # A long wall is checked as a chain of discs along its length.
            c, s = -math.sin(yaw), math.cos(yaw)
            steps = max(2, math.ceil(length / 0.05))
            discs = [
                (x + c * u, y + s * u)
                for u in (length * (j / (steps - 1) - 0.5) for j in range(steps))
            ]
            if all(fits(px, py, t) for px, py in discs):
                box(name, (t, length, h), x, y, top + h / 2, yaw)
                taken.extend(_Footprint(px, py, t) for px, py in discs)
                return
        else:  # cube
            x, y = around(d)
            if fits(x, y, CUBE_EDGE * 0.75):
                colour = colours[1 + len(cube_xy)]
                objects.append(
                    {"name": f"{colour}_cube", "shape": "box",
                     "size": (CUBE_EDGE, CUBE_EDGE, CUBE_EDGE),
                     "position": (x, y, top + CUBE_EDGE / 2), "yaw": rng.uniform(*FULL_TURN),
                     "colour": COLOURS[colour], "role": "candidate", "mass": CUBE_MASS}
                )  # fmt: skip
                taken.append(_Footprint(x, y, CUBE_EDGE * 0.75))
                cube_xy.append((x, y))
                return
