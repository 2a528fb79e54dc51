"""The room and its furniture: a fixed, hand-designed layout of simple primitives.

World frame of the synthetic scene: metres, z up, the floor at z = 0; the room is the axis-aligned
box ``ROOM_LO .. ROOM_HI`` (5 x 4 x 2.6 m) centred on the origin in x and y. Every primitive names a
material (see :mod:`dfnet.data.synthetic.materials`). Boxes may be turned about the vertical axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

ROOM_LO = (-2.5, -2.0, 0.0)
"""Room corner with the smallest coordinates (x, y, z), metres."""
ROOM_HI = (2.5, 2.0, 2.6)
"""Room corner with the largest coordinates (x, y, z), metres."""

WALL_MATERIALS = ("wall_west", "wall_east", "wall_south", "wall_north", "floor", "ceiling")
"""Materials of the room faces x=lo, x=hi, y=lo, y=hi, z=lo (floor), z=hi (ceiling)."""

LIGHTS = ((-0.9, 0.1, 2.45, 1.6), (1.3, -0.3, 2.45, 1.3))
"""Point lights under the ceiling: (x, y, z, intensity)."""


@dataclass(frozen=True)
class Box:
    center: tuple[float, float, float]
    """Centre (x, y, z) in metres."""
    half: tuple[float, float, float]
    """Half extents along the box's own axes, metres."""
    material: str
    """Material name."""
    yaw_deg: float = 0.0
    """Rotation about the world z axis, degrees."""


@dataclass(frozen=True)
class Cylinder:
    center_xy: tuple[float, float]
    """Axis position (x, y), metres; the axis is vertical."""
    radius: float
    """Radius, metres."""
    z0: float
    """Bottom height, metres."""
    z1: float
    """Top height, metres."""
    material: str
    """Material name."""


@dataclass(frozen=True)
class Sphere:
    center: tuple[float, float, float]
    """Centre (x, y, z), metres."""
    radius: float
    """Radius, metres."""
    material: str
    """Material name."""


Primitive = Box | Cylinder | Sphere


def _table(cx: float, cy: float, yaw_deg: float, hx: float, hy: float, height: float) -> list[Box]:
    top = Box((cx, cy, height - 0.025), (hx, hy, 0.025), "table_top", yaw_deg)
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    legs = []
    for sx in (-1, 1):
        for sy in (-1, 1):
            lx, ly = sx * (hx - 0.06), sy * (hy - 0.06)
            x, y = cx + c * lx - s * ly, cy + s * lx + c * ly
            legs.append(Box((x, y, (height - 0.05) / 2), (0.025, 0.025, (height - 0.05) / 2), "table_leg", yaw_deg))
    return [top, *legs]


def default_layout() -> tuple[Primitive, ...]:
    """The furniture of the embedded room. Cameras move in |x| < 1.7, |y| < 1.4, 1.1 < z < 1.8: nothing is there."""
    objects: list[Primitive] = [
        # north wall: a sideboard with a screen on it
        Box((-1.1, 1.72, 0.42), (0.75, 0.26, 0.42), "cabinet"),
        Box((-1.1, 1.86, 1.17), (0.48, 0.03, 0.28), "screen"),
        Box((-1.1, 1.80, 0.86), (0.12, 0.08, 0.02), "dark_plastic"),
        # west wall: a bookshelf
        Box((-2.28, -0.55, 0.95), (0.2, 0.55, 0.95), "bookshelf"),
        # east wall: a sofa (seat, back, arms)
        Box((2.08, 0.25, 0.22), (0.36, 0.95, 0.22), "sofa"),
        Box((2.38, 0.25, 0.55), (0.1, 0.95, 0.55), "sofa"),
        Box((2.08, -0.78, 0.32), (0.36, 0.08, 0.32), "sofa"),
        Box((2.08, 1.28, 0.32), (0.36, 0.08, 0.32), "sofa"),
        # a plant in a pot (south-east corner), a bin and a pillar
        Cylinder((1.95, -1.5), 0.2, 0.0, 0.42, "pot"),
        Sphere((1.95, -1.5, 0.78), 0.38, "foliage"),
        Cylinder((-1.95, -1.55), 0.17, 0.0, 0.5, "bin"),
        Cylinder((1.85, 1.6), 0.14, 0.0, 2.6, "pillar"),
        # a globe on the table, a box on the floor
        Sphere((0.55, -1.35, 0.92), 0.16, "globe"),
        Box((-0.2, 1.55, 0.2), (0.22, 0.18, 0.2), "crate", 25.0),
    ]
    objects += _table(0.55, -1.35, 12.0, 0.6, 0.38, 0.76)
    return tuple(objects)
