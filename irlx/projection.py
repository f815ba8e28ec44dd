"""Abbeel & Ng's projection algorithm for one strategy, and the paper's no-transfer baseline.

docs/algorithm.md, section 3. For expert feature expectation ``mu_E`` the learner keeps a point
``mu_bar`` of the hull of the policies it has seen, solves for the optimal policy of the
reward ``w = mu_E - mu_bar`` (L1-normalised, section 2), and projects ``mu_E`` onto the
segment from ``mu_bar`` to the new policy's ``mu`` (Algorithm 1, line 18).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from irlx.library import StrategyKey
from irlx.model import MDP
from irlx.planning import Solution, optimal_policy

#: ``||w_new - w||_2`` at or below which the weight counts as unchanged (stalled).
STALL_TOL = 1e-12
#: ``d^T d`` at or below which the projection direction counts as zero.
DIRECTION_TOL = 1e-24


@dataclass
class StrategyCounters:
    """What one strategy's learning did: the figures that make transfer visible (docs/algorithm.md, section 4)."""

    iterations: int = 0
    solves: int = 0
    skipped_distance: int = 0
    skipped_lp: int = 0
    discarded: int = 0
    policies_added: int = 0
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    status: str = "running"
    #: the largest certified relative error bound of any mu computed for this strategy (docs/planning.md)
    mu_bound: float = 0.0

    def certified(self, bound: float) -> None:
        """Count one more certified mu's bound."""
        self.mu_bound = max(self.mu_bound, float(bound))


@dataclass(frozen=True)
class NewPolicy:
    """A policy a learner computed and keeps: optimal for its normalised weight."""

    policy: np.ndarray
    weight: np.ndarray
    mu: np.ndarray
    added_by: StrategyKey
    iteration: int
    epsilon: float
    added_at: float = field(default_factory=time.time)


#: Called after every iteration with (the strategy's key, iteration, current error ||w||_2).
Progress = Callable[[StrategyKey, int, float], None]


def normalise(w: np.ndarray) -> np.ndarray | None:
    """``w / ||w||_1`` (section 2), or None for the zero vector (the expert is matched)."""
    scale = np.abs(w).sum()
    return None if scale == 0 else w / scale


def project(mu_bar: np.ndarray, mu_new: np.ndarray, mu_expert: np.ndarray) -> np.ndarray | None:
    """Step 4: ``mu_bar`` moved towards ``mu_new`` by the clipped projection of ``mu_E``; None if ``d = 0``."""
    d = mu_new - mu_bar
    dd = float(d @ d)
    if dd <= DIRECTION_TOL:
        return None
    step = float(np.clip(d @ (mu_expert - mu_bar) / dd, 0.0, 1.0))
    return mu_bar + step * d


#: One iteration's step: ``(w_hat, iteration, mu_bar) ->`` the moved ``mu_bar``, None when no direction is left.
Step = Callable[[np.ndarray, int, np.ndarray], "np.ndarray | None"]


def random_start(mdp: MDP, rng: np.random.Generator, counters: StrategyCounters, solver_tol: float,
                 mu_tol: float | None = None) -> tuple[np.ndarray, Solution]:
    """``pi_0``: the optimal policy of a random unit-L1 weight, one cold solve counted as iteration 1."""
    w_0 = normalise(rng.uniform(-1.0, 1.0, size=mdp.n_features))
    assert w_0 is not None
    solution = optimal_policy(mdp, w_0, tol=solver_tol, mu_tol=mu_tol)
    counters.iterations += 1
    counters.solves += 1
    counters.policies_added += 1
    counters.certified(solution.mu_bound)
    return w_0, solution


