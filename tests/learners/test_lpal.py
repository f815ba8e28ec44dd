"""LPAL by column generation over the library, against the direct occupancy LP and brute force.

LPAL's answer is the mixture whose feature expectation is closest to ``mu_E`` in the sup norm.
The occupancy polytope is the hull of the deterministic policies' occupancies, so three
answers must agree: the direct LP over ``x(s, a)`` (tests.learners_reference), the sup-norm
closest point of every deterministic policy's ``mu`` (brute force), and irlx's column
generation, which only ever sees the policies it priced.
"""

from __future__ import annotations

import numpy as np
import pytest

from irlx.hull import closest_point_sup
from irlx.learners.lpal import stationary_policy
from irlx.library import Library
from irlx.transfer import learn_strategies
from tests.conftest import dense_occupancy, dense_transitions, random_mdp
from tests.helpers_learn import experts
from tests.learners_reference import all_mus, direct_lp, seeded_library

CASES = [(seed, gamma) for seed in range(4) for gamma in (0.5, 0.9)]


def _targets(mdp, mus: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    """An expert mu inside the achievable hull (a random mixture: the optimum is 0) and two in the box."""
    inside = rng.dirichlet(np.ones(len(mus))) @ mus
    box = rng.uniform(0.0, 1.0 / (1.0 - mdp.gamma), size=(2, mdp.n_features))
    return [inside, *box]


@pytest.mark.parametrize(("seed", "gamma"), CASES)
def test_the_sup_norm_closest_point_of_every_policy_is_the_direct_lp(seed: int, gamma: float) -> None:
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=3, gamma=gamma)
    mus = all_mus(mdp)
    for target in _targets(mdp, mus, np.random.default_rng(seed)):
        sup = closest_point_sup(mus, target)
        assert sup.point.error == pytest.approx(direct_lp(mdp, target), abs=1e-7)
        assert np.abs(sup.point.mu - target).max() == pytest.approx(sup.point.error, abs=1e-12)
        # the duals certify the optimum: weak duality over every column, equality at the optimum
        assert sup.point.error == pytest.approx(float(sup.weight @ target) - sup.bound, abs=1e-7)
        if sup.point.error > 1e-9:
            assert np.abs(sup.weight).sum() == pytest.approx(1.0, abs=1e-7)


@pytest.mark.parametrize(("seed", "gamma"), CASES)
def test_lpal_from_scratch_reaches_the_lp_optimum_by_column_generation(seed: int, gamma: float) -> None:
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=3, gamma=gamma)
    mus = all_mus(mdp)
    targets = _targets(mdp, mus, np.random.default_rng(seed))
    outcome = learn_strategies(mdp, experts({f"e{i}": t for i, t in enumerate(targets)}), Library.empty("l", mdp),
                               learner="lpal", transfer=False, tol=1e-9, max_iter=200, seed=seed)
    for result in outcome.strategies:
        optimum = direct_lp(mdp, result.expert_mu)
        assert result.counters.status in ("optimal", "matched")
        assert result.point.error == pytest.approx(optimum, abs=1e-7)
        assert result.learner == "lpal"
        # the mixture's mu is the stored policies' mu mixed, within the error claimed
        stored = outcome.library.mu[result.point.policy_ids]
        assert np.abs(result.point.mixture @ stored - result.expert_mu).max() == pytest.approx(result.point.error)
    # every column is a deterministic policy optimal for its stored weight (the library's invariant)
    for w, mu in zip(outcome.library.weights, outcome.library.mu, strict=True):
        assert w @ mu >= (mus @ w).max() - 1e-9


@pytest.mark.parametrize("epsilon", [0.05, 0.5])
@pytest.mark.parametrize(("seed", "gamma"), CASES[:4])
def test_lpal_with_transfer_is_within_epsilon_of_the_lp_optimum(seed: int, gamma: float, epsilon: float) -> None:
    """Pricing through the epsilon-better tests stops once no column is epsilon-better: optimum + epsilon."""
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=3, gamma=gamma)
    rng = np.random.default_rng(100 + seed)
    library = seeded_library(mdp, rng.uniform(-1.0, 1.0, size=(3, mdp.n_features)))
    targets = _targets(mdp, all_mus(mdp), rng)
    outcome = learn_strategies(mdp, experts({f"e{i}": t for i, t in enumerate(targets)}), library, learner="lpal",
                               epsilon=epsilon, tol=1e-9, max_iter=200, seed=seed)
    for result in outcome.strategies:
        optimum = direct_lp(mdp, result.expert_mu)
        assert optimum - 1e-7 <= result.point.error <= optimum + epsilon + 1e-7
    assert len(outcome.library) >= len(library)
    assert np.array_equal(outcome.library.policies[:len(library)], library.policies)  # the library only grows


@pytest.mark.parametrize("seed", range(3))
def test_the_stationary_policy_has_the_mixtures_occupancy(seed: int) -> None:
    """Occupancy averaging: one stationary policy whose exact (dense) occupancy is the mixture's."""
    mdp = random_mdp(seed, n_states=5, n_actions=3, n_features=2, gamma=0.8)
    rng = np.random.default_rng(seed)
    policies = rng.integers(mdp.n_actions, size=(3, mdp.n_states))
    mixture = rng.dirichlet(np.ones(3))
    pi = stationary_policy(mdp, policies, mixture)
    assert pi.shape == (mdp.n_states, mdp.n_actions)
    np.testing.assert_allclose(pi.sum(axis=1), 1.0)
    P = dense_transitions(mdp)  # P[a, s, s']
    P_pi = np.einsum("sa,ast->st", pi, P)
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.alpha)

    expected = sum(share * dense_occupancy(mdp, p) for share, p in zip(mixture, policies, strict=True))
    np.testing.assert_allclose(d, expected, atol=1e-12)


@pytest.mark.parametrize("transfer", [True, False])
def test_every_lpal_iteration_is_a_solve_or_a_skip_and_every_solve_kept_or_discarded(transfer: bool) -> None:
    mdp = random_mdp(5, n_states=5, n_actions=3, n_features=3, gamma=0.9)
    rng = np.random.default_rng(5)
    targets = rng.uniform(0.0, 10.0, size=(4, 3))
    outcome = learn_strategies(mdp, experts({f"e{i}": t for i, t in enumerate(targets)}), Library.empty("l", mdp),
                               learner="lpal", transfer=transfer, epsilon=0.05, tol=1e-9)
    for result in outcome.strategies:
        c = result.counters
        assert c.iterations == c.solves + c.skipped_distance + c.skipped_lp
        assert c.solves == c.policies_added + c.discarded
    assert len(outcome.library) == sum(r.counters.policies_added for r in outcome.strategies)
