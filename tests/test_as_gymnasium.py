"""Stored models served as the Gymnasium env irlx/Model-v0, and matched strategies driving envs."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from irlx.envs.from_gymnasium import gymnasium_model
from irlx.errors import IrlxError
from irlx.gym_env import ENV_ID, MixedPolicy, ModelEnv, run_episodes
from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.sampling import empirical_feature_expectations
from irlx.store import Store
from irlx.transfer import learn_strategies, match_strategies, record_strategies
from tests.conftest import dense_occupancy, dense_transitions, random_mdp


@pytest.fixture
def stored(tmp_path: Path) -> tuple[Path, MDP]:
    mdp = random_mdp(4, n_states=6, n_actions=3, n_features=2)
    Store.open(tmp_path).save_model("tiny", mdp)
    return tmp_path, mdp


def test_the_registered_env_passes_gymnasiums_checker(stored) -> None:
    root, _ = stored
    env = gymnasium.make(ENV_ID, store=str(root), name="tiny", weights=[0.5, -1.0])
    check_env(env.unwrapped)
    assert env.observation_space == gymnasium.spaces.Discrete(6)
    assert env.action_space == gymnasium.spaces.Discrete(3)


def test_make_works_in_a_fresh_interpreter_without_importing_irlx(stored) -> None:
    """Gymnasium 1.x imports the module named before the colon; nothing of irlx is imported first."""
    root, mdp = stored
    script = (
        "import sys, json, gymnasium\n"
        "assert not any(m == 'irlx' or m.startswith('irlx.') for m in sys.modules)\n"
        f"env = gymnasium.make('irlx.gym_env:irlx/Model-v0', store={str(root)!r}, name='tiny', weights=[1, 0])\n"
        "obs, info = env.reset(seed=0)\n"
        "print(json.dumps([int(env.observation_space.n), int(env.action_space.n), info['features'].tolist()]))\n"
        "import irlx.gym_env\n"
        "print(gymnasium.make('irlx/Model-v0', store=%r, name='tiny').unwrapped.mdp.fingerprint)\n" % str(root)
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False,
                          cwd=root)
    assert done.returncode == 0, done.stderr
    first, second = done.stdout.splitlines()
    states, actions, features = json.loads(first)
    assert (states, actions) == (6, 3) and len(features) == 2
    assert second == mdp.fingerprint


def test_steps_follow_the_models_transitions_and_rewards(stored) -> None:
    root, mdp = stored
    w = np.array([0.3, -0.7])
    env = ModelEnv(store=root, name="tiny", weights=w)
    P = dense_transitions(mdp)
    draws = 3000
    obs, info = env.reset(seed=11)
    np.testing.assert_array_equal(info["features"], mdp.features[obs])
    counts = np.zeros((3, 6, 6))
    for _ in range(draws):
        s = int(obs)
        a = int(env.np_random.integers(3))
        obs, reward, terminated, truncated, info = env.step(a)
        assert reward == pytest.approx(float(mdp.features[s] @ w))  # the reward of the state left
        np.testing.assert_array_equal(info["features"], mdp.features[obs])
        assert not terminated and not truncated
        counts[a, s, obs] += 1
    visits = counts.sum(axis=2, keepdims=True)
    seen = visits[..., 0] > 50
    freq = counts / np.maximum(visits, 1)
    tolerance = 5 * np.sqrt(P * (1 - P) / np.maximum(visits, 1)) + 1e-12
    assert seen.sum() > 6
    assert np.all((np.abs(freq - P) <= tolerance)[seen])


def test_reset_samples_alpha(stored) -> None:
    root, mdp = stored
    env = ModelEnv(store=root, name="tiny")
    env.reset(seed=2)
    draws = 4000
    counts = np.bincount([int(env.reset()[0]) for _ in range(draws)], minlength=6)
    assert np.all(np.abs(counts / draws - mdp.alpha) <= 5 * np.sqrt(mdp.alpha * (1 - mdp.alpha) / draws))
    _, reward, *_ = env.step(0)
    assert reward == 0.0  # no weights, no reward


def test_bad_arguments_are_irlx_errors(stored) -> None:
    root, _ = stored
    with pytest.raises(IrlxError, match="entries"):
        ModelEnv(store=root, name="tiny", weights=[1.0, 2.0, 3.0])
    with pytest.raises(IrlxError, match="no model"):
        ModelEnv(store=root, name="absent")
    with pytest.raises(IrlxError, match="needs name"):
        ModelEnv(store=root)


def _exact_mixture_mu(mdp: MDP, policies: np.ndarray, mixture: np.ndarray) -> np.ndarray:
    """sum_i lambda_i alpha^T (I - gamma P_i)^-1 Phi by dense solves (independent of irlx.solvers)."""
    return sum(lam * dense_occupancy(mdp, pi) @ mdp.features for lam, pi in zip(mixture, policies, strict=True))


def _mc_agrees(states: np.ndarray, mdp: MDP, exact: np.ndarray) -> bool:
    """Empirical mu within 5 standard errors (plus the truncated tail) of the exact one."""
    per_episode = np.einsum("it,itk->ik", (mdp.gamma ** np.arange(states.shape[1]))[None, :] * (states >= 0),
                            mdp.features[np.maximum(states, 0)])
    se = per_episode.std(axis=0, ddof=1) / np.sqrt(states.shape[0])
    tail = mdp.gamma ** states.shape[1] / (1 - mdp.gamma)
    return bool(np.all(np.abs(per_episode.mean(axis=0) - exact) <= 5 * se + tail + 1e-9))


def test_a_matched_strategy_drives_the_env_to_its_exact_mu_by_monte_carlo() -> None:
    mdp = random_mdp(7, n_states=8, n_actions=3, n_features=3)
    rng = np.random.default_rng(0)
    targets = [Expert(StrategyKey(None, f"e{i}"), rng.uniform(0, 1.0 / (1 - mdp.gamma), 3)) for i in range(4)]
    library = learn_strategies(mdp, targets, Library.empty("lib", mdp), epsilon=0.1, seed=0).library
    distinct = np.unique(library.mu.round(9), axis=0)
    assert len(distinct) >= 2
    midpoint = distinct[:2].mean(axis=0)  # between two library policies: only a mixture reaches it
    matched = match_strategies(mdp, library, [Expert(StrategyKey(None, "mid"), midpoint)])
    mixed = [m for m in matched if m.point.policy_ids.size > 1]
    assert mixed, "the test needs a strategy matched by a true mixture"
    policy = MixedPolicy.of(library, mixed[0])
    exact = _exact_mixture_mu(mdp, policy.policies, policy.mixture)
    np.testing.assert_allclose(policy.mu, exact, atol=1e-9)
    states = run_episodes(ModelEnv(mdp=mdp), policy, episodes=1500, length=70, seed=4)
    assert _mc_agrees(states, mdp, exact)
    np.testing.assert_allclose(empirical_feature_expectations(mdp, states), exact, atol=0.5)


def test_one_policy_per_episode_not_per_step() -> None:
    """Two policies that each stay put, mixed 50/50: an episode never switches between them."""
    P = np.zeros((2, 2, 2))
    P[0] = np.eye(2)  # action 0 stays
    P[1] = [[0, 1], [1, 0]]  # action 1 swaps
    mdp = MDP.from_arrays(P, np.eye(2), [1.0, 0.0], 0.9)
    policies = np.array([[0, 0], [1, 0]])
    mus = np.array([dense_occupancy(mdp, p) @ mdp.features for p in policies])
    policy = MixedPolicy(policies, np.array([0.5, 0.5]), mus.mean(axis=0))
    states = run_episodes(ModelEnv(mdp=mdp), policy, episodes=400, length=6, seed=1)
    stayed = np.all(states == 0, axis=1)
    moved = np.all(states[:, 1:] == 1, axis=1)  # swap to 1, then policy [1, 0] stays there
    assert np.all(stayed | moved)
    assert 0.4 < stayed.mean() < 0.6


@pytest.mark.parametrize(("states", "actions", "fragment"), [
    (7, 3, "over 6 states but the env observes Discrete(7)"),  # more states: would run on, reading wrong rows
    (40, 3, "over 6 states but the env observes Discrete(40)"),  # a state past the policy's: an IndexError
    (6, 2, "actions 0..2 but the env's actions are Discrete(2)"),
])
def test_an_env_of_another_size_than_the_policy_is_refused(states: int, actions: int, fragment: str) -> None:
    policy = MixedPolicy(np.tile(np.arange(6) % 3, (2, 1)), np.array([0.5, 0.5]), np.zeros(2))
    env = ModelEnv(mdp=random_mdp(5, n_states=states, n_actions=actions, n_features=2))
    with pytest.raises(IrlxError, match=re.escape(fragment)):
        run_episodes(env, policy, episodes=5, length=50, seed=0)


def test_a_strategy_learned_on_frozen_lake_drives_the_real_env_to_its_mu() -> None:
    """Learn on the model of FrozenLake-v1, then play the mixture in Gymnasium's own FrozenLake."""
    mdp = gymnasium_model("FrozenLake-v1", features="tiles")
    goal_seeker = np.array([0.2, 4.0, 0.0, 0.1])  # letters F, G, H, S: mostly on the goal
    goal = Expert(StrategyKey(None, "goal"), goal_seeker)
    learned = learn_strategies(mdp, [goal], Library.empty("lib", mdp), epsilon=0.1, seed=0)
    policy = MixedPolicy.of(learned.library, learned.strategies[0])
    recorded = record_strategies(learned.library, learned.strategies, 0.1)  # what a stored library holds
    by_name = MixedPolicy.of_strategy(recorded, "goal")
    np.testing.assert_array_equal(by_name.policies, policy.policies)
    np.testing.assert_array_equal(by_name.mixture, policy.mixture)
    states = run_episodes(gymnasium.make("FrozenLake-v1"), policy, episodes=3000, length=80, seed=2)
    assert _mc_agrees(states, mdp, policy.mu)


def test_the_papers_models_pass_the_checker_too(paper_golf: MDP) -> None:
    from irlx.envs.gridworld import gridworld

    for mdp in (paper_golf, gridworld(20, n_features=5, seed=1)):
        env = gymnasium.make(ENV_ID, mdp=mdp, weights=np.linspace(-1, 1, mdp.n_features)).unwrapped
        check_env(env)
        obs, _ = env.reset(seed=0)
        _, reward, *_ = env.step(0)
        assert reward == pytest.approx(float(mdp.features[obs] @ env.weights))
