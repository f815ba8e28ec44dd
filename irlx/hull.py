"""Geometry over the library's feature expectations: the hull QP (eq. 2), its sup-norm LP, the LP test (eq. 11).

Both are small problems in ``T`` (library size) and ``k`` (features). The QP is solved in
its lifted sparse form with qpsolvers and PIQP (docs/algorithm.md, section 6): variables
``(lambda, y)``, ``min ||y||^2`` subject to ``M lambda - y = mu_E``, ``1^T lambda = 1``,
``lambda >= 0``, where ``M`` is ``k x T``; it stays sparse however large ``T`` grows.
The LP test is a feasibility problem for scipy's HiGHS; the sup-norm closest point (MWAL's and
LPAL's eq. 2, docs/algorithm.md, section 9) an LP for it too. Every solve's status is checked.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import qpsolvers
import scipy.sparse as sp
from scipy.optimize import linprog

from irlx.errors import SolverError
from irlx.scipy_private import highs_feasible

#: Mixture weights below this are dropped and the rest renormalised (docs/algorithm.md, section 6).
LAMBDA_FLOOR = 1e-9


@dataclass(frozen=True, eq=False)
class HullPoint:
    """The point of ``Co{mu_i}`` closest to a target (eq. 2).

    Attributes:
        policy_ids: indices (into the rows given) of the policies with non-zero weight.
        mixture: their weights ``lambda`` (positive, summing to 1).
        mu: ``sum_i lambda_i mu_i``, the mixed policy's exact feature expectation.
        error: ``||mu - target||_2``.
    """

    policy_ids: np.ndarray
    mixture: np.ndarray
    mu: np.ndarray
    error: float


def closest_point(mus: np.ndarray, target: np.ndarray) -> HullPoint:
    """Solve eq. (2): the convex combination of the rows of ``mus`` closest to ``target``."""
    mus = np.asarray(mus, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if mus.ndim != 2 or mus.shape[0] == 0 or mus.shape[1] != target.shape[0]:
        raise SolverError(f"hull QP needs a non-empty (T, {target.shape[0]}) array of feature expectations")
    # eq. (2)'s weights are those of the points and the target moved and scaled together: solved with the
    # points' centroid at 0 and their spread 1, PIQP's tolerances mean the same at every scale. (On the raw
    # points, feature expectations of 1e6 at gamma 0.999999, it stopped 75 away from an optimum at 3e-10.)
    centre = mus.mean(axis=0)
    spread = float(np.abs(mus - centre).max())
    if mus.shape[0] == 1 or spread == 0.0:
        weights = np.eye(mus.shape[0])[0]  # one point, or all the same: every mixture is that point
    else:
        moved, goal = (mus - centre) / spread, (target - centre) / spread
        weights = _polish(moved, goal, _solve_lifted_qp(moved, goal, largest=float(np.abs(mus).max())))
    point = _mixture_point(weights, mus, "hull QP")
    return replace(point, error=float(np.linalg.norm(point.mu - target)))


def _mixture_point(weights: np.ndarray, mus: np.ndarray, solver: str) -> HullPoint:
    """The mixture of a solver's weights: those below ``LAMBDA_FLOOR`` dropped, the rest renormalised (error unset)."""
    weights = np.where(weights < LAMBDA_FLOOR, 0.0, weights)
    if weights.sum() <= 0:
        raise SolverError(f"{solver} returned no positive weight")
    weights /= weights.sum()
    ids = np.flatnonzero(weights)
    mixture = weights[ids]
    return HullPoint(policy_ids=ids, mixture=mixture, mu=mixture @ mus[ids], error=float("nan"))


def _solve_lifted_qp(mus: np.ndarray, target: np.ndarray, *, largest: float) -> np.ndarray:
    """PIQP on the lifted QP; ``largest``, the raw points' largest entry, is named if it fails."""
    n_points, k = mus.shape
    n_vars = n_points + k
    P, A = _lifted_matrices(mus)
    q = np.zeros(n_vars)
    b = np.concatenate([target, [1.0]])
    lb = np.concatenate([np.zeros(n_points), np.full(k, -np.inf)])
    problem = qpsolvers.Problem(P, q, A=A, b=b, lb=lb)
    solution = qpsolvers.solve_problem(problem, solver="piqp", eps_abs=1e-10, eps_rel=1e-10)
    if not solution.found or solution.x is None or not np.all(np.isfinite(solution.x)):
        raise SolverError(f"hull QP (eq. 2) failed in PIQP: {_piqp_failure(solution.extras.get('info'), largest)}")
    return np.clip(solution.x[:n_points], 0.0, None)


_PIQP_STATUS = {
    "PIQP_MAX_ITER_REACHED": "it reached its iteration limit",
    "PIQP_PRIMAL_INFEASIBLE": "it found the problem infeasible",
    "PIQP_DUAL_INFEASIBLE": "it found the problem unbounded",
    "PIQP_NUMERICS": "it ran into numerical trouble",
    "PIQP_UNSOLVED": "it did not solve the problem",
    "PIQP_INVALID_SETTINGS": "its settings were refused",
}


