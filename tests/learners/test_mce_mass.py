"""MCE's target: ``mu_E`` at the discounted mass every policy has, where the features span a constant.

Checked against closed forms (the dual along the constant weight, the mass of full-length
episodes), a dense finite-horizon sum of a soft expert's truncated ``mu``, and the expert's own
policy recovered from it."""

from __future__ import annotations

import numpy as np
import pytest

from irlx.learners.mce import THETA_CAP, constant_weight, dual, fit, target, target_scale
from irlx.learners.soft import learn_soft
from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.planning.soft import soft_solve
from irlx.sampling import empirical_feature_expectations, sample_stochastic
from tests.conftest import dense_transitions, random_mdp


def simplex_mdp(seed: int, gamma: float = 0.9, n_states: int = 6, n_features: int = 4) -> MDP:
    """A random MDP whose feature rows are distributions: ``Phi 1 = 1``, a constant reward in their span."""
    base = random_mdp(seed, n_states=n_states, n_actions=3, n_features=n_features, gamma=gamma)
    phi = np.random.default_rng(seed + 100).dirichlet(np.ones(n_features), size=n_states)
    return MDP.from_arrays(dense_transitions(base), phi, base.alpha, gamma)


def truncated_mu(mdp: MDP, policy: np.ndarray, length: int) -> np.ndarray:
    """``sum_{t < L} gamma^t E[phi(s_t)]`` of a stochastic ``(N, M)`` policy, by dense matrix powers."""
    P_pi = np.einsum("sa,ast->st", policy, dense_transitions(mdp))
    d, total = mdp.alpha.copy(), np.zeros(mdp.n_states)
    for t in range(length):
        total += mdp.gamma ** t * d
        d = d @ P_pi
    return mdp.features.T @ total


@pytest.mark.parametrize("seed", range(3))
def test_the_constant_weight_is_found_where_the_features_span_a_constant_and_only_there(seed: int) -> None:
    mdp = simplex_mdp(seed)
    weight = constant_weight(mdp)
    assert weight is not None
    np.testing.assert_allclose(mdp.features @ weight, 1.0, atol=1e-12)
    # 5 random rows of 3 random features: Phi c = 1 has no solution
    assert constant_weight(random_mdp(seed, n_states=5, n_features=3)) is None


@pytest.mark.parametrize(("seed", "gamma"), [(0, 0.5), (1, 0.9), (2, 0.95)])
def test_the_dual_falls_without_end_along_the_constant_weight_unless_mu_has_the_models_mass(seed: int,
                                                                                       gamma: float) -> None:
    mdp = simplex_mdp(seed, gamma)
    weight = constant_weight(mdp)
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-2.0, 2.0, size=mdp.n_features)
    expert = soft_solve(mdp, rng.uniform(-3.0, 3.0, size=mdp.n_features))
    short = truncated_mu(mdp, expert.policy, 15)
    missing = 1.0 / (1.0 - gamma) - float(weight @ short)
    assert missing > 0.0  # the truncated episodes lack gamma^15 / (1 - gamma) of mass
    base = dual(mdp, theta, short)[0]
    for t in (-50.0, -5.0, 5.0):
        moved_value, _, moved = dual(mdp, theta + t * weight, short)
        # the same soft policy, and the dual moved by exactly t times the missing mass
        np.testing.assert_allclose(moved.policy, soft_solve(mdp, theta).policy, atol=1e-10)
        assert moved_value - base == pytest.approx(t * missing, abs=1e-8)
        # against the target the dual is flat along the weight
        goal = target(mdp, short)
        assert float(weight @ goal) == pytest.approx(1.0 / (1.0 - gamma), rel=1e-13)
        assert dual(mdp, theta + t * weight, goal)[0] == pytest.approx(dual(mdp, theta, goal)[0], abs=1e-8)


