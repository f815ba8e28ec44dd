"""One policy's LU, in the model's fill order, for value systems and their transposes (docs/planning.md)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import reverse_cuthill_mckee

from irlx.model import MDP
from irlx.planning.cache import planning_cache
from irlx.planning.fill_order import fill_order
from irlx.planning.lu import factor_ordered, factor_permuted, policy_system
from irlx.scipy_private import gather_rows


class PolicyFactor:
    """One sparse LU of a policy's ``I - gamma P_pi``, for value systems and their transposes.

    The matrix is permuted symmetrically by the model's fixed fill order (:func:`fill_order`)
    or, where it has none, by the policy's own reverse Cuthill-McKee order.
    """

    def __init__(self, mdp: MDP, policy: np.ndarray) -> None:
        self.mdp = mdp
        fixed = fill_order(mdp)
        if fixed is None:
            A = policy_system(mdp, policy)
            self.order = reverse_cuthill_mckee(A, symmetric_mode=False)
            self.lu = factor_permuted(A, self.order)
        else:
            # the rows of the system, already ordered, gathered from every action's: no arithmetic, no permuting
            self.order = fixed
            systems = ordered_systems(mdp)
            rows = policy[fixed] * mdp.n_states + np.arange(mdp.n_states)
            self.lu = factor_ordered(gather_rows(systems, rows))

    def solve(self, rhs: np.ndarray, *, values: bool) -> np.ndarray:
        """``(I - gamma P_pi) X = rhs`` (``values``) or ``(I - gamma P_pi)^T X = rhs``; ``rhs`` (N,) or (N, j)."""
        permuted = self.lu.solve(np.asfortranarray(rhs[self.order], dtype=np.float64), trans="T" if values else "N")
        out = np.empty_like(permuted)
        out[self.order] = permuted
        return out


def ordered_systems(mdp: MDP) -> sp.csr_matrix:
    """Every stacked row of ``I - gamma P`` in the model's fixed fill order, built once per model.

    Row ``a N + i`` is state ``order[i]`` under action ``a``, its columns renumbered by the
    order and sorted, the diagonal always stored: a policy's permuted system is then a
    gather of ``N`` of these rows, the same numbers :func:`~irlx.planning.lu.factor_permuted`
    would permute into place. Only for a model that has a fixed order.
    """
    return planning_cache(mdp).get("ordered_systems", lambda: _build_ordered_systems(mdp))


def _build_ordered_systems(mdp: MDP) -> sp.csr_matrix:
    order = fill_order(mdp)
    assert order is not None, "ordered systems exist only for a model with a fixed fill order"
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
        rows = gather_rows(P, a * n + order)
        block = sp.csr_matrix((-mdp.gamma * rows.data, position[rows.indices], rows.indptr), shape=(n, n))
        block.sort_indices()
        block = sp.csr_matrix(block + identity)  # the diagonal summed in, indices sorted
        data[filled : filled + block.nnz] = block.data
        indices[filled : filled + block.nnz] = block.indices
        indptr[a * n + 1 : (a + 1) * n + 1] = filled + block.indptr[1:]
        filled += block.nnz
    return sp.csr_matrix((data[:filled], indices[:filled], indptr), shape=(m * n, n), copy=False)
