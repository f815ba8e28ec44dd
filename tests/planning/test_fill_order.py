"""The fill-order choice: the bounds that stand in for factorising its candidates, and the choice they make."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse import linalg as spla
from scipy.sparse.csgraph import reverse_cuthill_mckee

from irlx.envs.gridworld import gridworld
from irlx.model import MDP
from irlx.planning.fill_order import envelope_size, fill_order
from irlx.planning.lu import factor_permuted, lu_size, policy_system
from tests.conftest import random_mdp


def _minimum_degree(mdp: MDP) -> np.ndarray:
    """SuperLU's minimum degree of the union of the actions' patterns, as :func:`fill_order` computes it."""
    return np.argsort(_union_lu(mdp).perm_c)


def _union_lu(mdp: MDP) -> spla.SuperLU:
    n, P = mdp.n_states, mdp.transitions
    pattern = sp.csr_matrix((np.ones(P.nnz), P.indices, P.indptr), shape=P.shape)
    union = sp.csr_matrix(sum(pattern[a * n : (a + 1) * n] for a in range(mdp.n_actions)) + sp.identity(n))
    weighted = sp.csc_matrix(union + sp.identity(n) * (mdp.n_actions + 1.0))
    return spla.splu(weighted, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})


@pytest.mark.parametrize("seed", range(40))
def test_the_envelope_bounds_the_stored_lu(seed: int) -> None:
    rng = np.random.default_rng(seed)
    mdp = random_mdp(seed, n_states=int(rng.integers(2, 40)), n_actions=2, sparsity=float(rng.uniform(0.3, 0.95)))
    policy = rng.integers(mdp.n_actions, size=mdp.n_states)
    A = policy_system(mdp, policy)
    for order in (reverse_cuthill_mckee(A, symmetric_mode=False), rng.permutation(mdp.n_states)):
        envelope, exact = envelope_size(A, order)
        stored = lu_size(factor_permuted(A, order))
        assert stored <= envelope
        if exact:
            assert stored == envelope


@pytest.mark.parametrize("size", [3, 10, 40])
def test_the_envelope_is_the_grid_worlds_rcm_fill(size: int) -> None:
    mdp = gridworld(size, seed=0)
    probe = policy_system(mdp, np.zeros(mdp.n_states, dtype=np.int64))
    own = reverse_cuthill_mckee(probe, symmetric_mode=False)
    envelope, exact = envelope_size(probe, own)
    assert exact and envelope == lu_size(factor_permuted(probe, own))


@pytest.mark.parametrize("build", [lambda: gridworld(30, seed=0), lambda: gridworld(9, seed=1, success=1.0),
                                   *(lambda seed=seed: random_mdp(seed, n_states=30, sparsity=0.9)
                                     for seed in range(6))])
def test_the_choice_is_the_one_both_factorisations_make(build: Callable[[], MDP]) -> None:
    mdp = build()
    probe = policy_system(mdp, np.zeros(mdp.n_states, dtype=np.int64))
    minimum_degree = _minimum_degree(mdp)
    own = reverse_cuthill_mckee(probe, symmetric_mode=False)
    factorised = lu_size(factor_permuted(probe, minimum_degree)) < lu_size(factor_permuted(probe, own))
    chosen = fill_order(mdp)
    assert (chosen is not None) == factorised
    if chosen is not None:
        assert np.array_equal(chosen, minimum_degree)


@pytest.mark.parametrize("seed", range(20))
def test_the_unions_lu_bounds_every_policys_lu_in_its_order(seed: int) -> None:
    rng = np.random.default_rng(seed)
    mdp = (gridworld(int(rng.integers(2, 25)), seed=seed, success=float(rng.uniform())) if seed % 2 else
           random_mdp(seed, n_states=int(rng.integers(2, 40)), n_actions=3, sparsity=float(rng.uniform(0.5, 0.97))))
    lu = _union_lu(mdp)
    assert np.array_equal(lu.perm_r, lu.perm_c)  # no pivot left the diagonal
    order = np.argsort(lu.perm_c)
    for _ in range(3):
        system = policy_system(mdp, rng.integers(mdp.n_actions, size=mdp.n_states))
        assert lu_size(factor_permuted(system, order)) <= lu.nnz + mdp.n_states


def test_the_grid_world_takes_minimum_degree() -> None:
    assert fill_order(gridworld(50, seed=0)) is not None
