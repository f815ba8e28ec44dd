"""The mini-golf task (Sec. IV-B) as a tabular MDP: cells, 24 shots, one distance feature per wall and hole.

States are the ball's cells, index ``s = i * height + j`` for cell ``(i, j)`` (column ``i``
along x); on the paper's 81 x 56 grid that is 4536 states. Actions are
``a = direction * n_speeds + speed`` with directions east, north, west, south (0..3) and the
six speeds of the field file: 24 actions. ``P(. | s, a)`` is the distribution of the cell
where a shot from the centre of ``s`` ends, over a fixed seeded set of noise draws (entries
are counts over ``noise_samples``). A sunk ball ends in its hole's cell, and every action
from a hole cell puts the ball back on the tee (``alpha``). Cells whose centre lies on a wall
cannot hold a ball; they keep a self-loop so every row stays stochastic.

Features (k = walls + holes, 8 + 5 = 13 on the paper's field): the distance from the cell
centre to each wall segment, then to each hole centre, each divided by its own maximum over
the field's cells, so each spans [0, 1] and reaches 1 (Sec. IV-B: "scaled such that
phi(s) <= 1"; footnote 1: "normalized to make their effect on the reward function comparable").
A field may transform its hole distances first (``Field.hole_scale``; docs/algorithm.md
gives the measurements for and against).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.sparse as sp

from irlx.envs.minigolf.field import Field, load_field, parse_field
from irlx.envs.minigolf.physics import ShotPath, shot_path, simulate_shots
from irlx.errors import FieldError, IrlxError
from irlx.model import MDP
from irlx.streams import MODEL, stream

DIRECTIONS = ("east", "north", "west", "south")
_AXES = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
_CELL_HALF_DIAGONAL = float(np.sqrt(0.5))
_BATCH = 1 << 15


def build_minigolf(field: Field | str | Path, *, gamma: float = 0.9, seed: int = 0) -> MDP:
    """Build the mini-golf MDP of ``field`` (a Field or a field file path); ``seed`` fixes the noise draws."""
    if not isinstance(field, Field):
        field = load_field(field)
    transitions = transition_matrix(field, seed=seed)
    return MDP.from_arrays(
        transitions,
        features(field),
        tee_distribution(field),
        gamma,
        kind="minigolf",
        params={"field": field.source, "field_sha256": field.sha256, "gamma": gamma, "seed": seed,
                "field_toml": field.text},
    )


def field_of(mdp: MDP) -> Field:
    """The field a mini-golf model was built from, rebuilt from the TOML text kept in its params."""
    if mdp.kind != "minigolf" or "field_toml" not in mdp.params:
        raise IrlxError(f"this model is a {mdp.kind}, not a mini-golf model built by irlx")
    return parse_field(mdp.params["field_toml"], source=str(mdp.params.get("field", "<field>")))


def action_index(direction: int, speed: int, n_speeds: int) -> int:
    """Action number of a shot in ``direction`` (0 east, 1 north, 2 west, 3 south) at speed level ``speed``."""
    return direction * n_speeds + speed


def action_path(field: Field, state: int, action: int) -> ShotPath:
    """The noise-free path of ``action`` from the centre of ``state``, for drawing trajectories."""
    n_speeds = len(field.physics.speeds)
    direction, speed = divmod(action, n_speeds)
    if not (0 <= state < field.n_cells and 0 <= direction < len(DIRECTIONS)):
        raise ValueError(f"no state {state} / action {action} on a {field.width} x {field.height} field")
    i, j = divmod(state, field.height)
    return shot_path(field, (i + 0.5, j + 0.5), direction * np.pi / 2, field.physics.speeds[speed])


def cell_centers(field: Field) -> np.ndarray:
    """``(N, 2)`` centre of every cell, row ``i * height + j`` for cell ``(i, j)``."""
    i, j = np.divmod(np.arange(field.n_cells), field.height)
    return np.stack([i + 0.5, j + 0.5], axis=1)


def hole_cells(field: Field) -> np.ndarray:
    """State index of each hole's cell, in hole order."""
    return _floor_cells(field, field.hole_centers())


def tee_cells(field: Field) -> np.ndarray:
    """Sorted state indices of the cells the tee line passes through."""
    start, end = np.array(field.tee)
    pieces = 4096
    # Midpoints of many equal pieces: a cell the line only touches at its edge is not a tee cell.
    fractions = (np.arange(pieces) + 0.5) / pieces
    points = start + fractions[:, None] * (end - start)
    return np.unique(_floor_cells(field, points))


def tee_distribution(field: Field) -> np.ndarray:
    """``alpha``: uniform over the tee cells."""
    alpha = np.zeros(field.n_cells)
    cells = tee_cells(field)
    alpha[cells] = 1.0 / cells.size
    return alpha


