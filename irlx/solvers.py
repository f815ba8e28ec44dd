"""Exact policy evaluation and the inner optimal-policy solver (ALGORITHM.md sections 1 and 3).

Evaluation is exact: one sparse LU of ``I - gamma P_pi`` gives the per-state feature
expectations ``Psi = (I - gamma P_pi)^{-1} Phi`` (``N x k``), from which
``mu_pi = alpha^T Psi`` (eq. 6) and the state values ``V_pi = Psi w`` of any reward follow.

``optimal_policy`` is modified policy iteration on the self-loop-eliminated Bellman
operator: each row ``(s, a)`` is divided by ``1 - gamma P(s|s,a)`` once, which keeps the
fixed point and the optimal actions and cuts sweeps. A warm start begins from the exact
value of a given policy (the paper's "value iteration starting from pi_init").
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from functools import cache

import numpy as np
import scipy.sparse as sp
from scipy.sparse import linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from irlx.errors import SolverError
from irlx.model import MDP, check_policy, check_weights

#: Evaluation sweeps between two policy improvements. ALGORITHM.md section 8 measured about 20 as best; with
#: the factored backups and the contiguous greedy pass an improvement costs fewer sweeps, and 12-15 won side
#: by side on both paper models (grid 48 -> 39-42 ms, golf level).
EVALUATION_SWEEPS = 12
#: The same under a floor (Lemma 1), where the policy, not the evaluation, limits how fast the bound closes.
FLOOR_SWEEPS = 10
#: Relative width within which actions count as tied; ties go to the lowest action index.
TIE_TOL = 1e-12
#: Actions within this of the best, relative to the value scale ``max |R| / (1 - gamma)``, are tied
#: too: the rounding of an exact evaluation is relative to the largest values, and where values
#: are tiny (a 200 x 200 grid far from every feature's centre) policy iteration otherwise cycles
#: among actions whose gaps are rounding noise (up to 5e-11 there, against a scale of 3).
NOISE_TOL = 1e-10
#: SuperLU's panel size and supernode relaxation: smaller than its defaults (10 and 1) factor the grid world's
#: policies 4-15% faster side by side, and mini-golf's no slower.
SUPERLU_BLOCKING = {"panel_size": 4, "relax": 4}
#: Minimum degree ordering is tried only when the union pattern has at most this many entries per state.
MMD_MAX_DENSITY = 40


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


@dataclass(frozen=True, eq=False)
class Solution:
    """The optimal policy for one reward, with its exact feature expectation.

    ``iterations`` counts policy improvements (full Bellman backups over all actions),
    ``sweeps`` the partial-evaluation sweeps between them. ``state_mu`` (``Psi``, ``N x k``)
    is solved from the policy's factorisation the first time it is read, since a solve
    itself needs only one value and one occupancy right-hand side.
    """

    policy: np.ndarray
    mu: np.ndarray
    value: float
    iterations: int
    sweeps: int
    seconds: float
    _state_mu: np.ndarray | None = field(default=None, repr=False)
    _factor: _Factor | None = field(default=None, repr=False)

    @property
    def state_mu(self) -> np.ndarray:
        """``Psi = (I - gamma P_pi)^{-1} Phi``; ``V_pi = Psi @ w`` for any reward weight ``w``."""
        if self._state_mu is None:
            assert self._factor is not None
            object.__setattr__(self, "_state_mu", self._factor.solve(self._factor.mdp.features, values=True))
            object.__setattr__(self, "_factor", None)  # the LU is no longer needed once Psi is known
        return self._state_mu

    def evaluation(self) -> Evaluation:
        """The solution as the exact :class:`Evaluation` of its policy (a free warm start)."""
        return Evaluation(policy=self.policy, state_mu=self.state_mu, mu=self.mu)


def occupancy(mdp: MDP, policy: np.ndarray) -> np.ndarray:
    """Discounted state occupancy ``d_pi = (I - gamma P_pi^T)^{-1} alpha`` (length N), one sparse solve."""
    return _Factor(mdp, check_policy(mdp, policy)).solve(mdp.alpha, values=False)


def evaluate(mdp: MDP, policy: np.ndarray) -> Evaluation:
    """Exact ``Psi`` and ``mu`` of a deterministic policy by one sparse LU."""
    policy = check_policy(mdp, policy)
    state_mu = _Factor(mdp, policy).solve(mdp.features, values=True)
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


def optimal_policy(
    mdp: MDP,
    w: np.ndarray,
    *,
    start: np.ndarray | Evaluation | None = None,
    tol: float = 1e-8,
    max_iterations: int = 10_000,
) -> Solution:
    """The optimal deterministic policy for ``R = Phi w``, verified exactly.

    Modified policy iteration: a full backup, then ``EVALUATION_SWEEPS`` sweeps of the
    greedy policy's own backup, until a full backup changes no state value by more than
    ``tol (1 - gamma) / gamma``. The greedy policy is then evaluated exactly (one sparse
    LU) and accepted only if it is greedy for its own exact value (the policy-iteration
    optimality test); otherwise policy iteration goes on from there. The returned policy
    is thus optimal up to the tie width (``TIE_TOL``, ``NOISE_TOL``), and its ``mu`` exact.

    ``start`` is a policy (or its :class:`Evaluation`, which makes the warm start free)
    whose exact value under ``w`` initialises the search: the paper's "value iteration
    starting from pi_init". Ties break towards the lowest action index.
    """
    solution = _search(mdp, w, start=start, tol=tol, max_iterations=max_iterations, floor=None)
    assert solution is not None  # no floor: the search always ends with a solution
    return solution


def optimal_policy_above(
    mdp: MDP,
    w: np.ndarray,
    floor: float,
    *,
    start: np.ndarray | Evaluation | None = None,
    tol: float = 1e-8,
    max_iterations: int = 10_000,
) -> Solution | None:
    """:func:`optimal_policy`, or None as soon as the optimal value is certified below ``floor``.

    The iterates rise monotonically towards ``V*`` (they start below it: at ``min R /
    (1 - gamma)`` or at the exact value of ``start``), and a backup bounds it from above,
    ``V* <= T V + gamma / (1 - gamma) max(T V - V)``. Once ``alpha^T`` of that bound falls
    below ``floor`` no policy can reach it, so the search stops without the exact
    evaluation. This decides Lemma 1 (eq. 4) for ``floor = V_init + epsilon`` exactly, at
    the cost of a few sweeps, when the answer is "discard".
    """
    return _search(mdp, w, start=start, tol=tol, max_iterations=max_iterations, floor=float(floor))


def _search(
    mdp: MDP,
    w: np.ndarray,
    *,
    start: np.ndarray | Evaluation | None,
    tol: float,
    max_iterations: int,
    floor: float | None,
) -> Solution | None:
    began = time.perf_counter()
    w = check_weights(mdp, w)
    if not tol > 0:
        raise ValueError(f"tol must be positive, got {tol}")
    op = bellman_operator(mdp)
    reward = mdp.features @ w
    base = op.reward_base(reward)
    exact: _Exact | None = None
    if start is None:
        # min R / (1 - gamma) lies below every value, so the iterates rise monotonically
        values = np.full(mdp.n_states, reward.min() / (1.0 - mdp.gamma))
    else:
        exact = _Exact.of(mdp, start, reward, w)
        values = exact.values
    threshold = tol * (1.0 - mdp.gamma) / mdp.gamma
    lookahead = mdp.gamma / (1.0 - mdp.gamma)
    n, m = mdp.n_states, mdp.n_actions
    iterations = sweeps = 0
    noise = NOISE_TOL * float(np.max(np.abs(reward))) / (1.0 - mdp.gamma)
    previous: np.ndarray | None = None
    states = np.arange(n)
    polishing = False  # True once the search has switched to exact policy-iteration steps
    q_buffer = np.empty_like(base)
    while iterations < max_iterations:
        q = op.backup(base, values, out=q_buffer).reshape(m, n)
        best = q.max(axis=0)
        iterations += 1
        if exact is not None:
            # policy iteration's test on an exact value: a state changes its action only for a gain beyond
            # the noise width, so every change is a real improvement and no cycle on rounding can start
            improvable = best > q[exact.policy, states] + noise
            if not improvable.any():
                # optimal within the tie width; ties then go to the lowest action index, whatever the
                # start, at the price of one more LU when that changes the policy
                canonical = _greedy(q, best, noise)
                if not np.array_equal(canonical, exact.policy):
                    exact = _Exact.of(mdp, canonical, reward, w)
                break
            policy = exact.policy.copy()
            policy[improvable] = _greedy(q[:, improvable], best[improvable], noise)
        else:
            policy = None  # chosen below, unless the floor ends the search first
        residual = float(np.max(np.abs(best - values)))
        if floor is not None and mdp.alpha @ best + lookahead * residual < floor:
            return None
        if policy is None:
            # a plain argmax while sweeping: an action merely tied within the noise width could lower
            # values by that width and break the monotone rise, stalling the residual above the tolerance
            policy = _first_max(q, best)
        # The exact test decides optimality, so it is worth its LU as soon as the greedy policy
        # repeats: by then it is final in practice, long before the residual reaches the tolerance.
        # Under a floor the LU waits until the lower bound clears it (the answer is then "keep").
        settled = previous is not None and np.array_equal(policy, previous)
        if settled and floor is not None:
            settled = mdp.alpha @ best >= floor
        if residual <= threshold or settled or polishing:
            exact = _Exact.of(mdp, policy, reward, w)
            values = exact.values
            previous, polishing = None, True
            continue
        exact, previous = None, policy
        count = EVALUATION_SWEEPS if floor is None else FLOOR_SWEEPS
        values = op.evaluate_partially(policy, base, best, count)
        sweeps += count
    else:
        raise SolverError(f"optimal_policy did not converge in {max_iterations} improvements")
    mu = exact.mu()
    return Solution(
        policy=exact.policy,
        mu=mu,
        value=float(mu @ w),
        iterations=iterations,
        sweeps=sweeps,
        seconds=time.perf_counter() - began,
        _state_mu=None if exact.evaluation is None else exact.evaluation.state_mu,
        _factor=exact.factor,
    )


@dataclass(frozen=True, eq=False)
class _Exact:
    """A policy with its exact value under the search's reward: from a given :class:`Evaluation`, or one LU."""

    policy: np.ndarray
    values: np.ndarray
    evaluation: Evaluation | None = None
    factor: _Factor | None = None

    @classmethod
    def of(cls, mdp: MDP, policy: np.ndarray | Evaluation, reward: np.ndarray, w: np.ndarray) -> _Exact:
        if isinstance(policy, Evaluation):
            return cls(policy=policy.policy, values=policy.state_mu @ w, evaluation=policy)
        factor = _Factor(mdp, policy)
        return cls(policy=policy, values=factor.solve(reward, values=True), factor=factor)

    def mu(self) -> np.ndarray:
        """``mu = Phi^T d`` from one occupancy solve (eq. 6), or the given evaluation's."""
        if self.evaluation is not None:
            return self.evaluation.mu
        assert self.factor is not None
        return self.factor.mdp.features.T @ self.factor.solve(self.factor.mdp.alpha, values=False)


