"""The hull QP (eq. 2) against scipy's NNLS, and the LP test (eq. 11) against cases built to pass or fail."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls

from irlx.hull import closest_point, epsilon_better_possible
from irlx.planning import optimal_policy
from irlx.projection import normalise
from tests.helpers_learn import brute_force, tiny_mdp

RHO = 1e5  # weight of the sum-to-one row: its violation is O(residual / RHO^2), far below the 1e-6 compared


def nnls_closest(mus: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Independent eq. (2): NNLS on ``[M; rho 1^T] lambda ~ [mu_E; rho]``, then the point ``M lambda``."""
    A = np.vstack([mus.T, np.full((1, mus.shape[0]), RHO)])
    b = np.concatenate([target, [RHO]])
    weights, _ = nnls(A, b, maxiter=50 * A.shape[1])
    return (weights / weights.sum()) @ mus


@settings(max_examples=80, deadline=None)
@given(n_points=st.integers(1, 60), k=st.integers(2, 13), seed=st.integers(0, 2**32 - 1), inside=st.booleans())
def test_closest_point_equals_nnls(n_points: int, k: int, seed: int, inside: bool) -> None:
    rng = np.random.default_rng(seed)
    mus = rng.uniform(0.0, 10.0, size=(n_points, k))
    target = rng.dirichlet(np.ones(n_points)) @ mus if inside else rng.uniform(-5.0, 15.0, size=k)
    point = closest_point(mus, target)
    expected = nnls_closest(mus, target)
    np.testing.assert_allclose(point.mu, expected, atol=1e-6)
    assert point.error == pytest.approx(float(np.linalg.norm(expected - target)), abs=1e-6)
    if inside:
        assert point.error <= 1e-6
    # the mixture itself is a distribution over distinct rows that reproduces the point
    assert np.all(point.mixture > 0) and point.mixture.sum() == pytest.approx(1.0, abs=1e-12)
    assert len(set(point.policy_ids.tolist())) == point.policy_ids.size
    np.testing.assert_allclose(point.mixture @ mus[point.policy_ids], point.mu, atol=1e-12)


def test_closest_point_of_duplicated_points() -> None:
    mus = np.array([[1.0, 2.0], [1.0, 2.0], [3.0, 0.0], [3.0, 0.0]])
    target = np.array([2.0, 5.0])
    point = closest_point(mus, target)
    np.testing.assert_allclose(point.mu, nnls_closest(mus, target), atol=1e-6)


