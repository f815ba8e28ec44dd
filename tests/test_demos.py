"""Demonstrations: generated experts and the CSV importer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from irlx.demos import DemoSet, generate_demos, parse_demo_csv, read_demo_csv
from irlx.envs.gridworld import gridworld
from irlx.errors import DemoError, FingerprintError
from irlx.model import MDP
from irlx.planning import optimal_policy
from tests.conftest import random_mdp


@pytest.fixture(scope="module")
def grid() -> MDP:
    return gridworld(6, seed=1)


def test_generate_demos_shapes_labels_and_weights(grid: MDP) -> None:
    demos = generate_demos(grid, experts=3, demos=4, length=7, seed=5)
    assert demos.trajectories.shape == (12, 7)
    assert demos.labels == ("expert-0", "expert-1", "expert-2")
    np.testing.assert_array_equal(demos.strategy, np.repeat(np.arange(3), 4))
    assert demos.expert_weights.shape == (3, grid.n_features)
    assert np.all(np.abs(demos.expert_weights) <= 1)
    assert demos.trajectories.min() >= 0 and demos.trajectories.max() < grid.n_states
    assert demos.fingerprint == grid.fingerprint
    np.testing.assert_array_equal(demos.lengths(), 7)
    assert demos.params == {"experts": 3, "demos": 4, "length": 7, "seed": 5, "source": "generated"}
    # each expert acts by its own optimal policy: every step is a possible move under it
    P = grid.transitions
    for j, w in enumerate(demos.expert_weights):
        policy = optimal_policy(grid, w / np.abs(w).sum()).policy
        traj = demos.strategy_trajectories(f"expert-{j}")
        rows = policy[traj[:, :-1]] * grid.n_states + traj[:, :-1]
        assert np.all(np.asarray(P[rows.ravel(), traj[:, 1:].ravel()]).ravel() > 0)
    assert set(demos.feature_expectations(grid)) == set(demos.labels)


def test_generate_demos_is_seeded_and_prefix_stable(grid: MDP) -> None:
    a = generate_demos(grid, experts=3, demos=2, length=5, seed=1)
    b = generate_demos(grid, experts=3, demos=2, length=5, seed=1)
    np.testing.assert_array_equal(a.trajectories, b.trajectories)
    more = generate_demos(grid, experts=4, demos=2, length=5, seed=1)
    np.testing.assert_array_equal(more.expert_weights[:3], a.expert_weights)
    np.testing.assert_array_equal(more.trajectories[:6], a.trajectories)
    with pytest.raises(DemoError):
        generate_demos(grid, experts=0)


def test_demo_set_checks_its_model(grid: MDP) -> None:
    demos = generate_demos(grid, experts=1, demos=1, length=3)
    with pytest.raises(FingerprintError):
        demos.check_model(gridworld(6, seed=2))
    with pytest.raises(DemoError, match="NUL"):
        DemoSet(np.zeros((1, 2), dtype=np.int64), np.zeros(1, dtype=np.int64), ("a\x00b",), "")
    with pytest.raises(DemoError, match="lone surrogate"):  # h5py cannot encode it: refused before the store
        DemoSet(np.zeros((1, 2), dtype=np.int64), np.zeros(1, dtype=np.int64), ("a\ud800",), "")
    with pytest.raises(DemoError, match="every strategy label"):
        DemoSet(np.zeros((2, 2), dtype=np.int64), np.zeros(2, dtype=np.int64), ("a", "b"), "")


@pytest.mark.parametrize("posterior, message", [
    (np.full((2, 3), 1 / 3), "one row per trajectory and one column per strategy"),
    (np.array([[0.5, 0.4], [0.0, 1.0]]), "distribution"),
    (np.array([[1.5, -0.5], [0.0, 1.0]]), "distribution"),
    (np.array([[np.nan, 1.0], [0.0, 1.0]]), "distribution"),
])
def test_a_posterior_is_one_distribution_per_trajectory(posterior: np.ndarray, message: str) -> None:
    trajectories, strategy = np.zeros((2, 2), dtype=np.int64), np.array([0, 1])
    DemoSet(trajectories, strategy, ("a", "b"), "", posterior=np.array([[0.9, 0.1], [0.2, 0.8]]))
    with pytest.raises(DemoError, match=message):
        DemoSet(trajectories, strategy, ("a", "b"), "", posterior=posterior)


VALID = """strategy,episode,t,state
left,0,0,1
left,0,1,2
left,0,2,3
left,1,0,0
left,1,1,4
right,0,0,2
right,0,1,2
"""


def _write(tmp_path: Path, text: str, name: str = "demos.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_valid_csv(tmp_path: Path) -> None:
    mdp = random_mdp(0)
    demos = read_demo_csv(_write(tmp_path, VALID), mdp)
    assert demos.labels == ("left", "right")
    np.testing.assert_array_equal(demos.trajectories, [[1, 2, 3], [0, 4, -1], [2, 2, -1]])
    np.testing.assert_array_equal(demos.strategy, [0, 0, 1])
    np.testing.assert_array_equal(demos.lengths(), [3, 2, 2])
    assert demos.fingerprint == mdp.fingerprint
    # column order is free and rows may come in any order
    shuffled = "state,t,episode,strategy\n" + "\n".join(
        ",".join(reversed(line.split(","))) for line in reversed(VALID.strip().splitlines()[1:])
    )
    again = parse_demo_csv(shuffled, mdp)
    assert set(again.labels) == {"left", "right"}
    for label in demos.labels:
        assert sorted(map(tuple, again.strategy_trajectories(label))) == sorted(
            map(tuple, demos.strategy_trajectories(label)))


@pytest.mark.parametrize(
    "text,message",
    [
        ("", "empty demo file"),
        ("strategy,episode,t,state\n", "header but no rows"),
        ("strategy,episode,t\nleft,0,0\n", "missing state"),
        ("strategy,episode,t,state,action\nleft,0,0,1,2\n", "unexpected action"),
        ("strategy,episode,time,state\nleft,0,0,1\n", "missing t; unexpected time"),
        ("strategy,episode,t,state\nleft,0,0,one\n", "line 2: state must be an integer, got 'one'"),
        ("strategy,episode,t,state\nleft,0,0,1\nleft,0,1.5,1\n", "line 3: t must be an integer"),
        ("strategy,episode,t,state\nleft,0,0,5\n", "line 2: state 5 outside the model's 0..4"),
        ("strategy,episode,t,state\nleft,0,0,-1\n", "state -1 outside"),
        ("strategy,episode,t,state\nleft,0,0,1\nleft,0,2,1\n", "left/0 skips time steps"),
        ("strategy,episode,t,state\nleft,0,1,1\n", "skips time steps"),
        ("strategy,episode,t,state\nleft,0,0,1\nleft,0,0,2\n", "step 0 of left/0 given twice"),
        ("strategy,episode,t,state\nleft,0,0,1,9\n", "line 2 has 5 fields"),
        ("strategy,episode,t,state\n,0,0,1\n", "empty strategy"),
        ("strategy,episode,t,state\nleft,0,-1,1\n", "negative time step"),
        ("strategy,episode,t,state\nle\x00ft,0,0,1\n", "NUL"),
    ],
)
def test_bad_csv_is_a_demo_error_naming_the_file(tmp_path: Path, text: str, message: str) -> None:
    path = _write(tmp_path, text, "bad-demos.csv")
    with pytest.raises(DemoError) as info:
        read_demo_csv(path, random_mdp(0))
    assert str(path) in str(info.value)
    assert message in str(info.value)


def test_unreadable_csv(tmp_path: Path) -> None:
    with pytest.raises(DemoError, match=r"absent\.csv: no such file"):
        read_demo_csv(tmp_path / "absent.csv", random_mdp(0))
    path = tmp_path / "binary.csv"
    path.write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(DemoError, match=r"binary\.csv"):
        read_demo_csv(path, random_mdp(0))
