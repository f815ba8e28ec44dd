"""Models built from Gymnasium's toy-text envs, checked against the envs themselves."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
import scipy.sparse as sp
from gymnasium import spaces

from irlx.envs.from_gymnasium import gymnasium_model, model_from_env, parse_env_kwargs
from irlx.errors import IrlxError, ModelError


class ChainEnv(gymnasium.Env):
    """A user's toy-text env: 3 states, no ``initial_state_distrib``, resets to 0 or 1 (1/4, 3/4)."""

    def __init__(self, row_sum: float = 1.0, space: str = "discrete") -> None:
        self.observation_space = spaces.Discrete(3) if space == "discrete" else spaces.Box(0, 1, (1,))
        self.action_space = spaces.Discrete(2)
        # action 0 moves right with 0.5 (listed twice as 0.25), action 1 stays; 2 is the goal (done)
        self.P = {s: {0: [(0.25 * row_sum, min(s + 1, 2), 0, s + 1 >= 2), (0.25, min(s + 1, 2), 0, s + 1 >= 2),
                          (0.5, s, 0, False)],
                      1: [(1.0, s, 0, False)]} for s in range(3)}
        self.s = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.s = int(self.np_random.random() < 0.75)
        return self.s, {}

    def step(self, action):
        raise NotImplementedError


gymnasium.register(id="irlxtest/Chain-v0", entry_point=ChainEnv)


def test_frozen_lake_transitions_match_the_env_by_monte_carlo() -> None:
    """Each (s, a) row equals the frequencies of the real env's steps from s (slippery FrozenLake)."""
    mdp = gymnasium_model("FrozenLake-v1")
    env = gymnasium.make("FrozenLake-v1").unwrapped
    env.reset(seed=3)
    desc = env.desc.ravel()
    draws = 400
    for s in np.flatnonzero((desc != b"H") & (desc != b"G")):
        for a in range(4):
            counts = np.zeros(16)
            for _ in range(draws):
                env.s = int(s)
                nxt, *_ = env.step(a)
                counts[nxt] += 1
            p = mdp.action_matrix(a)[s].toarray().ravel()
            assert np.all(np.abs(counts / draws - p) <= 5 * np.sqrt(p * (1 - p) / draws) + 1e-12)


def test_duplicate_successors_are_summed_and_done_states_absorb() -> None:
    mdp = gymnasium_model("FrozenLake-v1")
    # left from the top-left corner: the slips up and left both stay put, down moves
    assert mdp.action_matrix(0)[0, 0] == pytest.approx(2 / 3)
    assert mdp.action_matrix(0)[0, 4] == pytest.approx(1 / 3)
    desc = gymnasium.make("FrozenLake-v1").unwrapped.desc.ravel()
    terminal = np.flatnonzero((desc == b"H") | (desc == b"G"))
    assert mdp.params["absorbing_states"] == terminal.size
    for a in range(4):
        block = mdp.action_matrix(a)
        for s in terminal:
            assert block[s].nnz == 1 and block[s, s] == 1.0


def test_taxi_stays_sparse_and_takes_the_envs_initial_distribution() -> None:
    mdp = gymnasium_model("Taxi-v4")
    env = gymnasium.make("Taxi-v4").unwrapped
    assert (mdp.n_states, mdp.n_actions) == (500, 6)
    assert sp.issparse(mdp.transitions) and mdp.nnz == 500 * 6  # deterministic moves, no dense block
    np.testing.assert_array_equal(mdp.alpha, env.initial_state_distrib)
    assert mdp.params["alpha"] == "initial_state_distrib"
    np.testing.assert_array_equal(mdp.features, np.eye(500))


def test_alpha_of_an_env_without_initial_distribution_is_estimated_from_seeded_resets() -> None:
    mdp = gymnasium_model("irlxtest/Chain-v0", resets=4000, seed=5)
    assert mdp.params["alpha"] == "estimated" and mdp.params["resets"] == 4000
    assert mdp.alpha[2] == 0
    assert abs(mdp.alpha[1] - 0.75) < 5 * np.sqrt(0.75 * 0.25 / 4000)
    again = gymnasium_model("irlxtest/Chain-v0", resets=4000, seed=5)
    assert again.fingerprint == mdp.fingerprint
    assert gymnasium_model("irlxtest/Chain-v0", resets=4000, seed=6).fingerprint != mdp.fingerprint
    # the two 0.25 entries of the same successor are one 0.5; the goal absorbs every action
    assert mdp.action_matrix(0)[1, 2] == pytest.approx(0.5)
    assert mdp.action_matrix(0)[2, 2] == 1.0 and mdp.action_matrix(1)[2, 2] == 1.0