def test_a_policys_exact_mu_is_its_own_target_bit_for_bit() -> None:
    mdp = simplex_mdp(0)
    exact = soft_solve(mdp, np.array([1.0, -2.0, 0.5, 3.0])).mu
    assert target(mdp, exact) is not None and np.array_equal(target(mdp, exact), exact)
    assert target_scale(mdp, exact) == 1.0
    grid = random_mdp(0, n_states=5, n_features=3)  # no constant: every mu is its own target
    assert np.array_equal(target(grid, np.array([0.1, 5.0, 2.0])), np.array([0.1, 5.0, 2.0]))


@pytest.mark.parametrize("seed", range(3))
def test_mce_recovers_a_soft_expert_from_its_truncated_mu_within_what_truncation_leaves(seed: int) -> None:
    gamma, length = 0.9, 60
    mdp = simplex_mdp(seed, gamma)
    theta = np.random.default_rng(seed).uniform(-3.0, 3.0, size=mdp.n_features)
    expert = soft_solve(mdp, theta)
    short = truncated_mu(mdp, expert.policy, length)
    fitted = fit(mdp, short, tol=1e-7)
    assert fitted.status == "matched"
    assert np.abs(fitted.theta).max() < 0.01 * THETA_CAP
    np.testing.assert_allclose(fitted.target, short * target_scale(mdp, short), rtol=1e-15)
    # the target is within gamma^L / (1 - gamma) of the expert's full mu in each feature (rows of Phi in [0, 1])
    bound = 2.0 * gamma ** length / (1.0 - gamma)
    assert np.abs(fitted.target - expert.mu).max() <= bound
    assert np.abs(fitted.solution.mu - expert.mu).max() <= bound + 1e-7
    # and the soft policy is the expert's but for that much
    assert np.abs(fitted.solution.policy - expert.policy).max() < 0.01


def test_learn_soft_matches_full_length_demonstrations_at_the_closed_form_scale() -> None:
    gamma, length = 0.9, 30
    mdp = simplex_mdp(3, gamma)
    expert = soft_solve(mdp, np.array([2.0, -1.0, 0.5, -2.5]))
    trajectories = sample_stochastic(mdp, expert.policy, 4000, length, np.random.default_rng(7))
    mu_hat = empirical_feature_expectations(mdp, trajectories)
    # each step's features sum to 1 and no episode ends early: the mass is (1 - gamma^L) / (1 - gamma)
    assert target_scale(mdp, mu_hat) == pytest.approx(1.0 / (1.0 - gamma ** length), rel=1e-12)
    library = Library.empty("lib", mdp)
    outcome = learn_soft(mdp, [Expert(StrategyKey("demos", "a"), mu_hat)], library, transfer=False, tol=1e-8)
    (result,) = outcome.strategies
    assert result.strategy is not None and result.strategy.status == "matched"
    assert result.target_scale == pytest.approx(1.0 / (1.0 - gamma ** length), rel=1e-12)
    assert np.array_equal(result.expert_mu, mu_hat)  # the expert's own mu is kept as given
    assert result.point.error <= 1e-8 * np.sqrt(mdp.n_features)


def test_many_one_hot_features_are_found_by_their_row_sums_without_a_least_squares_solve() -> None:
    import irlx.learners.mce as mce

    n = mce.CONSTANT_SOLVE_FEATURES + 88
    rng = np.random.default_rng(0)
    P = rng.dirichlet(np.ones(n) * 0.05, size=(2, n))
    halves = np.hstack([np.eye(n), np.eye(n)]) * 0.5  # rows sum to 1 over twice as many features: c = 1
    onehot = MDP.from_arrays(P, halves, np.full(n, 1.0 / n), 0.9)
    np.testing.assert_array_equal(constant_weight(onehot), np.ones(2 * n))
    spread = MDP.from_arrays(P, np.hstack([np.eye(n)[:, :-1], 1.0 - np.eye(n)[:, :1]]), np.full(n, 1.0 / n), 0.9)
    assert constant_weight(spread) is None  # too many features for the solve, and rows of unequal sums