# ---- the LP test of eq. (11) -----------------------------------------------------------------
def _library_of_optima(mdp, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalised weights and the exact mu of their optimal policies: a valid epsilon-better library."""
    w_hats = np.array([normalise(w) for w in weights])
    return w_hats, np.array([optimal_policy(mdp, w).mu for w in w_hats])


def test_lp_never_rejects_when_an_epsilon_better_policy_exists() -> None:
    """Whenever brute force finds a policy epsilon-better than ``pi_init``, the LP must be feasible.

    The brute-force optimum at ``w_hat`` satisfies eq. (9) by construction: each stored
    policy is optimal for its own weight, so no achievable ``mu`` beats it there.
    """
    cases = 0
    for seed in range(12):
        mdp = tiny_mdp(seed, states=5, actions=3, features=3)
        brute = brute_force(mdp)
        rng = np.random.default_rng(seed)
        upper = 1.0 / (1.0 - mdp.gamma)
        for _ in range(6):
            stored_w, stored_mu = _library_of_optima(mdp, rng.uniform(-1, 1, size=(rng.integers(1, 5), 3)))
            w_hat = normalise(rng.uniform(-1, 1, size=3))
            mu_init = stored_mu[int(np.argmax(stored_mu @ w_hat))]
            gain = brute.best_value(w_hat) - w_hat @ mu_init
            for epsilon in (0.01, 0.05, 0.2):
                if gain > epsilon:
                    cases += 1
                    assert epsilon_better_possible(w_hat, mu_init, stored_w, stored_mu, epsilon, upper)
    assert cases >= 20  # the construction really produced cases to check


def _max_over_polygon(w: np.ndarray, normals: np.ndarray, offsets: np.ndarray, upper: float) -> float:
    """``max w^T mu`` over ``{mu in [0, upper]^2 : normals mu <= offsets}`` by enumerating vertices (k = 2)."""
    lines = [(n, b) for n, b in zip(normals, offsets, strict=True)]
    lines += [(np.array([1.0, 0.0]), upper), (np.array([-1.0, 0.0]), 0.0),
              (np.array([0.0, 1.0]), upper), (np.array([0.0, -1.0]), 0.0)]
    best = -np.inf
    for (n1, b1), (n2, b2) in itertools.combinations(lines, 2):
        A = np.vstack([n1, n2])
        if abs(np.linalg.det(A)) < 1e-12:
            continue
        vertex = np.linalg.solve(A, [b1, b2])
        if np.all(vertex >= -1e-9) and np.all(vertex <= upper + 1e-9) and np.all(normals @ vertex <= offsets + 1e-9):
            best = max(best, float(w @ vertex))
    return best


@pytest.mark.parametrize("seed", range(8))
def test_lp_decision_matches_exact_polygon_bound(seed: int) -> None:
    """For k = 2 the LP's answer is decided independently by the vertices of the feasible polygon."""
    mdp = tiny_mdp(100 + seed, states=5, actions=3, features=2)
    rng = np.random.default_rng(seed)
    upper = 1.0 / (1.0 - mdp.gamma)
    stored_w, stored_mu = _library_of_optima(mdp, rng.uniform(-1, 1, size=(4, 2)))
    w_hat = normalise(rng.uniform(-1, 1, size=2))
    mu_init = stored_mu[int(np.argmax(stored_mu @ w_hat))]
    bound = _max_over_polygon(w_hat, stored_w, np.einsum("ij,ij->i", stored_w, stored_mu), upper) - w_hat @ mu_init
    assert bound >= -1e-9  # mu_init itself is feasible
    if bound > 2e-3:
        assert epsilon_better_possible(w_hat, mu_init, stored_w, stored_mu, bound - 1e-3, upper)
    assert not epsilon_better_possible(w_hat, mu_init, stored_w, stored_mu, bound + 1e-3, upper)


def test_lp_rejects_when_stored_optima_surround_the_weight() -> None:
    """Optimal policies stored at weights on both sides of ``w_hat`` cut off every epsilon-better ``mu``."""
    mdp = tiny_mdp(7, states=6, actions=2, features=2)
    brute = brute_force(mdp)
    upper = 1.0 / (1.0 - mdp.gamma)
    angle = 0.9
    surrounding = [np.array([np.cos(a), np.sin(a)]) for a in (angle - 0.05, angle + 0.05)]
    stored_w, stored_mu = _library_of_optima(mdp, np.array(surrounding))
    w_hat = normalise(np.array([np.cos(angle), np.sin(angle)]))
    mu_init = stored_mu[int(np.argmax(stored_mu @ w_hat))]
    # the two half-planes meet in a wedge whose tip bounds every mu at w_hat (w_hat lies between their normals)
    tip = np.linalg.solve(stored_w, np.einsum("ij,ij->i", stored_w, stored_mu))
    slack = float(w_hat @ tip - w_hat @ mu_init)
    epsilon = slack + 0.01
    assert epsilon < 0.5  # the constraints really are tight here
    assert brute.best_value(w_hat) - w_hat @ mu_init < epsilon  # and brute force agrees none exists
    assert not epsilon_better_possible(w_hat, mu_init, stored_w, stored_mu, epsilon, upper)
    # with the optimum for w_hat itself stored no positive epsilon is possible at all
    own_w, own_mu = _library_of_optima(mdp, np.array([w_hat]))
    assert not epsilon_better_possible(w_hat, own_mu[0], own_w, own_mu, 1e-6, upper)


@settings(max_examples=60, deadline=None)
@given(n_stored=st.integers(1, 25), k=st.integers(2, 13), seed=st.integers(0, 2**32 - 1),
       margin=st.sampled_from([-1e-3, -1e-7, -1e-10, 0.0, 1e-10, 1e-7, 1e-3]))
def test_lp_direct_highs_decides_as_linprog(n_stored: int, k: int, seed: int, margin: float) -> None:
    """The LP test hands HiGHS linprog's model itself: the same answer as linprog, at the boundary too."""
    from scipy.optimize import linprog

    from irlx.scipy_private import highs_feasible

    rng = np.random.default_rng(seed)
    weights = rng.uniform(-1.0, 1.0, size=(n_stored, k))
    weights /= np.abs(weights).sum(axis=1, keepdims=True)
    mus = rng.uniform(0.0, 10.0, size=(n_stored, k))
    w_hat = normalise(rng.uniform(-1.0, 1.0, size=k))
    mu_init = mus[int(np.argmax(mus @ w_hat))]
    offsets = np.einsum("ij,ij->i", weights, mus)
    best = linprog(-w_hat, A_ub=weights, b_ub=offsets, bounds=[(0.0, 10.0)] * k, method="highs")
    # at the largest feasible epsilon, give or take the margin (random mus may leave no feasible mu at all)
    epsilon = (-best.fun - w_hat @ mu_init if best.status == 0 else 0.1) + margin
    A_ub = np.vstack([-w_hat[None, :], weights])
    b_ub = np.concatenate([[-(epsilon + w_hat @ mu_init)], offsets])
    expected = linprog(np.zeros(k), A_ub=A_ub, b_ub=b_ub, bounds=[(0.0, 10.0)] * k, method="highs").status
    direct = highs_feasible(A_ub, b_ub, 10.0)
    assert (expected, direct) in ((0, True), (2, False))
    assert epsilon_better_possible(w_hat, mu_init, weights, mus, epsilon, 10.0) is direct


@pytest.mark.parametrize("scale", [1e3, 1e6])
def test_closest_point_moves_with_its_points(scale: float) -> None:
    """Eq. (2) is affine-equivariant: points and target moved and scaled give the same weights, the error scaled.

    At gamma 0.999999 feature expectations reach 1e6; the raw QP then stopped 75 away from an optimum at 3e-10.
    """
    rng = np.random.default_rng(7)
    mus = rng.uniform(0.0, 1.0, size=(6, 3))
    for target in (rng.dirichlet(np.ones(6)) @ mus, rng.uniform(-0.5, 1.5, size=3)):
        small = closest_point(mus, target)
        shift = rng.uniform(0.0, 1.0, size=3) * scale
        large = closest_point(mus * scale + shift, target * scale + shift)
        np.testing.assert_allclose(large.mu, small.mu * scale + shift, rtol=0, atol=1e-6 * scale)
        assert large.error == pytest.approx(small.error * scale, abs=1e-6 * scale)
        np.testing.assert_allclose(large.mu, nnls_closest(mus, target) * scale + shift, rtol=0, atol=1e-5 * scale)


@pytest.mark.parametrize("seed", range(6))
def test_the_support_solve_is_lstsqs_minimum_norm_answer(seed: int) -> None:
    """The factored KKT solve of the polish equals numpy's lstsq on the full system, also where it is singular:
    more points than features, duplicated points, a feature repeated (the factor itself rank-deficient)."""
    from irlx.hull import _support_solve

    rng = np.random.default_rng(seed)
    for size, k in ((3, 5), (6, 5), (40, 4), (250, 13)):
        points = rng.normal(size=(size, k))
        if seed % 2:
            points[size // 2:] = points[:size - size // 2]
        if seed % 3 == 0:
            points[:, -1] = points[:, 0]
        target = rng.normal(size=k)
        kkt = np.zeros((size + 1, size + 1))
        kkt[:size, :size] = 2.0 * points @ points.T
        kkt[:size, size] = kkt[size, :size] = 1.0
        expected = np.linalg.lstsq(kkt, np.concatenate([2.0 * points @ target, [1.0]]), rcond=None)[0][:size]
        scale = max(1.0, float(np.abs(expected).max()))
        np.testing.assert_allclose(_support_solve(points, target), expected, rtol=0, atol=1e-11 * scale)
