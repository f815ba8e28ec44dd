"""EM clustering of unlabelled demonstrations, against references that share no code with its EM.

The likelihood references are dense: ``V = (I - gamma P_pi)^{-1} R`` by ``np.linalg.solve``,
``Q = R + gamma P V``, the Boltzmann policy and each step's ``sum_a pi(a|s) P(s'|s,a)``
multiplied out trajectory by trajectory. The adjusted Rand index is checked against
counting over every pair of items and averaging over every permutation of one labelling.
"""

from __future__ import annotations

import itertools
import zlib
from math import comb

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irlx.clustering import Clustering, EMSettings, choose_strategies, cluster_demonstrations
from irlx.clustering import em as clustering
from irlx.clustering.boltzmann import (
    ObservedSteps,
    fit_scaled_weight,
    lookahead,
    observed_steps,
    policy_log_likelihoods,
    trajectory_scores,
)
from irlx.clustering.partitions import adjusted_rand_index, canonical_order, kmeans_starts, partition_key
from irlx.demos import feature_expert_demos
from irlx.errors import DemoError, IrlxError
from irlx.library import Library
from irlx.model import MDP
from irlx.planning import evaluate, optimal_policy
from irlx.sampling import sample_trajectories
from irlx.streams import DEMOS, EM_STARTS, root, stream
from tests.conftest import dense_policy_matrix, dense_transitions, random_mdp
from tests.helpers_experiments import library_of


def hand_log_likelihood(mdp: MDP, policy: np.ndarray, scaled: np.ndarray, trajectory: np.ndarray) -> float:
    """A trajectory's log-likelihood given its first state under Boltzmann over ``Q^pi`` of ``beta w``, densely."""
    P = dense_transitions(mdp)
    reward = mdp.features @ scaled
    values = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * dense_policy_matrix(mdp, policy), reward)
    q = reward[None, :] + mdp.gamma * P @ values  # (M, N)
    total = 0.0
    states = trajectory[trajectory >= 0]
    for s, s_next in itertools.pairwise(states):
        pi = np.exp(q[:, s] - q[:, s].max())
        pi /= pi.sum()
        total += np.log(pi @ P[:, s, s_next])
    return total


def hand_joint(mdp: MDP, fit: Clustering, trajectories: np.ndarray) -> np.ndarray:
    """``(m, K)`` ``log pi_c + log p(tau_n | c)`` from the fitted clusters, each likelihood multiplied out densely."""
    with np.errstate(divide="ignore"):  # a greedy cluster can give another's trajectory probability 0
        return np.array([[np.log(c.share) + hand_log_likelihood(mdp, fit.library.policies[c.policy_id],
                                                                c.beta * c.weight, t) for c in fit.clusters]
                         for t in trajectories])


def assert_bayes_posterior(mdp: MDP, fit: Clustering, trajectories: np.ndarray) -> None:
    """The E-step by hand from the fitted clusters: shares times dense likelihoods, normalised."""
    joint = hand_joint(mdp, fit, trajectories)
    np.testing.assert_allclose(fit.posterior, np.exp(joint - np.logaddexp.reduce(joint, axis=1)[:, None]),
                               atol=1e-9)
    assert fit.log_likelihood == pytest.approx(np.logaddexp.reduce(joint, axis=1).sum(), rel=1e-9)


