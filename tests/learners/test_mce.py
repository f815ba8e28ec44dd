"""Maximum causal entropy IRL against independent references: a dense soft value iteration,
central differences of the dual, brute force over every deterministic policy, and a known theta."""

from __future__ import annotations

import numpy as np
import pytest

from irlx.learners.mce import dual, fit, soft_epsilon_better_ruled_out, soft_slack
from irlx.planning.soft import soft_solve
from tests.conftest import dense_transitions, random_mdp
from tests.learners_reference import all_mus

CASES = [(seed, gamma) for seed in range(3) for gamma in (0.5, 0.9)]


def dense_soft(mdp, theta: np.ndarray, sweeps: int = 4000):
    """Plain soft value iteration on dense arrays, then the policy, its occupancy, mu and causal entropy."""
    P = dense_transitions(mdp)  # P[a, s, s']
    r = mdp.features @ theta
    V = np.zeros(mdp.n_states)
    for _ in range(sweeps):
        Q = r[None, :] + mdp.gamma * P @ V
        top = Q.max(axis=0)
        V = top + np.log(np.exp(Q - top).sum(axis=0))
    Q = r[None, :] + mdp.gamma * P @ V
    pi = np.exp(Q - V[None, :]).T  # (N, M)
    P_pi = np.einsum("sa,ast->st", pi, P)
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.alpha)
    h = -(pi * np.log(pi)).sum(axis=1)
    return V, pi, mdp.features.T @ d, float(d @ h)


@pytest.mark.parametrize(("seed", "gamma"), CASES)
def test_soft_policy_iteration_agrees_with_dense_soft_value_iteration(seed: int, gamma: float) -> None:
    mdp = random_mdp(seed, n_states=5, n_actions=3, n_features=3, gamma=gamma)
    theta = np.random.default_rng(seed).uniform(-3.0, 3.0, size=3)
    V, pi, mu, entropy = dense_soft(mdp, theta)
    solution = soft_solve(mdp, theta)
    np.testing.assert_allclose(solution.values, V, atol=1e-9)
    np.testing.assert_allclose(solution.policy, pi, atol=1e-11)
    np.testing.assert_allclose(solution.mu, mu, atol=1e-10)
    assert solution.entropy == pytest.approx(entropy, abs=1e-10)
    # alpha^T V (the forward solve) = theta^T mu + H (the transposed solve)
    assert float(mdp.alpha @ solution.values) == pytest.approx(solution.value, abs=1e-10)
    assert solution.mu_bound < 1e-12


@pytest.mark.parametrize(("seed", "gamma"), CASES)
def test_the_duals_gradient_is_its_central_difference(seed: int, gamma: float) -> None:
    mdp = random_mdp(seed, n_states=5, n_actions=3, n_features=3, gamma=gamma)
    rng = np.random.default_rng(seed)
    theta, mu_expert = rng.uniform(-2.0, 2.0, size=3), rng.uniform(0.0, 1.0 / (1.0 - gamma), size=3)
    _, gradient, _ = dual(mdp, theta, mu_expert)
    h = 1e-5
    central = [(dual(mdp, theta + h * e, mu_expert)[0] - dual(mdp, theta - h * e, mu_expert)[0]) / (2 * h)
               for e in np.eye(3)]
    np.testing.assert_allclose(gradient, central, atol=1e-7)


@pytest.mark.parametrize(("seed", "gamma"), CASES)
def test_soft_optimality_bounds_every_policy_by_the_entropy(seed: int, gamma: float) -> None:
    """The soft policy maximises theta^T mu + H: every deterministic policy has theta^T (mu - mu_i) <= H_i.

    This is the bound the soft epsilon-better tests rest on (``w_i^T (mu - mu_i) <= H_i / ||theta_i||_1``).
    """
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=3, gamma=gamma)
    theta = np.random.default_rng(seed).uniform(-5.0, 5.0, size=3)
    solution = soft_solve(mdp, theta)
    gains = all_mus(mdp) @ theta - theta @ solution.mu
    assert gains.max() <= solution.entropy + 1e-10
    # and the bound shrinks with the temperature: at 20x theta the best deterministic policy is nearly soft-optimal
    colder = soft_solve(mdp, 20.0 * theta)
    assert colder.entropy / 20.0 < solution.entropy


