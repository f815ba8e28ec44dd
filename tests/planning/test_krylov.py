"""BiCGSTAB as a certified route: its answers against dense solves, and every way it can fail falling back."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from irlx.model import MDP
from irlx.planning import certified, krylov, optimal_policy
from irlx.planning.certified import KrylovRecord, PolicySystems, krylov_record, krylov_worth_trying
from irlx.planning.factor import PolicyFactor
from irlx.planning.krylov import KrylovResult, ScaledSystem, bicgstab
from tests.conftest import dense_occupancy, dense_state_values, random_mdp, unit_l1


def _contraction(seed: int, n: int = 40, radius: float = 0.9) -> sp.csr_matrix:
    """A sparse nonnegative ``K`` whose rows sum to ``radius``: ``I - K`` is an M-matrix, as a policy's is."""
    rng = np.random.default_rng(seed)
    K = rng.random((n, n)) * (rng.random((n, n)) < 0.2)
    K[np.arange(n), rng.integers(n, size=n)] += 0.1
    np.fill_diagonal(K, 0.0)
    K *= radius / np.maximum(K.sum(axis=1, keepdims=True), 1e-300)
    return sp.csr_matrix(K)


def _sup(r: np.ndarray) -> float:
    return float(np.max(np.abs(r)))


@pytest.mark.parametrize("seed", range(6))
def test_bicgstab_meets_its_goal_against_a_dense_solve(seed: int) -> None:
    K = _contraction(seed)
    b = np.random.default_rng(seed).random(K.shape[0])
    result = bicgstab(ScaledSystem(K), b, np.zeros_like(b), measure=_sup, goal=1e-13, budget=200)
    assert result.status == "converged" and result.x is not None
    exact = np.linalg.solve(np.eye(K.shape[0]) - K.toarray(), b)
    # ||x - x*||_inf <= ||r||_inf / (1 - 0.9) for the rows summing to 0.9
    assert _sup(result.x - exact) <= 1e-13 / (1.0 - 0.9) * 1.01
    assert 0 < result.iterations < 40  # far fewer than the ~280 sweeps the Neumann series would need


def test_a_sparse_right_hand_side_does_not_break_it_down() -> None:
    # b on one state (mini-golf's alpha is on a few): the textbook shadow (b itself) spans too little
    K = _contraction(3, n=60)
    b = np.zeros(60)
    b[7] = 1.0
    result = bicgstab(ScaledSystem(K), b, b.copy(), measure=_sup, goal=1e-13, budget=200)
    assert result.status == "converged"
    np.testing.assert_allclose(result.x, np.linalg.solve(np.eye(60) - K.toarray(), b), atol=1e-11)


def test_an_unreachable_goal_gives_up_within_its_budget() -> None:
    K = _contraction(1)
    b = np.ones(K.shape[0])
    result = bicgstab(ScaledSystem(K), b, np.zeros_like(b), measure=_sup, goal=0.0, budget=300)
    assert result.x is None and result.status in ("stall", "slow", "budget")
    assert result.iterations <= 300


def test_a_slow_rate_is_abandoned_early() -> None:
    # a budget of 15 iterations for a 1e-300 goal: the rate after PREDICT_FROM iterations predicts far more
    K = _contraction(2)
    b = np.ones(K.shape[0])
    result = bicgstab(ScaledSystem(K), b, np.zeros_like(b), measure=_sup, goal=1e-300, budget=15)
    assert result.x is None and result.status == "slow" and result.iterations == krylov.PREDICT_FROM


def test_falling_behind_a_rival_pace_is_abandoned() -> None:
    # the same solve converges unhindered, but not at 1e-3 per iteration: behind that pace it gives up
    K = _contraction(2)
    b = np.random.default_rng(2).random(K.shape[0])
    free = bicgstab(ScaledSystem(K), b, np.zeros_like(b), measure=_sup, goal=1e-12, budget=200)
    assert free.status == "converged" and free.iterations > krylov.PREDICT_FROM
    paced = bicgstab(ScaledSystem(K), b, np.zeros_like(b), measure=_sup, goal=1e-12, budget=200, pace=1e-3)
    assert paced.x is None and paced.status == "slow" and paced.iterations == krylov.PREDICT_FROM


def test_a_broken_system_is_a_breakdown_not_an_answer() -> None:
    K = sp.csr_matrix(np.full((5, 5), np.nan))
    result = bicgstab(ScaledSystem(K), np.ones(5), np.zeros(5), measure=_sup, goal=1e-12, budget=50)
    assert result.x is None and result.status == "breakdown"


def _case(seed: int = 2, n_states: int = 25) -> tuple[MDP, np.ndarray]:
    mdp = random_mdp(seed, n_states=n_states, n_actions=3, gamma=0.9, sparsity=0.7)
    return mdp, np.random.default_rng(seed).integers(mdp.n_actions, size=mdp.n_states)


