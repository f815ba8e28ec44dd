"""Vectorised rolling-ball simulation on a mini-golf field.

A shot starts at a point with a unit direction and a speed ``v``; the ball decelerates
uniformly (``friction``), so it rolls ``v**2 / (2 friction)`` cells in all and its speed with
``r`` cells still to roll is ``sqrt(2 friction r)``. Walls are capsules of radius
``ball_radius`` around their segments: the ball's centre reflects (angle of incidence equals
angle of reflection, about the contact normal) the first time it reaches that distance, so
it never crosses a segment, and endpoints and corners reflect off their round caps. A ball
whose path passes within a hole's radius of its centre, with speed at most ``sink_speed``
at the closest point, sinks there, as does a ball that stops within the radius; a faster
ball rolls on.

The simulation is event-driven: every round moves each still-rolling ball to its next wall
contact (or to rest, or into a hole), for all balls at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irlx.envs.minigolf.field import Field

_NO_HIT = np.inf


@dataclass(frozen=True)
class ShotOutcome:
    """Where a batch of shots ended.

    Attributes:
        end: ``(B, 2)`` rest point of each ball (the hole centre for a sunk ball).
        hole: ``(B,)`` index of the hole the ball sank in, ``-1`` if it came to rest.
    """

    end: np.ndarray
    hole: np.ndarray


@dataclass(frozen=True)
class ShotPath:
    """The path of one shot, for drawing: ``points`` ``(P, 2)`` from start via each wall contact to rest.

    A sunk ball's path runs to its closest approach to the hole, then to the hole's centre;
    ``hole`` is the hole's index, ``-1`` if the ball came to rest.
    """

    points: np.ndarray
    hole: int


def simulate_shots(field: Field, start: np.ndarray, direction: np.ndarray, speed: np.ndarray) -> ShotOutcome:
    """Roll ``B`` balls at once from ``start`` ``(B, 2)`` along ``direction`` ``(B, 2)`` at ``speed`` ``(B,)``.

    Directions need not be unit vectors (they are normalised here).
    """
    end, hole, _ = _simulate(field, start, direction, speed, record=False)
    return ShotOutcome(end, hole)


def shot_path(field: Field, start: tuple[float, float], angle: float, speed: float) -> ShotPath:
    """The path of one shot from ``start`` at ``angle`` (radians, from the x axis) and ``speed``."""
    direction = np.array([[np.cos(angle), np.sin(angle)]])
    _, hole, points = _simulate(field, np.array([start], dtype=np.float64), direction, np.array([speed]), record=True)
    return ShotPath(np.array(points), int(hole[0]))


def _simulate(
    field: Field, start: np.ndarray, direction: np.ndarray, speed: np.ndarray, *, record: bool
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """Event-driven rounds over all balls; with ``record``, also the path points of ball 0."""
    phys = field.physics
    pos = np.array(start, dtype=np.float64).reshape(-1, 2)
    d = np.array(direction, dtype=np.float64).reshape(-1, 2)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    remaining = np.maximum(np.asarray(speed, dtype=np.float64).reshape(-1), 0.0) ** 2 / (2.0 * phys.friction)
    hole = np.full(pos.shape[0], -1, dtype=np.int64)
    walls = _Walls(field)
    centers, radii = field.hole_centers(), field.hole_radii()
    sink_remaining = phys.sink_speed**2 / (2.0 * phys.friction)
    points = [pos[0].copy()] if record else []
    # Compacted state of the balls still rolling; finished balls are written out once.
    active = np.flatnonzero(remaining > 0)
    p, v, rem = pos[active], d[active], remaining[active]
    for bounce in range(phys.max_bounces + 1):
        if active.size == 0:
            break
        t_hit, normal = walls.first_contact(p, v)
        length = np.minimum(t_hit, rem)
        sunk_at, sunk_hole = _first_sink(p, v, rem, length, centers, radii, sink_remaining)
        sinks = sunk_hole >= 0
        # Out of bounces, a ball stops at its next contact rather than passing the wall.
        bounces = ~sinks & (t_hit < rem) & (bounce < phys.max_bounces)
        new_p = p + length[:, None] * v
        new_p[sinks] = centers[sunk_hole[sinks]]
        if record:
            if sinks[0]:
                points.append(p[0] + sunk_at[0] * v[0])
            points.append(new_p[0].copy())
        done = ~bounces
        pos[active[done]] = new_p[done]
        hole[active[sinks]] = sunk_hole[sinks]
        n, v = normal[bounces], v[bounces]
        v -= 2.0 * np.sum(v * n, axis=1, keepdims=True) * n
        p, rem, active = new_p[bounces], (rem - length)[bounces], active[bounces]
    return pos, hole, points


def _first_sink(
    p: np.ndarray,
    v: np.ndarray,
    rem: np.ndarray,
    length: np.ndarray,
    centers: np.ndarray,
    radii: np.ndarray,
    sink_remaining: float,
) -> tuple[np.ndarray, np.ndarray]:
    """For each ball rolling ``length`` cells from ``p`` along ``v``: the first hole it drops into.

    Returns the distance along the path of the closest approach to that hole, and its index
    (``-1`` where the ball sinks in none). The ball is slow enough when the distance it still
    has to roll there, ``rem - t``, is at most ``sink_remaining`` (speed at most ``sink_speed``);
    a ball that stops within a hole's radius sinks too, so a ball never rests in a hole's cell.
    """
    # |c - p - t v|^2 = |c - p|^2 - 2 t (c - p).v + t^2 for unit v, with (c - p).v = c.v - p.v.
    along = _outer_dot(v, centers) - np.sum(p * v, axis=1)[:, None]
    t = np.clip(along, 0.0, length[:, None])
    rel2 = np.sum(p * p, axis=1)[:, None] - 2.0 * _outer_dot(p, centers) + np.sum(centers * centers, axis=1)[None]
    gap2 = rel2 - 2.0 * t * along + t * t
    radii2 = radii[None, :] ** 2
    sinks = (gap2 <= radii2) & (rem[:, None] - t <= sink_remaining)
    # A ball that comes to rest inside a hole's radius is in it, however fast it passed the centre.
    rest = (length >= rem)[:, None]
    rests_inside = rest & (rel2 - 2.0 * rem[:, None] * along + (rem * rem)[:, None] <= radii2)
    t_sink = np.where(sinks, t, np.where(rests_inside, rem[:, None], np.inf))
    first = np.argmin(t_sink, axis=1)
    at = t_sink[np.arange(p.shape[0]), first]
    return at, np.where(np.isfinite(at), first, -1)


def _outer_dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``(B, W)`` dot products of the rows of ``x`` ``(B, 2)`` with the rows of ``y`` ``(W, 2)``.

    Written out rather than as ``x @ y.T``: a BLAS call with an inner dimension of 2 is no
    faster, and its threads only contend with the elementwise work on a loaded machine.
    """
    return x[:, :1] * y[:, 0] + x[:, 1:] * y[:, 1]