def planted(mdp: MDP, weights: list[np.ndarray], per_expert: int, length: int, seed: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """Trajectories of each weight's optimal policy, expert by expert, and the expert of each."""
    rng = np.random.default_rng(seed)
    trajectories = [sample_trajectories(mdp, optimal_policy(mdp, w).policy, per_expert, length, stream)
                    for w, stream in zip(weights, rng.spawn(len(weights)), strict=True)]
    return np.concatenate(trajectories), np.repeat(np.arange(len(weights)), per_expert)


@pytest.fixture(scope="module")
def tiny() -> MDP:
    return random_mdp(3, n_states=6, n_actions=3, n_features=3)


def random_episodes(mdp: MDP, seed: int) -> tuple[np.ndarray, ObservedSteps, np.ndarray]:
    """Trajectories of one random policy, one of them cut short, their steps, and another random policy."""
    rng = np.random.default_rng(seed)
    trajectories = sample_trajectories(mdp, rng.integers(mdp.n_actions, size=mdp.n_states), 5, 9, rng)
    trajectories[1, 5:] = -1  # a shorter episode
    return trajectories, observed_steps(mdp, trajectories), rng.integers(mdp.n_actions, size=mdp.n_states)


def test_trajectory_likelihoods_match_the_dense_product(tiny: MDP) -> None:
    trajectories, steps, policy = random_episodes(tiny, 0)
    for scaled in (np.zeros(3), np.array([2.0, -1.0, 0.5]), np.array([40.0, 10.0, -30.0])):
        got = policy_log_likelihoods(tiny, evaluate(tiny, policy).state_mu @ scaled, steps)
        want = [hand_log_likelihood(tiny, policy, scaled, t) for t in trajectories]
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


def test_an_impossible_step_is_a_demo_error() -> None:
    P = np.array([[[1.0, 0.0], [0.0, 1.0]]])  # one action that never moves
    mdp = MDP.from_arrays(P, np.array([[0.0], [1.0]]), np.array([0.5, 0.5]), 0.9)
    with pytest.raises(DemoError, match="impossible under every action"):
        observed_steps(mdp, np.array([[0, 1], [1, 1]]))


def test_the_fitted_weight_is_a_local_maximum_of_the_hand_likelihood(tiny: MDP) -> None:
    rng = np.random.default_rng(1)
    policy = optimal_policy(tiny, np.array([0.6, -0.3, 0.1])).policy
    trajectories = sample_trajectories(tiny, policy, 30, 12, rng)
    steps = observed_steps(tiny, trajectories)
    responsibility = rng.random(30)
    features = lookahead(tiny, evaluate(tiny, policy).state_mu, steps)
    scaled, value = fit_scaled_weight(features, steps.log_transition, steps.counts.T @ responsibility,
                                      np.array([1.0, 0.0, 0.0]), max_iter=200)

    def objective(v: np.ndarray) -> float:
        return float(responsibility @ [hand_log_likelihood(tiny, policy, v, t) for t in trajectories])

    assert value == pytest.approx(objective(scaled), rel=1e-9)
    assert value >= objective(np.array([1.0, 0.0, 0.0]))
    for direction in np.eye(3):
        for h in (1e-2, -1e-2):
            assert objective(scaled + h * direction) <= value + 1e-7 * abs(value)


def test_each_trajectory_s_score_is_the_central_difference_of_its_hand_likelihood(tiny: MDP) -> None:
    trajectories, steps, policy = random_episodes(tiny, 4)
    features = lookahead(tiny, evaluate(tiny, policy).state_mu, steps)
    for scaled in (np.zeros(3), np.array([2.0, -1.0, 0.5]), np.array([8.0, 3.0, -6.0])):
        got = trajectory_scores(features, steps.log_transition, steps.counts, scaled)
        h = 1e-5
        want = [[(hand_log_likelihood(tiny, policy, scaled + h * e, t) - hand_log_likelihood(tiny, policy,
                                                                                            scaled - h * e, t))
                 / (2 * h) for e in np.eye(3)] for t in trajectories]
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_a_planted_mixture_is_recovered_with_the_bayes_posterior(tiny: MDP) -> None:
    weights = [np.array([1.0, -0.5, 0.0]), np.array([-0.5, 0.0, 1.0])]
    assert not np.array_equal(*(optimal_policy(tiny, w).policy for w in weights))
    trajectories, truth = planted(tiny, weights, 12, 25, seed=2)
    fit = cluster_demonstrations(tiny, trajectories, Library.empty("x", tiny), strategies=2,
                                 settings=EMSettings(seed=root(0)))
    assert adjusted_rand_index(truth, fit.assignment) == 1.0
    assert_bayes_posterior(tiny, fit, trajectories)
    assert sum(c.share for c in fit.clusters) == pytest.approx(1.0)
    np.testing.assert_allclose([c.share for c in fit.clusters], fit.posterior.mean(axis=0), atol=1e-9)


def test_a_library_given_whole_scores_each_policy_by_its_own_values(tiny: MDP) -> None:
    """Several policies taken in at once (a stored library; an M-step adding more than one): the Bayes posterior."""
    weights = [np.array([1.0, -0.5, 0.0]), np.array([-0.5, 0.0, 1.0])]
    trajectories, truth = planted(tiny, weights, 12, 25, seed=2)
    # an epsilon this large adds no policy by Algorithm 1: the clusters draw on these three
    library = library_of(tiny, [np.array([0.0, 1.0, -1.0]), weights[1], weights[0]])
    fit = cluster_demonstrations(tiny, trajectories, library, strategies=2,
                                 settings=EMSettings(seed=root(0), restarts=2, epsilon=1e3))
    assert adjusted_rand_index(truth, fit.assignment) == 1.0
    assert_bayes_posterior(tiny, fit, trajectories)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**16), k=st.integers(1, 3))
