"""Shared helpers: tiny random MDPs and a brute force over every deterministic policy.

The brute force is the independent answer the solver tests compare against: it forms the
dense ``(M, N, N)`` array (fine at 5 states) and solves each policy's linear system with
``np.linalg.solve``, sharing no code with ``irlx.planning``.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from irlx.envs.minigolf import PAPER_FIELD, Field, build_minigolf, load_field
from irlx.model import MDP


def random_mdp(
    seed: int,
    *,
    n_states: int = 5,
    n_actions: int = 3,
    n_features: int = 3,
    gamma: float = 0.9,
    sparsity: float = 0.4,
) -> MDP:
    """A seeded random MDP with some zero transition entries and random features in [0, 1].

    Each row keeps at least one entry; a fraction ``sparsity`` of the others is zeroed, so
    the stacked CSR has rows of different lengths (and self-loops some of the time).
    """
    rng = np.random.default_rng(seed)
    P = rng.random((n_actions, n_states, n_states))
    P[rng.random(P.shape) < sparsity] = 0.0
    keep = rng.integers(n_states, size=(n_actions, n_states))
    a_idx, s_idx = np.meshgrid(np.arange(n_actions), np.arange(n_states), indexing="ij")
    P[a_idx, s_idx, keep] += 0.1
    P /= P.sum(axis=2, keepdims=True)
    phi = rng.random((n_states, n_features))
    alpha = rng.random(n_states) + 0.05
    alpha /= alpha.sum()
    return MDP.from_arrays(P, phi, alpha, gamma)


def dense_transitions(mdp: MDP) -> np.ndarray:
    """``P[a, s, s']`` as a dense array (tiny models only)."""
    n, m = mdp.n_states, mdp.n_actions
    return mdp.transitions.toarray().reshape(m, n, n)


def dense_policy_matrix(mdp: MDP, policy: np.ndarray) -> np.ndarray:
    """``P_pi[s, s'] = P[pi(s), s, s']`` (dense)."""
    P = dense_transitions(mdp)
    return P[np.asarray(policy), np.arange(mdp.n_states)]


def dense_occupancy(mdp: MDP, policy: np.ndarray) -> np.ndarray:
    """``d_pi = (I - gamma P_pi^T)^{-1} alpha`` by a dense solve."""
    P_pi = dense_policy_matrix(mdp, policy)
    return np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.alpha)


def dense_state_values(mdp: MDP, policy: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``V_pi = (I - gamma P_pi)^{-1} Phi w`` by a dense solve."""
    P_pi = dense_policy_matrix(mdp, policy)
    return np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi, mdp.features @ w)


@dataclass(frozen=True)
class BruteForce:
    """Every deterministic policy with its exact alpha-weighted value and per-state values."""

    policies: np.ndarray  # (M^N, N)
    values: np.ndarray  # (M^N,)
    state_values: np.ndarray  # (M^N, N)

    @property
    def best_value(self) -> float:
        return float(self.values.max())

    @property
    def best_state_values(self) -> np.ndarray:
        """The optimal value function: per state, the max over all deterministic policies."""
        return self.state_values.max(axis=0)


def brute_force(mdp: MDP, w: np.ndarray) -> BruteForce:
    """Enumerate all ``M^N`` deterministic policies (tiny models only)."""
    policies = np.array(list(itertools.product(range(mdp.n_actions), repeat=mdp.n_states)), dtype=np.int64)
    state_values = np.array([dense_state_values(mdp, pi, w) for pi in policies])
    return BruteForce(policies=policies, values=state_values @ mdp.alpha, state_values=state_values)


def unit_l1(w: np.ndarray) -> np.ndarray:
    """``w / ||w||_1`` (docs/algorithm.md, section 2)."""
    return w / np.abs(w).sum()


@pytest.fixture(scope="session", autouse=True)
def _trusted_list(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The list of trusted file digests (irlx/store/trust.py) in a scratch folder, not the user's home.

    Set in the environment, so the CLI's child processes share it.
    """
    from irlx.store.trust import TRUST_ENV

    os.environ[TRUST_ENV] = str(tmp_path_factory.mktemp("trust") / "trusted-digests")


@pytest.fixture
def tiny_mdp() -> MDP:
    return random_mdp(0)


@pytest.fixture(scope="session")
def paper_field() -> Field:
    return load_field(PAPER_FIELD)


@pytest.fixture(scope="session")
def paper_golf(paper_field: Field) -> MDP:
    """The paper field's model as the experiments build it (about 4 s, so once per session)."""
    return build_minigolf(paper_field, gamma=0.9, seed=0)


@pytest.fixture(scope="session")
def fast_results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The fast presets of ``minigolf``, ``gridworld`` and ``surface``, run once per session through the CLI.

    Returns the scratch folder the runs were started in; the records are under
    ``results/<experiment>/runs.jsonl`` there. Tests must not change these files (copy first).
    """
    from tests.helpers_experiments import run_fast

    cwd = tmp_path_factory.mktemp("fast-runs")
    for experiment in ("minigolf", "gridworld", "surface"):
        run_fast(experiment, cwd / "results", cwd)
    return cwd
