"""10^6 states: a solve with certified mu on the 1000 x 1000 grid world (slow: ``pytest -m slow``)."""

from __future__ import annotations

import numpy as np
import pytest

from irlx.envs.gridworld import gridworld
from irlx.planning import optimal_policy
from tests.conftest import unit_l1


@pytest.mark.slow
def test_a_million_states_solve_with_a_certified_mu() -> None:
    mdp = gridworld(1000, seed=0)
    w = unit_l1(np.random.default_rng(0).uniform(-1.0, 1.0, mdp.n_features))
    solution = optimal_policy(mdp, w)
    assert solution.mu_bound <= 1e-10
    assert solution.certificate.method == "sweeps"  # no LU at this size
    # the bound, recomputed with plain scipy from the model's arrays: ||d - d*||_1 <= ||r||_1 / (1 - gamma)
    d = solution.occupancy
    P = mdp.policy_matrix(solution.policy)
    residual = mdp.alpha - d + mdp.gamma * (P.T @ d)
    absolute = np.abs(residual).sum() / (1.0 - mdp.gamma) * mdp.features.sum(axis=1).max()
    assert absolute / np.abs(solution.mu).sum() <= solution.mu_bound
    np.testing.assert_allclose(solution.mu, mdp.features.T @ d, rtol=1e-14)
    assert d.sum() == pytest.approx(1.0 / (1.0 - mdp.gamma), rel=1e-9)
