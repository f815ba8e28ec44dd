"""Shared helpers of the learning tests: tiny random MDPs solved by brute force.

Every answer here is computed independently of irlx's solvers: dense numpy solves
over every deterministic policy of a model small enough to enumerate.
"""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from irlx.library import Expert, StrategyKey
from irlx.model import MDP

REPO_ROOT = Path(__file__).resolve().parent.parent


def experts(named: object, source: str = "test") -> list[Expert]:
    """``(name, mu)`` pairs (or a ``{name: mu}`` mapping) as the learner's experts, all from ``source``."""
    pairs = named.items() if isinstance(named, dict) else named
    return [Expert(StrategyKey(source, name), np.asarray(mu)) for name, mu in pairs]


def tiny_mdp(seed: int, *, states: int = 5, actions: int = 3, features: int = 2, gamma: float = 0.9) -> MDP:
    """A random dense MDP: rows drawn from a Dirichlet, features uniform in [0, 1], alpha random."""
    rng = np.random.default_rng(seed)
    P = rng.dirichlet(np.full(states, 0.5), size=(actions, states))
    phi = rng.uniform(0.0, 1.0, size=(states, features))
    alpha = rng.dirichlet(np.ones(states))
    return MDP.from_arrays(P, phi, alpha, gamma, kind="tiny")


def dense_transitions(mdp: MDP) -> np.ndarray:
    """``P[a, s, s']`` as a dense array (tiny models only)."""
    return mdp.transitions.toarray().reshape(mdp.n_actions, mdp.n_states, mdp.n_states)


def dense_mu(mdp: MDP, policy: np.ndarray) -> np.ndarray:
    """Exact ``mu_pi = Phi^T d`` with ``(I - gamma P_pi)^T d = alpha``, one dense solve."""
    P = dense_transitions(mdp)
    P_pi = P[np.asarray(policy), np.arange(mdp.n_states)]
    d = np.linalg.solve((np.eye(mdp.n_states) - mdp.gamma * P_pi).T, mdp.alpha)
    return mdp.features.T @ d


@dataclass(frozen=True)
class BruteForce:
    """Every deterministic policy of a tiny model with its exact feature expectation."""

    policies: np.ndarray  # (M^N, N)
    mus: np.ndarray  # (M^N, k)

    def best_value(self, w: np.ndarray) -> float:
        return float((self.mus @ w).max())

    def optimal_mus(self, w: np.ndarray, atol: float = 1e-12) -> np.ndarray:
        values = self.mus @ w
        return self.mus[values >= values.max() - atol]


def brute_force(mdp: MDP) -> BruteForce:
    """All ``M^N`` deterministic policies, each evaluated by a dense solve."""
    policies = np.array(list(itertools.product(range(mdp.n_actions), repeat=mdp.n_states)), dtype=np.int64)
    return BruteForce(policies, np.array([dense_mu(mdp, p) for p in policies]))


def hull_vertices(brute: BruteForce, rng: np.random.Generator, count: int = 60) -> np.ndarray:
    """Feature expectations of policies optimal for random weights: points spanning the achievable hull."""
    k = brute.mus.shape[1]
    found = [brute.optimal_mus(w)[0] for w in rng.uniform(-1.0, 1.0, size=(count, k))]
    return np.unique(np.round(np.array(found), 12), axis=0)


def random_inside(vertices: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` random convex combinations of the rows of ``vertices``."""
    return rng.dirichlet(np.ones(vertices.shape[0]), size=n) @ vertices


def run_cli(args: list[str], store: Path, *, check: bool = True, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python -m irlx ARGS --store STORE`` in a child process with the repository on its path."""
    return subprocess.run(cli_command(args, store), env=cli_env(), capture_output=True, text=True, timeout=timeout,
                          check=check)


def cli_command(args: list[str], store: Path) -> list[str]:
    return [sys.executable, "-m", "irlx", *args, "--store", str(store)]


def cli_env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.pop("IRLX_STORE", None)
    return env


def mu_arg(mu: np.ndarray) -> str:
    """A ``--mu`` value that round-trips the floats exactly."""
    return ",".join(repr(float(x)) for x in mu)
