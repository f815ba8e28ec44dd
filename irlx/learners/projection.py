"""Abbeel & Ng's projection learner, with the paper's transfer (Algorithm 1) and without (docs/algorithm.md, 3-4)."""

from __future__ import annotations

import numpy as np

from irlx.hull import closest_point
from irlx.learners.protocol import Learner, Run, Settings
from irlx.learners.working import WorkingLibrary
from irlx.library import StrategyKey
from irlx.model import MDP
from irlx.projection import NewPolicy, StrategyCounters, learn_from_scratch, project, projection_loop, random_start


def with_transfer(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings) -> Run:
    """Algorithm 1 for one strategy, growing ``work`` in place."""
    epsilon, solver_tol = settings.epsilon, settings.solver_tol
    counters = StrategyCounters()
    if not len(work):
        # step 1: an empty library starts from the optimal policy of a random unit-L1 weight, the
        # strategy's first iteration (as in the baseline)
        w0, solution = random_start(mdp, settings.rng, counters, solver_tol, settings.mu_tol)
        work.add(NewPolicy(solution.policy, w0, solution.mu, key, 0, epsilon), solution.evaluation())

    def transfer_step(w_hat: np.ndarray, iteration: int, mu_bar: np.ndarray) -> np.ndarray | None:
        init, solution = work.epsilon_better(mdp, w_hat, epsilon=epsilon, counters=counters, solver_tol=solver_tol)
        mu_new = work.mu[init]
        if solution is not None:
            work.add(NewPolicy(solution.policy, w_hat, solution.mu, key, iteration, epsilon), solution.evaluation())
            counters.policies_added += 1
            mu_new = solution.mu
        if settings.step == "hull":
            return closest_point(work.mus(), mu_expert).mu
        return project(mu_bar, mu_new, mu_expert)

    projection_loop(closest_point(work.mus(), mu_expert).mu, mu_expert, transfer_step, counters, key=key,
                    tol=settings.tol, max_iter=settings.max_iter, progress=settings.progress)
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