def test_the_log_likelihood_never_decreases(seed: int, k: int) -> None:
    mdp = random_mdp(seed, n_states=7, n_actions=3, n_features=3)
    rng = np.random.default_rng(seed)
    weights = [rng.uniform(-1, 1, 3) for _ in range(3)]
    trajectories, _ = planted(mdp, weights, 5, 15, seed=seed)
    fit = cluster_demonstrations(mdp, trajectories, Library.empty("x", mdp), strategies=k,
                                 settings=EMSettings(seed=root(seed), restarts=2))
    trace = np.asarray(fit.trace)
    assert np.all(np.diff(trace) >= -1e-9 * np.abs(trace[1:]))
    # the most likely run is kept: the restarts, the kept one after its exact phase, then the moves judged by theirs;
    # to rounding, since a screened move's log-likelihood is its polishing fit's, not an exact phase's (seed 2620,
    # k 2: a screened move 7e-13 above the kept run's -245.258, a relative 3e-15)
    assert fit.restart_log_likelihoods[fit.restart] >= max(fit.restart_log_likelihoods) * (1 + 1e-12)
    assert fit.log_likelihood >= max(fit.restart_log_likelihoods) * (1 + 1e-12)  # to rounding (LL < 0)


def test_the_result_is_seeded_and_its_labels_do_not_depend_on_cluster_numbering(tiny: MDP) -> None:
    weights = [np.array([1.0, -0.5, 0.0]), np.array([-0.5, 0.0, 1.0]), np.array([0.0, 1.0, -1.0])]
    trajectories, _ = planted(tiny, weights, 6, 20, seed=4)
    one = cluster_demonstrations(tiny, trajectories, Library.empty("x", tiny), strategies=3,
                                 settings=EMSettings(seed=root(5), restarts=2))
    again = cluster_demonstrations(tiny, trajectories, Library.empty("x", tiny), strategies=3,
                                   settings=EMSettings(seed=root(5), restarts=2))
    np.testing.assert_array_equal(one.posterior, again.posterior)
    # the labels are a function of the partition: clusters numbered by their first trajectory
    first_members = [int(np.flatnonzero(one.assignment == c)[0]) for c in np.unique(one.assignment)]
    assert first_members == sorted(first_members)
    for permutation in itertools.permutations(range(3)):
        shuffled = one.posterior[:, list(permutation)]
        np.testing.assert_array_equal(shuffled[:, canonical_order(shuffled)], one.posterior)


def test_ems_draws_are_keyed_by_name_and_place_never_by_spawn_order(tiny: MDP, monkeypatch) -> None:
    """Restart ``r``'s learner draws from ``em-restarts`` at ``(r, c)`` whatever the restarts around it.

    Spawned children depended on the order and number of spawns: the moves' stream was child
    ``restarts + 1``, and a ``SeedSequence`` given twice spawned other children the second time.
    """
    weights = [np.array([1.0, -0.5, 0.0]), np.array([-0.5, 0.0, 1.0]), np.array([0.0, 1.0, -1.0])]
    trajectories, _ = planted(tiny, weights, 6, 20, seed=4)
    seen: list[tuple[int, ...]] = []
    real = clustering.learn_strategies

    def spy(*args, seed, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(tuple(seed.spawn_key))
        return real(*args, seed=seed, **kwargs)

    monkeypatch.setattr(clustering, "learn_strategies", spy)
    given = np.random.SeedSequence(11, spawn_key=(4,))
    fits = []
    for restarts in (2, 3, 3):
        seen.clear()
        fits.append(cluster_demonstrations(tiny, trajectories, Library.empty("x", tiny), strategies=3,
                                           settings=EMSettings(seed=given, restarts=restarts)))
        key = (4, 3, zlib.crc32(b"em-restarts"))  # the given key, K = 3, the purpose
        assert seen == [(*key, r, c) for r in range(restarts) for c in range(3)]
    assert given.n_children_spawned == 0
    np.testing.assert_array_equal(fits[1].posterior, fits[2].posterior)
    assert fits[1].restart_log_likelihoods == fits[2].restart_log_likelihoods


def test_em_settings_take_a_seed_sequence_never_a_number() -> None:
    """EM's draws are keyed below one ``SeedSequence``: a number is refused, not made into one silently."""
    with pytest.raises(TypeError, match="SeedSequence"):
        EMSettings(seed=3)  # type: ignore[arg-type]
    settings = EMSettings.drawing_from(3, restarts=2)
    assert (settings.seed.entropy, settings.seed.spawn_key) == (3, (zlib.crc32(b"em"),))  # the em purpose's key
    assert settings.restarts == 2 and settings.epsilon == EMSettings().epsilon


def test_kmeans_starts_are_distinct_partitions_the_best_first() -> None:
    # two pairs of tight groups, the pairs far apart: a single k-means++ seeding puts two centres in one group
    # in about one run of six (two groups then share one); the best of the runs is theirs every time
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [0.6, 0.0], [5.0, 0.0], [5.6, 0.0]])
    points = np.repeat(centres, 25, axis=0) + rng.normal(0.0, 0.1, (100, 2))
    truth = np.repeat(np.arange(4), 25)
    for seed in range(30):
        starts = kmeans_starts(points, 4, 3, seed, EM_STARTS)
        assert adjusted_rand_index(truth, starts[0]) == 1.0
        assert len({partition_key(labels) for labels in starts}) == len(starts)
        inertia = [sum(((points[labels == c] - points[labels == c].mean(axis=0)) ** 2).sum() for c in range(4))
                   for labels in starts]
        assert inertia == sorted(inertia)
    assert partition_key(np.array([2, 2, 0, 1])) == partition_key(np.array([0, 0, 1, 2])) == (0, 0, 1, 2)


