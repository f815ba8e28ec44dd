"""The finite MDP <S, A, P, alpha, gamma, Phi> of the paper, as its matrices.

Transitions are one stacked CSR matrix in action-major order: row ``a * N + s`` holds
``P(. | s, a)``, so ``transitions[a*N:(a+1)*N]`` is ``P[a]`` and a Bellman backup is one
sparse matvec whose result reshapes to ``(M, N)`` with the max over actions contiguous in
memory (docs/planning.md). The model is validated once, when built, and is frozen
afterwards; no code path forms a dense ``(M, N, N)`` array.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import scipy.sparse as sp

from irlx.errors import ModelError

ROW_SUM_TOL = 1e-9
#: Entries widened at a time where the fingerprint hashes 32-bit positions as the 64-bit ones it is defined
#: over: a block, not a 64-bit copy of the whole array (648 MB for the 8.1e7 entries of a 10^6-state grid world).
_FINGERPRINT_BLOCK = 1 << 20


@dataclass(frozen=True, eq=False)
class MDP:
    """A finite MDP with state-based linear reward ``R = Phi w``.

    Attributes:
        transitions: ``(M*N, N)`` CSR, row ``a*N + s`` is ``P(. | s, a)``; rows sum to 1.
        features: ``(N, k)`` state features ``Phi``, every entry in [0, 1].
        alpha: ``(N,)`` initial state distribution.
        gamma: discount factor in (0, 1).
        kind: what built it (``gridworld``, ``minigolf``, ``imported``, ...).
        params: the builder's parameters, kept for ``mdp show`` (JSON-serialisable).
    """

    transitions: sp.csr_matrix
    features: np.ndarray
    alpha: np.ndarray
    gamma: float
    kind: str = "custom"
    params: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _validate(self)

    @classmethod
    def from_arrays(
        cls,
        P: Any,
        phi: Any,
        alpha: Any,
        gamma: Any,
        *,
        kind: str = "custom",
        params: dict[str, Any] | None = None,
    ) -> MDP:
        """Build and validate a model from user arrays.

        ``P`` may be a dense ``(M, N, N)`` array indexed ``P[a, s, s']``, a sequence of
        ``M`` sparse or dense ``(N, N)`` matrices, or the stacked ``(M*N, N)`` sparse matrix.
        """
        features = _float_array(phi, "features (phi)", ndim=2)
        n_states = features.shape[0]
        if n_states == 0 or features.shape[1] == 0:
            raise ModelError(f"features (phi) must be a non-empty (states, features) array, got shape {features.shape}")
        transitions = stack_transitions(P, n_states)
        alpha_arr = _float_array(alpha, "alpha", ndim=1)
        try:
            gamma_arr = np.asarray(gamma)
            if gamma_arr.dtype.kind == "c":
                raise TypeError("a complex number")
            gamma_val = float(gamma_arr.reshape(()))
        except (TypeError, ValueError) as exc:
            raise ModelError(f"gamma must be a single number, got {gamma!r}") from exc
        return cls(transitions, features, alpha_arr, gamma_val, kind=kind, params=dict(params or {}))

    @property
    def n_states(self) -> int:
        return int(self.transitions.shape[1])

    @property
    def n_actions(self) -> int:
        return int(self.transitions.shape[0] // self.transitions.shape[1])

    @property
    def n_features(self) -> int:
        return int(self.features.shape[1])

    @property
    def nnz(self) -> int:
        return int(self.transitions.nnz)

    @cached_property
    def fingerprint(self) -> str:
        """A hash of the arrays (and gamma) that identifies the model across save and load."""
        h = hashlib.sha256()
        P = self.transitions
        h.update(json.dumps([list(P.shape), list(self.features.shape)]).encode())
        for array in (P.indptr, P.indices):
            _hash_as_int64(h, array)
        for array in (P.data, self.features, self.alpha):
            h.update(np.ascontiguousarray(array).data)  # its C-order bytes, as tobytes(), without a copy
        h.update(np.float64(self.gamma).tobytes())
        return h.hexdigest()[:16]

    def action_matrix(self, action: int) -> sp.csr_matrix:
        """``P[a]``, the ``(N, N)`` transition matrix of one action."""
        n = self.n_states
        return self.transitions[action * n : (action + 1) * n]

    def policy_rows(self, policy: np.ndarray) -> np.ndarray:
        """Row indices ``pi(s) * N + s`` of the stacked matrix selected by a deterministic policy."""
        policy = check_policy(self, policy)
        return policy * self.n_states + np.arange(self.n_states)

    def policy_matrix(self, policy: np.ndarray) -> sp.csr_matrix:
        """``P_pi``: the ``(N, N)`` transition matrix under a deterministic policy."""
        return self.transitions[self.policy_rows(policy)]

    def reward(self, w: np.ndarray) -> np.ndarray:
        """State reward ``R = Phi w`` (length N)."""
        w = check_weights(self, w)
        return self.features @ w

    def describe(self) -> dict[str, Any]:
        """The keys of ``irlx mdp show --json`` (docs/cli.md), without the name."""
        return {
            "kind": self.kind,
            "states": self.n_states,
            "actions": self.n_actions,
            "features": self.n_features,
            "gamma": self.gamma,
            "nnz": self.nnz,
            "fingerprint": self.fingerprint,
            "params": self.params,
        }


def _hash_as_int64(h: Any, array: np.ndarray) -> None:
    """Feed ``h`` the bytes of ``array.astype(np.int64)`` (a 1-D array), widened a block at a time if narrower."""
    if array.dtype == np.int64:
        h.update(np.ascontiguousarray(array).data)
        return
    block = np.empty(min(array.size, _FINGERPRINT_BLOCK), dtype=np.int64)
    for start in range(0, array.size, _FINGERPRINT_BLOCK):
        part = array[start:start + _FINGERPRINT_BLOCK]
        block[:part.size] = part
        h.update(block[:part.size].data)


def check_weights(mdp: MDP, w: Any, parameter: str = "weights") -> np.ndarray:
    """A reward weight for ``mdp`` as a float array, or a ModelError naming ``parameter`` (the caller's argument).

    One finite entry per feature, and ``||w||_1`` small enough that every value
    ``|w . mu| <= ||w||_1 / (1 - gamma)`` stays a factor ``1e6`` below a float's overflow,
    so that every reward and value of it is a finite float. The model's
    rewards, the solvers, the Gymnasium view and ``irlx solve`` check their weights here.
    """
    arr = np.asarray(w, dtype=np.float64)
    if arr.ndim != 1 or arr.shape[0] != mdp.n_features:
        raise ModelError(f"{{{parameter}}} must have {mdp.n_features} entries (one per feature), got shape {arr.shape}",
                         parameter=parameter)
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{{{parameter}}} must be finite", parameter=parameter)
    with np.errstate(over="ignore"):
        largest_value = float(np.abs(arr).sum()) / (1.0 - mdp.gamma) * 1e6
    if not np.isfinite(largest_value):
        raise ModelError(f"{{{parameter}}} are too large: values up to ||w||_1 / (1 - gamma) would overflow a float",
                         parameter=parameter)
    return arr


def check_policy(mdp: MDP, policy: Any) -> np.ndarray:
    """A deterministic policy: ``N`` integer actions in ``[0, M)``, or a ModelError."""
    arr = np.asarray(policy)
    if arr.shape != (mdp.n_states,):
        raise ModelError(f"a policy must have {mdp.n_states} entries (one action per state), got shape {arr.shape}")
    if arr.dtype.kind not in "iu" and (
        arr.dtype.kind != "f" or not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr))
    ):
        raise ModelError("a policy must hold integer action indices")
    arr = arr.astype(np.int64)
    if arr.size and (arr.min() < 0 or arr.max() >= mdp.n_actions):
        raise ModelError(f"policy actions must lie in [0, {mdp.n_actions}), got [{arr.min()}, {arr.max()}]")
    return arr


def stack_transitions(P: Any, n_states: int) -> sp.csr_matrix:
    """Canonical ``(M*N, N)`` CSR from a dense ``(M, N, N)`` array, ``M`` matrices, or the stack."""
    if sp.issparse(P):
        # a copy: the clean-up below works in place, and the input may be another model's read-only arrays
        if P.dtype.kind == "c":
            raise ModelError("transitions (P) must hold real numbers, got complex values")
        stacked = sp.csr_matrix(P, dtype=np.float64, copy=True)
    else:
        if isinstance(P, (list, tuple)):
            if not P:
                raise ModelError("transitions (P) hold no action")
            blocks = [
                sp.csr_matrix(b, dtype=np.float64) if sp.issparse(b) and b.dtype.kind != "c"
                else sp.csr_matrix(_float_array(b, f"transitions (P) of action {a}", ndim=2))
                for a, b in enumerate(P)
            ]
            if any(b.shape != (n_states, n_states) for b in blocks):
                shapes = sorted({b.shape for b in blocks})
                raise ModelError(f"each action's transition matrix must be {n_states} x {n_states}, got {shapes}")
            stacked = sp.vstack(blocks, format="csr", dtype=np.float64)
        else:
            dense = _float_array(P, "transitions (P)", ndim=3)
            if dense.shape[1:] != (n_states, n_states):
                raise ModelError(
                    f"transitions (P) must be (actions, {n_states}, {n_states}) to match {n_states} feature rows,"
                    f" got {dense.shape}"
                )
            stacked = sp.csr_matrix(dense.reshape(-1, n_states))
    if stacked.shape[1] != n_states or stacked.shape[0] % max(n_states, 1) or stacked.shape[0] == 0:
        raise ModelError(
            f"stacked transitions must be (actions*{n_states}, {n_states}) to match {n_states} feature rows,"
            f" got {stacked.shape}"
        )
    stacked.sum_duplicates()
    stacked.eliminate_zeros()
    stacked.sort_indices()
    stacked.indptr = stacked.indptr.astype(np.int64, copy=False)
    stacked.indices = stacked.indices.astype(np.int64, copy=False)
    return stacked


def _float_array(value: Any, what: str, *, ndim: int) -> np.ndarray:
    try:
        raw = np.asarray(value)
        if raw.dtype.kind == "c":
            raise ModelError(f"{what} must hold real numbers, got complex values")
        arr = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{what} must be a numeric array: {exc}") from exc
    if arr.ndim != ndim:
        raise ModelError(f"{what} must be a {ndim}-dimensional array, got shape {arr.shape}")
    return arr


def _validate(mdp: MDP) -> None:
    P, phi, alpha, gamma = mdp.transitions, mdp.features, mdp.alpha, mdp.gamma
    if not sp.isspmatrix_csr(P) and not isinstance(P, sp.csr_array):
        raise ModelError("transitions must be a CSR matrix (use MDP.from_arrays for other forms)")
    if phi.ndim != 2 or phi.shape[0] == 0 or phi.shape[1] == 0:
        raise ModelError(f"features (phi) must be a non-empty (states, features) array, got shape {phi.shape}")
    n = phi.shape[0]
    if P.shape[1] != n or P.shape[0] == 0 or P.shape[0] % n:
        raise ModelError(f"transitions must be (actions*{n}, {n}) to match {n} feature rows, got {P.shape}")
    if not np.all(np.isfinite(P.data)):
        raise ModelError("transitions (P) contain NaN or infinite entries")
    if P.data.size and P.data.min() < 0:
        row = int(np.searchsorted(P.indptr, int(np.argmin(P.data)), side="right") - 1)
        raise ModelError(f"transitions (P) have a negative entry (state {row % n}, action {row // n})")
    sums = np.asarray(P.sum(axis=1)).ravel()
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_SUM_TOL)
    if bad.size:
        row = int(bad[0])
        raise ModelError(
            f"transition rows must sum to 1: state {row % n}, action {row // n} sums to {sums[row]:.12g}"
            f" ({bad.size} bad rows)"
        )
    if not np.all(np.isfinite(phi)):
        raise ModelError("features (phi) contain NaN or infinite entries")
    if phi.min() < 0 or phi.max() > 1:
        raise ModelError(f"features (phi) must lie in [0, 1], got range [{phi.min():.6g}, {phi.max():.6g}]")
    if alpha.shape != (n,):
        raise ModelError(f"alpha must have {n} entries (one per state), got shape {alpha.shape}")
    if not np.all(np.isfinite(alpha)) or alpha.min() < 0 or abs(alpha.sum() - 1.0) > ROW_SUM_TOL:
        raise ModelError("alpha must be a distribution: finite, non-negative, summing to 1")
    if not (np.isfinite(gamma) and 0.0 < gamma < 1.0):
        raise ModelError(f"gamma must lie in (0, 1), got {gamma}")
    for array in (phi, alpha, P.data):
        array.setflags(write=False)