@pytest.mark.parametrize(("seed", "gamma"), CASES)
def test_fit_recovers_theta_from_a_soft_experts_exact_mu(seed: int, gamma: float) -> None:
    mdp = random_mdp(seed, n_states=5, n_actions=3, n_features=3, gamma=gamma)
    truth = np.random.default_rng(10 + seed).uniform(-2.0, 2.0, size=3)
    mu_expert = soft_solve(mdp, truth).mu
    fitted = fit(mdp, mu_expert, tol=1e-8)
    assert fitted.status == "matched"
    assert np.abs(fitted.solution.mu - mu_expert).max() <= 1e-8
    np.testing.assert_allclose(fitted.theta, truth, atol=1e-5)
    warm = fit(mdp, mu_expert, tol=1e-8, start=truth)  # the transfer's start: a stored theta that matches
    assert warm.status == "matched" and warm.evaluations == 1 < fitted.evaluations


def test_a_deterministic_expert_drives_theta_to_the_cap_and_its_direction_makes_the_expert_optimal() -> None:
    """No finite theta matches a deterministic expert exactly: the cap binds, the error falls as it rises."""
    mdp = random_mdp(4, n_states=4, n_actions=3, n_features=3, gamma=0.9)
    mus = all_mus(mdp)
    w = np.array([0.5, -0.3, 0.2])
    expert = mus[np.argmax(mus @ w)]  # an optimal deterministic policy's mu
    errors = []
    for cap in (2.0, 10.0, 30.0):
        fitted = fit(mdp, expert, cap=cap)
        assert fitted.status == "capped"
        assert np.abs(fitted.theta).max() == pytest.approx(cap)
        errors.append(fitted.error)
    assert errors[0] > errors[1] > errors[2]
    cold = fit(mdp, expert, cap=1e3)  # cold enough to be within tol: theta large, never at the cap here
    assert cold.status == "matched" and np.abs(cold.theta).max() > 30.0
    direction = cold.theta / np.abs(cold.theta).sum()
    assert expert @ direction >= (mus @ direction).max() - 1e-9


def test_the_soft_epsilon_better_tests_never_discard_an_epsilon_better_policy() -> None:
    """Over stored soft policies at three temperatures, the soft distance and LP tests rule out only what
    brute force confirms; the hard tests (slack 0) applied to the same soft policies wrongly discard."""
    ruled_out = wrong_hard = 0
    for seed in range(6):
        mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=3, gamma=0.9)
        every = all_mus(mdp)
        rng = np.random.default_rng(seed)
        thetas = [rng.uniform(-1.0, 1.0, size=3) * scale for scale in (0.3, 3.0, 30.0)]
        solutions = [soft_solve(mdp, theta) for theta in thetas]
        mus = np.array([s.mu for s in solutions])
        weights = np.array([theta / np.abs(theta).sum() for theta in thetas])
        slacks = np.array([soft_slack(theta, s.entropy) for theta, s in zip(thetas, solutions, strict=True)])
        for epsilon in (0.05, 0.5, 2.0):
            near = [w + rng.normal(scale=0.01, size=3) for w in weights]  # where the distance test fires
            for w_hat in [*rng.uniform(-1.0, 1.0, size=(10, 3)), *near]:
                w_hat = w_hat / np.abs(w_hat).sum()
                gain = (every @ w_hat).max() - (mus @ w_hat).max()  # the best policy's lead over pi_init
                if soft_epsilon_better_ruled_out(mdp, w_hat, mus, weights, slacks, epsilon) is not None:
                    ruled_out += 1
                    assert gain < epsilon
                if soft_epsilon_better_ruled_out(mdp, w_hat, mus, weights, np.zeros(3), epsilon) and gain >= epsilon:
                    wrong_hard += 1
    assert ruled_out > 0 and wrong_hard > 0