def _piqp_failure(info: object, largest: float) -> str:
    """PIQP's status in words, with the scale of the points (a discount near 1 makes them huge)."""
    status = getattr(getattr(info, "status", None), "name", None)
    words = _PIQP_STATUS.get(str(status), "no solution found")
    iterations = getattr(info, "iter", None)
    after = f" after {iterations} iterations" if isinstance(iterations, int) else ""
    return f"{words}{after} (feature expectations up to {largest:.3g}; a discount very close to 1 makes" \
           " the problem ill-conditioned)"


def _lifted_matrices(mus: np.ndarray) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """The lifted QP's ``P = diag(0_T, 2 I_k)`` and ``A = [[M, -I_k], [1^T, 0]]`` (``M = mus^T``), in CSC.

    The arrays are those ``sp.block_diag`` and ``sp.bmat`` build (``M``'s zeros dropped,
    sorted indices, int32), assembled directly: scipy's block assembly cost more than PIQP's
    solve at the library sizes of a learning run.
    """
    n_points, k = mus.shape
    n_vars = n_points + k
    lifted = np.arange(n_points, n_vars, dtype=np.int32)
    P_indptr = np.concatenate([np.zeros(n_points), np.arange(k + 1)]).astype(np.int32)
    P = sp.csc_matrix((np.full(k, 2.0), lifted, P_indptr), shape=(n_vars, n_vars))
    points, features = np.nonzero(mus)  # the nonzero entries of M, by column
    rows = np.concatenate([features, np.full(n_points, k), np.arange(k)])
    columns = np.concatenate([points, np.arange(n_points), lifted])
    values = np.concatenate([mus[points, features], np.ones(n_points), np.full(k, -1.0)])
    order = np.lexsort((rows, columns))
    indptr = np.concatenate([[0], np.cumsum(np.bincount(columns, minlength=n_vars))]).astype(np.int32)
    A = sp.csc_matrix((values[order], rows[order].astype(np.int32), indptr), shape=(k + 1, n_vars))
    return P, A


