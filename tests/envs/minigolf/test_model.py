"""The mini-golf MDP: the model contract, seeded builds, hand-checked rows, and sinkable holes."""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np
import pytest

from irlx.envs.minigolf import (
    Field,
    action_index,
    action_path,
    build_minigolf,
    cell_centers,
    features,
    field_of,
    hole_cells,
    load_field,
    parse_field,
    snap_to_cells,
    tee_cells,
    transition_matrix,
)
from irlx.envs.minigolf.experts import absorbing_model
from irlx.model import MDP
from tests.conftest import PAPER_FIELD


def _noise_free(field: Field) -> Field:
    physics = dataclasses.replace(field.physics, speed_noise=0.0, direction_noise_deg=0.0, noise_samples=1)
    return dataclasses.replace(field, physics=physics)


def test_model_contract(mdp: MDP) -> None:
    assert (mdp.n_states, mdp.n_actions, mdp.n_features) == (81 * 56, 24, 13)
    assert mdp.kind == "minigolf"
    assert mdp.features.min() >= 0 and mdp.features.max() <= 1
    sums = np.asarray(mdp.transitions.sum(axis=1)).ravel()
    np.testing.assert_allclose(sums, 1.0, atol=1e-12)
    assert mdp.transitions.data.min() > 0


def test_params_record_the_field(mdp: MDP, field: Field) -> None:
    text = PAPER_FIELD.read_text(encoding="utf-8")
    assert mdp.params == {"field": "paper.toml", "field_sha256": field.sha256, "gamma": 0.9, "seed": 0,
                          "field_toml": text}
    assert hashlib.sha256(text.encode()).hexdigest() == field.sha256
    # the field is rebuilt from the model alone, identical to the file's
    assert field_of(mdp) == field


def test_alpha_is_uniform_on_the_tee(mdp: MDP, field: Field) -> None:
    tee = tee_cells(field)
    assert tee.size == 13  # the line x = 40.5, y in [22, 35]: cells (40, 22) .. (40, 34)
    np.testing.assert_array_equal(np.flatnonzero(mdp.alpha), tee)
    np.testing.assert_allclose(mdp.alpha[tee], 1.0 / 13)
    np.testing.assert_array_equal(tee, 40 * 56 + np.arange(22, 35))


def test_hole_cells_reset_to_the_tee(mdp: MDP, field: Field) -> None:
    holes = hole_cells(field)
    assert len(set(holes.tolist())) == 5
    for action in range(mdp.n_actions):
        rows = mdp.action_matrix(action)[holes].toarray()
        np.testing.assert_allclose(rows, np.broadcast_to(mdp.alpha, rows.shape))


def _segment_distance_by_sampling(points: np.ndarray, start: tuple, end: tuple, pieces: int = 20000) -> np.ndarray:
    """Distance from each point to a segment, as the minimum over ``pieces + 1`` points along it."""
    t = np.linspace(0.0, 1.0, pieces + 1)[:, None]
    along = np.asarray(start) + t * (np.asarray(end) - np.asarray(start))
    return np.min(np.linalg.norm(points[:, None, :] - along[None], axis=2), axis=1)


def test_features_are_distances_over_their_own_maximum(mdp: MDP, field: Field) -> None:
    # Closed forms on the paper's field: the south wall (y = 0, full width) is at distance y from
    # every cell centre, the farthest row's centre at 55.5; the east wall (x = 81) at 81 - x, at most 80.5.
    centers = cell_centers(field)
    np.testing.assert_allclose(mdp.features[:, 0], centers[:, 1] / 55.5, rtol=0, atol=1e-15)
    np.testing.assert_allclose(mdp.features[:, 1], (81.0 - centers[:, 0]) / 80.5, rtol=0, atol=1e-15)
    # Every other wall against a brute-force distance (a segment sampled every ~0.002 cells).
    sample = np.random.default_rng(7).choice(field.n_cells, size=300, replace=False)
    for k, wall in enumerate(field.walls):
        whole = _segment_distance_by_sampling(centers, wall.start, wall.end, pieces=2000)
        close = _segment_distance_by_sampling(centers[sample], wall.start, wall.end)
        np.testing.assert_allclose(mdp.features[sample, k], close / whole.max(), atol=2e-4, err_msg=wall.name)
    # Each feature reaches 1 exactly, and only at its farthest cells.
    assert np.all(mdp.features.max(axis=0) == 1.0) and mdp.features.min() >= 0