def test_resets_that_would_not_fit_in_memory_are_refused_before_any_reset() -> None:
    """--resets 10^11 allocated every reset's seed word at once: numpy's MemoryError traceback."""
    with pytest.raises(IrlxError, match=r"^resets 100000000000 .* of memory, more than"):
        gymnasium_model("irlxtest/Chain-v0", resets=100_000_000_000)


def test_tiles_are_one_indicator_per_map_letter() -> None:
    mdp = gymnasium_model("FrozenLake8x8-v1", features="tiles")
    desc = gymnasium.make("FrozenLake8x8-v1").unwrapped.desc.ravel()
    letters = mdp.params["tiles"]
    assert letters == sorted({c.decode() for c in desc})
    assert np.all(mdp.features.sum(axis=1) == 1)
    for s, cell in enumerate(desc):
        assert letters[int(np.argmax(mdp.features[s]))] == cell.decode()


def test_user_feature_function_and_its_checks(tmp_path, monkeypatch) -> None:
    (tmp_path / "user_features.py").write_text(
        "import numpy as np\n"
        "def rows(env):\n    n = env.observation_space.n\n    return np.c_[np.arange(n) / (n - 1), np.ones(n)]\n"
        "def wide(env):\n    return np.full((env.observation_space.n, 2), 1.5)\n"
        "def short(env):\n    return np.zeros((3, 2))\n"
    )
    monkeypatch.chdir(tmp_path)
    mdp = gymnasium_model("FrozenLake-v1", features="user_features:rows")
    assert mdp.params["features"] == "user_features:rows"
    np.testing.assert_allclose(mdp.features[:, 0], np.arange(16) / 15)
    with pytest.raises(ModelError, match=r"\[0, 1\]"):
        gymnasium_model("FrozenLake-v1", features="user_features:wide")
    with pytest.raises(ModelError, match=r"\(16, k\)"):
        gymnasium_model("FrozenLake-v1", features="user_features:short")
    with pytest.raises(ModelError, match="no function"):
        gymnasium_model("FrozenLake-v1", features="user_features:missing")
    with pytest.raises(ModelError, match="cannot import"):
        gymnasium_model("FrozenLake-v1", features="no_such_module_xyz:f")


@pytest.mark.parametrize(("env_id", "kwargs", "features", "message"), [
    ("NoSuchEnv-v0", {}, "onehot", "cannot make"),
    ("CartPole-v1", {}, "onehot", "Discrete"),
    ("Blackjack-v1", {}, "onehot", "Discrete"),
    ("FrozenLake-v1", {"no_such_keyword": 1}, "onehot", "cannot make"),
    ("CliffWalking-v1", {}, "tiles", "desc"),
    ("FrozenLake-v1", {}, "bogus", "onehot, tiles or MODULE:FUNCTION"),
    ("irlxtest/Chain-v0", {"row_sum": 0.5}, "onehot", "sum to 1"),
    ("irlxtest/Chain-v0", {"space": "box"}, "onehot", "Discrete"),
])
def test_bad_envs_are_refused_with_one_clear_error(env_id, kwargs, features, message) -> None:
    with pytest.raises(ModelError, match=message):
        gymnasium_model(env_id, env_kwargs=kwargs, features=features)


def test_p_as_nested_lists_reads_as_the_dict_does() -> None:
    env = gymnasium.make("irlxtest/Chain-v0").unwrapped
    as_dict = model_from_env(env, resets=200)
    env.P = [[env.P[s][a] for a in range(2)] for s in range(3)]
    assert model_from_env(env, resets=200).fingerprint == as_dict.fingerprint
    env.P = env.P[:2]
    with pytest.raises(ModelError, match="no entry for state 2"):
        model_from_env(env)


def test_an_env_without_p_is_refused() -> None:
    env = gymnasium.make("irlxtest/Chain-v0").unwrapped
    del env.P
    with pytest.raises(ModelError, match=r"unwrapped\.P"):
        model_from_env(env)


@pytest.mark.parametrize("text", ["[1, 2]", "not json", "3"])
def test_env_kwargs_must_be_a_json_object(text) -> None:
    with pytest.raises(ModelError, match="JSON object"):
        parse_env_kwargs(text)
    assert parse_env_kwargs('{"is_slippery": false}') == {"is_slippery": False}


def test_resets_past_their_limit_are_refused_before_any_reset() -> None:
    from irlx.limits import MAX_RESETS

    with pytest.raises(IrlxError, match=rf"^resets {10 * MAX_RESETS} is past its limit of {MAX_RESETS:,}"):
        gymnasium_model("irlxtest/Chain-v0", resets=10 * MAX_RESETS)
