"""Certified evaluation of a deterministic policy: ``Psi``, ``mu`` and the occupancy (eq. 6; docs/planning.md).

The occupancy ``d = (I - gamma P_pi^T)^{-1} alpha`` gives ``mu_pi = Phi^T d`` (eq. 6) with a
certified bound on its relative error (:mod:`irlx.planning.certified`); the per-state feature
expectations ``Psi = (I - gamma P_pi)^{-1} Phi`` (``N x k``) give the state values
``V_pi = Psi w`` of any reward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irlx.model import MDP, check_policy, check_weights
from irlx.planning.certified import Certificate, PolicySystems, resolve_mu_tol, sweeps_first

#: Sup-norm accuracy of each column of ``Psi`` when it is swept rather than factorised, relative to its scale
#: ``1 / (1 - gamma)`` (the features lie in [0, 1]).
STATE_MU_TOL = 1e-13


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Certified evaluation of a deterministic policy.

    Attributes:
        policy: ``(N,)`` action per state.
        state_mu: ``(N, k)`` per-state feature expectations ``Psi``; ``V_pi = Psi @ w``.
        mu: ``(k,)`` feature expectation ``mu_pi = Phi^T d`` (eq. 6).
        mu_bound: certified bound on ``||mu - mu_exact||_1 / ||mu_exact||_1``.
        occupancy: ``(N,)`` the discounted occupancy ``d`` behind ``mu`` (a warm start's first guess).
    """

    policy: np.ndarray
    state_mu: np.ndarray
    mu: np.ndarray
    mu_bound: float = float("nan")
    occupancy: np.ndarray | None = None


def occupancy(mdp: MDP, policy: np.ndarray, *, mu_tol: float | None = None) -> np.ndarray:
    """Discounted state occupancy ``d_pi = (I - gamma P_pi^T)^{-1} alpha`` (length N), certified to ``mu_tol``."""
    policy = check_policy(mdp, policy)
    d, _ = PolicySystems(mdp, policy).occupancy(resolve_mu_tol(mu_tol), sweeps_first=sweeps_first(mdp))
    return d


def certified_mu(mdp: MDP, systems: PolicySystems, mu_tol: float, *,
                 guess: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, Certificate]:
    """``(mu, d, certificate)`` of ``systems``' policy: by its LU when it has one, else swept from ``guess``.

    Without an LU, a small model (at most ``DIRECT_MAX_STATES``) factorises unless a guess is given.
    """
    swept = not systems.has_factor() and (guess is not None or sweeps_first(mdp))
    d, certificate = systems.occupancy(mu_tol, guess=guess, sweeps_first=swept)
    return mdp.features.T @ d, d, certificate


def state_mu_of(mdp: MDP, systems: PolicySystems) -> np.ndarray:
    """``Psi`` of ``systems``' policy: from its LU when it has one or the model is small, else column by column."""
    if systems.has_factor() or not sweeps_first(mdp):
        return systems.factor().solve(mdp.features, values=True)
    tol = STATE_MU_TOL / (1.0 - mdp.gamma)
    columns = []
    for j in range(mdp.n_features):
        feature = np.ascontiguousarray(mdp.features[:, j])
        guess = np.full(mdp.n_states, float(feature.mean()) / (1.0 - mdp.gamma))
        columns.append(systems.values(feature, tol, guess=guess)[0])
    return np.stack(columns, axis=1)


def evaluate(mdp: MDP, policy: np.ndarray, *, mu_tol: float | None = None) -> Evaluation:
    """Certified ``Psi`` and ``mu`` of a deterministic policy (``mu``'s relative error at most ``mu_tol``).

    ``mu_tol`` None (in every function here) is ``MU_TOL``.
    """
    policy = check_policy(mdp, policy)
    systems = PolicySystems(mdp, policy)
    state_mu = state_mu_of(mdp, systems)
    mu, d, certificate = certified_mu(mdp, systems, resolve_mu_tol(mu_tol))
    return Evaluation(policy=policy, state_mu=state_mu, mu=mu, mu_bound=certificate.bound, occupancy=d)


def feature_expectations(mdp: MDP, policy: np.ndarray, *, mu_tol: float | None = None) -> np.ndarray:
    """``mu_pi = Phi^T d_pi`` (length k), certified to ``mu_tol`` relative error."""
    policy = check_policy(mdp, policy)
    return certified_mu(mdp, PolicySystems(mdp, policy), resolve_mu_tol(mu_tol))[0]


def policy_value(mdp: MDP, policy: np.ndarray, w: np.ndarray) -> float:
    """``V_pi = w^T mu_pi`` for the state reward ``R = Phi w``."""
    return float(check_weights(mdp, w) @ feature_expectations(mdp, policy))


def mixture_feature_expectations(mus: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Exact ``mu`` of a mixed policy (one policy drawn at t = 0): ``sum_i lambda_i mu_i``."""
    return np.asarray(weights, dtype=np.float64) @ np.asarray(mus, dtype=np.float64)
