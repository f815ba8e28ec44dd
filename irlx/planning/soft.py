"""The soft-optimal policy of a reward, for maximum causal entropy IRL (docs/algorithm.md, section 9).

For ``r = Phi theta`` (``theta`` unnormalised: its size is the inverse temperature) the
soft Bellman equation ``V(s) = log sum_a exp(r(s) + gamma sum_s' P(s' | s, a) V(s'))`` has
one solution, and the soft policy ``pi(a | s) = exp(Q(s, a) - V(s))`` maximises
``theta^T mu_pi + H_pi`` over all stationary policies, ``H_pi`` the discounted causal
entropy. :func:`soft_solve` finds it by soft policy iteration on the sparse model (each
evaluation one sparse LU, or BiCGSTAB where the soft policy's matrix is too dense for one,
its occupancy certified by its residual either way).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.special import logsumexp

from irlx.errors import SolverError, UsageError
from irlx.model import MDP
from irlx.planning.cache import planning_cache

#: Soft policy iteration stops when one soft backup changes no value by more than this (times 1 / (1 - gamma)).
VALUE_TOL = 1e-12
#: A soft policy's system with more entries per state than this is solved by BiCGSTAB from the last iterate:
#: every action's successors are in its rows, and a sparse LU fills in (mini-golf: 805k entries, 16.2 M in
#: the LU's factors, 10.1 s to factor against 0.05 s for BiCGSTAB to a residual of 2e-13).
KRYLOV_ROW_ENTRIES = 40
#: On BiCGSTAB's route each soft policy iteration's evaluation is solved to this share of the soft Bellman
#: residual of the values it starts from (an inexact Newton step: the iterate is that far from the answer
#: anyway), and never looser than the stopping test asks of the last one.
KRYLOV_FORCING = 1e-3
#: The occupancy's certified relative error ``||alpha - (I - gamma P_pi)^T d||_1`` BiCGSTAB must reach (an LU's
#: is about 1e-15); short of it, after ``KRYLOV_RESTARTS`` restarts from its own answer, the LU decides.
KRYLOV_OCCUPANCY_TOL = 1e-12
KRYLOV_RESTARTS = 3
KRYLOV_ITERATIONS = 1000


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


def soft_solve(mdp: MDP, theta: np.ndarray, *, start: np.ndarray | None = None,
               start_occupancy: np.ndarray | None = None, tol: float = VALUE_TOL,
               max_iterations: int = 200) -> SoftSolution:
    """The soft-optimal policy of ``r = Phi theta`` by soft policy iteration, its occupancy certified.

    Each iteration takes the soft-greedy policy of the current values and evaluates it
    exactly, ``(I - gamma P_pi) V = r + h_pi`` with ``h_pi(s) = -sum_a pi log pi``, by one
    sparse LU; the same LU gives the occupancy (transposed solve), certified by its residual:
    ``||d - d*||_1 <= ||alpha - (I - gamma P_pi)^T d||_1 / (1 - gamma)``. Where the soft
    policy's matrix would hold more than ``KRYLOV_ROW_ENTRIES`` entries a state (every action's
    successors, as on mini-golf), both systems are solved by BiCGSTAB instead, on the stacked
    model itself (``P_pi`` is never formed), the values from the last iterate's, each
    iteration's to ``KRYLOV_FORCING`` of its start's residual and the last to the stopping
    test's width, the occupancy to its bound. ``start`` is a guess of the values (a nearby
    ``theta``'s), ``start_occupancy`` one of the occupancy: fewer iterations, the same answer.
    """
    theta = np.asarray(theta, dtype=np.float64)
    if theta.shape != (mdp.n_features,) or not np.all(np.isfinite(theta)):
        raise UsageError(f"theta must be {mdp.n_features} finite numbers, got {theta.shape}")
    reward = mdp.features @ theta
    values = np.zeros(mdp.n_states) if start is None else np.asarray(start, dtype=np.float64)
    goal = tol * max(1.0, float(np.abs(reward).max())) / (1.0 - mdp.gamma)
    tight = 0.1 * goal * (1.0 - mdp.gamma)  # values to a tenth of the stopping test's width
    krylov = _uses_krylov(mdp)
    iterations = 0
    while True:
        iterations += 1
        q, backed = _backup(mdp, reward, values)
        policy = np.exp(q - backed[None, :]).T  # (N, M)
        policy /= policy.sum(axis=1, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            entropy_rate = -np.where(policy > 0.0, policy * np.log(policy), 0.0).sum(axis=1)
        system, lu = _system(mdp, policy, krylov)
        # ||V - V*||_inf <= ||T V - V||_inf / (1 - gamma): BiCGSTAB need not solve far below that (an LU is exact)
        forced = max(tight, KRYLOV_FORCING * float(np.abs(backed - values).max())) if krylov else tight
        evaluated = _solve(system, reward + entropy_rate, values, lu, trans=False, norm=np.inf, tol=forced)
        change = float(np.abs(evaluated - values).max())
        values = evaluated
        if change <= goal and forced <= tight:
            break
        if iterations >= max_iterations:
            raise SolverError(f"soft policy iteration did not converge in {max_iterations} iterations")
    occupancy, residual = _occupancy(mdp, system, lu, start_occupancy)
    return SoftSolution(theta=theta, values=values, policy=policy, occupancy=occupancy,
                        mu=mdp.features.T @ occupancy, entropy=float(occupancy @ entropy_rate),
                        mu_bound=residual, iterations=iterations)


def stochastic_occupancy(mdp: MDP, policy: np.ndarray) -> tuple[np.ndarray, float]:
    """The discounted occupancy ``d = (I - gamma P_pi^T)^{-1} alpha`` of a stochastic ``(N, M)`` policy, certified.

    Returns ``(d, bound)``, ``bound = ||alpha - (I - gamma P_pi)^T d||_1``, the relative L1 error's
    bound, by one sparse LU of ``P_pi``, or by BiCGSTAB on the stacked model where ``P_pi`` is as
    dense as :func:`soft_solve` finds it. ``mu = Phi^T d``.
    """
    policy = np.asarray(policy, dtype=np.float64)
    if policy.shape != (mdp.n_states, mdp.n_actions) or not np.all(np.isfinite(policy)) or policy.min() < 0 or \
            not np.allclose(policy.sum(axis=1), 1.0, rtol=0.0, atol=1e-9):
        raise UsageError(f"a stochastic policy is {mdp.n_states} x {mdp.n_actions} rows of probabilities,"
                         f" got shape {policy.shape}")
    system, lu = _system(mdp, policy, _uses_krylov(mdp))
    return _occupancy(mdp, system, lu, None)


def _uses_krylov(mdp: MDP) -> bool:
    """Whether a soft policy's systems go to BiCGSTAB: ``P_pi`` would hold more than ``KRYLOV_ROW_ENTRIES`` a state."""
    return _pattern_entries(mdp) > KRYLOV_ROW_ENTRIES * mdp.n_states


