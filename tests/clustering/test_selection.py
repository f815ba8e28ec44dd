"""The choice of ``K`` and the fits it compares, against references that share no code with irlx's EM.

The reference for a cluster is the model's own maximum likelihood found by brute force: the
soft policy Boltzmann over the optimal action values ``Q*_w`` of a reward ``w``, with ``Q*``
from dense value iteration for every direction of a fine grid on the L1 circle (two
features) and every inverse temperature of a fine grid, each step's likelihood
``sum_a pi(a|s) P(s'|s,a)`` multiplied out by hand. EM's fits must reach it: a fit whose
policies are only epsilon-better in value can miss it by tens of nats, which a spare
cluster then buys back (docs/clustering.md, "Choosing K").
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp

from irlx.clustering import Clustering, EMSettings, choose_strategies, cluster_demonstrations
from irlx.clustering import candidates as cluster_candidates
from irlx.clustering import em as clustering
from irlx.clustering.candidates import Candidates
from irlx.clustering.partitions import adjusted_rand_index
from irlx.library import Library
from irlx.model import MDP
from irlx.planning import optimal_policy
from irlx.streams import root
from tests.clustering.test_em import hand_joint, planted
from tests.conftest import (
    brute_force,
    dense_policy_matrix,
    dense_state_values,
    dense_transitions,
    random_mdp,
    unit_l1,
)
from tests.helpers_experiments import library_of

EXPERTS = [unit_l1(np.array([1.0, -0.3])), unit_l1(np.array([-0.4, 1.0]))]
#: the inverse temperatures of the brute-force search
BETAS = np.geomspace(0.05, 1e3, 120)


def l1_circle(directions: int) -> np.ndarray:
    """``(directions, 2)`` weights evenly spaced along the unit L1 circle's four edges."""
    t = np.linspace(0.0, 4.0, directions, endpoint=False)
    corners = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
    edge, along = np.floor(t).astype(int), (t - np.floor(t))[:, None]
    return corners[edge] * (1.0 - along) + corners[edge + 1] * along


def soft_optimal_maximum(mdp: MDP, trajectories: np.ndarray, *, directions: int = 720) -> float:
    """``max_{w, beta} sum_n log p(tau_n)`` under Boltzmann over ``Q*_w``, over the grids, densely."""
    P = dense_transitions(mdp)  # P[a, s, s']
    rewards = l1_circle(directions) @ mdp.features.T  # (D, N)
    values = np.zeros_like(rewards)
    for _ in range(400):  # gamma^400 < 1e-18: converged
        q = rewards[:, None, :] + mdp.gamma * np.einsum("ast,dt->das", P, values)
        values = q.max(axis=1)
    counts = np.zeros((mdp.n_states, mdp.n_states))
    for trajectory in trajectories:
        states = trajectory[trajectory >= 0]
        np.add.at(counts, (states[:-1], states[1:]), 1.0)
    best = -np.inf
    for beta in BETAS:
        scores = beta * q
        pi = np.exp(scores - scores.max(axis=1, keepdims=True))
        pi /= pi.sum(axis=1, keepdims=True)
        step = np.einsum("das,ast->dst", pi, P)
        with np.errstate(divide="ignore"):
            per_direction = np.where(counts > 0, np.log(step), 0.0) * counts
        best = max(best, float(per_direction.sum(axis=(1, 2)).max()))
    return best