def projection_loop(mu_bar: np.ndarray, mu_expert: np.ndarray, step: Step, counters: StrategyCounters, *,
                    key: StrategyKey, tol: float, max_iter: int, progress: Progress | None = None) -> None:
    """Steps 2 to 5 from ``mu_bar``: ``w = mu_E - mu_bar`` until matched, stalled or ``max_iter`` iterations.

    The baseline and the transfer differ only in ``step``: how an iteration gets its policy
    for ``w_hat`` (a cold solve, or the library's epsilon-better search) and moves ``mu_bar``
    (the projection of step 4, or the hull step). Iterations already in ``counters`` (a
    start's solve) count towards ``max_iter``; ``counters.status`` says how the loop ended.
    """
    w = mu_expert - mu_bar
    counters.status = "max_iter"
    for iteration in range(1, max_iter + 1 - counters.iterations):
        if np.linalg.norm(w) <= tol:
            counters.status = "matched"
            return
        w_hat = normalise(w)
        assert w_hat is not None  # ||w|| > tol >= 0
        counters.iterations += 1
        moved = step(w_hat, iteration, mu_bar)
        w_new = next_weight(moved, w, mu_expert, counters, key, iteration, progress)
        if w_new is None or moved is None:  # stalled (a None move gives no new weight)
            return
        mu_bar, w = moved, w_new
    if np.linalg.norm(w) <= tol:
        counters.status = "matched"


def learn_from_scratch(
    mdp: MDP,
    key: StrategyKey,
    mu_expert: np.ndarray,
    *,
    tol: float,
    max_iter: int,
    rng: np.random.Generator,
    solver_tol: float = 1e-8,
    progress: Progress | None = None,
    mu_tol: float | None = None,
) -> tuple[list[NewPolicy], StrategyCounters]:
    """The no-transfer baseline: projection from a random ``pi_0``, cold solves, every solved policy kept.

    ``pi_0`` is the optimal policy of a random unit-L1 weight (one cold solve, counted as
    iteration 1) and is kept with the others: ``mu_bar`` is a convex combination of
    ``mu_0, mu_1, ...``, so only when every one of them is stored can the strategy's
    mixture (eq. 2 over its own policies) reach the point the projection matched; a
    uniformly random ``pi_0`` is optimal for no weight, so it could not be stored and the
    mixture could miss that point by up to ``||mu_E - mu_1||``. A strategy that never
    converges adds exactly ``max_iter`` policies (Table I).
    """
    counters = StrategyCounters()
    w_0, first = random_start(mdp, rng, counters, solver_tol, mu_tol)
    kept: list[NewPolicy] = [NewPolicy(first.policy, w_0, first.mu, key, 0, float("nan"))]

    def cold_step(w_hat: np.ndarray, iteration: int, mu_bar: np.ndarray) -> np.ndarray | None:
        solution = optimal_policy(mdp, w_hat, tol=solver_tol, mu_tol=mu_tol)
        counters.solves += 1
        counters.certified(solution.mu_bound)
        kept.append(NewPolicy(solution.policy, w_hat, solution.mu, key, iteration, float("nan")))
        counters.policies_added += 1
        return project(mu_bar, solution.mu, mu_expert)

    projection_loop(first.mu, mu_expert, cold_step, counters, key=key, tol=tol, max_iter=max_iter, progress=progress)
    return kept, counters


def next_weight(
    mu_bar: np.ndarray | None,
    w: np.ndarray,
    mu_expert: np.ndarray,
    counters: StrategyCounters,
    key: StrategyKey,
    iteration: int,
    progress: Progress | None,
) -> np.ndarray | None:
    """Step 5 after a projection to ``mu_bar``: the new ``w = mu_E - mu_bar``, or None when stalled.

    Stalled means no projection direction (``mu_bar`` is None) or a weight that no longer
    changes; ``counters.status`` says so.
    """
    if mu_bar is None:
        counters.status = "stalled"
        return None
    w_new = mu_expert - mu_bar
    if progress is not None:
        progress(key, iteration, float(np.linalg.norm(w_new)))
    if np.linalg.norm(w_new - w) <= STALL_TOL:
        counters.status = "stalled"
        return None
    return w_new