def _first_max(q: np.ndarray, best: np.ndarray) -> np.ndarray:
    """``q.argmax(axis=0)`` given ``best = q.max(axis=0)``: one contiguous pass per action, not a strided scan."""
    policy = np.empty(q.shape[1], dtype=np.int64)
    hit = np.empty(q.shape[1], dtype=bool)
    for a in range(q.shape[0] - 1, -1, -1):  # downwards, so the lowest maximising action is written last
        np.equal(q[a], best, out=hit)
        np.copyto(policy, a, where=hit)
    return policy


def _greedy(q: np.ndarray, best: np.ndarray, noise: float = 0.0) -> np.ndarray:
    """Lowest action index whose value is within ``TIE_TOL`` (relative) or ``noise`` (absolute) of the best."""
    slack = np.maximum(TIE_TOL * np.maximum(1.0, np.abs(best)), noise)
    return np.argmax(q >= best - slack, axis=0).astype(np.int64)


@dataclass(frozen=True, eq=False)
class BellmanOperator:
    """The self-loop-eliminated backup ``Q = scale * R + G V`` over the stacked rows.

    ``G`` is ``gamma P`` with the diagonal ``P(s|s,a)`` removed and row ``(s, a)`` divided
    by ``1 - gamma P(s|s,a)``; ``scale`` is that divisor's inverse.

    Where the actions of a state share most of their successors (a move that slips to
    the neighbours with the same probabilities whatever the action), ``P_a = C + E_a``
    with ``C`` the entrywise minimum over actions, and a full backup computes ``C V``
    once per state: ``Q = scale * (R + gamma C V) + G_E V``, with ``common = gamma C``
    and ``specific = G_E`` the rows of ``G`` less their common part. ``matrix`` stays
    whole, for the rows of one policy.
    """

    matrix: sp.csr_matrix
    scale: np.ndarray
    common: sp.csr_matrix | None = None
    specific: sp.csr_matrix | None = None

    def reward_base(self, reward: np.ndarray) -> np.ndarray:
        n = reward.shape[0]
        return self.scale * np.tile(reward, self.scale.shape[0] // n)

    def backup(self, base: np.ndarray, values: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``Q`` over every stacked row, into ``out`` when given (a solve reuses one buffer: no page faults)."""
        if out is None:
            out = np.empty_like(base)
        if self.common is None or self.specific is None:
            np.copyto(out, base)
            _csr_matvec_add(self.matrix, values, out)
            return out
        shared = np.zeros_like(values)
        _csr_matvec_add(self.common, values, shared)
        n = values.shape[0]
        np.multiply(self.scale.reshape(-1, n), shared, out=out.reshape(-1, n))
        out += base
        _csr_matvec_add(self.specific, values, out)
        return out

    def _policy_rows(self, rows: np.ndarray) -> sp.csr_matrix | _Rows:
        """A policy's rows as bare arrays, for the sweeps (a method of its own, for the bench's profile)."""
        return _gather_rows(self.matrix, rows)

    def evaluate_partially(self, policy: np.ndarray, base: np.ndarray, values: np.ndarray, sweeps: int) -> np.ndarray:
        """``sweeps`` applications of ``policy``'s own backup to ``values``, in two preallocated buffers."""
        n = values.shape[0]
        rows = policy * n + np.arange(n)
        sub = self._policy_rows(rows)
        sub_base = base[rows]
        current, spare = values.copy(), np.empty_like(values)
        for _ in range(sweeps):
            np.copyto(spare, sub_base)
            _csr_matvec_add(sub, current, spare)
            current, spare = spare, current
        return current


@cache
def _scipy_kernel(name: str):  # pragma: no cover - depends on the scipy build
    """One of scipy's private CSR kernels (``csr_matvec``, ``csr_row_index``), or None if this build lacks it."""
    try:
        from scipy.sparse import _sparsetools
    except ImportError:
        return None
    return getattr(_sparsetools, name, None)


def _csr_matvec_add(A: sp.csr_matrix | _Rows, x: np.ndarray, out: np.ndarray) -> None:
    """``out += A @ x`` without a temporary, through scipy's own kernel when it is there."""
    kernel = _scipy_kernel("csr_matvec")
    if kernel is None:
        if isinstance(A, _Rows):
            A = sp.csr_matrix((A.data, A.indices, A.indptr), shape=A.shape)
        out += A @ x
    else:
        kernel(A.shape[0], A.shape[1], A.indptr, A.indices, A.data, x, out)


def bellman_operator(mdp: MDP) -> BellmanOperator:
    """The model's backup operator, built once per model and cached on it."""
    cached = mdp.__dict__.get("_bellman_operator")
    if cached is None:
        cached = _build_operator(mdp)
        object.__setattr__(mdp, "_bellman_operator", cached)
    return cached


#: A full backup is factored into common and specific parts only when that reads at most this fraction of the entries.
FACTOR_MAX_FRACTION = 0.6


def _build_operator(mdp: MDP, *, factor: bool | None = None) -> BellmanOperator:
    """The operator of ``mdp``; ``factor`` forces the common-successor factoring on or off (None: when it pays).

    Built one action block at a time into preallocated arrays, so that no temporary grows
    with all the transitions at once (the stacked matrix is the largest thing the model has).
    """
    P = mdp.transitions
    n, m = mdp.n_states, mdp.n_actions
    scale = np.concatenate([1.0 / (1.0 - mdp.gamma * _block(P, a, n).diagonal()) for a in range(m)])
    matrix = _stack_off_diagonal((_block(P, a, n) for a in range(m)), mdp.gamma * scale, P)
    operator = BellmanOperator(matrix=matrix, scale=scale)
    if factor is False or m < 2:
        return operator
    common = _common_successors(P, n, m, required=None if factor else FACTOR_MAX_FRACTION)
    if common is None:
        return operator

    def rest(a: int) -> sp.csr_matrix:
        """Action ``a``'s rows less the common part; entries it used up entirely are dropped."""
        block = _block(P, a, n) - common
        block.eliminate_zeros()
        return block

    specific = _stack_off_diagonal((rest(a) for a in range(m)), mdp.gamma * scale, P)
    if factor is None and common.nnz + specific.nnz + 2 * P.shape[0] > FACTOR_MAX_FRACTION * matrix.nnz:
        return operator
    return BellmanOperator(matrix=matrix, scale=scale, common=sp.csr_matrix(mdp.gamma * common), specific=specific)


def _block(P: sp.csr_matrix, a: int, n: int) -> sp.csr_matrix:
    """Action ``a``'s ``N x N`` rows of the stacked ``P``."""
    return P[a * n : (a + 1) * n]


def _stack_off_diagonal(blocks: Iterable[sp.csr_matrix], row_scale: np.ndarray, like: sp.csr_matrix) -> sp.csr_matrix:
    """The blocks stacked without their diagonals, stacked row ``r`` multiplied by ``row_scale[r]``.

    The arrays are allocated for ``like.nnz`` entries and filled block by block; pages never
    written (the dropped diagonal) cost no memory.
    """
    n = like.shape[1]
    data = np.empty(like.nnz)
    indices = np.empty(like.nnz, dtype=like.indices.dtype)
    indptr = np.zeros(like.shape[0] + 1, dtype=like.indptr.dtype)
    filled = 0
    for a, block in enumerate(blocks):
        rows = np.repeat(np.arange(n), np.diff(block.indptr))
        keep = block.indices != rows
        count = int(np.count_nonzero(keep))
        data[filled : filled + count] = (block.data * row_scale[a * n + rows])[keep]
        indices[filled : filled + count] = block.indices[keep]
        indptr[a * n + 1 : (a + 1) * n + 1] = filled + np.cumsum(np.bincount(rows[keep], minlength=n))
        filled += count
    return sp.csr_matrix((data[:filled], indices[:filled], indptr), shape=like.shape, copy=False)


def _common_successors(P: sp.csr_matrix, n: int, m: int, *, required: float | None) -> sp.csr_matrix | None:
    """``C = min_a P_a`` off the diagonal (``N x N``), or None once it is too small to pay (``required`` set)."""
    common = _block(P, 0, n)
    for a in range(1, m):
        common = common.minimum(_block(P, a, n))
        if required is not None and (m - 1) * common.nnz < (1.0 - required) * P.nnz:
            return None  # factoring would save less than the fraction asked for
    common = sp.csr_matrix(common)
    common.setdiag(0.0)
    common.eliminate_zeros()
    return common


class _Factor:
    """One sparse LU of a policy's ``I - gamma P_pi``, for value systems and their transposes.

    The matrix is permuted symmetrically by the model's fixed fill order (:func:`_fill_order`)
    or, where it has none, by the policy's own reverse Cuthill-McKee order. The
    CSR arrays of ``I - gamma P_pi`` read as CSC are its transpose, so no format conversion:
    SuperLU factors the transpose, and ``trans="T"`` gives the value system. The matrix is
    strictly diagonally dominant, so no pivoting is needed and any symmetric order is stable.
    """

    def __init__(self, mdp: MDP, policy: np.ndarray) -> None:
        self.mdp = mdp
        fixed = _fill_order(mdp)
        if fixed is None:
            A = _policy_system(mdp, policy)
            self.order = reverse_cuthill_mckee(A, symmetric_mode=False)
            self.lu = _factor(A, self.order)
        else:
            # the rows of the system, already ordered, gathered from every action's: no arithmetic, no permuting
            self.order = fixed
            systems = _ordered_systems(mdp, fixed)
            rows = policy[fixed] * mdp.n_states + np.arange(mdp.n_states)
            self.lu = _factor_ordered(_gather_rows(systems, rows))

    def solve(self, rhs: np.ndarray, *, values: bool) -> np.ndarray:
        """``(I - gamma P_pi) X = rhs`` (``values``) or ``(I - gamma P_pi)^T X = rhs``; ``rhs`` (N,) or (N, j)."""
        permuted = self.lu.solve(np.asfortranarray(rhs[self.order], dtype=np.float64), trans="T" if values else "N")
        out = np.empty_like(permuted)
        out[self.order] = permuted
        return out


def _policy_system(mdp: MDP, policy: np.ndarray) -> sp.csr_matrix:
    """``I - gamma P_pi`` in CSR."""
    return sp.csr_matrix(sp.identity(mdp.n_states, format="csr") - mdp.gamma * mdp.policy_matrix(policy))


def _factor(A: sp.csr_matrix, order: np.ndarray) -> spla.SuperLU:
    """SuperLU of ``A^T`` permuted symmetrically by ``order``, without pivoting."""
    return _factor_ordered(A[order][:, order])


def _factor_ordered(A: sp.csr_matrix | _Rows) -> spla.SuperLU:
    """SuperLU of ``A^T`` as it stands (its CSR arrays read as CSC), without pivoting."""
    transposed = sp.csc_matrix((A.data, A.indices, A.indptr), shape=A.shape[::-1])
    return spla.splu(transposed, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True, "Equil": False}, **SUPERLU_BLOCKING)


