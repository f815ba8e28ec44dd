"""The one module that calls scipy's private API, each call beside its public fallback.

Three fast paths, each measured in docs/planning.md: ``csr_matvec`` (``out += A @ x`` with no
temporary), ``csr_row_index`` (a CSR row gather without a matrix's construction checks), both
from ``scipy.sparse._sparsetools``, and the HiGHS binding ``scipy.optimize._highspy._core``
(the LP of eq. 11 without ``linprog``'s Python layer). These are not scipy's public API and
have moved between releases, so ``pyproject.toml`` bounds scipy to the releases they were
tested on, and each fast path falls back to the public call on *any* exception, not only a
failed import. :data:`FAST` switches all of them off at once (the tests use it to run the
fallbacks and compare).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import scipy.sparse as sp

#: False forces every public fallback (monkeypatched by the tests; no user setting).
FAST = True


@dataclass(frozen=True)
class Rows:
    """Gathered CSR rows as bare arrays: what the kernels read, without a matrix's construction checks."""

    data: np.ndarray
    indices: np.ndarray
    indptr: np.ndarray
    shape: tuple[int, int]

    def tocsr(self) -> sp.csr_matrix:
        return sp.csr_matrix((self.data, self.indices, self.indptr), shape=self.shape)


@cache
def _sparsetools_kernel(name: str):
    """One of scipy's private CSR kernels, or None when this scipy build lacks it (or its module fails)."""
    try:
        from scipy.sparse import _sparsetools

        return getattr(_sparsetools, name)
    except Exception:
        return None


def _kernel(name: str):
    return _sparsetools_kernel(name) if FAST else None


def csr_matvec_add(A: sp.csr_matrix | Rows, x: np.ndarray, out: np.ndarray) -> None:
    """``out += A @ x``, through scipy's kernel without a temporary when it works, else ``A @ x``.

    The kernel's wrapper checks its arguments' types before it writes, so a refusal leaves
    ``out`` as it was and the fallback starts from there.
    """
    kernel = _kernel("csr_matvec")
    if kernel is not None:
        try:
            kernel(A.shape[0], A.shape[1], A.indptr, A.indices, A.data, x, out)
            return
        except Exception:
            pass
    if isinstance(A, Rows):
        A = A.tocsr()
    out += A @ x


def gather_rows(A: sp.csr_matrix | Rows, rows: np.ndarray) -> sp.csr_matrix | Rows:
    """``A[rows]``: as bare arrays through scipy's gather kernel when it works, else by public indexing.

    No matrix is made on the fast path: its constructor scans every index for its dtype choice,
    which costs a fifth of the gather on mini-golf, and a solve gathers once per improvement.
    """
    kernel = _kernel("csr_row_index")
    if kernel is not None:
        try:
            rows = rows.astype(A.indptr.dtype, copy=False)
            indptr = np.empty(rows.shape[0] + 1, dtype=A.indptr.dtype)
            indptr[0] = 0
            np.cumsum(A.indptr[rows + 1] - A.indptr[rows], out=indptr[1:])
            indices = np.empty(indptr[-1], dtype=A.indices.dtype)
            data = np.empty(indptr[-1], dtype=A.data.dtype)
            kernel(rows.shape[0], rows, A.indptr, A.indices, A.data, indices, data)
            return Rows(data=data, indices=indices, indptr=indptr, shape=(rows.shape[0], A.shape[1]))
        except Exception:
            pass
    return (A.tocsr() if isinstance(A, Rows) else A)[rows]


#: How ``linprog`` checks a solution HiGHS calls optimal (its ``_check_result`` at the default ``tol = 1e-9``).
_LINPROG_CHECK_TOL = np.sqrt(1e-9) * 10


@cache
def _highs_binding():
    """scipy's private HiGHS binding and the options ``linprog(method="highs")`` gives it, or None."""
    try:
        from scipy.optimize._highspy import _core

        options = _core.HighsOptions()
        options.presolve = "on"
        options.highs_debug_level = _core.HighsDebugLevel.kHighsDebugLevelNone
        options.log_to_console = False
        options.output_flag = False
        options.simplex_strategy = _core.simplex_constants.SimplexStrategy.kSimplexStrategyDual
        return _core, options
    except Exception:
        return None


def highs_feasible(A_ub: np.ndarray, b_ub: np.ndarray, upper: float) -> bool | None:
    """Feasibility of ``A_ub x <= b_ub``, ``0 <= x <= upper`` as ``linprog`` decides it, minus its set-up.

    The same model and options go to HiGHS, and an optimum is checked as ``linprog`` checks it,
    so the answer is ``linprog``'s. None (the caller then runs the public ``linprog``) when the
    binding is missing, raises anything, or ends in anything but a checked optimum or
    infeasibility.
    """
    found = _highs_binding() if FAST else None
    if found is None:
        return None
    try:
        return _highs_feasible(found, A_ub, b_ub, upper)
    except Exception:
        return None


def _highs_feasible(found, A_ub: np.ndarray, b_ub: np.ndarray, upper: float) -> bool | None:
    core, options = found
    n_rows, n_cols = A_ub.shape
    columns, rows = np.nonzero(A_ub.T)  # column-major with sorted rows: the CSC arrays linprog builds
    model = core.HighsLp()
    model.num_col_ = model.a_matrix_.num_col_ = n_cols
    model.num_row_ = model.a_matrix_.num_row_ = n_rows
    model.a_matrix_.format_ = core.MatrixFormat.kColwise
    model.a_matrix_.start_ = np.concatenate([[0], np.cumsum(np.bincount(columns, minlength=n_cols))])
    model.a_matrix_.index_ = rows
    model.a_matrix_.value_ = A_ub[rows, columns]
    model.col_cost_ = np.zeros(n_cols)
    model.col_lower_ = np.zeros(n_cols)
    model.col_upper_ = np.full(n_cols, float(upper))
    model.row_lower_ = np.full(n_rows, -core.kHighsInf)
    model.row_upper_ = b_ub
    highs = core._Highs()
    if (highs.passOptions(options) == core.HighsStatus.kError or highs.passModel(model) == core.HighsStatus.kError
            or highs.run() == core.HighsStatus.kError):
        return None
    status = highs.getModelStatus()
    if status == core.HighsModelStatus.kInfeasible:
        return False
    if status != core.HighsModelStatus.kOptimal:
        return None
    solution = highs.getSolution()
    x = np.asarray(solution.col_value)
    slack = b_ub - np.asarray(solution.row_value)
    tol = _LINPROG_CHECK_TOL
    if (np.isnan(x).any() or np.isnan(slack).any() or np.isnan(highs.getInfo().objective_function_value)
            or np.any(x < -tol) or np.any(x > upper + tol) or np.any(slack < -tol)):
        return None
    return True
