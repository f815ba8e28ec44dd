"""The soft planner's BiCGSTAB route (a soft policy's matrix too dense for an LU) against its LU route and a
dense solve: the same soft policy, values, occupancy and mu, the occupancy certified by its own residual."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import irlx.planning.soft as soft
from irlx.model import MDP
from irlx.planning.soft import soft_solve
from tests.conftest import dense_transitions


def dense_mdp(seed: int, gamma: float, n: int = 80, m: int = 5, successors: int = 20) -> MDP:
    """Every action reaches ``successors`` random states: a soft policy's row holds up to ``m * successors``."""
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(m * n):
        row = np.zeros(n)
        row[rng.choice(n, successors, replace=False)] = rng.random(successors) + 0.1
        rows.append(row / row.sum())
    return MDP(sp.csr_matrix(np.array(rows)), rng.random((n, 4)), np.full(n, 1.0 / n), gamma)


def dense_check(mdp: MDP, pi: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The soft policy's values and occupancy by dense solves of its own systems."""
    P_pi = np.einsum("sa,ast->st", pi, dense_transitions(mdp))
    h = -np.where(pi > 0, pi * np.log(np.where(pi > 0, pi, 1.0)), 0.0).sum(axis=1)
    system = np.eye(mdp.n_states) - mdp.gamma * P_pi
    return np.linalg.solve(system, mdp.features @ theta + h), np.linalg.solve(system.T, mdp.alpha)


@pytest.mark.parametrize(("seed", "gamma", "scale"), [(0, 0.9, 1.0), (1, 0.95, 30.0), (2, 0.99, 5.0)])
def test_the_krylov_route_gives_the_lu_routes_answer_certified(seed: int, gamma: float, scale: float,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    mdp = dense_mdp(seed, gamma)
    theta = np.random.default_rng(seed + 10).uniform(-1, 1, mdp.n_features) * scale
    uniform = np.full((mdp.n_states, mdp.n_actions), 1.0 / mdp.n_actions)  # every soft policy's pattern
    assert soft._soft_policy_matrix(mdp, uniform).nnz > soft.KRYLOV_ROW_ENTRIES * mdp.n_states  # BiCGSTAB's route
    with monkeypatch.context() as patched:  # BiCGSTAB reaches both bounds itself: no LU is factored
        patched.setattr(soft.spla, "splu", lambda *_: pytest.fail("the BiCGSTAB route fell back to an LU"))
        krylov = soft_solve(mdp, theta)
    monkeypatch.setattr(soft, "KRYLOV_ROW_ENTRIES", 10**9)
    factored = soft_solve(mdp, theta)
    values, occupancy = dense_check(mdp, krylov.policy, theta)
    scale_v = float(np.abs(values).max())
    np.testing.assert_allclose(krylov.policy, factored.policy, atol=1e-10)
    np.testing.assert_allclose(krylov.values, values, atol=1e-9 * scale_v)
    np.testing.assert_allclose(krylov.occupancy, occupancy, atol=1e-11 / (1.0 - gamma))
    np.testing.assert_allclose(krylov.mu, factored.mu, rtol=1e-10)
    assert krylov.mu_bound <= soft.KRYLOV_OCCUPANCY_TOL
    # the certificate holds: the occupancy's relative L1 error is within its bound
    assert np.abs(krylov.occupancy - occupancy).sum() * (1.0 - gamma) <= krylov.mu_bound + 1e-14


def test_a_krylov_solve_that_never_reaches_its_bound_falls_back_to_the_lu(monkeypatch: pytest.MonkeyPatch) -> None:
    mdp = dense_mdp(3, 0.9)
    theta = np.random.default_rng(4).uniform(-1, 1, mdp.n_features)
    monkeypatch.setattr(soft, "KRYLOV_ITERATIONS", 1)  # BiCGSTAB stops far from any bound
    rough = soft_solve(mdp, theta)
    _, occupancy = dense_check(mdp, rough.policy, theta)
    np.testing.assert_allclose(rough.occupancy, occupancy, atol=1e-12 / (1.0 - mdp.gamma))
    assert rough.mu_bound <= 1e-13


def test_the_unformed_soft_system_applies_the_formed_matrix_and_its_transpose() -> None:
    mdp = dense_mdp(5, 0.95)
    rng = np.random.default_rng(6)
    pi = rng.random((mdp.n_states, mdp.n_actions)) ** 3  # uneven, some rows nearly deterministic
    pi /= pi.sum(axis=1, keepdims=True)
    formed = np.eye(mdp.n_states) - mdp.gamma * np.einsum("sa,ast->st", pi, dense_transitions(mdp))
    system = soft._SoftSystem(mdp, pi)
    x = rng.normal(size=mdp.n_states)
    np.testing.assert_allclose(system @ x, formed @ x, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(system.T @ x, formed.T @ x, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(system.matrix().toarray(), formed, atol=1e-15)
    np.testing.assert_allclose(system.T.matrix().toarray(), formed.T, atol=1e-15)


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_guesses_change_the_work_and_not_the_certified_answer(gamma: float) -> None:
    """A nearby theta's values and occupancy as guesses (MCE's line search), or wild ones: the same policy and
    mu within the certificate, each iteration's loose solve notwithstanding."""
    mdp = dense_mdp(7, gamma)
    theta = np.random.default_rng(8).uniform(-1, 1, mdp.n_features) * 20.0
    cold = soft_solve(mdp, theta)
    near = soft_solve(mdp, theta * 1.05)
    rng = np.random.default_rng(9)
    for values, occupancy in ((near.values, near.occupancy), (rng.normal(size=mdp.n_states) * 100.0,
                                                              rng.random(mdp.n_states))):
        warm = soft_solve(mdp, theta, start=values, start_occupancy=occupancy)
        _, occupancy_exact = dense_check(mdp, warm.policy, theta)
        np.testing.assert_allclose(warm.policy, cold.policy, atol=1e-10)
        np.testing.assert_allclose(warm.mu, cold.mu, rtol=1e-10)
        assert warm.mu_bound <= soft.KRYLOV_OCCUPANCY_TOL
        assert np.abs(warm.occupancy - occupancy_exact).sum() * (1.0 - gamma) <= warm.mu_bound + 1e-14
