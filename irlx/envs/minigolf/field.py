"""The mini-golf field file (TOML): grid, wall segments, holes, tee and physics constants.

This module owns the format. A field is read once with :func:`load_field` (or
:func:`parse_field` for text), validated, and returned as a frozen :class:`Field`; every
problem is a :class:`~irlx.errors.FieldError` whose message names the file and the key.

Coordinates are in cell units: the field is the box ``[0, width] x [0, height]`` and cell
``(i, j)`` is the unit square ``[i, i+1) x [j, j+1)`` with centre ``(i + 0.5, j + 0.5)``.

Keys (required unless a default is given; any other key is an error; docs/algorithm.md
describes the format with the reasons for each default)::

    [grid]      width, height                     positive integers (cells)
    [physics]   friction                          > 0, uniform deceleration (cells / s^2)
                speeds                            exactly 6, positive, increasing (cells / s)
                sink_speed                        > 0, fastest speed at which a ball drops in
                speed_noise = 0.04                >= 0, relative std of the hit speed (0.04 = 4 %)
                direction_noise_deg = 1.5         >= 0, std of the hit direction (degrees)
                noise_samples = 16                positive integer, seeded draws per shot
                ball_radius                       in (0, 0.5), collision distance to walls
                max_bounces                       positive integer
    [features]  hole_scale (optional)             > 0; hole features 1 - exp(-d / hole_scale)
                                                  over their maximum; absent: plain distance
    [experts]   sunk_ball = "reset"               "absorbing": the hole experts plan as if a sunk
                                                  ball stayed in its hole (they play, and their
                                                  demonstrations are drawn, in the model, where it
                                                  returns to the tee); "reset": they plan in the model
    [tee]       start, end                        [x, y] points strictly inside the field
    [[walls]]   one or more: start, end, name (optional)    one feature each
    [[holes]]   one or more: center, radius (>= sqrt(1/2)), name (optional)    one feature each
"""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from irlx.errors import FieldError

N_SPEEDS = 6

#: Shot-noise defaults of the paper's field (its Sec. IV-B gives no figures; docs/algorithm.md).
DEFAULT_SPEED_NOISE = 0.04
DEFAULT_DIRECTION_NOISE_DEG = 1.5
DEFAULT_NOISE_SAMPLES = 16

_TOP_KEYS = {"grid", "physics", "features", "experts", "tee", "walls", "holes"}
_GRID_KEYS = {"width", "height"}
_PHYSICS_KEYS = {
    "friction",
    "speeds",
    "sink_speed",
    "speed_noise",
    "direction_noise_deg",
    "noise_samples",
    "ball_radius",
    "max_bounces",
}
_PHYSICS_DEFAULTS = {
    "speed_noise": DEFAULT_SPEED_NOISE,
    "direction_noise_deg": DEFAULT_DIRECTION_NOISE_DEG,
    "noise_samples": DEFAULT_NOISE_SAMPLES,
}
_FEATURE_KEYS = {"hole_scale"}
_EXPERT_KEYS = {"sunk_ball"}
#: How the hole experts plan a sunk ball (docs/algorithm.md, "The hole features").
SUNK_BALL = ("reset", "absorbing")
_TEE_KEYS = {"start", "end"}
_WALL_KEYS = {"name", "start", "end"}
_HOLE_KEYS = {"name", "center", "radius"}


@dataclass(frozen=True)
class Wall:
    """A straight wall segment from ``start`` to ``end`` (cell units)."""

    name: str
    start: tuple[float, float]
    end: tuple[float, float]


@dataclass(frozen=True)
class Hole:
    """A hole: a ball whose path passes within ``radius`` of ``center`` slowly enough sinks."""

    name: str
    center: tuple[float, float]
    radius: float


@dataclass(frozen=True)
class Physics:
    """Constants of the ball simulation (units: cells and seconds).

    A shot of speed ``v`` decelerates uniformly by ``friction`` and rolls ``v**2 / (2 friction)``
    cells; it sinks over a hole if its speed there is at most ``sink_speed``. Each shot is
    perturbed by a relative speed error (std ``speed_noise``) and an angle error (std
    ``direction_noise_deg``), integrated over ``noise_samples`` fixed seeded draws.
    ``ball_radius`` is the collision distance to walls (walls behave as capsules of that
    radius, so corners and endpoints reflect robustly).
    """

    friction: float
    speeds: tuple[float, ...]
    sink_speed: float
    speed_noise: float
    direction_noise_deg: float
    noise_samples: int
    ball_radius: float
    max_bounces: int


