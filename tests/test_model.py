"""Model validation: every contract violation is a ModelError with a message that names it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from irlx.errors import ModelError
from irlx.model import MDP
from tests.conftest import dense_transitions, random_mdp


def _parts(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    mdp = random_mdp(seed)
    return dense_transitions(mdp).copy(), np.array(mdp.features), np.array(mdp.alpha), mdp.gamma


def _with(**changes: object) -> MDP:
    P, phi, alpha, gamma = _parts()
    values = {"P": P, "phi": phi, "alpha": alpha, "gamma": gamma}
    values.update(changes)
    return MDP.from_arrays(values["P"], values["phi"], values["alpha"], values["gamma"])


def test_valid_model_builds() -> None:
    mdp = _with()
    assert (mdp.n_states, mdp.n_actions, mdp.n_features) == (5, 3, 3)
    assert mdp.nnz == np.count_nonzero(_parts()[0])


def _bad_rows() -> np.ndarray:
    P = _parts()[0]
    P[1, 2] *= 1.01
    return P


def _negative() -> np.ndarray:
    P = _parts()[0]
    P[0, 3, :2] = [-0.1, 0.1 + P[0, 3, 0] + P[0, 3, 1]]
    return P


def _nan_transitions() -> np.ndarray:
    P = _parts()[0]
    P[2, 0, 0] = np.nan
    return P


def _nan_phi() -> np.ndarray:
    phi = _parts()[1]
    phi[0, 0] = np.inf
    return phi


@pytest.mark.parametrize(
    "changes,message",
    [
        ({"P": _bad_rows()}, r"rows must sum to 1: state 2, action 1"),
        ({"P": np.full((3, 5, 5), 0.1)}, r"rows must sum to 1"),
        ({"P": _negative()}, r"negative entry \(state 3, action 0\)"),
        ({"P": _nan_transitions()}, r"NaN or infinite"),
        ({"phi": _nan_phi()}, r"features \(phi\) contain NaN or infinite"),
        ({"phi": _parts()[1] * 2.0}, r"features \(phi\) must lie in \[0, 1\]"),
        ({"phi": _parts()[1] - 0.5}, r"features \(phi\) must lie in \[0, 1\]"),
        ({"alpha": np.full(5, 0.3)}, r"alpha must be a distribution"),
        ({"alpha": np.array([1.2, -0.2, 0.0, 0.0, 0.0])}, r"alpha must be a distribution"),
        ({"alpha": np.array([np.nan, 1.0, 0.0, 0.0, 0.0])}, r"alpha must be a distribution"),
        ({"alpha": np.full(4, 0.25)}, r"alpha must have 5 entries"),
        ({"gamma": 1.0}, r"gamma must lie in \(0, 1\)"),
        ({"gamma": 0.0}, r"gamma must lie in \(0, 1\)"),
        ({"gamma": -0.5}, r"gamma must lie in \(0, 1\)"),
        ({"gamma": float("nan")}, r"gamma must lie in \(0, 1\)"),
        ({"gamma": [0.9, 0.8]}, r"gamma must be a single number"),
        ({"P": np.full((3, 4, 4), 0.25)}, r"must be \(actions, 5, 5\) to match 5 feature rows"),
        ({"P": np.full((5, 5), 0.2)}, r"3-dimensional"),
        ({"P": [np.full((5, 5), 0.2), np.full((4, 4), 0.25)]}, r"must be 5 x 5"),
        ({"P": []}, r"no action"),
        ({"P": sp.csr_matrix(np.full((7, 5), 0.2))}, r"actions\*5, 5"),
        ({"P": sp.csr_matrix(np.full((10, 4), 0.25))}, r"actions\*5, 5"),
        ({"phi": np.zeros(5)}, r"features \(phi\) must be a 2-dimensional"),
        ({"phi": np.zeros((5, 0))}, r"non-empty"),
        ({"phi": [["a", "b"]]}, r"numeric array"),
    ],
)
def test_violations_raise_model_error(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ModelError, match=message):
        _with(**changes)


def test_row_sum_tolerance_is_1e_9() -> None:
    P = _parts()[0]
    P[0, 0, np.argmax(P[0, 0])] += 5e-10
    _with(P=P)  # within tolerance
    P[0, 0, np.argmax(P[0, 0])] += 1e-9
    with pytest.raises(ModelError, match="sum to 1"):
        _with(P=P)


def test_direct_construction_is_validated_too() -> None:
    mdp = random_mdp(0)
    with pytest.raises(ModelError, match="CSR"):
        MDP(mdp.transitions.tocsc(), mdp.features, mdp.alpha, mdp.gamma)
    with pytest.raises(ModelError, match="gamma"):
        MDP(mdp.transitions, mdp.features, mdp.alpha, 1.5)


def test_input_forms_give_the_same_fingerprint() -> None:
    P, phi, alpha, gamma = _parts(3)
    dense = MDP.from_arrays(P, phi, alpha, gamma)
    listed = MDP.from_arrays([P[a] for a in range(P.shape[0])], phi, alpha, gamma)
    sparse_list = MDP.from_arrays([sp.csr_matrix(P[a]) for a in range(P.shape[0])], phi, alpha, gamma)
    csc_list = MDP.from_arrays([sp.csc_matrix(P[a]) for a in range(P.shape[0])], phi, alpha, gamma)
    stacked = MDP.from_arrays(sp.csr_matrix(P.reshape(-1, P.shape[2])), phi, alpha, gamma)
    coo = MDP.from_arrays(sp.coo_matrix(P.reshape(-1, P.shape[2])), phi, alpha, gamma)
    prints = {m.fingerprint for m in (dense, listed, sparse_list, csc_list, stacked, coo)}
    assert len(prints) == 1
    np.testing.assert_array_equal(stacked.transitions.toarray(), P.reshape(-1, P.shape[2]))


def test_explicit_zeros_and_duplicates_do_not_change_the_fingerprint() -> None:
    P, phi, alpha, gamma = _parts(4)
    stacked = sp.coo_matrix(P.reshape(-1, 5))
    # split every entry into two duplicates and add explicit zeros
    rows = np.concatenate([stacked.row, stacked.row, [0, 1]])
    cols = np.concatenate([stacked.col, stacked.col, [0, 1]])
    data = np.concatenate([stacked.data / 2, stacked.data / 2, [0.0, 0.0]])
    messy = sp.csr_matrix((data, (rows, cols)), shape=stacked.shape)
    before = (messy.data.copy(), messy.indices.copy(), messy.indptr.copy())
    clean = MDP.from_arrays(P, phi, alpha, gamma)
    assert MDP.from_arrays(messy, phi, alpha, gamma).transitions.nnz == clean.nnz
    np.testing.assert_allclose(MDP.from_arrays(messy, phi, alpha, gamma).transitions.toarray(),
                               clean.transitions.toarray(), atol=1e-16)
    # the caller's matrix is left as it was
    for array, saved in zip((messy.data, messy.indices, messy.indptr), before, strict=True):
        np.testing.assert_array_equal(array, saved)


def test_a_model_can_be_rebuilt_from_another_models_arrays() -> None:
    mdp = random_mdp(5)
    again = MDP.from_arrays(mdp.transitions, mdp.features, mdp.alpha, mdp.gamma)
    assert again.fingerprint == mdp.fingerprint


def test_fingerprint_sees_every_array() -> None:
    P, phi, alpha, gamma = _parts(6)
    base = MDP.from_arrays(P, phi, alpha, gamma).fingerprint
    phi2 = phi.copy()
    phi2[0, 0] = 1.0 - phi2[0, 0]
    alpha2 = np.roll(alpha, 1)
    P2 = P.copy()
    P2[0] = np.roll(P2[0], 1, axis=1)
    assert MDP.from_arrays(P, phi2, alpha, gamma).fingerprint != base
    assert MDP.from_arrays(P, phi, alpha2, gamma).fingerprint != base
    assert MDP.from_arrays(P, phi, alpha, 0.5).fingerprint != base
    assert MDP.from_arrays(P2, phi, alpha, gamma).fingerprint != base


def test_model_arrays_are_frozen() -> None:
    mdp = random_mdp(0)
    with pytest.raises(ValueError):
        mdp.features[0, 0] = 0.5
    with pytest.raises(ValueError):
        mdp.transitions.data[0] = 0.5


def test_policy_matrix_and_action_matrix() -> None:
    mdp = random_mdp(8)
    P = dense_transitions(mdp)
    policy = np.array([2, 0, 1, 1, 0])
    np.testing.assert_array_equal(mdp.policy_matrix(policy).toarray(), P[policy, np.arange(5)])
    for a in range(mdp.n_actions):
        np.testing.assert_array_equal(mdp.action_matrix(a).toarray(), P[a])
    np.testing.assert_allclose(mdp.reward(np.array([1.0, 0.0, -1.0])), mdp.features[:, 0] - mdp.features[:, 2])
    with pytest.raises(ModelError, match="integer"):
        mdp.policy_matrix(np.array([0.5, 0, 0, 0, 0]))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 6), m=st.integers(1, 4), scale=st.floats(1.001, 3.0))
def test_scaled_rows_are_always_refused(seed: int, n: int, m: int, scale: float) -> None:
    mdp = random_mdp(seed, n_states=n, n_actions=m)
    P = dense_transitions(mdp).copy()
    rng = np.random.default_rng(seed)
    a, s = rng.integers(m), rng.integers(n)
    P[a, s] *= scale
    with pytest.raises(ModelError, match=f"state {s}, action {a} sums to"):
        MDP.from_arrays(P, mdp.features, mdp.alpha, mdp.gamma)


def test_every_use_of_a_weight_refuses_it_alike() -> None:
    """One weight check (irlx.model.check_weights) behind the rewards, the solvers, values and the Gymnasium view."""
    from irlx.as_gymnasium import ModelEnv
    from irlx.planning import optimal_policy, policy_value

    mdp = random_mdp(4)
    def value(w: np.ndarray) -> float:
        return policy_value(mdp, np.zeros(mdp.n_states, dtype=np.int64), w)

    uses = (mdp.reward, lambda w: optimal_policy(mdp, w), value, lambda w: ModelEnv(mdp=mdp, weights=w))
    # values are at most ||w||_1 / (1 - gamma): refused once that is within a factor 1e6 of a float's overflow
    limit = np.finfo(np.float64).max * (1.0 - mdp.gamma) / 1e6
    for use in uses:
        for bad, message in (([1.0, 2.0], "must have 3 entries"), ([0.0, np.nan, 1.0], "must be finite"),
                             ([np.inf, 0.0, 0.0], "must be finite"), ([limit, limit, 0.0], "too large"),
                             ([1e308, 1e308, 1e308], "too large")):
            with pytest.raises(ModelError, match=message):
                use(np.array(bad))
    accepted = np.array([limit / 2.01, -limit / 2.01, 0.0])  # ||w||_1 just under the limit
    assert np.all(np.isfinite(mdp.reward(accepted)))
    assert np.isfinite(value(accepted))
    assert np.all(np.isfinite(ModelEnv(mdp=mdp, weights=accepted).rewards))


@pytest.mark.parametrize("block", [7, 1 << 20])
def test_the_fingerprint_of_32_bit_positions_is_that_of_their_64_bit_values(block: int,
                                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """A model read back with 32-bit positions (as the store writes them) keeps the fingerprint of its 64-bit build:
    the SHA-256 of the shapes and of every array's bytes, positions as int64, widened a block at a time."""
    import hashlib
    import json

    import irlx.model

    monkeypatch.setattr(irlx.model, "_FINGERPRINT_BLOCK", block)
    mdp = random_mdp(5, n_states=30, n_actions=3)
    P = mdp.transitions
    narrow = sp.csr_matrix((P.data, P.indices.astype(np.int32), P.indptr.astype(np.int32)), shape=P.shape)
    assert narrow.indices.dtype == np.int32 and narrow.indptr.dtype == np.int32
    read_back = MDP(narrow, mdp.features, mdp.alpha, mdp.gamma)
    expected = hashlib.sha256(json.dumps([list(P.shape), list(mdp.features.shape)]).encode())
    for part in (P.indptr.astype(np.int64).tobytes(), P.indices.astype(np.int64).tobytes(), P.data.tobytes(),
                 mdp.features.tobytes(), mdp.alpha.tobytes(), np.float64(mdp.gamma).tobytes()):
        expected.update(part)
    assert read_back.fingerprint == mdp.fingerprint == expected.hexdigest()[:16]