def _system(mdp: MDP, policy: np.ndarray, krylov: bool) -> tuple[sp.spmatrix | _SoftSystem, spla.SuperLU | None]:
    """``I - gamma P_pi``: unformed on BiCGSTAB's route, else formed with its LU."""
    if krylov:
        return _SoftSystem(mdp, policy), None
    system = _formed_system(mdp, policy)
    return system, spla.splu(system)


def _formed_system(mdp: MDP, policy: np.ndarray) -> sp.csc_matrix:
    return (sp.identity(mdp.n_states, format="csc") - mdp.gamma * _soft_policy_matrix(mdp, policy)).tocsc()


def _occupancy(mdp: MDP, system: sp.spmatrix | _SoftSystem, lu: spla.SuperLU | None,
               guess: np.ndarray | None) -> tuple[np.ndarray, float]:
    """The occupancy by ``system``'s transposed solve (its LU's, or BiCGSTAB from ``guess``) and its certificate,
    ``||alpha - (I - gamma P_pi)^T d||_1``."""
    transposed = system.T
    occupancy = _solve(transposed, mdp.alpha, guess, lu, trans=True, norm=1, tol=KRYLOV_OCCUPANCY_TOL)
    return occupancy, float(np.abs(mdp.alpha - transposed @ occupancy).sum())


