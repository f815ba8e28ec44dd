"""Abbeel & Ng's projection learner, with the paper's transfer (Algorithm 1) and without (docs/algorithm.md, 3-4)."""

from __future__ import annotations

import numpy as np

from irlx.hull import closest_point
from irlx.learners import Learner, Run, Settings
from irlx.learners.working import WorkingLibrary, epsilon_better_policy
from irlx.library import StrategyKey
from irlx.model import MDP
from irlx.planning import optimal_policy
from irlx.projection import NewPolicy, StrategyCounters, learn_from_scratch, next_weight, normalise, project


def with_transfer(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings) -> Run:
    """Algorithm 1 for one strategy, growing ``work`` in place."""
    epsilon, tol, solver_tol, progress = settings.epsilon, settings.tol, settings.solver_tol, settings.progress
    counters = StrategyCounters()
    k = mdp.n_features
    if not len(work):
        # step 1: an empty library starts from the optimal policy of a random unit-L1 weight
        w0 = normalise(settings.rng.uniform(-1.0, 1.0, size=k))
        assert w0 is not None
        solution = optimal_policy(mdp, w0, tol=solver_tol, mu_tol=settings.mu_tol)
        work.add(NewPolicy(solution.policy, w0, solution.mu, key, 0, epsilon), solution.evaluation())
        counters.iterations += 1
        counters.solves += 1
        counters.policies_added += 1
        counters.certified(solution.mu_bound)
    mu_bar = closest_point(work.mus(), mu_expert).mu
    w = mu_expert - mu_bar
    counters.status = "max_iter"
    # the initial solve of an empty library is this strategy's first iteration, as in the baseline
    for iteration in range(1, settings.max_iter + 1 - counters.iterations):
        if np.linalg.norm(w) <= tol:
            counters.status = "matched"
            break
        w_hat = normalise(w)
        assert w_hat is not None
        counters.iterations += 1
        init, solution = epsilon_better_policy(mdp, work.mus(), work.weight_matrix(), w_hat, epsilon=epsilon,
                                               start=lambda i: work.evaluation(mdp, i), counters=counters,
                                               solver_tol=solver_tol, mu_tol=settings.mu_tol)
        mu_new = work.mu[init]
        if solution is not None:
            work.add(NewPolicy(solution.policy, w_hat, solution.mu, key, iteration, epsilon), solution.evaluation())
            counters.policies_added += 1
            mu_new = solution.mu
        if settings.step == "hull":
            moved = closest_point(work.mus(), mu_expert).mu
        else:
            moved = project(mu_bar, mu_new, mu_expert)
        w_new = next_weight(moved, w, mu_expert, counters, key, iteration, progress)
        if w_new is None:
            break
        mu_bar, w = moved, w_new
    else:
        if np.linalg.norm(w) <= tol:
            counters.status = "matched"
    return Run(counters)


def from_scratch(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings) -> Run:
    """The paper's baseline (section 3): projection from a random ``pi_0``, every solved policy stored."""
    kept, counters = learn_from_scratch(mdp, key, mu_expert, tol=settings.tol, max_iter=settings.max_iter,
                                        rng=settings.rng, solver_tol=settings.solver_tol, progress=settings.progress,
                                        mu_tol=settings.mu_tol)
    for new in kept:
        work.add(new)
    return Run(counters)


LEARNER = Learner("projection", "l2", with_transfer, from_scratch, options=frozenset({"step"}))