@pytest.mark.parametrize("model_seed", [0, 3, 4, 7])
def test_auto_fits_reach_the_soft_optimal_maximum_from_a_library_that_cannot_grow(model_seed: int) -> None:
    mdp = random_mdp(model_seed, n_states=6, n_actions=3, n_features=2)
    assert not np.array_equal(*(optimal_policy(mdp, w).policy for w in EXPERTS))
    trajectories, truth = planted(mdp, EXPERTS, 15, 30, seed=model_seed)
    # the library's policies are optimal for weights near the experts', not for theirs, and an epsilon this
    # large stops Algorithm 1 from adding any: only the exact phase can reach the experts' own policies
    rng = np.random.default_rng(model_seed)
    library = library_of(mdp, [w + rng.normal(0.0, 0.3, 2) for w in EXPERTS])
    choice = choose_strategies(mdp, trajectories, library, max_strategies=4,
                               settings=EMSettings(seed=root(0), restarts=2, epsilon=1e3))
    fits = {fit.n_strategies: fit for fit in choice.fits}
    m, k = trajectories.shape[0], mdp.n_features
    assert choice.chosen.n_strategies == 2
    assert adjusted_rand_index(truth, choice.chosen.assignment) == 1.0
    # one cluster for all: at least the brute-force maximum over every reward and temperature
    one = soft_optimal_maximum(mdp, trajectories)
    assert fits[1].log_likelihood >= one - 1e-6 * abs(one)
    # two: at least the mixture of the two experts' brute-force maxima with their true shares
    two = sum(soft_optimal_maximum(mdp, trajectories[truth == e]) + np.sum(truth == e) * np.log(np.mean(truth == e))
              for e in range(2))
    assert fits[2].log_likelihood >= two - 1e-6 * abs(two)
    # each K also starts from the fit of K + 1 less one cluster: at least as likely as the best such removal,
    # log sum_{c != b} pi_c / (1 - pi_b) p(tau_n | c) with each likelihood multiplied out by hand
    for smaller in (1, 2, 3):
        larger = fits[smaller + 1]
        joint = hand_joint(mdp, larger, trajectories)
        removals = [logsumexp(np.delete(joint, b, axis=1), axis=1).sum() - m * np.log1p(-larger.clusters[b].share)
                    for b in range(smaller + 1) if larger.clusters[b].share < 1.0]
        assert fits[smaller].log_likelihood >= max(removals) - 1e-9 * abs(max(removals))
    # the criterion is Schwarz's on the likelihood multiplied out by hand
    for fit in choice.fits:
        by_hand = float(logsumexp(hand_joint(mdp, fit, trajectories), axis=1).sum())
        assert fit.log_likelihood == pytest.approx(by_hand, rel=1e-9)
        assert choice.criterion[fit.n_strategies] == pytest.approx(
            -2 * by_hand + (fit.n_strategies * (k + 1) - 1) * np.log(m), rel=1e-9)


def test_exact_policies_are_stored_once_with_epsilon_zero() -> None:
    mdp = random_mdp(0, n_states=6, n_actions=3, n_features=2)
    trajectories, _ = planted(mdp, EXPERTS, 10, 25, seed=3)
    # one policy, optimal for neither expert, and no growth by Algorithm 1: the exact phase must add
    library = library_of(mdp, [unit_l1(np.array([-1.0, -1.0]))])
    fit = cluster_demonstrations(mdp, trajectories, library, strategies=2,
                                 settings=EMSettings(seed=root(0), restarts=2, epsilon=1e3))
    added = fit.library.tail(len(library))
    assert len({p.tobytes() for p in fit.library.policies}) == len(fit.library)  # no policy twice
    assert len(added) > 0 and np.all(added.epsilon == 0.0)
    for policy, w in zip(added.policies, added.weights, strict=True):
        # each is optimal for the weight stored with it: brute force over every deterministic policy
        best = brute_force(mdp, w).state_values.max(axis=0)
        np.testing.assert_allclose(dense_state_values(mdp, policy, w), best, atol=1e-9)


def test_the_chosen_fit_is_seeded() -> None:
    mdp = random_mdp(3, n_states=6, n_actions=3, n_features=2)
    trajectories, _ = planted(mdp, EXPERTS, 8, 20, seed=5)
    one = choose_strategies(mdp, trajectories, Library.empty("x", mdp), max_strategies=3,
                            settings=EMSettings(seed=root(2), restarts=2))
    two = choose_strategies(mdp, trajectories, Library.empty("x", mdp), max_strategies=3,
                            settings=EMSettings(seed=root(2), restarts=2))
    assert one.criterion == two.criterion
    np.testing.assert_array_equal(one.chosen.posterior, two.chosen.posterior)


THREE = [unit_l1(np.array(w)) for w in ([1.0, -0.3], [-0.4, 1.0], [-1.0, -0.6])]


def labelled_bound(mdp: MDP, trajectories: np.ndarray, truth: np.ndarray) -> float:
    """A lower bound on the mixture's maximum: the true labelling, each group at its brute-force maximum and share."""
    return sum(soft_optimal_maximum(mdp, trajectories[truth == e]) + np.sum(truth == e) * np.log(np.mean(truth == e))
               for e in np.unique(truth))


def assert_reaches(found: Clustering, bound: float, truth: np.ndarray) -> None:
    assert found.log_likelihood >= bound - 1e-6 * abs(bound)
    assert adjusted_rand_index(truth, found.assignment) == 1.0


@pytest.mark.parametrize("model_seed", [2, 5, 7])
def test_split_and_merge_leaves_a_start_that_merges_two_strategies(model_seed: int, monkeypatch) -> None:
    mdp = random_mdp(model_seed, n_states=6, n_actions=3, n_features=2)
    assert len({optimal_policy(mdp, w).policy.tobytes() for w in THREE}) == 3
    trajectories, truth = planted(mdp, THREE, 10, 30, seed=model_seed)
    # the only start: experts 0 and 1 in one cluster, expert 2 split over the other two
    merged = np.where(truth == 1, 0, truth)
    merged[np.flatnonzero(truth == 2)[::2]] = 1
    real = clustering.kmeans_starts
    monkeypatch.setattr(clustering, "kmeans_starts",
                        lambda points, k, count, *seed: [merged] if k == 3 else real(points, k, count, *seed))
    # any labelling bounds the mixture's maximum from below: the truth's
    bound = labelled_bound(mdp, trajectories, truth)

    def fit() -> Clustering:
        return cluster_demonstrations(mdp, trajectories, Library.empty("x", mdp), strategies=3,
                                      settings=EMSettings(seed=root(0), restarts=1))

    assert_reaches(fit(), bound, truth)
    # EM from that start alone stays far below it: the moves are what reach it
    monkeypatch.setattr(clustering, "SPLIT_ROUNDS", 0)
    assert fit().log_likelihood < bound - 10.0


