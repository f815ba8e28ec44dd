"""Exact evaluation of a deterministic policy: ``Psi``, ``mu`` and the occupancy (eq. 6; docs/planning.md).

One sparse LU of ``I - gamma P_pi`` gives the per-state feature expectations
``Psi = (I - gamma P_pi)^{-1} Phi`` (``N x k``), from which ``mu_pi = alpha^T Psi`` (eq. 6)
and the state values ``V_pi = Psi w`` of any reward follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irlx.model import MDP, check_policy, check_weights
from irlx.planning.factor import PolicyFactor


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Exact evaluation of a deterministic policy.

    Attributes:
        policy: ``(N,)`` action per state.
        state_mu: ``(N, k)`` per-state feature expectations ``Psi``; ``V_pi = Psi @ w``.
        mu: ``(k,)`` feature expectation ``mu_pi = alpha^T Psi`` (eq. 6).
    """

    policy: np.ndarray
    state_mu: np.ndarray
    mu: np.ndarray


def occupancy(mdp: MDP, policy: np.ndarray) -> np.ndarray:
    """Discounted state occupancy ``d_pi = (I - gamma P_pi^T)^{-1} alpha`` (length N), one sparse solve."""
    return PolicyFactor(mdp, check_policy(mdp, policy)).solve(mdp.alpha, values=False)


def evaluate(mdp: MDP, policy: np.ndarray) -> Evaluation:
    """Exact ``Psi`` and ``mu`` of a deterministic policy by one sparse LU."""
    policy = check_policy(mdp, policy)
    state_mu = PolicyFactor(mdp, policy).solve(mdp.features, values=True)
    mu = mdp.alpha @ state_mu
    return Evaluation(policy=policy, state_mu=state_mu, mu=mu)


def feature_expectations(mdp: MDP, policy: np.ndarray) -> np.ndarray:
    """Exact ``mu_pi = Phi^T d_pi`` (length k)."""
    return evaluate(mdp, policy).mu


def policy_value(mdp: MDP, policy: np.ndarray, w: np.ndarray) -> float:
    """``V_pi = w^T mu_pi`` for the state reward ``R = Phi w``."""
    return float(check_weights(mdp, w) @ feature_expectations(mdp, policy))


def mixture_feature_expectations(mus: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Exact ``mu`` of a mixed policy (one policy drawn at t = 0): ``sum_i lambda_i mu_i``."""
    return np.asarray(weights, dtype=np.float64) @ np.asarray(mus, dtype=np.float64)
