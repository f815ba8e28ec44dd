"""Certified mu: every returned mu lies within its reported bound of a dense solve, on every route and fault path."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.sparse as sp

from irlx.errors import ParameterError, SolverError
from irlx.model import MDP
from irlx.planning import certified, evaluate, optimal_policy, optimal_policy_above
from irlx.planning.certified import PolicySystems, use_krylov
from tests.conftest import brute_force, dense_occupancy, dense_state_values, random_mdp, unit_l1

TOLERANCES = (1e-6, 1e-10)


def _exact_mu(mdp: MDP, policy: np.ndarray) -> np.ndarray:
    return mdp.features.T @ dense_occupancy(mdp, policy)


def _assert_within_bound(mdp: MDP, result, tol: float) -> None:
    """The returned mu is within its own bound of the dense answer, and that bound within the request."""
    exact = _exact_mu(mdp, result.policy)
    error = np.abs(result.mu - exact).sum() / np.abs(exact).sum()
    assert result.mu_bound <= tol
    assert error <= result.mu_bound
    np.testing.assert_allclose(result.occupancy.sum(), 1.0 / (1.0 - mdp.gamma), rtol=1e-6)


#: The routes each fixture setting certifies by. Small models as they are try BiCGSTAB, then the LU; a large one
#: tries BiCGSTAB only where more sweeps are predicted than its iterations cost.
ROUTES = {"krylov": ("krylov",), "lu": ("lu",), "sweeps": ("sweeps",), "krylov-large": ("krylov", "sweeps")}


@dataclass(frozen=True)
class Route:
    """The routes a test's models certify by; :meth:`on` applies the setting to a model made in the test."""

    methods: tuple[str, ...]
    krylov: bool

    def on(self, mdp: MDP) -> MDP:
        use_krylov(mdp, self.krylov)
        return mdp


