"""The soft-optimal policy of a reward, for maximum causal entropy IRL (docs/algorithm.md, section 9).

For ``r = Phi theta`` (``theta`` unnormalised: its size is the inverse temperature) the
soft Bellman equation ``V(s) = log sum_a exp(r(s) + gamma sum_s' P(s' | s, a) V(s'))`` has
one solution, and the soft policy ``pi(a | s) = exp(Q(s, a) - V(s))`` maximises
``theta^T mu_pi + H_pi`` over all stationary policies, ``H_pi`` the discounted causal
entropy. :func:`soft_solve` finds it by soft policy iteration on the sparse model (each
evaluation one sparse LU, whose occupancy is certified by its residual).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.special import logsumexp

from irlx.errors import SolverError, UsageError
from irlx.model import MDP

#: Soft policy iteration stops when one soft backup changes no value by more than this (times 1 / (1 - gamma)).
VALUE_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class SoftSolution:
    """The soft-optimal policy of ``r = Phi theta`` and its exact evaluation.

    Attributes:
        theta: ``(k,)`` the reward weight.
        values: ``(N,)`` the policy's soft values (the soft Bellman solution within the tolerance).
        policy: ``(N, M)`` ``pi(a | s)``, each row a distribution.
        occupancy: ``(N,)`` its discounted occupancy ``d = (I - gamma P_pi^T)^{-1} alpha``.
        mu: ``(k,)`` ``Phi^T d``.
        entropy: the discounted causal entropy ``H = sum_s d(s) sum_a -pi log pi``.
        mu_bound: certified bound on ``||d - d_exact||_1 / ||d_exact||_1`` (the solve's residual).
        iterations: soft policy iterations (one sparse LU each).
    """

    theta: np.ndarray
    values: np.ndarray
    policy: np.ndarray
    occupancy: np.ndarray
    mu: np.ndarray
    entropy: float
    mu_bound: float
    iterations: int

    @property
    def value(self) -> float:
        """``alpha^T V = theta^T mu + H``."""
        return float(self.theta @ self.mu + self.entropy)


def _soft_policy_matrix(mdp: MDP, policy: np.ndarray) -> sp.csr_matrix:
    """``P_pi[s, s'] = sum_a pi(a | s) P(s' | s, a)``, sparse."""
    n = mdp.n_states
    weights = sp.diags(policy.T.reshape(-1))  # row a N + s scaled by pi(a | s)
    stack = sp.hstack([sp.identity(n, format="csr")] * mdp.n_actions, format="csr")
    return (stack @ weights @ mdp.transitions).tocsr()


def _backup(mdp: MDP, reward: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Q, V')``: ``Q[a, s] = r(s) + gamma P_a V`` and ``V' = logsumexp_a Q``."""
    q = reward[None, :] + mdp.gamma * (mdp.transitions @ values).reshape(mdp.n_actions, mdp.n_states)
    return q, logsumexp(q, axis=0)


def soft_solve(mdp: MDP, theta: np.ndarray, *, start: np.ndarray | None = None, tol: float = VALUE_TOL,
               max_iterations: int = 200) -> SoftSolution:
    """The soft-optimal policy of ``r = Phi theta`` by soft policy iteration, its occupancy certified.

    Each iteration takes the soft-greedy policy of the current values and evaluates it
    exactly, ``(I - gamma P_pi) V = r + h_pi`` with ``h_pi(s) = -sum_a pi log pi``, by one
    sparse LU; the same LU gives the occupancy (transposed solve), certified by its residual:
    ``||d - d*||_1 <= ||alpha - (I - gamma P_pi)^T d||_1 / (1 - gamma)``. ``start`` is a
    guess of the values (a nearby ``theta``'s).
    """
    theta = np.asarray(theta, dtype=np.float64)
    if theta.shape != (mdp.n_features,) or not np.all(np.isfinite(theta)):
        raise UsageError(f"theta must be {mdp.n_features} finite numbers, got {theta.shape}")
    reward = mdp.features @ theta
    values = np.zeros(mdp.n_states) if start is None else np.asarray(start, dtype=np.float64)
    goal = tol * max(1.0, float(np.abs(reward).max())) / (1.0 - mdp.gamma)
    identity = sp.identity(mdp.n_states, format="csc")
    iterations = 0
    while True:
        iterations += 1
        q, backed = _backup(mdp, reward, values)
        policy = np.exp(q - backed[None, :]).T  # (N, M)
        policy /= policy.sum(axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            entropy_rate = -np.where(policy > 0.0, policy * np.log(policy), 0.0).sum(axis=1)
        system = (identity - mdp.gamma * _soft_policy_matrix(mdp, policy)).tocsc()
        lu = spla.splu(system)
        evaluated = lu.solve(reward + entropy_rate)
        change = float(np.abs(evaluated - values).max())
        values = evaluated
        if change <= goal:
            break
        if iterations >= max_iterations:
            raise SolverError(f"soft policy iteration did not converge in {max_iterations} iterations")
    occupancy = lu.solve(mdp.alpha, trans="T")
    residual = float(np.abs(mdp.alpha - system.T @ occupancy).sum())
    return SoftSolution(theta=theta, values=values, policy=policy, occupancy=occupancy,
                        mu=mdp.features.T @ occupancy, entropy=float(occupancy @ entropy_rate),
                        mu_bound=residual, iterations=iterations)