@dataclass(frozen=True)
class Field:
    """A validated mini-golf field.

    Attributes:
        width, height: grid size in cells (``width * height`` states).
        walls: the wall segments, in feature order.
        holes: the holes, in feature order.
        tee: the tee line ``(start, end)``; the initial distribution is uniform on its cells.
        physics: simulation constants.
        hole_scale: length scale (cells) of the hole-distance features, ``1 - exp(-d / scale)``
            over its maximum on the field; ``None`` means the plain distance over its maximum.
        source: the file name the field came from (for messages and model params).
        sha256: hash of the file's bytes (model params record it).
        text: the file's TOML text, kept with the model so its field can be rebuilt anywhere.
        sunk_ball: how the hole experts plan: ``"reset"`` in the model itself, ``"absorbing"`` as if a
            sunk ball stayed in its hole (:func:`irlx.envs.minigolf.experts.hole_experts`).
    """

    width: int
    height: int
    walls: tuple[Wall, ...]
    holes: tuple[Hole, ...]
    tee: tuple[tuple[float, float], tuple[float, float]]
    physics: Physics
    hole_scale: float | None
    source: str
    sha256: str
    text: str = ""
    sunk_ball: str = "reset"

    @property
    def n_cells(self) -> int:
        return self.width * self.height

    def wall_array(self) -> np.ndarray:
        """``(W, 2, 2)`` array: ``[w, 0]`` is a wall's start point, ``[w, 1]`` its end."""
        return np.array([[w.start, w.end] for w in self.walls], dtype=np.float64)

    def hole_centers(self) -> np.ndarray:
        """``(H, 2)`` hole centres."""
        return np.array([h.center for h in self.holes], dtype=np.float64)

    def hole_radii(self) -> np.ndarray:
        """``(H,)`` capture radii."""
        return np.array([h.radius for h in self.holes], dtype=np.float64)


#: The fields shipped inside the package (package data, so an installed irlx has them too).
FIELDS_DIR = Path(__file__).resolve().with_name("fields")
#: The paper's field (Fig. 4), the default of ``irlx mdp create minigolf``.
PAPER_FIELD = FIELDS_DIR / "paper.toml"