@pytest.fixture(params=list(ROUTES))
def route(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> Route:
    """Run a test on small models as they are (BiCGSTAB, then the LU), with the LU only, and as if they were large
    (no LU before the iterative routes fail: certified sweeps alone, or BiCGSTAB then sweeps)."""
    if request.param in ("sweeps", "krylov-large"):
        monkeypatch.setattr(certified, "DIRECT_MAX_STATES", 0)
    return Route(ROUTES[request.param], krylov=request.param not in ("sweeps", "lu"))


@pytest.mark.parametrize("seed", range(16))
@pytest.mark.parametrize("tol", TOLERANCES)
def test_every_solve_is_within_its_bound_and_optimal(seed: int, tol: float, route: Route) -> None:
    mdp = route.on(random_mdp(seed, n_states=6, n_actions=3, gamma=[0.5, 0.9, 0.95, 0.99][seed % 4]))
    w = unit_l1(np.random.default_rng(seed).uniform(-1.0, 1.0, mdp.n_features))
    solution = optimal_policy(mdp, w, mu_tol=tol)
    _assert_within_bound(mdp, solution, tol)
    brute = brute_force(mdp, w)
    assert solution.value == pytest.approx(brute.best_value, rel=max(tol, 1e-9) * 10)
    np.testing.assert_allclose(dense_state_values(mdp, solution.policy, w), brute.best_state_values, atol=1e-9)
    if route.methods == ("lu",) or mdp.gamma <= 0.95:  # at 0.99 the values' rounding allowance sends it to the LU
        assert solution.certificate.method in route.methods
    evaluation = evaluate(mdp, np.random.default_rng(seed).integers(mdp.n_actions, size=mdp.n_states), mu_tol=tol)
    _assert_within_bound(mdp, evaluation, tol)


@pytest.mark.parametrize("seed", range(8))
def test_warm_starts_near_far_and_optimal(seed: int, route: Route) -> None:
    mdp = route.on(random_mdp(seed, n_states=30, n_actions=4, gamma=0.95, sparsity=0.8))
    rng = np.random.default_rng(seed)
    w = unit_l1(rng.uniform(-1.0, 1.0, mdp.n_features))
    cold = optimal_policy(mdp, w)
    near = optimal_policy(mdp, unit_l1(w + rng.normal(0.0, 0.02, w.shape)))
    far = evaluate(mdp, rng.integers(mdp.n_actions, size=mdp.n_states))
    for start in (near, near.evaluation(), near.policy, far, far.policy):
        warm = optimal_policy(mdp, w, start=start)
        np.testing.assert_array_equal(warm.policy, cold.policy)
        _assert_within_bound(mdp, warm, certified.MU_TOL)
    # a start that is already the optimum costs one backup and returns its own certified mu
    again = optimal_policy(mdp, w, start=cold)
    assert again.iterations == 1 and again.certificate.method == "start"
    np.testing.assert_array_equal(again.mu, cold.mu)
    floored = optimal_policy_above(mdp, w, cold.value - 1e-3, start=near)
    assert floored is not None
    _assert_within_bound(mdp, floored, certified.MU_TOL)


@pytest.mark.parametrize(("gamma", "tol"), [(0.999, 1e-10), (0.9999, 1e-9)])
def test_gamma_near_one(gamma: float, tol: float, route: Route) -> None:
    # a nearly singular system: the sweeps would need too many steps and give way to the LU, still certified
    # (at 0.9999 the rounding of the residual itself, a 1e-10-sized allowance here, sets the floor of a bound)
    mdp, w = _near_one(gamma)
    solution = optimal_policy(route.on(mdp), w, mu_tol=tol)
    _assert_within_bound(mdp, solution, tol)
    assert solution.value == pytest.approx(_near_one_best(gamma), rel=1e-8)


def _near_one(gamma: float) -> tuple[MDP, np.ndarray]:
    mdp = random_mdp(4, n_states=12, n_actions=3, gamma=gamma, sparsity=0.7)
    return mdp, unit_l1(np.random.default_rng(4).uniform(-1.0, 1.0, mdp.n_features))


@functools.cache
def _near_one_best(gamma: float) -> float:
    """The brute-force optimum (3^12 policies), once per gamma for every route."""
    return brute_force(*_near_one(gamma)).best_value


def _systems_case(seed: int = 2) -> tuple[MDP, np.ndarray]:
    mdp = random_mdp(seed, n_states=25, n_actions=3, gamma=0.9, sparsity=0.7)
    return mdp, np.random.default_rng(seed).integers(mdp.n_actions, size=mdp.n_states)


def test_failing_sweeps_fall_back_to_the_lu(monkeypatch: pytest.MonkeyPatch) -> None:
    # the diagonal-preconditioned sweeps produce NaN (a broken preconditioner): the LU answers, certified
    mdp, policy = _systems_case()
    broken = sp.csr_matrix(np.full((mdp.n_states, mdp.n_states), np.nan))
    monkeypatch.setattr(PolicySystems, "transposed", property(lambda self: broken))
    d, certificate = PolicySystems(mdp, policy).occupancy(1e-10, sweeps_first=True)
    assert certificate.method == "lu"
    exact = dense_occupancy(mdp, policy)
    assert np.abs(mdp.features.T @ (d - exact)).sum() / np.abs(mdp.features.T @ exact).sum() <= certificate.bound
    assert certificate.bound <= 1e-10


def test_a_stalling_iteration_falls_back_to_the_lu(monkeypatch: pytest.MonkeyPatch) -> None:
    # sweeps of a matrix that barely contracts (0.9999 per sweep) never reach the tolerance: detected as a stall
    mdp, policy = _systems_case()
    slow = sp.identity(mdp.n_states, format="csr") * 0.9999
    monkeypatch.setattr(PolicySystems, "transposed", property(lambda self: slow))
    monkeypatch.setattr(certified, "_predicted_sweeps", lambda *args: 10.0)  # as if the sweeps were promising
    d, certificate = PolicySystems(mdp, policy).occupancy(1e-10, sweeps_first=True)
    assert certificate.method == "lu" and 0 < certificate.sweeps <= 3 * certified.STALL_SWEEPS
    np.testing.assert_allclose(d, dense_occupancy(mdp, policy), rtol=1e-9)


def test_sweeps_that_certify_a_wrong_answer_are_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    # sweeps of the wrong rows converge, and their own residual says so: the model's own residual does not
    mdp, policy = _systems_case()
    wrong = PolicySystems(mdp, (policy + 1) % mdp.n_actions).transposed
    monkeypatch.setattr(PolicySystems, "transposed", property(lambda self: wrong))
    d, certificate = PolicySystems(mdp, policy).occupancy(1e-10, sweeps_first=True)
    assert certificate.method == "lu"
    np.testing.assert_allclose(d, dense_occupancy(mdp, policy), rtol=1e-9)


def test_an_unmeetable_tolerance_is_refused() -> None:
    mdp, policy = _systems_case()
    with pytest.raises(SolverError, match="cannot be certified"):
        evaluate(mdp, policy, mu_tol=1e-30)
    with pytest.raises(SolverError, match="cannot be certified"):
        optimal_policy(mdp, unit_l1(np.ones(mdp.n_features)), mu_tol=1e-30)


def test_a_broken_lu_is_refused_not_returned(monkeypatch: pytest.MonkeyPatch) -> None:
    # both routes fail: the sweeps stall and the LU answers garbage; no mu comes back
    from irlx.planning.factor import PolicyFactor

    mdp, policy = _systems_case()
    monkeypatch.setattr(PolicySystems, "transposed", property(lambda self: sp.identity(mdp.n_states, format="csr")))
    monkeypatch.setattr(PolicyFactor, "solve", lambda self, rhs, values: np.ones_like(rhs))
    with pytest.raises(SolverError, match="cannot be certified"):
        PolicySystems(mdp, policy).occupancy(1e-10, sweeps_first=True)


def test_bad_mu_tolerance_is_refused(tiny_mdp: MDP) -> None:
    with pytest.raises(ParameterError, match=r"mu_tol must be a relative error between 0 and 1, got 0\.0"):
        optimal_policy(tiny_mdp, np.ones(tiny_mdp.n_features), mu_tol=0.0)


def test_a_gamma_whose_rounding_alone_exceeds_the_tolerance_is_refused_saying_so() -> None:
    """At gamma 0.99999 the occupancy check's rounding allowance (|d|_1 = 1e5) exceeds 1e-10: the error says why."""
    from irlx.envs.gridworld import gridworld

    mdp = gridworld(10, gamma=0.99999, seed=0)
    with pytest.raises(SolverError, match="rounding of double precision alone"):
        optimal_policy(mdp, np.array([1.0, 0, 0, 0, 0]))
    assert optimal_policy(mdp, np.array([1.0, 0, 0, 0, 0]), mu_tol=1e-8).mu_bound <= 1e-8


@pytest.mark.parametrize("seed", range(6))
def test_the_union_pattern_counts_each_successor_once(seed: int) -> None:
    """Against every stacked (state, successor) pair made unique by numpy: the same pattern, stored zeros too."""
    from irlx.planning.certified import union_pattern

    base = random_mdp(seed, n_states=9, n_actions=4, sparsity=0.7)
    P = base.transitions.copy()
    largest = np.maximum.reduceat(P.data, P.indptr[:-1]).repeat(np.diff(P.indptr))
    P.data[(np.arange(P.nnz) % 3 == 0) & (P.data < largest)] = 0.0  # stored zeros count: the bound is over the pattern
    P.data /= np.asarray(P.sum(axis=1)).ravel().repeat(np.diff(P.indptr))
    assert np.count_nonzero(P.data == 0.0) > 0
    mdp = MDP(P, base.features, base.alpha, base.gamma)
    stacked = mdp.transitions.tocoo()
    pairs = np.unique((stacked.row % mdp.n_states) * mdp.n_states + stacked.col)
    union = union_pattern(mdp)
    got = np.repeat(np.arange(mdp.n_states), np.diff(union.indptr)) * mdp.n_states + union.indices
    np.testing.assert_array_equal(np.sort(got), pairs)