class _Walls:
    """Wall segments as capsules of radius ``ball_radius``; finds a ray's first contact.

    Every projection onto a wall's axes is written as a ``(B, 2) x (W, 2)`` dot product, which
    keeps the per-round cost to a few passes over ``(B, W)`` arrays.
    """

    def __init__(self, field: Field) -> None:
        segments = field.wall_array()
        self.a, self.b = segments[:, 0], segments[:, 1]
        edge = self.b - self.a
        self.length = np.linalg.norm(edge, axis=1)
        self.u = edge / self.length[:, None]
        self.n = np.stack([-self.u[:, 1], self.u[:, 0]], axis=1)
        self.a_n = np.sum(self.a * self.n, axis=1)
        self.a_u = np.sum(self.a * self.u, axis=1)
        self.rho = field.physics.ball_radius
        self.ends = np.concatenate([self.a, self.b])  # caps: start points, then end points
        self.ends_offset = np.sum(self.ends * self.ends, axis=1) - self.rho**2

    def first_contact(self, p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance along ``v`` to the first wall contact (``inf`` if none) and the unit contact normal.

        Only walls the ball is approaching count, so a ball just reflected (at contact
        distance, moving away) is not caught again by the wall it left.
        """
        caps = self._cap_contact(p, v)
        n_walls = self.a.shape[0]
        t = np.minimum(self._side_contact(p, v), np.minimum(caps[:, :n_walls], caps[:, n_walls:]))
        wall = np.argmin(t, axis=1)
        rows = np.arange(p.shape[0])
        t_hit = t[rows, wall]
        hit = p + np.where(np.isfinite(t_hit), t_hit, 0.0)[:, None] * v
        a, u = self.a[wall], self.u[wall]
        along = np.clip(np.sum((hit - a) * u, axis=1), 0.0, self.length[wall])
        normal = hit - (a + along[:, None] * u)
        norm = np.linalg.norm(normal, axis=1, keepdims=True)
        fallback = self.n[wall] * -np.sign(np.sum(v * self.n[wall], axis=1, keepdims=True))
        normal = np.where(norm > 1e-12, normal / np.maximum(norm, 1e-300), fallback)
        return t_hit, normal

    def _side_contact(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``(B, W)`` distance to the flat sides of each capsule, ``inf`` where not approached."""
        signed = _outer_dot(p, self.n) - self.a_n
        normal_speed = _outer_dot(v, self.n)
        # A ball exactly on a wall's line counts as being on the side it moves away from.
        side = np.where(signed != 0, np.sign(signed), -np.sign(normal_speed))
        closing = -normal_speed * side
        valid = closing > 0
        t = np.maximum((np.abs(signed) - self.rho) / np.where(valid, closing, 1.0), 0.0)
        along = _outer_dot(p, self.u) + t * _outer_dot(v, self.u) - self.a_u
        valid &= (along >= 0) & (along <= self.length)
        return np.where(valid, t, _NO_HIT)

    def _cap_contact(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``(B, 2W)`` distance to the round cap at each wall end point, ``inf`` where not approached.

        Solves ``|p + t v - e|^2 = rho^2`` for the smaller root, with ``b = (p - e).v``.
        """
        b = np.sum(p * v, axis=1)[:, None] - _outer_dot(v, self.ends)
        excess = np.sum(p * p, axis=1)[:, None] - 2.0 * _outer_dot(p, self.ends) + self.ends_offset
        disc = b * b - excess
        valid = (b < 0) & (disc >= 0)
        t = np.maximum(-b - np.sqrt(np.maximum(disc, 0.0)), 0.0)
        return np.where(valid, t, _NO_HIT)