def test_kmeans_best_start_is_the_brute_force_optimum_and_degenerate_points_are_quiet() -> None:
    """The best 2-means start of a few points is the split of least within-cluster sum of squares over every
    split (brute force); points with fewer distinct values than k give a partition without a warning."""
    import itertools
    import warnings

    def wss(points: np.ndarray, labels: np.ndarray) -> float:
        return float(sum(((points[labels == c] - points[labels == c].mean(axis=0)) ** 2).sum()
                         for c in np.unique(labels)))

    for seed in range(20):
        rng = np.random.default_rng(seed)
        points = rng.normal(size=(9, 2)) + np.repeat([[0.0, 0.0], [2.0, 1.0]], [5, 4], axis=0)
        splits = [np.array((0, *bits)) for bits in itertools.product((0, 1), repeat=8) if any(bits)]
        best = min(wss(points, labels) for labels in splits)
        start = kmeans_starts(points, 2, 1, seed, EM_STARTS)[0]
        assert wss(points, start) == pytest.approx(best, rel=1e-12)
    twice = np.repeat(np.array([[0.0, 1.0], [1.0, 0.0]]), 3, axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for k in (2, 3, 4):
            assert partition_key(kmeans_starts(twice, k, 2, 0, EM_STARTS)[0]) == (0, 0, 0, 1, 1, 1)


def test_feature_experts_draw_from_the_demos_stream() -> None:
    # not from SeedSequence(seed)'s own children, which EM's restarts at the same seed spawn
    mdp = random_mdp(1, n_states=6, n_actions=3, n_features=3)
    source = feature_expert_demos(mdp, demos=4, length=7, seed=9)
    for i in range(3):
        expected = sample_trajectories(mdp, optimal_policy(mdp, np.eye(3)[i]).policy, 4, 7, stream(9, DEMOS, i))
        np.testing.assert_array_equal(source.trajectories[source.strategy == i], expected)
    restart = sample_trajectories(mdp, optimal_policy(mdp, np.eye(3)[0]).policy, 4, 7,
                                  np.random.default_rng(np.random.SeedSequence(9).spawn(1)[0]))
    assert not np.array_equal(source.trajectories[source.strategy == 0], restart)


def pair_counting_ari(truth: np.ndarray, labels: np.ndarray) -> float:
    """ARI from its definition: agreeing pairs, their mean over every permutation of ``labels``, and the maximum."""
    def together(x: np.ndarray) -> np.ndarray:
        return np.array([x[i] == x[j] for i, j in itertools.combinations(range(x.size), 2)])

    def index(x: np.ndarray) -> int:
        return int(np.sum(together(truth) & together(x)))

    expected = np.mean([index(labels[list(p)]) for p in itertools.permutations(range(labels.size))])
    top = (together(truth).sum() + together(labels).sum()) / 2
    return (index(labels) - expected) / (top - expected)


@settings(max_examples=30, deadline=None)
@given(truth=st.lists(st.integers(0, 2), min_size=6, max_size=6),
       labels=st.lists(st.integers(0, 3), min_size=6, max_size=6))
def test_adjusted_rand_index_against_pair_counting(truth: list[int], labels: list[int]) -> None:
    t, c = np.array(truth), np.array(labels)
    if len(set(truth)) in (1, 6) and len(set(labels)) in (1, 6):
        return  # both trivial: the index is 0/0; ours calls equal trivial partitions 1
    reference = pair_counting_ari(t, c)
    assert adjusted_rand_index(t, c) == pytest.approx(reference, abs=1e-12)
    # permuting the label values of either side changes nothing
    assert adjusted_rand_index((t + 1) % 3, c[::1] * 7) == pytest.approx(reference, abs=1e-12)


def test_adjusted_rand_index_of_known_cases() -> None:
    assert adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([5, 5, 2, 2])) == 1.0
    # contingency [[2, 0], [1, 1]]: index 1 pair, expected 2 * 3 / 6 = 1 pair: no better than chance
    assert adjusted_rand_index(np.array([0, 0, 1, 1]), np.array([0, 0, 0, 1])) == pytest.approx(0.0)
    # contingency [[2, 0, 0], [0, 2, 0], [0, 1, 1]]: index 2, rows 3 and columns 4 pairs of 15
    expected = 3 * 4 / comb(6, 2)
    assert adjusted_rand_index(np.array([0, 0, 1, 1, 2, 2]), np.array([0, 0, 1, 1, 1, 2])) == pytest.approx(
        (2 - expected) / (3.5 - expected))