def _polish(mus: np.ndarray, target: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Refine the interior-point answer to eq. (2) by a few active-set steps on exact KKT systems.

    PIQP stops at its tolerance (about 1e-8 in the objective). On a support ``S``,
    ``min ||S^T lambda - mu_E||^2`` with ``1^T lambda = 1`` is a small linear system; a
    support whose solution has negative weights loses them, and one that some policy off
    it could improve, ``(mu_i - mu)^T (mu - mu_E) < 0``, gains that policy. Starting from
    PIQP's support this ends in a step or two at the optimality conditions of the
    simplex-constrained least-squares problem; if it does not, PIQP's answer stands.
    """
    support = np.flatnonzero(weights > 1e-7 * weights.max())
    tol = 1e-12 * max(1.0, float(np.abs(mus).max()) + float(np.abs(target).max())) ** 2
    for _ in range(2 * mus.shape[0]):
        points = mus[support]
        refined = _support_solve(points, target)
        if not np.all(np.isfinite(refined)):
            break
        if refined.min() < 0.0:
            support = support[refined > 0.0]
            if not support.size:
                break
            continue
        point = refined @ points
        slack = (mus - point) @ (point - target)
        worst = int(np.argmin(slack))
        if slack[worst] >= -tol or worst in support:
            polished = np.zeros_like(weights)
            polished[support] = refined
            return polished
        support = np.append(support, worst)
    return weights


def _support_solve(points: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The weights of the minimum-norm solution of the support's KKT system, as ``np.linalg.lstsq`` gives it.

    The system is ``K x = b`` with ``K = [[2 S S^T, 1], [1^T, 0]]`` (``S`` the support's points) and
    ``b = [2 S mu_E, 1]``. A support of more points than ``k + 1`` makes ``K`` singular, of rank at most
    ``k + 2``: ``K = U C U^T`` with ``U = [[S, 1, 0], [0, 0, 1]]`` and ``C = [[2 I, 0, 0], [0, 0, 1], [0, 1, 0]]``.
    With ``U = Q R`` (orthonormal ``Q``), ``K = Q (R C R^T) Q^T`` has the singular values of the small
    ``R C R^T``, and ``K^+ b = Q (R C R^T)^+ Q^T b``: the same minimum-norm answer, cut at lstsq's own
    relative threshold, from ``O(T k^2)`` work instead of an SVD of the ``(T + 1)``-square ``K`` (a test
    mixture matched over a 250-policy library spent most of its time there).
    """
    size, k = points.shape
    rhs = np.concatenate([2.0 * points @ target, [1.0]])
    if size + 1 <= k + 2:
        kkt = np.zeros((size + 1, size + 1))
        kkt[:size, :size] = 2.0 * points @ points.T
        kkt[:size, size] = kkt[size, :size] = 1.0
        return np.linalg.lstsq(kkt, rhs, rcond=None)[0][:size]
    factor = np.zeros((size + 1, k + 2))
    factor[:size, :k] = points
    factor[:size, k] = 1.0
    factor[size, k + 1] = 1.0
    middle = np.zeros((k + 2, k + 2))
    middle[:k, :k] = 2.0 * np.eye(k)
    middle[k, k + 1] = middle[k + 1, k] = 1.0
    q, r = np.linalg.qr(factor)
    small = r @ middle @ r.T
    reduced = np.linalg.lstsq(small, q.T @ rhs, rcond=np.finfo(np.float64).eps * (size + 1))[0]
    return (q @ reduced)[:size]


def epsilon_better_possible(
    w_hat: np.ndarray,
    mu_init: np.ndarray,
    weights: np.ndarray,
    mus: np.ndarray,
    epsilon: float,
    upper: float,
    slack: np.ndarray | None = None,
) -> bool:
    """The LP test (eq. 11): is there a ``mu`` in ``[0, upper]^k`` that could be epsilon-better?

    Feasibility of ``w_hat^T (mu - mu_init) >= epsilon`` and ``w_i^T (mu - mu_i) <= 0`` for
    every stored ``(w_i, mu_i)``: a new policy's ``mu`` must beat ``pi_init`` by epsilon at
    ``w_hat`` without beating any stored policy at its own weight (Definition 1). ``slack``
    (one per stored policy) loosens each right-hand side: a soft-optimal policy is beaten by
    at most ``H_i / ||theta_i||_1`` (docs/algorithm.md, section 9).
    """
    weights = np.atleast_2d(np.asarray(weights, dtype=np.float64))
    mus = np.atleast_2d(np.asarray(mus, dtype=np.float64))
    k = w_hat.shape[0]
    A_ub = np.vstack([-w_hat[None, :], weights])
    bounds = np.einsum("ij,ij->i", weights, mus) + (0.0 if slack is None else np.asarray(slack, dtype=np.float64))
    b_ub = np.concatenate([[-(epsilon + w_hat @ mu_init)], bounds])
    feasible = highs_feasible(A_ub, b_ub, upper)  # the fast path; None: ask linprog
    if feasible is not None:
        return feasible
    result = linprog(np.zeros(k), A_ub=A_ub, b_ub=b_ub, bounds=[(0.0, upper)] * k, method="highs")
    if result.status == 0:
        return True
    if result.status == 2:
        return False
    raise SolverError(f"LP test (eq. 11) failed in HiGHS: status {result.status}, {result.message}")


@dataclass(frozen=True, eq=False)
class SupPoint:
    """The point of ``Co{mu_i}`` closest to a target in the sup norm, with the LP's dual weight.

    ``weight`` (``k``, L1 norm at most 1) is the reward the LP's duals price new columns with:
    a policy whose ``weight^T mu`` exceeds every stored ``weight^T mu_i`` would lower the
    optimum (negative reduced cost); ``bound`` is ``max_i weight^T mu_i`` over the rows given.
    """

    point: HullPoint
    weight: np.ndarray
    bound: float


def closest_point_sup(mus: np.ndarray, target: np.ndarray) -> SupPoint:
    """``min_lambda ||sum_i lambda_i mu_i - target||_inf`` over the simplex: LPAL's master LP, by HiGHS.

    Variables ``(lambda, t)``: ``min t`` with ``-t <= M lambda - target <= t`` row by row and
    ``1^T lambda = 1``, ``lambda >= 0``. The duals ``p, q >= 0`` of the two row blocks sum to 1
    (stationarity in ``t``); the pricing weight is ``q - p``, the adversary's reward of MWAL's game.
    """
    mus = np.asarray(mus, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if mus.ndim != 2 or mus.shape[0] == 0 or mus.shape[1] != target.shape[0]:
        raise SolverError(f"sup-norm LP needs a non-empty (T, {target.shape[0]}) array of feature expectations")
    n_points, k = mus.shape
    ones = np.ones((k, 1))
    A_ub = np.block([[mus.T, -ones], [-mus.T, -ones]])
    b_ub = np.concatenate([target, -target])
    A_eq = np.concatenate([np.ones(n_points), [0.0]])[None, :]
    cost = np.concatenate([np.zeros(n_points), [1.0]])
    result = linprog(cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=[1.0], bounds=[(0.0, None)] * (n_points + 1),
                     method="highs", options={"primal_feasibility_tolerance": 1e-10,
                                              "dual_feasibility_tolerance": 1e-10})
    if result.status != 0 or result.x is None:
        raise SolverError(f"sup-norm LP (eq. 2 in the sup norm) failed in HiGHS: status {result.status},"
                          f" {result.message}")
    point = _mixture_point(np.clip(result.x[:n_points], 0.0, None), mus, "sup-norm LP")
    point = replace(point, error=float(np.abs(point.mu - target).max()))
    marginals = result.ineqlin.marginals  # <= 0: the sensitivity of the optimum to each row's bound
    weight = marginals[:k] - marginals[k:]
    return SupPoint(point, weight, float((mus @ weight).max()))
