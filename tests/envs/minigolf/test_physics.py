"""Ball physics: reflection, no wall crossing, sinking, and distances checked by hand."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from irlx.envs.minigolf import PAPER_FIELD, Field, load_field, parse_field, shot_path, simulate_shots

PAPER = PAPER_FIELD
Point = tuple[float, float]


@pytest.fixture(scope="module")
def field() -> Field:
    return load_field(PAPER)


def _cross(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _segments_intersect(p: Point, q: Point, a: Point, b: Point) -> bool:
    """Independent closed-segment intersection test (orientations plus collinear overlap)."""
    d1, d2, d3, d4 = _cross(a, b, p), _cross(a, b, q), _cross(p, q, a), _cross(p, q, b)
    if ((d1 > 0 > d2) or (d1 < 0 < d2)) and ((d3 > 0 > d4) or (d3 < 0 < d4)):
        return True

    def on_segment(x: Point, y: Point, r: Point) -> bool:
        inside_box = min(x[0], y[0]) <= r[0] <= max(x[0], y[0]) and min(x[1], y[1]) <= r[1] <= max(x[1], y[1])
        return _cross(x, y, r) == 0 and inside_box

    return on_segment(a, b, p) or on_segment(a, b, q) or on_segment(p, q, a) or on_segment(p, q, b)


def _angle_to_normal(direction: np.ndarray, normal: np.ndarray) -> float:
    cos = abs(float(direction @ normal)) / float(np.linalg.norm(direction))
    return math.degrees(math.acos(min(1.0, cos)))


def test_reflection_off_a_side_wall_has_equal_angles(field: Field) -> None:
    angle = math.radians(-60.0)  # heading down-right into the south wall
    path = shot_path(field, (30.5, 6.5), angle, 8.0)
    start, contact, after = path.points[0], path.points[1], path.points[2]
    assert contact[1] == pytest.approx(field.physics.ball_radius)
    incoming, outgoing = contact - start, after - contact
    normal = np.array([0.0, 1.0])
    assert _angle_to_normal(incoming, normal) == pytest.approx(30.0)
    assert _angle_to_normal(outgoing, normal) == pytest.approx(30.0)
    assert incoming[0] > 0 and outgoing[0] > 0 and outgoing[1] > 0  # tangential part kept, normal part reversed


def test_bank_shot_off_the_diagonal_deflector_turns_south(field: Field) -> None:
    path = shot_path(field, (40.5, 46.5), math.pi, 9.0)
    contact, after = path.points[1], path.points[2]
    incoming = contact - path.points[0]
    outgoing = after - contact
    normal = np.array([1.0, -1.0]) / math.sqrt(2.0)
    assert _angle_to_normal(incoming, normal) == pytest.approx(45.0)
    assert _angle_to_normal(outgoing, normal) == pytest.approx(45.0)
    assert outgoing[0] == pytest.approx(0.0, abs=1e-9) and outgoing[1] < 0


def test_head_on_bounce_distance_by_hand(field: Field) -> None:
    rho = field.physics.ball_radius
    path = shot_path(field, (70.5, 20.5), 0.0, 6.0)  # rolls 18 cells: 10.45 to the east wall, 7.55 back
    assert path.hole == -1
    np.testing.assert_allclose(path.points[-1], [81.0 - rho - (18.0 - (81.0 - rho - 70.5)), 20.5])


@pytest.mark.parametrize("speed", [2.0, 4.0, 6.0])
def test_open_straight_shot_rolls_v2_over_2f(field: Field, speed: float) -> None:
    start = np.array([[30.5, 20.5]])
    out = simulate_shots(field, start, np.array([[1.0, 0.0]]), np.array([speed]))
    distance = speed**2 / (2.0 * field.physics.friction)
    np.testing.assert_allclose(out.end, [[30.5 + distance, 20.5]])
    assert out.hole.tolist() == [-1]


def test_slow_ball_sinks_fast_ball_rolls_on(field: Field) -> None:
    start, hole = (40.5, 28.5), field.holes[0].center  # the straight hole, 18 cells east of the tee's middle
    distance = hole[0] - start[0]
    f, sink = field.physics.friction, field.physics.sink_speed
    slow = math.sqrt(2 * f * distance + (0.8 * sink) ** 2)  # passes the hole at 0.8 x the sink speed
    fast = math.sqrt(2 * f * distance + (1.2 * sink) ** 2)
    out = simulate_shots(field, np.array([start, start]), np.array([[1.0, 0.0]] * 2), np.array([slow, fast]))
    assert out.hole.tolist() == [0, -1]
    np.testing.assert_allclose(out.end[0], hole)
    np.testing.assert_allclose(out.end[1], [hole[0] + (1.2 * sink) ** 2 / (2 * f), 28.5])


def test_ball_stopping_within_the_radius_sinks(field: Field) -> None:
    # Rolls 0.5 cells to (57.7, 28.7), 0.82 cells from the hole's centre (radius 0.9).
    out = simulate_shots(field, np.array([[57.2, 28.7]]), np.array([[1.0, 0.0]]), np.array([1.0]))
    assert out.hole.tolist() == [0]


def test_vectorised_and_single_shot_agree(field: Field) -> None:
    rng = np.random.default_rng(3)
    starts = rng.uniform([1, 1], [80, 55], size=(50, 2))
    angles = rng.uniform(0, 2 * np.pi, 50)
    speeds = rng.uniform(0.5, 16.0, 50)
    batch = simulate_shots(field, starts, np.stack([np.cos(angles), np.sin(angles)], axis=1), speeds)
    for k in range(50):
        path = shot_path(field, tuple(starts[k]), float(angles[k]), float(speeds[k]))
        np.testing.assert_allclose(path.points[-1], batch.end[k], atol=1e-9)
        assert path.hole == batch.hole[k]


def _random_shots(field: Field, count: int, rng: np.random.Generator) -> list[tuple[Point, float, float]]:
    """Random shots, half of them aimed straight at a wall end point (the hard case for reflection)."""
    walls = field.wall_array()
    shots = []
    for k in range(count):
        start = (float(rng.uniform(0.2, field.width - 0.2)), float(rng.uniform(0.2, field.height - 0.2)))
        if k % 2:
            target = walls[rng.integers(len(walls)), rng.integers(2)]
            angle = math.atan2(target[1] - start[1], target[0] - start[0])
        else:
            angle = float(rng.uniform(0, 2 * np.pi))
        shots.append((start, angle, float(rng.uniform(1.0, 20.0))))
    return shots


def _assert_paths_clear(field: Field, shots: list[tuple[Point, float, float]]) -> int:
    """Check every path segment against every wall; return how many shots were checked."""
    walls = [(tuple(w.start), tuple(w.end)) for w in field.walls]
    rho = field.physics.ball_radius
    checked = 0
    for start, angle, speed in shots:
        if any(_point_segment_distance(start, a, b) <= rho for a, b in walls):
            continue  # a ball cannot start on a wall
        points = shot_path(field, start, angle, speed).points
        for p, q in itertools.pairwise(points):
            for a, b in walls:
                assert not _segments_intersect(tuple(p), tuple(q), a, b), (start, angle, speed, p, q, a, b)
                assert _segment_distance(tuple(p), tuple(q), a, b) >= rho * (1 - 1e-6), (start, angle, speed)
        assert np.all((points >= 0) & (points <= [field.width, field.height]))
        checked += 1
    return checked


def test_no_path_crosses_a_wall(field: Field) -> None:
    assert _assert_paths_clear(field, _random_shots(field, 400, np.random.default_rng(7))) > 300


def test_no_path_crosses_a_wall_near_its_ends_and_joints(field: Field) -> None:
    # Starts within 1.5 cells of every wall end point (the corners, the free ends, the shelf
    # meeting the east wall), in every direction.
    rng = np.random.default_rng(11)
    shots = []
    for wall in field.walls:
        for end in (wall.start, wall.end):
            for _ in range(12):
                start = (
                    float(np.clip(end[0] + rng.uniform(-1.5, 1.5), 0.1, field.width - 0.1)),
                    float(np.clip(end[1] + rng.uniform(-1.5, 1.5), 0.1, field.height - 0.1)),
                )
                shots.append((start, float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(2.0, 20.0))))
    assert _assert_paths_clear(field, shots) > 150


def _point_segment_distance(p: Point, a: Point, b: Point) -> float:
    ex, ey = b[0] - a[0], b[1] - a[1]
    t = max(0.0, min(1.0, ((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / (ex * ex + ey * ey)))
    return math.hypot(p[0] - a[0] - t * ex, p[1] - a[1] - t * ey)


def _segment_distance(p: Point, q: Point, a: Point, b: Point) -> float:
    if _segments_intersect(p, q, a, b):
        return 0.0
    return min(
        _point_segment_distance(p, a, b),
        _point_segment_distance(q, a, b),
        _point_segment_distance(a, p, q),
        _point_segment_distance(b, p, q),
    )


def test_shot_along_a_wall_line_reflects_off_its_end(field: Field) -> None:
    # East along the bottom shelf's own line (y = 12) into its end cap at x = 30: straight back
    # west for the rest of the 18 cells.
    rho = field.physics.ball_radius
    path = shot_path(field, (22.5, 12.0), 0.0, 6.0)
    assert path.points.shape[0] == 3
    np.testing.assert_allclose(path.points[1], [30.0 - rho, 12.0])
    np.testing.assert_allclose(path.points[-1], [30.0 - rho - (18.0 - (30.0 - rho - 22.5)), 12.0])


def test_shot_into_a_corner_comes_back(field: Field) -> None:
    # Aimed exactly at the south-east corner: both walls reflect it, so it returns along its line.
    rho = field.physics.ball_radius
    path = shot_path(field, (74.5, 6.5), math.radians(-45.0), 5.0)  # rolls 12.5 cells
    to_corner = (6.5 - rho) * math.sqrt(2.0)
    back = (12.5 - to_corner) / math.sqrt(2.0)
    np.testing.assert_allclose(path.points[1], [81.0 - rho, rho], atol=1e-9)
    np.testing.assert_allclose(path.points[-1], [81.0 - rho - back, rho + back], atol=1e-9)


def test_ball_resting_inside_the_radius_sinks_even_past_the_centre() -> None:
    text = PAPER.read_text().replace("sink_speed = 2.5", "sink_speed = 0.1")
    strict = parse_field(text, source="strict.toml")
    # Passes the straight hole's centre with 0.8 cells to go (speed 1.26 > 0.1), stops inside its radius.
    start, speed = (51.5, 28.5), math.sqrt(2.0 * (7.0 + 0.8))
    out = simulate_shots(strict, np.array([start]), np.array([[1.0, 0.0]]), np.array([speed]))
    assert out.hole.tolist() == [0]
    passing = simulate_shots(strict, np.array([start]), np.array([[1.0, 0.0]]), np.array([math.sqrt(2.0 * 8.0)]))
    assert passing.hole.tolist() == [-1]