def _ordered_systems(mdp: MDP, order: np.ndarray) -> sp.csr_matrix:
    """Every stacked row of ``I - gamma P`` in the fixed order, built once per model and cached on it.

    Row ``a N + i`` is state ``order[i]`` under action ``a``, its columns renumbered by the
    order and sorted, the diagonal always stored: a policy's permuted system is then a
    gather of ``N`` of these rows, the same numbers ``_factor`` would permute into place.
    """
    cached = mdp.__dict__.get("_ordered_systems")
    if cached is not None:
        return cached
    n, m = mdp.n_states, mdp.n_actions
    position = np.empty(n, dtype=np.int64)
    position[order] = np.arange(n)
    P = mdp.transitions
    identity = sp.identity(n, format="csr")
    capacity = P.nnz + m * n
    data = np.empty(capacity)
    indices = np.empty(capacity, dtype=P.indices.dtype)
    indptr = np.zeros(m * n + 1, dtype=P.indptr.dtype)
    filled = 0
    for a in range(m):  # one action block at a time: no temporary of every transition
        rows = _gather_rows(P, a * n + order)
        block = sp.csr_matrix((-mdp.gamma * rows.data, position[rows.indices], rows.indptr), shape=(n, n))
        block.sort_indices()
        block = sp.csr_matrix(block + identity)  # the diagonal summed in, indices sorted
        data[filled : filled + block.nnz] = block.data
        indices[filled : filled + block.nnz] = block.indices
        indptr[a * n + 1 : (a + 1) * n + 1] = filled + block.indptr[1:]
        filled += block.nnz
    systems = sp.csr_matrix((data[:filled], indices[:filled], indptr), shape=(m * n, n), copy=False)
    object.__setattr__(mdp, "_ordered_systems", systems)
    return systems


