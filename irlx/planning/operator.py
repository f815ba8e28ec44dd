"""The self-loop-eliminated Bellman operator over the stacked transitions (docs/planning.md).

Each row ``(s, a)`` is divided by ``1 - gamma P(s|s,a)`` once, which keeps the fixed point
and the optimal actions and cuts sweeps; a full backup is one sparse matvec into a buffer
preloaded with the reward, reshaped to ``(M, N)`` so the max over actions is contiguous.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from irlx.model import MDP
from irlx.planning.cache import planning_cache
from irlx.scipy_private import Rows, csr_matvec_add, gather_rows

#: A full backup is factored into common and specific parts only when that reads at most this fraction of the
#: entries (docs/planning.md, "Factored backups").
FACTOR_MAX_FRACTION = 0.6
#: The specific part is stored with every row padded to the same width when that adds at most this fraction of
#: its entries: a policy's rows are then two gathers of N entries each (docs/planning.md, "A policy's backup").
PAD_MAX_FRACTION = 0.25


@dataclass(frozen=True, eq=False)
class BellmanOperator:
    """The self-loop-eliminated backup ``Q = scale * R + G V`` over the stacked rows.

    ``G`` is ``gamma P`` with the diagonal ``P(s|s,a)`` removed and row ``(s, a)`` divided
    by ``1 - gamma P(s|s,a)``; ``scale`` is that divisor's inverse.

    Where the actions of a state share most of their successors (a move that slips to
    the neighbours with the same probabilities whatever the action), ``P_a = C + E_a``
    with ``C`` the entrywise minimum over actions, and a full backup computes ``C V``
    once per state: ``Q = scale * (R + gamma C V) + G_E V``, with ``common = gamma C``
    and ``specific = G_E`` the rows of ``G`` less their common part. Then ``matrix`` is
    not kept (it is as large as the model): a policy's rows of ``G`` are made from the
    model's ``transitions`` when asked for, the same numbers with the diagonal zeroed.
    """

    matrix: sp.csr_matrix | None
    scale: np.ndarray
    common: sp.csr_matrix | None = None
    specific: sp.csr_matrix | None = None
    transitions: sp.csr_matrix | None = None
    row_factor: np.ndarray | None = None  # gamma * scale, the factor of every stacked row of G
    specific_width: int | None = None  # every row of ``specific`` holds exactly this many entries (zeros padded)

    def reward_base(self, reward: np.ndarray) -> np.ndarray:
        """``scale * R`` over every stacked row."""
        n = reward.shape[0]
        return self.scale * np.tile(reward, self.scale.shape[0] // n)

    def backup(self, base: np.ndarray, values: np.ndarray, out: np.ndarray | None = None, *,
               reward: np.ndarray | None = None) -> np.ndarray:
        """``Q`` over every stacked row, into ``out`` when given (a solve reuses one buffer: no page faults).

        ``reward``, ``R`` itself, lets the factored form compute ``scale * (R + gamma C V)`` in one
        pass over the stacked rows instead of two.
        """
        if out is None:
            out = np.empty_like(base)
        if self.common is None or self.specific is None:
            assert self.matrix is not None
            np.copyto(out, base)
            csr_matvec_add(self.matrix, values, out)
            return out
        n = values.shape[0]
        shared = np.zeros_like(values) if reward is None else reward.copy()
        csr_matvec_add(self.common, values, shared)
        np.multiply(self.scale.reshape(-1, n), shared, out=out.reshape(-1, n))
        if reward is None:
            out += base
        csr_matvec_add(self.specific, values, out)
        return out

    def policy_rows(self, rows: np.ndarray) -> sp.csr_matrix | Rows:
        """The stacked rows ``rows`` of ``G`` (one per state: a policy's) as bare arrays, for its sweeps."""
        if self.matrix is not None:
            return gather_rows(self.matrix, rows)
        assert self.transitions is not None and self.row_factor is not None
        gathered = gather_rows(self.transitions, rows)
        state = np.repeat(np.arange(rows.shape[0]), np.diff(gathered.indptr))
        data = gathered.data * self.row_factor[rows][state]  # the products _stack_off_diagonal forms
        data[gathered.indices == state] = 0.0  # the self-loop, divided out: a zero adds nothing to a sweep
        return Rows(data=data, indices=gathered.indices, indptr=gathered.indptr, shape=gathered.shape)

    def policy_backup(self, policy: np.ndarray, reward: np.ndarray, base: np.ndarray) -> PolicyBackup:
        """``policy``'s own backup ``V <- scale_pi R + G_pi V``, for the sweeps of a partial evaluation."""
        n = policy.shape[0]
        rows = policy * n + np.arange(n)
        if self.common is None or self.specific is None:
            return PolicyBackup(rows=self.policy_rows(rows), base=base[rows])
        # the factored form reads only the policy's specific rows, about one entry a state on the grid
        return PolicyBackup(rows=self.specific_rows(rows), base=reward, common=self.common, scale=self.scale[rows])

    def specific_rows(self, rows: np.ndarray) -> sp.csr_matrix | Rows:
        """The stacked rows ``rows`` of the specific part: padded to one width, two gathers and no index arithmetic."""
        assert self.specific is not None
        if self.specific_width is None:
            return gather_rows(self.specific, rows)
        width, specific = self.specific_width, self.specific
        indptr = np.arange(0, (rows.shape[0] + 1) * width, width, dtype=specific.indptr.dtype)
        data = specific.data.reshape(-1, width)[rows].ravel()
        indices = specific.indices.reshape(-1, width)[rows].ravel()
        return Rows(data=data, indices=indices, indptr=indptr, shape=(rows.shape[0], specific.shape[1]))

    def evaluate_partially(self, policy: np.ndarray, reward: np.ndarray, base: np.ndarray, values: np.ndarray,
                           sweeps: int) -> np.ndarray:
        """``sweeps`` applications of ``policy``'s own backup to ``values``."""
        return self.policy_backup(policy, reward, base).sweep(values, sweeps)

    def pruned(self, base: np.ndarray, kept: np.ndarray, previous: PrunedBackup | None = None) -> PrunedBackup:
        """The full backup over the stacked rows where ``kept`` (a boolean mask over them) holds, the others ``-inf``.

        Only for the plain form. ``previous`` is an earlier pruning whose rows hold this one's: its rows
        are gathered again, fewer each time. Each row's entries keep their order, so its ``Q`` is the
        full backup's bit for bit.
        """
        if previous is None:
            assert self.matrix is not None
            rows = np.flatnonzero(kept)
            return PrunedBackup(rows=rows, matrix=gather_rows(self.matrix, rows), base=base[rows])
        local = np.flatnonzero(kept[previous.rows])
        return PrunedBackup(rows=previous.rows[local], matrix=gather_rows(previous.matrix, local),
                            base=previous.base[local])


@dataclass(frozen=True, eq=False)
class PrunedBackup:
    """A full backup restricted to the stacked rows ``rows``: their ``Q = base + matrix V``, ``-inf`` elsewhere.

    The rows left out are actions proved suboptimal for the search's reward (docs/planning.md,
    "Action elimination"), so the max over actions and every greedy choice are unchanged.
    """

    rows: np.ndarray
    matrix: sp.csr_matrix | Rows
    base: np.ndarray

    def backup(self, values: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``Q`` into ``out`` (every stacked row)."""
        out.fill(-np.inf)
        q = self.base.copy()
        csr_matvec_add(self.matrix, values, q)
        out[self.rows] = q
        return out


@dataclass(frozen=True, eq=False)
class PolicyBackup:
    """One policy's backup: ``base + rows V`` or, factored, ``scale * (base + common V) + rows V``.

    Plain, ``rows`` are the policy's rows of ``G`` and ``base`` is ``scale_pi R``; factored,
    ``rows`` are its rows of the specific part, ``base`` is ``R`` and ``scale`` is ``scale_pi``,
    so that no policy's copy of the model's rows is made (docs/planning.md, "Sweeps").
    """

    rows: sp.csr_matrix | Rows
    base: np.ndarray
    common: sp.csr_matrix | None = None
    scale: np.ndarray | None = None

    def apply(self, values: np.ndarray, out: np.ndarray) -> np.ndarray:
        """One backup of ``values`` into ``out`` (not ``values`` itself)."""
        np.copyto(out, self.base)
        if self.common is not None:
            assert self.scale is not None
            csr_matvec_add(self.common, values, out)
            np.multiply(out, self.scale, out=out)
        csr_matvec_add(self.rows, values, out)
        return out

    def sweep(self, values: np.ndarray, sweeps: int) -> np.ndarray:
        """``sweeps`` backups of ``values`` (left as it is), in two buffers."""
        current, spare = values.copy(), np.empty_like(values)
        for _ in range(sweeps):
            current, spare = self.apply(current, spare), current
        return current


def bellman_operator(mdp: MDP) -> BellmanOperator:
    """The model's backup operator, built once per model (kept in its :class:`PlanningCache`)."""
    return planning_cache(mdp).get("operator", lambda: build_operator(mdp))


def build_operator(mdp: MDP, *, factor: bool | None = None) -> BellmanOperator:
    """The operator of ``mdp``; ``factor`` forces the common-successor factoring on or off (None: when it pays).

    Built one action block at a time into preallocated arrays, so that no temporary grows
    with all the transitions at once; the whole ``G`` (as large as the model) is built only
    when the backup uses it, that is when it is not factored.
    """
    P = mdp.transitions
    n, m = mdp.n_states, mdp.n_actions
    diagonals = [action_block(P, a, n).diagonal() for a in range(m)]
    scale = np.concatenate([1.0 / (1.0 - mdp.gamma * diagonal) for diagonal in diagonals])

    def plain() -> BellmanOperator:
        matrix = _stack_off_diagonal((action_block(P, a, n) for a in range(m)), mdp.gamma * scale, P)
        return BellmanOperator(matrix=matrix, scale=scale)

    if factor is False or m < 2:
        return plain()
    common = _common_successors(P, n, m, required=None if factor else FACTOR_MAX_FRACTION)
    if common is None:
        return plain()

    def rest(a: int) -> sp.csr_matrix:
        """Action ``a``'s rows less the common part; entries it used up entirely are dropped."""
        block = action_block(P, a, n) - common
        block.eliminate_zeros()
        return block

    specific = _stack_off_diagonal((rest(a) for a in range(m)), mdp.gamma * scale, P)
    off_diagonal = P.nnz - sum(int(np.count_nonzero(diagonal)) for diagonal in diagonals)  # G's entries
    if factor is None and common.nnz + specific.nnz + 2 * P.shape[0] > FACTOR_MAX_FRACTION * off_diagonal:
        return plain()
    specific, width = _padded(specific)
    return BellmanOperator(matrix=None, scale=scale, common=sp.csr_matrix(mdp.gamma * common), specific=specific,
                           transitions=P, row_factor=mdp.gamma * scale, specific_width=width)


def _padded(matrix: sp.csr_matrix) -> tuple[sp.csr_matrix, int | None]:
    """``matrix`` with every row padded by explicit zeros to its widest row's length, and that length.

    Unchanged, with None, when padding would add more than ``PAD_MAX_FRACTION`` of its entries.
    A padded entry's column is its row's own state (``row mod N``), within the matrix.
    """
    counts = np.diff(matrix.indptr)
    width = int(np.max(counts, initial=0))
    rows, n = matrix.shape
    if width == 0 or rows * width > (1.0 + PAD_MAX_FRACTION) * matrix.nnz:
        return matrix, None
    # 32-bit positions where they fit: at 4 x 10^6 states the part has 3.6 x 10^7 rows
    index = np.int32 if rows * width < np.iinfo(np.int32).max else np.int64
    row = np.repeat(np.arange(rows, dtype=index), counts.astype(index, copy=False))
    slot = np.arange(matrix.nnz, dtype=index)
    slot -= matrix.indptr[row].astype(index, copy=False)  # the entry's place within its row
    slot += row * index(width)
    del row
    data = np.zeros(rows * width)
    data[slot] = matrix.data
    indices = np.repeat(np.tile(np.arange(n, dtype=matrix.indices.dtype), rows // n), width)
    indices[slot] = matrix.indices
    indptr = np.arange(0, (rows + 1) * width, width, dtype=matrix.indptr.dtype)
    return sp.csr_matrix((data, indices, indptr), shape=matrix.shape, copy=False), width


def action_block(P: sp.csr_matrix, a: int, n: int) -> sp.csr_matrix:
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
    common = action_block(P, 0, n)
    for a in range(1, m):
        common = common.minimum(action_block(P, a, n))
        if required is not None and (m - 1) * common.nnz < (1.0 - required) * P.nnz:
            return None  # factoring would save less than the fraction asked for
    common = sp.csr_matrix(common)
    common.setdiag(0.0)
    common.eliminate_zeros()
    return common
