"""The grid world's contract (docs/algorithm.md, section 7), checked against a per-state reference."""

from __future__ import annotations

import numpy as np
import pytest

from irlx.envs.gridworld import MOVES, gridworld
from irlx.errors import ModelError
from irlx.model import MDP


@pytest.fixture(scope="module")
def grid() -> MDP:
    return gridworld()


def _reference_row(size: int, state: int, action: int, success: float) -> dict[int, float]:
    """``P(. | s, a)`` written out move by move, independently of the vectorised builder."""
    row, col = divmod(state, size)
    probs: dict[int, float] = {}
    for move, (dr, dc) in enumerate(MOVES):
        r, c = row + dr, col + dc
        dest = state if not (0 <= r < size and 0 <= c < size) else r * size + c
        p = (1.0 - success) / len(MOVES) + (success if move == action else 0.0)
        probs[dest] = probs.get(dest, 0.0) + p
    return probs


def test_paper_defaults(grid: MDP) -> None:
    assert grid.n_states == 10_000 and grid.n_actions == 9 and grid.n_features == 5
    assert grid.gamma == 0.9
    assert grid.transitions.shape == (90_000, 10_000)
    rows = np.asarray(grid.transitions.sum(axis=1)).ravel()
    np.testing.assert_allclose(rows, 1.0, atol=1e-12)
    assert grid.transitions.data.min() > 0
    assert grid.features.min() >= 0 and grid.features.max() <= 1
    # every RBF peaks (at 1) on its centre
    np.testing.assert_allclose(grid.features.max(axis=0), 1.0)
    np.testing.assert_allclose(grid.alpha, 1.0 / 10_000)
    widths = np.array(grid.params["widths"])
    assert np.all((widths >= 1) & (widths <= 20))


def test_interior_probabilities(grid: MDP) -> None:
    size, s = 100, 50 * 100 + 50
    for a, (dr, dc) in enumerate(MOVES):
        row = grid.transitions[a * grid.n_states + s]
        assert row.nnz == 9
        got = dict(zip(row.indices.tolist(), row.data.tolist(), strict=True))
        intended = (50 + dr) * size + 50 + dc
        assert got[intended] == pytest.approx(0.7 + 0.3 / 9, abs=1e-15)
        for dest, p in got.items():
            if dest != intended:
                assert p == pytest.approx(0.3 / 9, abs=1e-15)


def test_corner_moves_merge_into_stay(grid: MDP) -> None:
    n = grid.n_states
    # top-left corner: 5 of the 9 moves leave the grid and stay, plus "stay" itself
    stay = grid.transitions[8 * n + 0]
    got = dict(zip(stay.indices.tolist(), stay.data.tolist(), strict=True))
    assert got[0] == pytest.approx(0.7 + 6 * 0.3 / 9, abs=1e-15)
    assert got[1] == got[100] == got[101] == pytest.approx(0.3 / 9, abs=1e-15)
    up_left = grid.transitions[0 * n + 0]
    got = dict(zip(up_left.indices.tolist(), up_left.data.tolist(), strict=True))
    assert got[0] == pytest.approx(0.7 + 6 * 0.3 / 9, abs=1e-15)


@pytest.mark.parametrize("size,success", [(100, 0.7), (7, 0.7), (5, 0.3), (1, 0.7), (4, 1.0)])
def test_rows_match_the_reference(size: int, success: float, grid: MDP) -> None:
    mdp = grid if size == 100 and success == 0.7 else gridworld(size, success=success, seed=2)
    n = size * size
    rng = np.random.default_rng(size)
    corners = [0, size - 1, n - size, n - 1]
    edges = [size // 2, (size // 2) * size, (size // 2) * size + size - 1, n - 1 - size // 2]
    states = sorted(set(corners + edges + rng.integers(n, size=20).tolist()))
    for s in states:
        for a in range(9):
            row = mdp.transitions[a * n + s]
            got = dict(zip(row.indices.tolist(), row.data.tolist(), strict=True))
            expected = {d: p for d, p in _reference_row(size, s, a, success).items() if p > 0}
            assert got.keys() == expected.keys(), (s, a)
            for dest, p in expected.items():
                assert got[dest] == pytest.approx(p, abs=1e-14), (s, a, dest)


def test_seeded_builds_are_identical(grid: MDP) -> None:
    again = gridworld(seed=0)
    assert again.fingerprint == grid.fingerprint
    np.testing.assert_array_equal(again.features, grid.features)
    other = gridworld(seed=1)
    assert other.fingerprint != grid.fingerprint
    assert not np.array_equal(other.features, grid.features)
    # the dynamics do not depend on the seed, only the features do
    assert (other.transitions != grid.transitions).nnz == 0


def test_parameters_are_kept_and_checked() -> None:
    mdp = gridworld(6, n_features=3, success=0.5, gamma=0.8, seed=4)
    assert mdp.n_states == 36 and mdp.n_features == 3 and mdp.gamma == 0.8
    assert mdp.params["size"] == 6 and mdp.params["seed"] == 4 and len(mdp.params["centres"]) == 3
    assert mdp.kind == "gridworld"
    for kwargs in ({"size": 0}, {"n_features": 0}, {"success": 1.5}, {"gamma": 1.0}):
        with pytest.raises(ModelError):
            gridworld(**{"size": 5, **kwargs})


@pytest.mark.parametrize("size,success", [(100, 0.7), (3, 0.7), (1, 0.7), (4, 0.35)])
def test_actions_with_the_same_intended_cell_have_identical_rows(size: int, success: float, grid: MDP) -> None:
    # At an edge, every move off the grid lands where "stay" does, so those actions are the same
    # distribution and their rows must be the same floats (a tie broken by rounding is no tie).
    mdp = grid if size == 100 and success == 0.7 else gridworld(size, success=success, seed=2)
    n = size * size
    states = np.arange(n) if n < 100 else np.array([0, size - 1, n - size, n - 1, size // 2, (size // 2) * size])
    ties = 0
    for s in states:
        row, col = divmod(int(s), size)
        landing = [s if not (0 <= row + dr < size and 0 <= col + dc < size) else (row + dr) * size + col + dc
                   for dr, dc in MOVES]
        for a in range(9):
            for b in range(a + 1, 9):
                first, second = mdp.transitions[a * n + s], mdp.transitions[b * n + s]
                if landing[a] == landing[b]:
                    ties += 1
                    assert np.array_equal(first.indices, second.indices), (s, a, b)
                    assert np.array_equal(first.data, second.data), (s, a, b, first.data, second.data)
                else:
                    assert (first != second).nnz > 0
    assert ties > 0


def test_corner_stay_probability_is_one_product_and_one_sum(grid: MDP) -> None:
    # The top-left corner: 6 of the 9 moves land on it (5 off the grid, and "stay").
    n = grid.n_states
    expected = 6 * ((1.0 - 0.7) / 9) + 0.7
    for action in (0, 1, 2, 3, 5, 8):  # the moves off the grid and stay
        row = grid.transitions[action * n]
        assert dict(zip(row.indices.tolist(), row.data.tolist(), strict=True))[0] == expected