@dataclass(frozen=True)
class _Rows:
    """Gathered CSR rows as bare arrays: what the kernels read, without a matrix's construction checks."""

    data: np.ndarray
    indices: np.ndarray
    indptr: np.ndarray
    shape: tuple[int, int]


def _gather_rows(A: sp.csr_matrix, rows: np.ndarray) -> sp.csr_matrix | _Rows:
    """``A[rows]`` through scipy's gather kernel, as bare arrays, when the build has the kernel.

    No matrix is made: its constructor scans every index for its dtype choice, which costs
    a fifth of the gather on mini-golf, and a solve gathers once per improvement.
    """
    kernel = _scipy_kernel("csr_row_index")
    if kernel is None:
        return A[rows]
    rows = rows.astype(A.indptr.dtype, copy=False)
    indptr = np.empty(rows.shape[0] + 1, dtype=A.indptr.dtype)
    indptr[0] = 0
    np.cumsum(A.indptr[rows + 1] - A.indptr[rows], out=indptr[1:])
    indices = np.empty(indptr[-1], dtype=A.indices.dtype)
    data = np.empty(indptr[-1], dtype=A.data.dtype)
    kernel(rows.shape[0], rows, A.indptr, A.indices, A.data, indices, data)
    return _Rows(data=data, indices=indices, indptr=indptr, shape=(rows.shape[0], A.shape[1]))