def _mu_error(mdp: MDP, policy: np.ndarray, d: np.ndarray) -> float:
    exact = mdp.features.T @ dense_occupancy(mdp, policy)
    return float(np.abs(mdp.features.T @ d - exact).sum() / np.abs(exact).sum())


@pytest.mark.parametrize("large", [False, True])
def test_the_krylov_route_is_within_its_bound(large: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    if large:
        monkeypatch.setattr(certified, "DIRECT_MAX_STATES", 0)
    mdp, policy = _case()
    systems = PolicySystems(mdp, policy)
    d, certificate = systems.occupancy(1e-10, sweeps_first=large)
    assert certificate.method == "krylov" and certificate.iterations > 0
    assert _mu_error(mdp, policy, d) <= certificate.bound <= 1e-10
    w = unit_l1(np.random.default_rng(0).uniform(-1.0, 1.0, mdp.n_features))
    reward = mdp.features @ w
    tol = 1e-12
    values, certificate = systems.values(reward, tol, guess=np.zeros(mdp.n_states), sweeps_first=large)
    assert certificate.method == "krylov"
    assert np.max(np.abs(values - dense_state_values(mdp, policy, w))) <= certificate.bound <= tol
    assert not systems.has_factor()  # no LU was made


@pytest.mark.parametrize(("large", "fallback"), [(False, "lu"), (True, "sweeps")])
@pytest.mark.parametrize("status", ["breakdown", "stall", "slow", "drift"])
def test_a_failing_krylov_falls_back(large: bool, fallback: str, status: str, monkeypatch: pytest.MonkeyPatch) -> None:
    if large:
        monkeypatch.setattr(certified, "DIRECT_MAX_STATES", 0)
    monkeypatch.setattr(certified, "bicgstab", lambda *args, **kwargs: KrylovResult(None, 7, status))
    mdp, policy = _case()
    d, certificate = PolicySystems(mdp, policy).occupancy(1e-10, sweeps_first=large)
    assert certificate.method == fallback and certificate.iterations == 7
    assert _mu_error(mdp, policy, d) <= certificate.bound <= 1e-10


def test_a_wrong_krylov_answer_is_caught_by_the_independent_residual(monkeypatch: pytest.MonkeyPatch) -> None:
    # BiCGSTAB "converges" to an answer 1e-6 off: the check against the model's arrays refuses it
    mdp, policy = _case()

    def wrong(system, b, x0, **kwargs):
        exact = dense_occupancy(mdp, policy) / PolicySystems(mdp, policy).scale
        return KrylovResult(exact * (1.0 + 1e-6), 3, "converged")

    monkeypatch.setattr(certified, "bicgstab", wrong)
    d, certificate = PolicySystems(mdp, policy).occupancy(1e-10, sweeps_first=False)
    assert certificate.method == "lu"
    assert _mu_error(mdp, policy, d) <= certificate.bound <= 1e-10
    assert krylov_record(mdp, "occupancy").abandoned == 1


def test_a_model_that_does_not_suit_krylov_stops_trying_it(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []

    def failing(*args, **kwargs):
        calls.append(1)
        return KrylovResult(None, 12, "slow")

    monkeypatch.setattr(certified, "bicgstab", failing)
    mdp, _ = _case(n_states=30)
    w = unit_l1(np.random.default_rng(1).uniform(-1.0, 1.0, mdp.n_features))
    tried = []
    for _ in range(3):
        solution = optimal_policy(mdp, w)
        tried.append(len(calls))
        assert solution.certificate.method == "lu"
        assert _mu_error(mdp, solution.policy, solution.occupancy) <= solution.mu_bound <= 1e-10
    assert tried[0] > 0 and tried[-1] == tried[-2]  # given up after a few failures
    assert not krylov_worth_trying(mdp, "values")


def test_the_record_gives_up_only_on_repeated_failures() -> None:
    record = KrylovRecord()
    record.note(False)
    assert record.worth_trying()
    record.note(True)
    record.note(False)
    assert record.worth_trying()
    record.note(False)
    assert not record.worth_trying()


def test_mini_golf_is_certified_by_krylov(paper_golf: MDP) -> None:
    # the paper's model: BiCGSTAB certifies each system in about a dozen iterations, no LU
    w = unit_l1(np.random.default_rng(0).uniform(-1.0, 1.0, paper_golf.n_features))
    solution = optimal_policy(paper_golf, w)
    assert solution.certificate.method == "krylov" and solution.certificate.iterations <= 30
    factor = PolicyFactor(paper_golf, solution.policy)  # the independent answer: an LU of the same system
    exact = paper_golf.features.T @ factor.solve(paper_golf.alpha, values=False)
    assert np.abs(solution.mu - exact).sum() / np.abs(exact).sum() <= solution.mu_bound <= 1e-10