@pytest.mark.parametrize("strategies, message", [(0, "1..4"), (5, "1..4")])
def test_bad_numbers_of_strategies(tiny: MDP, strategies: int, message: str) -> None:
    trajectories = np.zeros((4, 3), dtype=np.int64)
    with pytest.raises(IrlxError, match=message):
        cluster_demonstrations(tiny, trajectories, Library.empty("x", tiny), strategies=strategies)


def test_more_clusters_than_distinct_trajectories(tiny: MDP) -> None:
    trajectories = np.tile(sample_trajectories(tiny, np.zeros(6, dtype=np.int64), 1, 8, np.random.default_rng(0)),
                           (3, 1))
    fit = cluster_demonstrations(tiny, trajectories, Library.empty("x", tiny), strategies=3,
                                 settings=EMSettings(restarts=1))
    assert fit.posterior.shape == (3, 3) and np.unique(fit.assignment).size == 1


def test_one_trajectory_cannot_be_clustered(tiny: MDP) -> None:
    with pytest.raises(IrlxError, match="at least two trajectories"):
        cluster_demonstrations(tiny, np.zeros((1, 3), dtype=np.int64), Library.empty("x", tiny), strategies=1)


def test_auto_chooses_the_planted_number_and_reports_bic_per_k(tiny: MDP) -> None:
    weights = [np.array([1.0, -0.5, 0.0]), np.array([-0.5, 0.0, 1.0])]
    trajectories, truth = planted(tiny, weights, 12, 25, seed=2)
    choice = choose_strategies(tiny, trajectories, Library.empty("x", tiny), max_strategies=4,
                               settings=EMSettings(seed=root(0), restarts=2))
    assert sorted(choice.criterion) == [1, 2, 3, 4]
    for fit in choice.fits:
        m, k = trajectories.shape[0], tiny.n_features
        parameters = fit.n_strategies * (k + 1) - 1
        assert choice.criterion[fit.n_strategies] == pytest.approx(-2 * fit.log_likelihood + parameters * np.log(m))
    assert choice.chosen.n_strategies == 2
    assert adjusted_rand_index(truth, choice.chosen.assignment) == 1.0


def test_transfer_and_cold_solves_find_the_same_partition(tiny: MDP) -> None:
    weights = [np.array([1.0, -0.5, 0.0]), np.array([-0.5, 0.0, 1.0])]
    trajectories, truth = planted(tiny, weights, 10, 25, seed=6)
    warm = cluster_demonstrations(tiny, trajectories, Library.empty("x", tiny), strategies=2,
                                  settings=EMSettings(seed=root(1), restarts=2))
    cold = cluster_demonstrations(tiny, trajectories, Library.empty("x", tiny), strategies=2,
                                  settings=EMSettings(seed=root(1), restarts=2, transfer=False))
    assert adjusted_rand_index(truth, warm.assignment) == adjusted_rand_index(truth, cold.assignment) == 1.0
    assert cold.counters.solves > warm.counters.solves
    assert np.isnan(cold.library.epsilon).any() and not np.isnan(warm.library.epsilon).any()


def test_single_state_trajectories_cannot_be_clustered(tiny: MDP) -> None:
    """No trajectory makes a step: no likelihood to fit, refused before EM (a library call, not only the CLI)."""
    singles = np.array([[0, -1, -1], [3, -1, -1], [5, -1, -1]])
    with pytest.raises(DemoError, match="single state"):
        cluster_demonstrations(tiny, singles, Library.empty("x", tiny), strategies=2)
    with pytest.raises(DemoError, match="single state"):
        choose_strategies(tiny, singles, Library.empty("x", tiny))