def blocked_cells(field: Field) -> np.ndarray:
    """Boolean ``(N,)``: cells whose centre is within the ball radius of a wall (no ball rests there)."""
    return _wall_distances(field, cell_centers(field)).min(axis=1) <= field.physics.ball_radius


def features(field: Field) -> np.ndarray:
    """``(N, W + H)`` features: the distance to each wall, then to each hole, each over its maximum on the field."""
    centers = cell_centers(field)
    walls = _wall_distances(field, centers)
    holes = np.linalg.norm(centers[:, None, :] - field.hole_centers()[None], axis=2)
    if field.hole_scale is not None:
        holes = -np.expm1(-holes / field.hole_scale)
    distances = np.concatenate([walls, holes], axis=1)
    top = distances.max(axis=0)
    if not np.all(top > 0):
        name = [*(w.name for w in field.walls), *(h.name for h in field.holes)][int(np.argmin(top))]
        raise FieldError(f"{field.source}: {name} is at distance 0 from every cell centre: no feature")
    return distances / top


def noise_draws(field: Field, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The fixed ``(K,)`` speed factors and ``(K,)`` angle offsets (radians) every shot is integrated over."""
    phys = field.physics
    rng = stream(seed, MODEL)
    normal = rng.standard_normal((2, phys.noise_samples))
    speed_factor = np.maximum(1.0 + phys.speed_noise * normal[0], 0.0)
    return speed_factor, np.deg2rad(phys.direction_noise_deg) * normal[1]


#: Bytes per simulated ball (one per action, cell and noise sample) while :func:`transition_matrix`
#: runs: peak memory measured at 71-77 bytes on the paper's field with 16 and 64 samples, rounded up.
SHOT_BYTES = 96


def build_bytes(field: Field) -> float:
    """The memory :func:`build_minigolf` needs for ``field``, to refuse a field too large before building it."""
    return SHOT_BYTES * len(DIRECTIONS) * len(field.physics.speeds) * float(field.n_cells) * field.physics.noise_samples


def transition_matrix(field: Field, *, seed: int = 0) -> sp.csr_matrix:
    """Stacked ``(M*N, N)`` CSR, row ``a*N + s`` = ``P(. | s, a)``: every shot of a direction simulated together."""
    n, n_speeds = field.n_cells, len(field.physics.speeds)
    n_actions = len(DIRECTIONS) * n_speeds
    speed_factor, angle_noise = noise_draws(field, seed)
    k = speed_factor.size
    holes, blocked = hole_cells(field), blocked_cells(field)
    shooting = np.ones(n, dtype=bool)
    shooting[holes] = False
    shooting[blocked] = False
    sources = np.flatnonzero(shooting)
    centers = cell_centers(field)
    speeds = np.asarray(field.physics.speeds)
    rows, cols = [], []
    for direction in range(len(DIRECTIONS)):
        # Balls ordered (speed, source cell, noise draw) within one direction.
        # The noise rotates an exact unit vector, so noise-free shots run exactly along an axis.
        base = _AXES[direction]
        cos, sin = np.cos(angle_noise), np.sin(angle_noise)
        unit = np.stack([base[0] * cos - base[1] * sin, base[0] * sin + base[1] * cos], axis=-1)
        speed = (speeds[:, None, None] * speed_factor[None, None, :]) * np.ones((1, sources.size, 1))
        start = np.broadcast_to(centers[sources][None, :, None, :], (n_speeds, sources.size, k, 2))
        end = _simulate_cells(
            field,
            start.reshape(-1, 2),
            np.broadcast_to(unit[None, None], (n_speeds, sources.size, k, 2)).reshape(-1, 2),
            speed.reshape(-1),
            holes,
        )
        actions = direction * n_speeds + np.arange(n_speeds)
        rows.append(np.repeat((actions[:, None] * n + sources[None, :]).reshape(-1), k))
        cols.append(end)
    counts = sp.csr_matrix(
        (np.ones(sum(c.size for c in cols)), (np.concatenate(rows), np.concatenate(cols))), shape=(n_actions * n, n)
    )
    counts.sum_duplicates()
    simulated = counts.multiply(1.0 / k).tocsr()
    return simulated + _fixed_rows(field, n_actions, holes, np.flatnonzero(blocked))


def _simulate_cells(
    field: Field, start: np.ndarray, direction: np.ndarray, speed: np.ndarray, holes: np.ndarray
) -> np.ndarray:
    """End state of every shot, simulated in cache-sized batches (whole-array rounds thrash memory)."""
    end = np.empty(speed.size, dtype=np.int64)
    for lo in range(0, speed.size, _BATCH):
        hi = lo + _BATCH
        outcome = simulate_shots(field, start[lo:hi], direction[lo:hi], speed[lo:hi])
        cells = snap_to_cells(field, outcome.end)
        sunk = outcome.hole >= 0
        cells[sunk] = holes[outcome.hole[sunk]]
        end[lo:hi] = cells
    return end


def _fixed_rows(field: Field, n_actions: int, holes: np.ndarray, blocked: np.ndarray) -> sp.csr_matrix:
    """Rows not simulated: hole cells go to the tee (alpha), blocked cells loop on themselves."""
    n = field.n_cells
    tee = tee_cells(field)
    action_base = np.arange(n_actions)[:, None] * n
    hole_rows = np.repeat((action_base + holes[None, :]).reshape(-1), tee.size)
    hole_cols = np.tile(tee, n_actions * holes.size)
    block_rows = (action_base + blocked[None, :]).reshape(-1)
    block_cols = np.tile(blocked, n_actions)
    data = np.concatenate([np.full(hole_rows.size, 1.0 / tee.size), np.ones(block_rows.size)])
    return sp.csr_matrix(
        (data, (np.concatenate([hole_rows, block_rows]), np.concatenate([hole_cols, block_cols]))),
        shape=(n_actions * n, n),
    )


def snap_to_cells(field: Field, points: np.ndarray) -> np.ndarray:
    """State of each rest point: its cell, unless a wall separates the point from that cell's centre.

    Next to a slanted wall a ball can stop in a cell whose centre lies across the wall; it is
    then given the nearest of the 3 x 3 neighbouring cells whose centre it can see, so the
    tabular model does not carry balls through walls.
    """
    cells = _floor_cells(field, points)
    centers = cell_centers(field)
    rho = field.physics.ball_radius
    wall_distance = _wall_distances(field, centers).min(axis=1)
    near = np.flatnonzero(wall_distance[cells] <= _CELL_HALF_DIAGONAL + rho)
    suspect = near[_crosses_any_wall(field, points[near], centers[cells[near]]) | (wall_distance[cells[near]] <= rho)]
    if suspect.size == 0:
        return cells
    p = points[suspect]
    offsets = np.array([(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)])
    ci = np.clip(np.floor(p[:, None, 0]) + offsets[None, :, 0], 0, field.width - 1)
    cj = np.clip(np.floor(p[:, None, 1]) + offsets[None, :, 1], 0, field.height - 1)
    candidates = (ci * field.height + cj).astype(np.int64)
    target = centers[candidates]
    # Neither a cell on a wall nor a hole's cell (that would sink a ball that stopped outside it).
    forbidden = wall_distance <= rho
    forbidden[hole_cells(field)] = True
    visible = ~_crosses_any_wall(field, np.broadcast_to(p[:, None, :], target.shape), target) & ~forbidden[candidates]
    distance = np.where(visible, np.linalg.norm(target - p[:, None, :], axis=2), np.inf)
    best = np.argmin(distance, axis=1)
    chosen = candidates[np.arange(suspect.size), best]
    cells[suspect] = np.where(np.isfinite(distance.min(axis=1)), chosen, cells[suspect])
    return cells


def _floor_cells(field: Field, points: np.ndarray) -> np.ndarray:
    i = np.clip(np.floor(points[..., 0]), 0, field.width - 1).astype(np.int64)
    j = np.clip(np.floor(points[..., 1]), 0, field.height - 1).astype(np.int64)
    return i * field.height + j


def _wall_distances(field: Field, points: np.ndarray) -> np.ndarray:
    """``(P, W)`` Euclidean distance from each point to each wall segment."""
    walls = field.wall_array()
    a, edge = walls[:, 0], walls[:, 1] - walls[:, 0]
    rel = points[:, None, :] - a[None]
    t = np.clip(np.einsum("pwk,wk->pw", rel, edge) / np.sum(edge * edge, axis=1), 0.0, 1.0)
    return np.linalg.norm(rel - t[:, :, None] * edge[None], axis=2)


def _crosses_any_wall(field: Field, p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Whether segment ``p -> q`` (arrays ``(..., 2)``) properly crosses or touches any wall."""
    walls = field.wall_array()
    a, b = walls[:, 0], walls[:, 1]

    def orient(o: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return (x[..., 0] - o[..., 0]) * (y[..., 1] - o[..., 1]) - (x[..., 1] - o[..., 1]) * (y[..., 0] - o[..., 0])

    pe, qe = p[..., None, :], q[..., None, :]
    d1, d2 = orient(a, b, pe), orient(a, b, qe)
    d3, d4 = orient(pe, qe, a), orient(pe, qe, b)
    return np.any((d1 * d2 <= 0) & (d3 * d4 <= 0), axis=-1)
