"""Sampled trajectories against the exact feature expectations they estimate."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from irlx.envs.gridworld import gridworld
from irlx.errors import ModelError
from irlx.model import MDP
from irlx.planning import feature_expectations, mixture_feature_expectations, optimal_policy
from irlx.sampling import (
    STEP_BLOCK,
    discounts,
    empirical_feature_expectations,
    episode_features,
    sample_each,
    sample_mixture,
    sample_trajectories,
)
from tests.conftest import dense_transitions, random_mdp, unit_l1

#: gamma = 0.9: 0.9^400 ~ 5e-19, far below the Monte-Carlo error, so truncation is negligible
LONG = 400


def _episode_returns(mdp: MDP, trajectories: np.ndarray) -> np.ndarray:
    """Per-episode discounted feature sums ``(m, k)``: their mean is mu_hat, their spread its error."""
    return np.einsum("t,itk->ik", discounts(mdp.gamma, trajectories.shape[1]), mdp.features[trajectories])


def _assert_within_standard_errors(returns: np.ndarray, exact: np.ndarray, n_se: float = 4.0) -> None:
    mean = returns.mean(axis=0)
    se = returns.std(axis=0, ddof=1) / np.sqrt(returns.shape[0])
    assert np.all(np.abs(mean - exact) <= n_se * se + 1e-12), (mean, exact, se)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_monte_carlo_mu_matches_exact_mu(seed: int) -> None:
    mdp = random_mdp(seed)
    policy = np.random.default_rng(seed).integers(mdp.n_actions, size=mdp.n_states)
    traj = sample_trajectories(mdp, policy, 8000, LONG, np.random.default_rng(seed))
    assert traj.shape == (8000, LONG)
    returns = _episode_returns(mdp, traj)
    np.testing.assert_allclose(empirical_feature_expectations(mdp, traj), returns.mean(axis=0), atol=1e-12)
    _assert_within_standard_errors(returns, feature_expectations(mdp, policy))


def test_monte_carlo_mu_matches_truncated_exact_mu_on_a_grid() -> None:
    """Short demos: compare with ``sum_{t<L} gamma^t alpha^T P_pi^t Phi`` by repeated sparse matvecs."""
    mdp = gridworld(10, seed=3)
    w = unit_l1(np.random.default_rng(3).uniform(-1.0, 1.0, size=mdp.n_features))
    policy = optimal_policy(mdp, w).policy
    length = 25
    P_pi_T = mdp.policy_matrix(policy).T.tocsr()
    d, truncated = mdp.alpha.copy(), np.zeros(mdp.n_features)
    for t in range(length):
        truncated += mdp.gamma**t * (mdp.features.T @ d)
        d = P_pi_T @ d
    traj = sample_trajectories(mdp, policy, 6000, length, np.random.default_rng(5))
    _assert_within_standard_errors(_episode_returns(mdp, traj), truncated)
    # and the truncation is visible: the infinite-horizon mu differs by more than the error
    assert np.abs(feature_expectations(mdp, policy) - truncated).max() > 0.1


def test_one_step_frequencies_match_the_transition_row() -> None:
    base = random_mdp(11, n_states=6, sparsity=0.5)
    alpha = np.zeros(base.n_states)
    alpha[2] = 1.0
    mdp = MDP.from_arrays(base.transitions, base.features, alpha, base.gamma)
    policy = np.full(mdp.n_states, 1)
    m = 20000
    traj = sample_trajectories(mdp, policy, m, 2, np.random.default_rng(0))
    assert np.all(traj[:, 0] == 2)
    row = dense_transitions(mdp)[1, 2]
    freq = np.bincount(traj[:, 1], minlength=mdp.n_states) / m
    assert np.all(freq[row == 0] == 0)
    se = np.sqrt(row * (1 - row) / m)
    assert np.all(np.abs(freq - row) <= 4 * se + 1e-12)


def test_samples_follow_nonzero_transitions() -> None:
    mdp = random_mdp(4, n_states=6, sparsity=0.6)
    policy = np.arange(mdp.n_states) % mdp.n_actions
    traj = sample_trajectories(mdp, policy, 200, 50, np.random.default_rng(1))
    P = dense_transitions(mdp)
    assert np.all(P[policy[traj[:, :-1]], traj[:, :-1], traj[:, 1:]] > 0)
    assert np.all(mdp.alpha[traj[:, 0]] > 0)


def test_mixture_monte_carlo_matches_exact_mixture_mu() -> None:
    mdp = random_mdp(6)
    rng = np.random.default_rng(6)
    policies = rng.integers(mdp.n_actions, size=(3, mdp.n_states))
    weights = np.array([0.2, 0.5, 0.3])
    m = 9000
    traj, components = sample_mixture(mdp, policies, weights, m, LONG, np.random.default_rng(7))
    assert traj.shape == (m, LONG) and components.shape == (m,)
    freq = np.bincount(components, minlength=3) / m
    assert np.all(np.abs(freq - weights) <= 4 * np.sqrt(weights * (1 - weights) / m))
    mus = np.array([feature_expectations(mdp, p) for p in policies])
    _assert_within_standard_errors(_episode_returns(mdp, traj), mixture_feature_expectations(mus, weights))
    # each episode follows its own component for the whole episode
    P = dense_transitions(mdp)
    acting = policies[components[:, None], traj[:, :-1]]
    assert np.all(P[acting, traj[:, :-1], traj[:, 1:]] > 0)


def test_seeded_rollouts_repeat_exactly() -> None:
    mdp = gridworld(8, seed=1)
    policy = np.arange(mdp.n_states) % mdp.n_actions
    a = sample_trajectories(mdp, policy, 50, 30, np.random.default_rng(42))
    b = sample_trajectories(mdp, policy, 50, 30, np.random.default_rng(42))
    c = sample_trajectories(mdp, policy, 50, 30, np.random.default_rng(43))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    policies = np.stack([policy, np.zeros_like(policy)])
    ma = sample_mixture(mdp, policies, [0.4, 0.6], 50, 30, np.random.default_rng(9))
    mb = sample_mixture(mdp, policies, [0.4, 0.6], 50, 30, np.random.default_rng(9))
    np.testing.assert_array_equal(ma[0], mb[0])
    np.testing.assert_array_equal(ma[1], mb[1])


def test_padding_contributes_nothing(tiny_mdp: MDP) -> None:
    traj = np.array([[0, 1, -1, -1], [2, -1, -1, -1]])
    g = tiny_mdp.gamma
    expected = (tiny_mdp.features[0] + g * tiny_mdp.features[1] + tiny_mdp.features[2]) / 2
    np.testing.assert_allclose(empirical_feature_expectations(tiny_mdp, traj), expected)


def test_episode_features_are_each_episodes_own_discounted_sum(tiny_mdp: MDP) -> None:
    """Per episode, as EM's k-means and likelihood scores use them: a plain sum over each episode's own steps."""
    rng = np.random.default_rng(3)
    traj = rng.integers(0, tiny_mdp.n_states, size=(6, 5))
    for i, length in enumerate([5, 1, 3, 2, 4, 5]):
        traj[i, length:] = -1
    expected = [sum(tiny_mdp.gamma ** t * tiny_mdp.features[s] for t, s in enumerate(row) if s >= 0) for row in traj]
    np.testing.assert_allclose(episode_features(tiny_mdp, traj), expected, rtol=1e-14)
    for malformed in (np.zeros(3, dtype=int), np.zeros((0, 3), dtype=int), np.zeros((2, 3, 1), dtype=int)):
        with pytest.raises(ModelError, match="non-empty"):
            episode_features(tiny_mdp, malformed)


def test_bad_sampling_arguments(tiny_mdp: MDP) -> None:
    policy = np.zeros(tiny_mdp.n_states, dtype=int)
    with pytest.raises(ModelError):
        sample_trajectories(tiny_mdp, policy, 0, 5, np.random.default_rng(0))
    with pytest.raises(ModelError):
        sample_trajectories(tiny_mdp, policy, 5, 0, np.random.default_rng(0))
    with pytest.raises(ModelError, match="distribution"):
        sample_mixture(tiny_mdp, np.stack([policy, policy]), [0.7, 0.7], 5, 5, np.random.default_rng(0))
    with pytest.raises(ModelError):
        empirical_feature_expectations(tiny_mdp, np.zeros((0, 3), dtype=int))


def _reference_rollout(mdp: MDP, policies: np.ndarray, components: np.ndarray, length: int,
                       rng: np.random.Generator) -> np.ndarray:
    """The sampler as first written: one search of the whole CSR running sum per step, clipped to the row.

    Kept as the reference the row-wise search must reproduce bit for bit (the README's tables were
    made with it).
    """
    n, P = mdp.n_states, mdp.transitions
    cum = np.cumsum(mdp.alpha)
    states = np.minimum(np.searchsorted(cum, rng.random(components.size) * cum[-1], side="right"), n - 1)
    out = np.empty((components.size, length), dtype=np.int64)
    out[:, 0] = states
    row_cum = np.cumsum(P.data)
    for t in range(1, length):
        rows = policies[components, states] * n + states
        lo, hi = P.indptr[rows], P.indptr[rows + 1]
        u = rng.random(components.size)
        before = row_cum[lo] - P.data[lo]
        targets = before + u * (row_cum[hi - 1] - before)
        pos = np.clip(np.searchsorted(row_cum, targets, side="right"), lo, hi - 1)
        states = P.indices[pos]
        out[:, t] = states
    return out


def _wide_rows_mdp(seed: int) -> MDP:
    """Rows of 1 to 40 entries, some of them explicit zeros, so the search takes every number of steps."""
    rng = np.random.default_rng(seed)
    n, m = 48, 3
    P = np.zeros((m, n, n))
    for a in range(m):
        for s in range(n):
            width = int(rng.integers(1, 41))
            cols = rng.choice(n, size=width, replace=False)
            P[a, s, cols] = rng.random(width) * (rng.random(width) > 0.1)
            P[a, s, cols[0]] += 1e-3
    P /= P.sum(axis=2, keepdims=True)
    alpha = rng.random(n)
    return MDP.from_arrays(P, rng.random((n, 2)), alpha / alpha.sum(), 0.9)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_rollouts_are_bit_identical_to_the_whole_array_search(seed: int) -> None:
    """Same seed, same trajectories as the reference, over step blocks, mixtures and rows of any width."""
    length = 2 * STEP_BLOCK + 7
    for mdp in (_wide_rows_mdp(seed), random_mdp(seed, n_states=7, sparsity=0.6), gridworld(12, seed=seed)):
        rng = np.random.default_rng(seed)
        policy = rng.integers(mdp.n_actions, size=mdp.n_states)
        got = sample_trajectories(mdp, policy, 300, length, np.random.default_rng(seed + 10))
        want = _reference_rollout(mdp, policy[None, :], np.zeros(300, dtype=np.int64), length,
                                  np.random.default_rng(seed + 10))
        np.testing.assert_array_equal(got, want)
        policies = rng.integers(mdp.n_actions, size=(3, mdp.n_states))
        got, components = sample_mixture(mdp, policies, [0.5, 0.2, 0.3], 200, length,
                                          np.random.default_rng(seed + 20))
        reference_rng = np.random.default_rng(seed + 20)
        reference_components = reference_rng.choice(3, size=200, p=np.array([0.5, 0.2, 0.3]))
        np.testing.assert_array_equal(components, reference_components)
        np.testing.assert_array_equal(got, _reference_rollout(mdp, policies, components, length, reference_rng))


def test_rollouts_leave_the_stream_where_the_reference_does() -> None:
    """Drawn in blocks of steps, the uniforms are the same numbers as one draw per step: what follows is too."""
    mdp = gridworld(6, seed=2)
    policy = np.zeros(mdp.n_states, dtype=np.int64)
    ours, reference = np.random.default_rng(3), np.random.default_rng(3)
    sample_trajectories(mdp, policy, 17, STEP_BLOCK + 3, ours)
    _reference_rollout(mdp, policy[None, :], np.zeros(17, dtype=np.int64), STEP_BLOCK + 3, reference)
    assert ours.random() == reference.random()


def test_successor_counts_fit_the_transition_rows() -> None:
    """One step from every (state, action) of a tiny model: chi-square of the successor counts against P."""
    mdp = _wide_rows_mdp(5)
    P = dense_transitions(mdp)
    starts = np.arange(mdp.n_states)
    alpha = np.zeros(mdp.n_states)
    p_values = []
    for state in starts[:12]:
        alpha[:] = 0.0
        alpha[state] = 1.0
        one = MDP.from_arrays(mdp.transitions, mdp.features, alpha, mdp.gamma)
        for action in range(mdp.n_actions):
            policy = np.full(mdp.n_states, action)
            traj = sample_trajectories(one, policy, 4000, 2, np.random.default_rng(100 * state + action))
            counts = np.bincount(traj[:, 1], minlength=mdp.n_states)
            row = P[action, state]
            assert np.all(counts[row == 0] == 0)
            support = row > 0
            if support.sum() > 1:
                p_values.append(stats.chisquare(counts[support], 4000 * row[support]).pvalue)
    # 36 independent tests: under the null their p-values are uniform; none should be tiny
    assert min(p_values) > 1e-4
    assert stats.kstest(p_values, "uniform").pvalue > 1e-3


def test_sample_each_is_the_same_as_one_call_per_policy() -> None:
    """One rollout of every policy's episodes draws what consecutive calls draw, and leaves the stream there too."""
    mdp = _wide_rows_mdp(7)
    rng = np.random.default_rng(7)
    policies = rng.integers(mdp.n_actions, size=(4, mdp.n_states))
    together, apart = np.random.default_rng(8), np.random.default_rng(8)
    got = sample_each(mdp, policies, 30, STEP_BLOCK + 5, together)
    want = np.stack([sample_trajectories(mdp, p, 30, STEP_BLOCK + 5, apart) for p in policies])
    np.testing.assert_array_equal(got, want)
    assert together.random() == apart.random()