def fixed_policy_maximum(mdp: MDP, policy: np.ndarray, trajectories: np.ndarray) -> float:
    """``max_{w, beta}`` of the trajectories' log-likelihood under Boltzmann over ``Q^pi`` of ``beta w``, densely.

    ``Q^pi`` of ``beta w`` is ``beta`` times that of ``w``: one dense solve per direction.
    """
    P = dense_transitions(mdp)
    counts = np.zeros((mdp.n_states, mdp.n_states))
    for trajectory in trajectories:
        states = trajectory[trajectory >= 0]
        np.add.at(counts, (states[:-1], states[1:]), 1.0)
    solve = np.linalg.inv(np.eye(mdp.n_states) - mdp.gamma * dense_policy_matrix(mdp, policy))
    best = -np.inf
    for w in l1_circle(720):
        reward = mdp.features @ w
        q = reward[None, :] + mdp.gamma * P @ (solve @ reward)  # (M, N)
        for beta in np.geomspace(0.05, 1e3, 120):
            pi = np.exp(beta * (q - q.max(axis=0)))
            pi /= pi.sum(axis=0)
            with np.errstate(divide="ignore"):
                best = max(best, float((np.where(counts > 0, np.log(np.einsum("as,ast->st", pi, P)), 0.0)
                                        * counts).sum()))
    return best


@pytest.mark.parametrize("model_seed", [0, 3, 7])
def test_a_spread_fit_leaves_a_saturated_start_for_the_brute_force_maximum(model_seed: int) -> None:
    mdp = random_mdp(model_seed, n_states=6, n_actions=3, n_features=2)
    trajectories, _ = planted(mdp, EXPERTS, 10, 30, seed=model_seed)
    candidates = Candidates(mdp, trajectories, library_of(mdp, [unit_l1(np.array([0.5, 0.5]))]), None)
    responsibility = np.ones(trajectories.shape[0])
    step_weights = candidates.steps.counts.T @ responsibility
    # the fixed policy's likelihood over every direction of the L1 circle and every temperature of a grid,
    # each likelihood multiplied out by hand
    grid = fixed_policy_maximum(mdp, candidates.library.policies[0], trajectories)
    # a start so greedy that the demonstrations' steps have vanishing gradients: the ascent alone stalls
    start = 1e4 * unit_l1(np.array([1.0, 1.0]))
    stalled = candidates.fit(0, start, step_weights, 200)[1]
    assert stalled < grid - 100.0
    fitted, value = candidates.fit(0, start, step_weights, 200, spread=True)
    assert value >= grid - 1e-6 * abs(grid)
    assert float(responsibility @ candidates.log_likelihoods(0, fitted)) == pytest.approx(value, rel=1e-9)


@pytest.mark.parametrize("model_seed", [2, 5, 7])
def test_split_moves_by_score_separate_strategies_whose_visits_look_alike(model_seed: int, monkeypatch) -> None:
    mdp = random_mdp(model_seed, n_states=6, n_actions=3, n_features=2)
    trajectories, truth = planted(mdp, THREE, 10, 30, seed=model_seed)
    # visits that tell the trajectories apart not at all: k-means starts every restart with all of them in one
    # cluster, and a split by visits moves none, so only the split by each trajectory's score can part them
    monkeypatch.setattr(cluster_candidates, "mean_features",
                        lambda mdp, trajectories: np.zeros((np.asarray(trajectories).shape[0], mdp.n_features)))
    bound = labelled_bound(mdp, trajectories, truth)

    def fit() -> Clustering:
        return cluster_demonstrations(mdp, trajectories, Library.empty("x", mdp), strategies=3,
                                      settings=EMSettings(seed=root(0), restarts=2))

    assert_reaches(fit(), bound, truth)
    # without the scores the moves have nothing to split by, and the fit stays one cluster far below
    monkeypatch.setattr(Candidates, "scores", lambda self, policy_id, scaled: np.zeros((self.steps.n_trajectories, 2)))
    alone = fit()
    assert alone.log_likelihood < bound - 10.0 and np.unique(alone.assignment).size == 1