def _fill_order(mdp: MDP) -> np.ndarray | None:
    """How every policy's ``I - gamma P_pi`` is ordered, chosen once per model: a fixed order, or None.

    Two candidates. None stands for reverse Cuthill-McKee of each policy's own pattern
    (a millisecond per policy, and the best when each state reaches many others, as in
    mini-golf, where the policies learned use few of the 24 actions' destinations and an
    order of their union fills in 2-3 times more). The fixed candidate, tried when the
    union of all actions' patterns is sparse enough for it to be cheap, is SuperLU's
    minimum degree of that union (the best on local stencils such as the grid world,
    where every policy has the union's pattern and RCM's band fills in). The candidate
    giving the smaller LU of the all-zeros policy wins; the choice depends on the model
    alone and each order on the policy alone, so a policy always factorises the same way.

    RCM's LU is sized by its envelope (:func:`_envelope_size`) where that settles the
    comparison, not by factorising it: on a grid world the band holds ``N^1.5`` entries
    and takes ``N^2`` time (21 s and 1.7 GB on the 300 x 300 grid, against 0.9 s for the
    minimum degree LU). There the envelope is RCM's exact structural fill, which counts
    the few far band entries that underflow to zero and SuperLU's ``L`` and ``U`` omit,
    and the union's own LU, which bounds minimum degree's, already falls below it: the
    probe is then not factorised at all.
    """
    if "_fill_order" in mdp.__dict__:
        return mdp.__dict__["_fill_order"]
    n = mdp.n_states
    P = mdp.transitions
    union = sp.identity(n, format="csr")
    for a in range(mdp.n_actions):  # action by action: no copy of all transitions' pattern
        begin, end = P.indptr[a * n], P.indptr[(a + 1) * n]
        union = union + sp.csr_matrix((np.ones(end - begin), P.indices[begin:end], P.indptr[a * n : (a + 1) * n + 1]
                                       - begin), shape=(n, n))
    chosen: np.ndarray | None = None
    if union.nnz <= MMD_MAX_DENSITY * n:
        weighted = sp.csc_matrix(union + sp.identity(n) * (mdp.n_actions + 1.0))
        del union
        lu = spla.splu(weighted, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        minimum_degree = np.argsort(lu.perm_c)
        # without a pivot off the diagonal the union's stored LU holds the structural fill of any
        # policy's LU in that order (each policy's pattern lies within the union), so it bounds them
        md_bound = lu.nnz + n if np.array_equal(lu.perm_r, lu.perm_c) else None
        del lu, weighted
        probe = _policy_system(mdp, np.zeros(n, dtype=np.int64))
        own = reverse_cuthill_mckee(probe, symmetric_mode=False)
        # RCM's LU lies within its envelope; when that is its exact fill, or already no larger than
        # minimum degree's LU, it decides without factorising the band (N^1.5 entries, N^2 time on a grid)
        envelope, exact = _envelope_size(probe, own)
        if exact and md_bound is not None and md_bound < envelope:
            chosen = minimum_degree
        else:
            md_size = _lu_size(_factor(probe, minimum_degree))
            own_size = envelope if exact or envelope <= md_size else _lu_size(_factor(probe, own))
            if md_size < own_size:
                chosen = minimum_degree
    object.__setattr__(mdp, "_fill_order", chosen)
    return chosen


def _lu_size(lu: spla.SuperLU) -> int:
    return int(lu.L.nnz + lu.U.nnz)


def _envelope_size(A: sp.csr_matrix, order: np.ndarray) -> tuple[int, bool]:
    """``L.nnz + U.nnz`` bound of the LU without pivoting of ``A`` ordered by ``order``, and whether it is exact.

    Row ``i`` of ``L`` (column ``i`` of ``U``) fills at most from the first column ``f_i`` of
    row ``i`` of the symmetrised pattern up to the diagonal, so ``2 sum_i (i - f_i) + 2 N``
    (the unit diagonal of ``L`` counted, as SuperLU's ``L`` holds it) bounds the structural
    LU, hence the stored one, which only drops entries that come out zero. For a
    structurally symmetric pattern whose every leading set ``{0..j}`` is connected (each row
    after the first reaches back to an earlier one) the fill is exactly that envelope, by the
    fill-path theorem: a path from ``i`` through ``f_i`` to ``j`` exists within ``{0..j}``.
    """
    n = A.shape[0]
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    pattern = sp.csr_matrix((np.ones(A.nnz), A.indices, A.indptr), shape=A.shape)
    symmetric = (pattern != pattern.T).nnz == 0
    pattern = (pattern + pattern.T).tocsr() + sp.identity(n, format="csr")
    first = np.empty(n, dtype=np.int64)
    first[rank] = np.minimum.reduceat(rank[pattern.indices], pattern.indptr[:-1])
    position = np.arange(n)
    connected = bool(np.all(first[1:] < position[1:]))
    return 2 * int((position - first).sum()) + 2 * n, symmetric and connected
