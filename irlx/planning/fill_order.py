"""How every policy's system is ordered before its LU, chosen once per model (docs/planning.md, "Fill order")."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from irlx.model import MDP
from irlx.planning.cache import planning_cache
from irlx.planning.lu import factor_permuted, lu_size, policy_system

#: Minimum degree ordering is tried only when the union pattern has at most this many entries per state.
MMD_MAX_DENSITY = 40


def fill_order(mdp: MDP) -> np.ndarray | None:
    """The model's fixed fill order (minimum degree of the union of all actions' patterns), or None.

    None stands for reverse Cuthill-McKee of each policy's own pattern. The candidate giving
    the smaller LU of the all-zeros policy wins, sized by bounds where they settle it
    (:func:`envelope_size`, the union's own LU) rather than by factorising: why, and what it
    costs, is in docs/planning.md. Chosen once per model (kept in its :class:`PlanningCache`).
    """
    return planning_cache(mdp).get("fill_order", lambda: choose_fill_order(mdp))


def choose_fill_order(mdp: MDP) -> np.ndarray | None:
    """:func:`fill_order` computed afresh, not cached."""
    n = mdp.n_states
    P = mdp.transitions
    union = sp.identity(n, format="csr")
    for a in range(mdp.n_actions):  # action by action: no copy of all transitions' pattern
        begin, end = P.indptr[a * n], P.indptr[(a + 1) * n]
        union = union + sp.csr_matrix((np.ones(end - begin), P.indices[begin:end], P.indptr[a * n : (a + 1) * n + 1]
                                       - begin), shape=(n, n))
    if union.nnz > MMD_MAX_DENSITY * n:
        return None
    weighted = sp.csc_matrix(union + sp.identity(n) * (mdp.n_actions + 1.0))
    del union
    lu = spla.splu(weighted, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    minimum_degree = np.argsort(lu.perm_c)
    # without a pivot off the diagonal the union's stored LU holds the structural fill of any
    # policy's LU in that order (each policy's pattern lies within the union), so it bounds them
    md_bound = lu.nnz + n if np.array_equal(lu.perm_r, lu.perm_c) else None
    del lu, weighted
    probe = policy_system(mdp, np.zeros(n, dtype=np.int64))
    own = reverse_cuthill_mckee(probe, symmetric_mode=False)
    # RCM's LU lies within its envelope; when that is its exact fill, or already no larger than
    # minimum degree's LU, it decides without factorising the band (N^1.5 entries, N^2 time on a grid)
    envelope, exact = envelope_size(probe, own)
    if exact and md_bound is not None and md_bound < envelope:
        return minimum_degree
    md_size = lu_size(factor_permuted(probe, minimum_degree))
    own_size = envelope if exact or envelope <= md_size else lu_size(factor_permuted(probe, own))
    return minimum_degree if md_size < own_size else None


def envelope_size(A: sp.csr_matrix, order: np.ndarray) -> tuple[int, bool]:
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
