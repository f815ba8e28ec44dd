"""Independent references for the learner tests: every deterministic policy's mu, the direct occupancy LP.

The direct LP is LPAL as Syed, Bowling & Schapire state it, over the state-action occupancies
``x(s, a)`` of a tiny model written out densely: it shares no code with irlx's column generation
(``irlx.learners.lpal``) or its master LP (``irlx.hull.closest_point_sup``).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.optimize import linprog

from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.planning import optimal_policy
from tests.conftest import dense_occupancy, dense_transitions


def all_policies(mdp: MDP) -> np.ndarray:
    """Every deterministic policy, ``(M^N, N)``."""
    return np.array(list(itertools.product(range(mdp.n_actions), repeat=mdp.n_states)), dtype=np.int64)


def all_mus(mdp: MDP) -> np.ndarray:
    """Every deterministic policy's exact ``mu = Phi^T d`` by a dense solve, ``(M^N, k)``."""
    return np.array([mdp.features.T @ dense_occupancy(mdp, p) for p in all_policies(mdp)])


def direct_lp(mdp: MDP, mu_expert: np.ndarray) -> float:
    """``min_d ||Phi^T d - mu_E||_inf`` over the discounted occupancy polytope (LPAL's LP), by HiGHS.

    Variables ``x(s, a) >= 0`` (index ``a N + s``) and ``t``: the Bellman flow
    ``sum_a x(s', a) - gamma sum_{s, a} P(s' | s, a) x(s, a) = alpha(s')`` and
    ``-t <= Phi^T sum_a x(., a) - mu_E <= t``.
    """
    n, m, k = mdp.n_states, mdp.n_actions, mdp.n_features
    P = dense_transitions(mdp)  # P[a, s, s']
    flow = np.zeros((n, m * n))
    for a in range(m):
        flow[:, a * n:(a + 1) * n] = np.eye(n) - mdp.gamma * P[a].T
    features = np.tile(mdp.features.T, (1, m))  # (k, M N): Phi^T summed over actions
    ones = np.ones((k, 1))
    A_ub = np.block([[features, -ones], [-features, -ones]])
    b_ub = np.concatenate([mu_expert, -mu_expert])
    A_eq = np.hstack([flow, np.zeros((n, 1))])
    cost = np.zeros(m * n + 1)
    cost[-1] = 1.0
    result = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=mdp.alpha, bounds=(0, None), method="highs")
    assert result.status == 0, result.message
    return float(result.fun)


def seeded_library(mdp: MDP, weights: np.ndarray, name: str = "lib") -> Library:
    """A library of the optimal policies of ``weights`` (each L1-normalised), as Algorithm 1 stores them."""
    from irlx.transfer import learn_strategies

    experts = [Expert(StrategyKey("seed", f"w{i}"), optimal_policy(mdp, w / np.abs(w).sum()).mu)
               for i, w in enumerate(weights)]
    return learn_strategies(mdp, experts, Library.empty(name, mdp), max_iter=3, seed=9).library
