"""Pictures of a model and its plays (``irlx render``) on a grid world; the shot reconstruction.

Mini-golf pictures are checked in ``tests/cli/test_minigolf.py`` (they need the field model);
here the grid world, which builds in milliseconds, and ``likely_actions`` on tiny models
whose most likely moves are known by construction.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from irlx.cli import app
from irlx.envs.gridworld import gridworld
from irlx.errors import IrlxError
from irlx.model import MDP
from irlx.planning import optimal_policy
from irlx.render import likely_actions, render
from irlx.sampling import sample_trajectories
from tests.conftest import random_mdp
from tests.helpers_experiments import assert_picture

runner = CliRunner()


def ok(*args: str | Path) -> str:
    result = runner.invoke(app, list(map(str, args)))
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result.stdout


@pytest.fixture(scope="module")
def grid() -> MDP:
    return gridworld(12, n_features=3, seed=4)


def test_render_a_grid_world_with_trajectories(grid: MDP, tmp_path: Path) -> None:
    policy = optimal_policy(grid, np.array([0.6, -0.3, 0.1])).policy
    trajectories = sample_trajectories(grid, policy, 3, 20, np.random.default_rng(0))
    padded = np.concatenate([trajectories[0][:10], -np.ones(10, dtype=np.int64)])  # a shorter episode
    out = render(grid, tmp_path / "sub" / "grid.png", [*trajectories, padded], title="three plays")
    assert out == tmp_path / "sub" / "grid.png"
    assert_picture(out)


def test_render_a_bare_grid_world(grid: MDP, tmp_path: Path) -> None:
    assert_picture(render(grid, tmp_path / "bare.png", []), min_bytes=3_000)


def test_a_model_that_is_no_picture_is_refused(tmp_path: Path) -> None:
    with pytest.raises(IrlxError, match="grid worlds and mini-golf"):
        render(random_mdp(0), tmp_path / "x.png", [])  # 5 states: not a square grid
    assert not (tmp_path / "x.png").exists()


def test_likely_actions_recover_deterministic_moves() -> None:
    # 3 states on a line: action 0 moves right, 1 left, 2 stays, w.p. 0.8; each state w.p. 0.1 otherwise
    P = np.full((3, 3, 3), 0.1)
    for s in range(3):
        for a, target in enumerate([min(s + 1, 2), max(s - 1, 0), s]):
            P[a, s, target] += 0.7
    mdp = MDP.from_arrays(P, np.eye(3), np.array([1.0, 0.0, 0.0]), 0.9)
    np.testing.assert_array_equal(likely_actions(mdp, np.array([0, 1, 1, 2, 1, -1, -1])), [0, 2, 0, 1])
    assert likely_actions(mdp, np.array([1, -1])).size == 0


def test_likely_actions_on_a_grid_world_follow_the_policy_in_the_open(grid: MDP) -> None:
    # in the middle of the grid, the intended move is far more likely than any other
    size = 12
    middle = np.array([5 * size + 5, 5 * size + 6, 6 * size + 6, 6 * size + 5])
    actions = likely_actions(grid, middle)
    assert actions.shape == (3,)
    probs = grid.transitions[actions * grid.n_states + middle[:-1], middle[1:]]
    assert np.all(np.asarray(probs).ravel() > 0.7)


def test_cli_render_on_a_grid_world(tmp_path: Path) -> None:
    store = tmp_path / "store"
    ok("mdp", "create", "gridworld", "g", "--size", "10", "--features", "3", "--store", store)
    ok("demo", "generate", "g", "d", "--experts", "2", "--demos", "4", "--length", "25", "--store", store)
    ok("learn", "g", "d", "--max-iter", "4", "--store", store)
    for name, options in [("demos", ["--demos", "d", "--strategy", "expert-1"]), ("library", ["--library", "default"]),
                          ("policy", ["--library", "default", "--policy", "0"]), ("bare", [])]:
        out = tmp_path / f"{name}.png"
        assert f"wrote {out}" in ok("render", "g", out, *options, "--store", store)
        assert_picture(out, min_bytes=3_000)


def test_cli_render_refuses_a_model_that_is_no_picture(tmp_path: Path) -> None:
    store = tmp_path / "store"
    mdp = random_mdp(0)
    arrays = tmp_path / "tiny.npz"
    np.savez(arrays, P=mdp.transitions.toarray().reshape(3, 5, 5), phi=np.asarray(mdp.features),
             alpha=mdp.alpha, gamma=mdp.gamma)
    ok("mdp", "import", "tiny", arrays, "--store", store)
    result = runner.invoke(app, ["render", "tiny", str(tmp_path / "x.png"), "--store", str(store)])
    assert result.exit_code == 2, (result.output, result.exception)
    assert result.stderr.strip().startswith("irlx: error: ") and len(result.stderr.strip().splitlines()) == 1
