"""Sparse LU of a policy's system ``I - gamma P_pi`` with SuperLU, without pivoting (docs/planning.md).

The matrix is strictly diagonally dominant, so no pivoting is needed and any symmetric
order is stable. The CSR arrays of a matrix read as CSC are its transpose, so SuperLU is
handed those arrays with no format conversion and factors the transpose; ``trans="T"`` in a
solve then gives the value system.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import linalg as spla

from irlx.model import MDP
from irlx.scipy_private import Rows

#: SuperLU's panel size and supernode relaxation, chosen side by side (docs/planning.md, "SuperLU settings").
SUPERLU_BLOCKING = {"panel_size": 4, "relax": 4}


def policy_system(mdp: MDP, policy: np.ndarray) -> sp.csr_matrix:
    """``I - gamma P_pi`` in CSR."""
    return sp.csr_matrix(sp.identity(mdp.n_states, format="csr") - mdp.gamma * mdp.policy_matrix(policy))


def factor_permuted(A: sp.csr_matrix, order: np.ndarray) -> spla.SuperLU:
    """SuperLU of ``A^T`` permuted symmetrically by ``order``, without pivoting."""
    return factor_ordered(A[order][:, order])


def factor_ordered(A: sp.csr_matrix | Rows) -> spla.SuperLU:
    """SuperLU of ``A^T`` as it stands (its CSR arrays read as CSC), without pivoting."""
    transposed = sp.csc_matrix((A.data, A.indices, A.indptr), shape=A.shape[::-1])
    return spla.splu(transposed, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                     options={"SymmetricMode": True, "Equil": False}, **SUPERLU_BLOCKING)


def lu_size(lu: spla.SuperLU) -> int:
    """Entries stored in ``L`` and ``U`` (``L``'s unit diagonal included, as SuperLU stores it)."""
    return int(lu.L.nnz + lu.U.nnz)
