"""Soft hole experts (``demo generate --hole-experts --temperature T``, an experiment's ``[experts] temperature``).

Each is the soft-optimal policy of its chosen weight over ``T``, planned where a sunk ball stays
sunk: checked here against the soft Bellman equation, the policy's values found by plain fixed-point
sweeps on matrices built in the test, its ``mu`` against a Monte-Carlo mean in the field's own model,
and the choice against the deterministic experts'.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.special import logsumexp

from irlx.envs.minigolf import Field
from irlx.envs.minigolf.experts import (
    HoleExpert,
    absorbing_model,
    generate_hole_demos,
    soft_hole_experts,
)
from irlx.envs.registry import Built, GolfExperts, MiniGolf
from irlx.errors import ParameterError
from irlx.model import MDP
from irlx.sampling import sample_stochastic

SHOTS, TEMPERATURE = 50, 0.05


@pytest.fixture(scope="module")
def soft(mdp: MDP, field: Field, experts: list[HoleExpert]) -> list[HoleExpert]:
    """The folder's hole experts (100 candidates, 20 episodes of 50 shots, seed 2013), made soft."""
    return soft_hole_experts(mdp, field, experts, TEMPERATURE)


def test_each_is_soft_optimal_for_its_weight_over_t_where_a_sunk_ball_stays(soft: list[HoleExpert], mdp: MDP,
                                                                           field: Field) -> None:
    """pi = exp(Q - V) with V the policy's own soft values (r + h, by 400 sweeps: gamma^400 < 1e-18) in the
    absorbing model."""
    planner = absorbing_model(mdp, field)
    n, m = mdp.n_states, mdp.n_actions
    actions = [planner.action_matrix(a) for a in range(m)]
    for expert in soft:
        pi = expert.policy
        assert pi.shape == (n, m) and np.allclose(pi.sum(axis=1), 1.0) and pi.min() >= 0
        reward = mdp.features @ (expert.weight / np.abs(expert.weight).sum() / TEMPERATURE)
        p_pi = sum(sp.diags(pi[:, a]) @ actions[a] for a in range(m))
        h = -np.where(pi > 0, pi * np.log(np.where(pi > 0, pi, 1.0)), 0.0).sum(axis=1)
        values = np.zeros(n)
        for _ in range(400):
            values = reward + h + mdp.gamma * (p_pi @ values)
        q = np.stack([reward + mdp.gamma * actions[a] @ values for a in range(m)])  # (M, N)
        np.testing.assert_allclose(pi, np.exp(q - logsumexp(q, axis=0)).T, atol=1e-8)


def test_each_keeps_the_choice_and_its_mu_is_the_mean_of_its_demonstrations(soft: list[HoleExpert],
                                                                            experts: list[HoleExpert],
                                                                            mdp: MDP) -> None:
    """The same holes, weights and selection counts; mu and value its own in the field's model (with resets)."""
    rng = np.random.default_rng(12)
    episodes = 400
    discount = mdp.gamma ** np.arange(SHOTS)
    tail = mdp.gamma**SHOTS / (1 - mdp.gamma)  # what 50 shots leave out of the discounted sum, at most
    for expert, hard in zip(soft, experts, strict=True):
        assert expert.hole == hard.hole
        np.testing.assert_array_equal(expert.weight, hard.weight)
        np.testing.assert_array_equal(expert.counts, hard.counts)
        assert expert.value == pytest.approx(float(expert.weight @ expert.mu), abs=1e-12)
        sums = np.einsum("t,etk->ek", discount, mdp.features[sample_stochastic(mdp, expert.policy, episodes, SHOTS,
                                                                               rng)])
        error = 5 * sums.std(axis=0) / np.sqrt(episodes) + tail
        assert np.all(np.abs(sums.mean(axis=0) - expert.mu) <= error), expert.hole


def test_a_soft_demo_set_has_the_deterministic_ones_experts_and_says_its_temperature(mdp: MDP) -> None:
    options = {"candidates": 40, "demos": 6, "length": 30, "selection_episodes": 8, "seed": 3}
    hard, soft = generate_hole_demos(mdp, **options), generate_hole_demos(mdp, **options, temperature=TEMPERATURE)
    assert soft.labels == hard.labels and soft.trajectories.shape == hard.trajectories.shape
    np.testing.assert_array_equal(soft.expert_weights, hard.expert_weights)
    assert soft.params["temperature"] == TEMPERATURE and "temperature" not in hard.params
    assert not np.array_equal(soft.trajectories, hard.trajectories)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ParameterError, match="temperature"):
            generate_hole_demos(mdp, **options, temperature=bad)


def test_an_experiments_soft_hole_experts_are_soft_hole_experts_of_its_choice(soft: list[HoleExpert], mdp: MDP,
                                                                              field: Field) -> None:
    """[experts] temperature: the choice the same settings and stream make (the ``experts`` fixture's), made soft."""
    settings = GolfExperts(candidates=100, selection_episodes=20, temperature=TEMPERATURE)
    got = MiniGolf().experts(Built(mdp, field), settings, SHOTS, np.random.default_rng(2013))
    assert [e.name for e in got] == [f"hole-{e.hole + 1}" for e in soft]
    for strategy, expert in zip(got, soft, strict=True):
        np.testing.assert_array_equal(strategy.policy, expert.policy)
        np.testing.assert_array_equal(strategy.mu, expert.mu)


def test_a_soft_experts_sinks_match_its_exact_expected_visits(soft: list[HoleExpert], mdp: MDP,
                                                              field: Field) -> None:
    """Fig. 5's counts of a soft expert (a pure mixture): each hole's visits per episode against the exact mean,
    the state distribution pushed through the soft policy's matrix shot by shot (X in [0, 50]: var <= 50 E X)."""
    from irlx.envs.minigolf.experts import hole_success_counts
    from irlx.envs.minigolf.model import hole_cells

    episodes, cells = 300, hole_cells(field)
    policies = np.array([e.policy for e in soft])
    p_pi_t = [sum(sp.diags(e.policy[:, a]) @ mdp.action_matrix(a) for a in range(mdp.n_actions)).T.tocsr()
              for e in soft]
    for j in (0, 3):
        counts = hole_success_counts(mdp, field, policies, np.eye(len(soft))[j], episodes, SHOTS,
                                     np.random.default_rng(20 + j))
        state, expected = mdp.alpha.copy(), np.zeros(len(cells))
        for _ in range(SHOTS):
            expected += state[cells]
            state = p_pi_t[j] @ state
        assert np.all(np.abs(counts / episodes - expected) <= 5 * np.sqrt(SHOTS * expected / episodes) + 1e-9), j
        assert counts[soft[j].hole] > 0
