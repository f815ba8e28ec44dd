"""scipy's private fast paths against their public fallbacks, each forced by a monkeypatch."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from irlx import scipy_private
from irlx.envs.gridworld import gridworld
from irlx.hull import epsilon_better_possible
from irlx.planning import evaluate, optimal_policy, optimal_policy_above
from tests.conftest import random_mdp, unit_l1


def _raising(*_args, **_kwargs):
    raise RuntimeError("a private binding that moved")


def _refuse_every_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every private kernel is found but raises when called: the fallbacks must take over at the call."""
    monkeypatch.setattr(scipy_private, "_sparsetools_kernel", lambda name: _raising)


class _BrokenCore:
    """A HiGHS binding whose every attribute access fails, as a renamed class would."""

    def __getattr__(self, name: str):
        raise AttributeError(name)


@pytest.mark.parametrize("break_how", ["switched off", "raises"])
def test_the_kernels_fall_back_to_public_scipy(monkeypatch: pytest.MonkeyPatch, break_how: str) -> None:
    rng = np.random.default_rng(0)
    A = sp.random(60, 40, density=0.2, format="csr", random_state=1)
    x, out = rng.normal(size=40), rng.normal(size=60)
    rows = rng.integers(60, size=25)
    fast_out = out.copy()
    scipy_private.csr_matvec_add(A, x, fast_out)
    fast_rows = scipy_private.gather_rows(A, rows)
    assert isinstance(fast_rows, scipy_private.Rows)  # this scipy has the kernel: the fast path was taken
    if break_how == "raises":
        _refuse_every_kernel(monkeypatch)
    else:
        monkeypatch.setattr(scipy_private, "FAST", False)
    slow_out = out.copy()
    scipy_private.csr_matvec_add(A, x, slow_out)
    slow_rows = scipy_private.gather_rows(A, rows)
    assert not isinstance(slow_rows, scipy_private.Rows)
    np.testing.assert_allclose(slow_out, out + A.toarray() @ x, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(fast_out, slow_out, rtol=1e-14, atol=1e-14)
    expected = A.toarray()[rows]
    np.testing.assert_array_equal(slow_rows.toarray(), expected)
    np.testing.assert_array_equal(fast_rows.tocsr().toarray(), expected)


def _solves(grid_seed: int) -> list:
    """Cold, warm and floored solves on a fresh grid world (fresh: its cache is built under the current path)."""
    mdp = gridworld(12, seed=grid_seed)
    rng = np.random.default_rng(grid_seed)
    out = []
    for _ in range(3):
        w = unit_l1(rng.uniform(-1.0, 1.0, mdp.n_features))
        cold = optimal_policy(mdp, w)
        near = unit_l1(w + rng.normal(0.0, 0.05, w.shape))
        warm = optimal_policy(mdp, near, start=cold.policy)
        above = optimal_policy_above(mdp, near, float(cold.mu @ near) + 0.01, start=evaluate(mdp, cold.policy))
        out.append((cold, warm, above))
    return out


@pytest.mark.parametrize("break_how", ["switched off", "raises"])
def test_solves_are_the_same_on_the_fallbacks(monkeypatch: pytest.MonkeyPatch, break_how: str) -> None:
    fast = _solves(3)
    if break_how == "raises":
        _refuse_every_kernel(monkeypatch)
    else:
        monkeypatch.setattr(scipy_private, "FAST", False)
    slow = _solves(3)
    for runs_fast, runs_slow in zip(fast, slow, strict=True):
        for a, b in zip(runs_fast, runs_slow, strict=True):
            assert (a is None) == (b is None)
            if a is None:
                continue
            # the same policies; mu to the rounding of a different summation order (the kernel adds into out)
            np.testing.assert_array_equal(a.policy, b.policy)
            np.testing.assert_allclose(a.mu, b.mu, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("break_how", ["switched off", "raises", "binding broken"])
def test_the_lp_test_falls_back_to_linprog(monkeypatch: pytest.MonkeyPatch, break_how: str) -> None:
    rng = np.random.default_rng(7)
    cases = []
    for _ in range(40):
        k, t = int(rng.integers(2, 8)), int(rng.integers(1, 12))
        weights = rng.uniform(-1.0, 1.0, size=(t, k))
        weights /= np.abs(weights).sum(axis=1, keepdims=True)
        mus = rng.uniform(0.0, 10.0, size=(t, k))
        w_hat = unit_l1(rng.uniform(-1.0, 1.0, size=k))
        cases.append((w_hat, mus[int(np.argmax(mus @ w_hat))], weights, mus, float(rng.uniform(0.001, 0.5))))
    fast = [epsilon_better_possible(*case, 10.0) for case in cases]
    assert scipy_private.highs_feasible(np.ones((1, 2)), np.ones(1), 1.0) is True  # the fast path works here
    if break_how == "raises":
        monkeypatch.setattr(scipy_private, "_highs_feasible", _raising)
    elif break_how == "binding broken":
        monkeypatch.setattr(scipy_private, "_highs_binding", lambda: (_BrokenCore(), None))
    else:
        monkeypatch.setattr(scipy_private, "FAST", False)
    assert scipy_private.highs_feasible(np.ones((1, 2)), np.ones(1), 1.0) is None
    slow = [epsilon_better_possible(*case, 10.0) for case in cases]
    assert fast == slow
    # and both are linprog's own answer
    for (w_hat, mu_init, weights, mus, epsilon), answer in zip(cases, slow, strict=True):
        A_ub = np.vstack([-w_hat[None, :], weights])
        b_ub = np.concatenate([[-(epsilon + w_hat @ mu_init)], np.einsum("ij,ij->i", weights, mus)])
        status = linprog(np.zeros(w_hat.size), A_ub=A_ub, b_ub=b_ub, bounds=[(0.0, 10.0)] * w_hat.size).status
        assert answer is (status == 0)
    assert any(slow) and not all(slow)


def test_random_models_solve_the_same_on_the_fallbacks(monkeypatch: pytest.MonkeyPatch) -> None:
    models = [random_mdp(seed, n_states=9, n_actions=3) for seed in range(6)]
    weights = [unit_l1(np.random.default_rng(seed).uniform(-1, 1, 3)) for seed in range(6)]
    fast = [optimal_policy(m, w) for m, w in zip(models, weights, strict=True)]
    monkeypatch.setattr(scipy_private, "FAST", False)
    slow = [optimal_policy(random_mdp(seed, n_states=9, n_actions=3), w) for seed, w in enumerate(weights)]
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a.policy, b.policy)
        np.testing.assert_allclose(a.mu, b.mu, rtol=1e-12, atol=1e-12)