def test_features_at_the_holes_are_the_distances_between_holes(mdp: MDP, field: Field) -> None:
    centres = np.array([h.center for h in field.holes])
    between = np.hypot(centres[:, None, 0] - centres[None, :, 0], centres[:, None, 1] - centres[None, :, 1])
    # The farthest cell centre from a hole centre is one of the four corner cells'.
    corners = np.array([[0.5, 0.5], [0.5, field.height - 0.5], [field.width - 0.5, 0.5],
                        [field.width - 0.5, field.height - 0.5]])
    farthest = np.max(np.hypot(*(centres[None, :, :] - corners[:, None, :]).transpose(2, 0, 1)), axis=0)
    plain = features(dataclasses.replace(field, hole_scale=None))
    at_holes = plain[hole_cells(field)][:, len(field.walls):]
    np.testing.assert_allclose(at_holes, between / farthest[None, :], rtol=1e-14, atol=0)
    assert np.all(np.diag(at_holes) == 0)


def test_seeded_build_is_identical(mdp: MDP, field: Field) -> None:
    again = build_minigolf(field, gamma=0.9, seed=0)
    assert again.fingerprint == mdp.fingerprint
    cheap = dataclasses.replace(field, physics=dataclasses.replace(field.physics, noise_samples=4))
    first, second, reseeded = (transition_matrix(cheap, seed=s) for s in (5, 5, 6))
    assert (first != second).nnz == 0
    assert (first != reseeded).nnz > 0


def test_noise_free_rows_land_where_a_hand_computation_says(field: Field) -> None:
    exact = _noise_free(field)
    P = transition_matrix(exact)
    n = field.n_cells

    def lands(cell: tuple[int, int], direction: int, speed: int) -> tuple[int, int]:
        row = P[action_index(direction, speed, 6) * n + cell[0] * field.height + cell[1]]
        assert row.nnz == 1 and row.data[0] == 1.0
        return divmod(int(row.indices[0]), field.height)

    assert lands((30, 20), 0, 2) == (48, 20)  # east at speed 6: 18 cells on open ground
    assert lands((20, 20), 1, 1) == (20, 28)  # north at speed 4: 8 cells
    assert lands((30, 30), 2, 0) == (28, 30)  # west at speed 2: 2 cells
    assert lands((40, 28), 0, 2) == divmod(int(hole_cells(field)[0]), field.height)  # the straight hole
    assert lands((70, 20), 0, 2) == (73, 20)  # bounce off the east wall: 10.45 out, 7.55 back to x = 73.4
    assert lands((27, 46), 2, 3) == divmod(int(hole_cells(field)[1]), field.height)  # the bank shot


def test_blocked_cells_self_loop() -> None:
    shifted = "start = [30.5, 12.5]\nend = [60.5, 12.5]"
    text = PAPER_FIELD.read_text().replace("start = [30.0, 12.0]\nend = [60.0, 12.0]", shifted)
    assert shifted in text
    field = _noise_free(parse_field(text, source="through-centres.toml"))
    P = transition_matrix(field)
    cell = 40 * field.height + 12  # centre (40.5, 12.5) lies on the shifted shelf
    for action in (0, 23):
        row = P[action * field.n_cells + cell]
        assert row.indices.tolist() == [cell] and row.data.tolist() == [1.0]