def _pattern_entries(mdp: MDP) -> int:
    """Entries of a soft policy's ``P_pi`` where every action has weight: the union of the actions' patterns."""
    def build() -> int:
        n = mdp.n_states
        stack = sp.hstack([sp.identity(n, format="csr")] * mdp.n_actions, format="csr")
        union = stack @ sp.csr_matrix((np.ones(mdp.transitions.nnz), mdp.transitions.indices,
                                       mdp.transitions.indptr), shape=mdp.transitions.shape)
        return int(union.nnz)

    return planning_cache(mdp).get("soft_pattern_entries", build)


class _SoftSystem(spla.LinearOperator):
    """``I - gamma P_pi`` of a soft policy on the stacked model, never formed: ``P_pi v`` is the policy's
    weighting of ``P v``, ``P_pi^T d`` is ``P^T`` of ``d`` spread over the actions by the policy.

    ``.T`` is the transposed system; ``matrix()`` forms the sparse matrix (an LU's fallback).
    """

    def __init__(self, mdp: MDP, policy: np.ndarray, transposed: bool = False) -> None:
        super().__init__(np.float64, (mdp.n_states, mdp.n_states))
        self.mdp, self.policy, self.transposed = mdp, policy, transposed
        self.weights = np.ascontiguousarray(policy.T)  # (M, N): row a of P's stack scaled by pi(a | .)

    def _matvec(self, x: np.ndarray) -> np.ndarray:
        mdp, x = self.mdp, np.ravel(x)
        if self.transposed:
            spread = (self.weights * x[None, :]).reshape(-1)
            return x - mdp.gamma * (_stacked_transpose(mdp) @ spread)
        return x - mdp.gamma * np.einsum("as,as->s", self.weights,
                                         (mdp.transitions @ x).reshape(mdp.n_actions, mdp.n_states))

    def _transpose(self) -> _SoftSystem:
        return _SoftSystem(self.mdp, self.policy, not self.transposed)

    def matrix(self) -> sp.csc_matrix:
        system = _formed_system(self.mdp, self.policy)
        return sp.csc_matrix(system.T) if self.transposed else system


def _stacked_transpose(mdp: MDP) -> sp.csr_matrix:
    """``P^T`` as CSR (N x M N), made once a model: ``P^T y`` by rows, not by scattering ``P``'s columns."""
    return planning_cache(mdp).get("stacked_transpose", lambda: sp.csr_matrix(mdp.transitions.T))


def _solve(matrix: sp.spmatrix | _SoftSystem, b: np.ndarray, guess: np.ndarray | None, lu: spla.SuperLU | None,
           *, trans: bool, norm: float, tol: float) -> np.ndarray:
    """``matrix x = b``, ``matrix`` the system or (``trans``) its transpose: by ``lu``, the system's, when given;
    else by BiCGSTAB from ``guess``, restarted from its answer until ``||b - matrix x||_norm`` is within ``tol``
    (or within what rounding leaves of it), and by a sparse LU if it never gets there: a slower answer, never
    an uncertified one."""
    if lu is not None:
        return lu.solve(b, trans="T") if trans else lu.solve(b)
    x = b.copy() if guess is None else guess.copy()
    # BiCGSTAB stops on the 2-norm: ||r||_inf <= ||r||_2, ||r||_1 <= sqrt(N) ||r||_2
    atol = 0.1 * tol / (np.sqrt(b.size) if norm == 1 else 1.0)
    for _ in range(KRYLOV_RESTARTS):
        x, _ = spla.bicgstab(matrix, b, x0=x, rtol=0.0, atol=atol, maxiter=KRYLOV_ITERATIONS)
        if not np.all(np.isfinite(x)):
            break
        # each entry of b - A x sums a row's products: rounding leaves about eps (|b| + 2 |x|) of it
        floor = 8.0 * np.finfo(np.float64).eps * (float(np.linalg.norm(b, ord=norm)) +
                                                   2.0 * float(np.linalg.norm(x, ord=norm)))
        if float(np.linalg.norm(b - matrix @ x, ord=norm)) <= max(tol, floor):
            return x
    explicit = matrix.matrix() if isinstance(matrix, _SoftSystem) else sp.csc_matrix(matrix)
    return spla.splu(explicit).solve(b)