def load_field(path: str | Path) -> Field:
    """Read and validate a field file; raise FieldError naming the file on any problem."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise FieldError(f"{path}: cannot read field file: {exc.strerror or exc}") from exc
    return parse_field(raw, source=path.name)


def parse_field(content: bytes | str, *, source: str = "<field>") -> Field:
    """Validate field TOML ``content``; ``source`` names it in error messages."""
    raw = content.encode() if isinstance(content, str) else content
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise FieldError(f"{source}: not UTF-8 text: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise FieldError(f"{source}: TOML syntax error: {exc}") from exc
    ctx = _Context(source)
    ctx.keys(doc, _TOP_KEYS, "the top level", required=_TOP_KEYS - {"features", "experts"})
    grid = ctx.table(doc, "grid", _GRID_KEYS)
    width, height = ctx.positive_int(grid, "width", "grid"), ctx.positive_int(grid, "height", "grid")
    physics_table = ctx.table(doc, "physics", _PHYSICS_KEYS, required=_PHYSICS_KEYS - set(_PHYSICS_DEFAULTS))
    physics = _parse_physics(ctx, {**_PHYSICS_DEFAULTS, **physics_table})
    features = ctx.table(doc, "features", _FEATURE_KEYS, required=set()) if "features" in doc else {}
    hole_scale = ctx.positive(features, "hole_scale", "features") if "hole_scale" in features else None
    experts = ctx.table(doc, "experts", _EXPERT_KEYS, required=set()) if "experts" in doc else {}
    sunk_ball = experts.get("sunk_ball", "reset")
    if sunk_ball not in SUNK_BALL:
        raise FieldError(f"{source}: [experts] sunk_ball must be one of {', '.join(map(repr, SUNK_BALL))},"
                         f" got {sunk_ball!r}")
    tee_table = ctx.table(doc, "tee", _TEE_KEYS)
    tee = (ctx.point(tee_table, "start", "tee"), ctx.point(tee_table, "end", "tee"))
    walls = tuple(_parse_wall(ctx, item, k) for k, item in enumerate(ctx.array(doc, "walls")))
    holes = tuple(_parse_hole(ctx, item, k) for k, item in enumerate(ctx.array(doc, "holes")))
    field = Field(width, height, walls, holes, tee, physics, hole_scale, source, hashlib.sha256(raw).hexdigest(),
                  raw.decode("utf-8"), sunk_ball)
    _check_geometry(ctx, field)
    return field


def _parse_physics(ctx: _Context, table: Mapping[str, Any]) -> Physics:
    speeds = table["speeds"]
    if not isinstance(speeds, list) or len(speeds) != N_SPEEDS:
        count = len(speeds) if isinstance(speeds, list) else "not a list"
        raise FieldError(f"{ctx.source}: physics.speeds must list exactly {N_SPEEDS} speeds, got {count}")
    values = tuple(ctx.number(v, f"physics.speeds[{k}]") for k, v in enumerate(speeds))
    if any(v <= 0 for v in values) or any(b <= a for a, b in itertools.pairwise(values)):
        raise FieldError(f"{ctx.source}: physics.speeds must be positive and increasing, got {list(values)}")
    physics = Physics(
        friction=ctx.positive(table, "friction", "physics"),
        speeds=values,
        sink_speed=ctx.positive(table, "sink_speed", "physics"),
        speed_noise=ctx.non_negative(table, "speed_noise", "physics"),
        direction_noise_deg=ctx.non_negative(table, "direction_noise_deg", "physics"),
        noise_samples=ctx.positive_int(table, "noise_samples", "physics"),
        ball_radius=ctx.positive(table, "ball_radius", "physics"),
        max_bounces=ctx.positive_int(table, "max_bounces", "physics"),
    )
    if physics.ball_radius >= 0.5:
        raise FieldError(f"{ctx.source}: physics.ball_radius must be below half a cell, got {physics.ball_radius}")
    return physics


def _parse_wall(ctx: _Context, item: Any, k: int) -> Wall:
    where = f"walls[{k}]"
    ctx.keys(item, _WALL_KEYS, where, required={"start", "end"})
    start, end = ctx.point(item, "start", where), ctx.point(item, "end", where)
    if math.dist(start, end) <= 0:
        raise FieldError(f"{ctx.source}: {where} has zero length")
    return Wall(str(item.get("name", f"wall{k}")), start, end)


def _parse_hole(ctx: _Context, item: Any, k: int) -> Hole:
    where = f"holes[{k}]"
    ctx.keys(item, _HOLE_KEYS, where, required={"center", "radius"})
    radius = ctx.positive(item, "radius", where)
    if radius < math.sqrt(0.5):
        # A ball at rest anywhere in the hole's own cell must be in the hole.
        raise FieldError(f"{ctx.source}: {where}.radius must be at least sqrt(1/2) (half a cell diagonal)")
    return Hole(str(item.get("name", f"hole{k}")), ctx.point(item, "center", where), radius)


def _check_geometry(ctx: _Context, field: Field) -> None:
    """Everything inside the box, holes clear of walls and each other, tee clear of walls."""
    box = (field.width, field.height)

    def inside(p: tuple[float, float], *, strict: bool) -> bool:
        if strict:
            return 0 < p[0] < box[0] and 0 < p[1] < box[1]
        return 0 <= p[0] <= box[0] and 0 <= p[1] <= box[1]

    for k, wall in enumerate(field.walls):
        if not (inside(wall.start, strict=False) and inside(wall.end, strict=False)):
            raise FieldError(f"{ctx.source}: walls[{k}] ({wall.name}) leaves the {box[0]} x {box[1]} field")
    rho = field.physics.ball_radius
    for k, hole in enumerate(field.holes):
        if not inside(hole.center, strict=True):
            raise FieldError(f"{ctx.source}: holes[{k}] ({hole.name}) is outside the field")
        for wall in field.walls:
            if _point_segment_distance(hole.center, wall.start, wall.end) <= hole.radius + rho:
                raise FieldError(f"{ctx.source}: holes[{k}] ({hole.name}) is inside or overlaps wall {wall.name}")
        for j, other in enumerate(field.holes[:k]):
            if math.dist(hole.center, other.center) <= hole.radius + other.radius:
                raise FieldError(f"{ctx.source}: holes[{k}] ({hole.name}) overlaps holes[{j}] ({other.name})")
    start, end = field.tee
    if not (inside(start, strict=True) and inside(end, strict=True)):
        raise FieldError(f"{ctx.source}: the tee {list(start)} -> {list(end)} is outside the field")
    for wall in field.walls:
        if _segment_distance(start, end, wall.start, wall.end) <= rho:
            raise FieldError(f"{ctx.source}: the tee touches wall {wall.name}")
    for k, hole in enumerate(field.holes):
        if _point_segment_distance(hole.center, start, end) <= hole.radius:
            raise FieldError(f"{ctx.source}: the tee passes over holes[{k}] ({hole.name})")


def _point_segment_distance(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    ax, ay = a
    ex, ey = b[0] - ax, b[1] - ay
    length2 = ex * ex + ey * ey
    t = 0.0 if length2 == 0 else min(1.0, max(0.0, ((p[0] - ax) * ex + (p[1] - ay) * ey) / length2))
    return math.hypot(p[0] - ax - t * ex, p[1] - ay - t * ey)


def _segment_distance(
    a: tuple[float, float], b: tuple[float, float], c: tuple[float, float], d: tuple[float, float]
) -> float:
    """Distance between segments ab and cd (zero when they cross)."""

    def orient(p: tuple[float, float], q: tuple[float, float], r: tuple[float, float]) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    if orient(a, b, c) * orient(a, b, d) < 0 and orient(c, d, a) * orient(c, d, b) < 0:
        return 0.0
    return min(
        _point_segment_distance(a, c, d),
        _point_segment_distance(b, c, d),
        _point_segment_distance(c, a, b),
        _point_segment_distance(d, a, b),
    )


class _Context:
    """Typed accessors that raise FieldError naming the file and the key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def keys(self, table: Any, allowed: set[str], where: str, *, required: set[str]) -> None:
        if not isinstance(table, Mapping):
            raise FieldError(f"{self.source}: {where} must be a table")
        unknown = sorted(set(table) - allowed)
        if unknown:
            raise FieldError(f"{self.source}: unknown key(s) in {where}: {', '.join(unknown)}")
        missing = sorted(required - set(table))
        if missing:
            raise FieldError(f"{self.source}: missing key(s) in {where}: {', '.join(missing)}")

    def table(self, doc: Mapping[str, Any], name: str, allowed: set[str], *, required: set[str] | None = None) -> Any:
        value = doc[name]
        self.keys(value, allowed, f"[{name}]", required=allowed if required is None else required)
        return value

    def array(self, doc: Mapping[str, Any], name: str) -> list[Any]:
        value = doc[name]
        if not isinstance(value, list):
            raise FieldError(f"{self.source}: {name} must be an array of tables ([[{name}]])")
        if not value:
            raise FieldError(f"{self.source}: the field must have at least one of {name}")
        return value

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise FieldError(f"{self.source}: {where} must be a finite number, got {value!r}")
        return float(value)

    def positive(self, table: Mapping[str, Any], key: str, where: str) -> float:
        value = self.number(table[key], f"{where}.{key}")
        if value <= 0:
            raise FieldError(f"{self.source}: {where}.{key} must be positive, got {value}")
        return value

    def non_negative(self, table: Mapping[str, Any], key: str, where: str) -> float:
        value = self.number(table[key], f"{where}.{key}")
        if value < 0:
            raise FieldError(f"{self.source}: {where}.{key} must be non-negative, got {value}")
        return value

    def positive_int(self, table: Mapping[str, Any], key: str, where: str) -> int:
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise FieldError(f"{self.source}: {where}.{key} must be a positive integer, got {value!r}")
        return value

    def point(self, table: Mapping[str, Any], key: str, where: str) -> tuple[float, float]:
        value = table[key]
        if not isinstance(value, list) or len(value) != 2:
            raise FieldError(f"{self.source}: {where}.{key} must be a point [x, y], got {value!r}")
        x, y = (self.number(v, f"{where}.{key}") for v in value)
        return (x, y)