def _value_iteration(mdp: MDP, w: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    reward = mdp.features @ w
    n, m = mdp.n_states, mdp.n_actions
    value = np.zeros(n)
    for _ in range(2000):
        q = reward + mdp.gamma * (mdp.transitions @ value).reshape(m, n)
        new = q.max(axis=0)
        if np.abs(new - value).max() < tol:
            break
        value = new
    return q.argmax(axis=0)


def test_each_hole_is_sunk_by_a_reward_that_prefers_it(mdp: MDP, field: Field) -> None:
    """The expert of Sec. IV-B needs every hole reachable and preferred by some reward (w = -1 on its distance).

    Planned as the paper field's experts plan, a sunk ball staying sunk; counted in the model, with resets.
    """
    holes = hole_cells(field)
    planner = absorbing_model(mdp, field)
    for h in range(5):
        w = np.zeros(13)
        w[8 + h] = -1.0
        policy = _value_iteration(planner, w)
        P_pi = mdp.policy_matrix(policy)
        d, sinks = mdp.alpha.copy(), np.zeros(5)
        for _ in range(50):  # expected visits to each hole cell over a 50-shot episode from the tee
            sinks += d[holes]
            d = P_pi.T @ d
        assert sinks[h] >= 3.0, (field.holes[h].name, sinks)
        assert sinks[h] >= 10 * np.delete(sinks, h).sum(), (field.holes[h].name, sinks)


@pytest.mark.parametrize(
    ("point", "cell"),
    [
        ((12.9, 44.2), (13, 44)),  # below the deflector, in a cell whose centre lies on it
        ((12.1, 44.7), (11, 44)),  # the same cell, from the other side
        ((20.3, 20.7), (20, 20)),  # open ground: the cell itself
    ],
)
def test_rest_points_snap_to_a_cell_on_their_side_of_the_wall(field: Field, point: tuple, cell: tuple) -> None:
    got = snap_to_cells(field, np.array([point]))
    assert divmod(int(got[0]), field.height) == cell


def test_action_path_draws_the_noise_free_shot(field: Field) -> None:
    bank = action_path(field, 27 * field.height + 46, action_index(2, 3, 6))  # west at speed 8 from (27, 46)
    assert bank.hole == 1
    np.testing.assert_allclose(bank.points[0], [27.5, 46.5])
    assert bank.points[1][0] == pytest.approx(14.5 + field.physics.ball_radius * np.sqrt(2.0))  # the deflector
    np.testing.assert_allclose(bank.points[-1], field.holes[1].center)


def test_hole_features_follow_the_field_scale() -> None:
    field = load_field(PAPER_FIELD.with_name("paper-hole-scale.toml"))
    centers = cell_centers(field)
    distance = np.linalg.norm(centers - np.array(field.holes[2].center), axis=1)
    scaled = -np.expm1(-distance / field.hole_scale)
    np.testing.assert_allclose(features(field)[:, 10], scaled / scaled.max())
    plain = features(dataclasses.replace(field, hole_scale=None))
    np.testing.assert_allclose(plain[:, 10], distance / distance.max())
    assert plain.min() >= 0 and np.all(plain.max(axis=0) == 1.0)


def test_an_experiment_builds_its_model_once_and_hands_each_unit_a_fresh_cache(tmp_path: Path) -> None:
    """Every repetition plays the same model: the second build shares the arrays, not the planning cache."""
    from irlx.envs.registry import ENVIRONMENTS, GolfModel
    from irlx.planning import optimal_policy, planning_cache

    text = PAPER_FIELD.read_text().replace("noise_samples = 16", "noise_samples = 2")
    (tmp_path / "field.toml").write_text(text)
    env, model = ENVIRONMENTS["minigolf"], GolfModel(field="field.toml")
    reads: list[str] = []

    def read(path: Path) -> str:
        reads.append(path.name)
        return path.read_text()

    first = env.build(model, tmp_path, 2013, read)
    w = np.full(first.mdp.n_features, 1.0 / first.mdp.n_features)
    optimal_policy(first.mdp, w)
    second = env.build(model, tmp_path, 2014, read)
    assert second.mdp is not first.mdp and second.mdp.transitions is first.mdp.transitions
    assert planning_cache(first.mdp).entries and not planning_cache(second.mdp).entries
    fresh = build_minigolf(parse_field(text, source="field.toml"))
    assert second.mdp.fingerprint == fresh.fingerprint
    assert reads == ["field.toml", "field.toml"]  # the file is read each time: an edited field is rebuilt
    (tmp_path / "field.toml").write_text(text.replace("noise_samples = 2", "noise_samples = 3"))
    assert env.build(model, tmp_path, 2015, read).mdp.fingerprint != fresh.fingerprint
