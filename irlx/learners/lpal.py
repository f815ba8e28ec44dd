"""LPAL (Syed, Bowling & Schapire 2008) by column generation over the library (docs/algorithm.md, section 9).

LPAL's answer is the policy whose feature expectations are closest to ``mu_E`` in the sup
norm. The occupancy polytope is the hull of the deterministic policies' occupancies, so
this is the sup-norm closest point of the hull of every deterministic policy's ``mu``: the
master LP (:func:`irlx.hull.closest_point_sup`) over the stored policies' ``mu``, one column
each, and a pricing step, the optimal policy for the master's dual weight, that adds a column
while one has negative reduced cost. With transfer the columns are the whole library and the
pricing goes through its epsilon-better tests, so the optimum is reached within epsilon.
"""

from __future__ import annotations

import numpy as np

from irlx.hull import closest_point_sup
from irlx.learners.protocol import Learner, Run, Settings
from irlx.learners.working import WorkingLibrary
from irlx.library import StrategyKey
from irlx.model import MDP
from irlx.planning import occupancy, optimal_policy
from irlx.projection import NewPolicy, StrategyCounters, normalise

#: A priced column must beat the master's bound by this much (times the value scale ``1/(1-gamma)``):
#: the exact solver's optimality is certified to a tie width of 1e-10 of it (docs/algorithm.md, section 5).
PRICING_TOL = 1e-9


def column_generation(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings, *,
                      transfer: bool) -> Run:
    """Master LP and pricing until no column has negative reduced cost, the error is within tol, or max_iter.

    Without transfer the columns are this strategy's own policies, from the optimal policy of
    a random unit-L1 weight, each priced cold and exactly; with transfer, the whole library.
    """
    counters = StrategyCounters()
    epsilon = settings.epsilon if transfer else float("nan")
    first = 0 if transfer else len(work)
    if not transfer or not len(work):
        w0 = normalise(settings.rng.uniform(-1.0, 1.0, size=mdp.n_features))
        assert w0 is not None
        solution = optimal_policy(mdp, w0, tol=settings.solver_tol, mu_tol=settings.mu_tol)
        work.add(NewPolicy(solution.policy, w0, solution.mu, key, 0, epsilon), solution.evaluation())
        counters.iterations = counters.solves = counters.policies_added = 1
        counters.certified(solution.mu_bound)
    counters.status = "max_iter"
    while True:
        master = closest_point_sup(work.mus()[first:], mu_expert)
        if settings.progress is not None:
            settings.progress(key, counters.iterations, master.point.error)
        w_hat = normalise(master.weight)
        if master.point.error <= settings.tol or w_hat is None:
            counters.status = "matched"
            break
        if counters.iterations >= settings.max_iter:
            break
        counters.iterations += 1
        if transfer:
            _, found = work.epsilon_better(mdp, w_hat, epsilon=epsilon, counters=counters,
                                           solver_tol=settings.solver_tol)
        else:
            found = optimal_policy(mdp, w_hat, tol=settings.solver_tol, mu_tol=settings.mu_tol)
            counters.solves += 1
            counters.certified(found.mu_bound)
            bound = master.bound / float(np.abs(master.weight).sum())
            if w_hat @ found.mu <= bound + PRICING_TOL / (1.0 - mdp.gamma):
                counters.discarded += 1  # solved, no negative reduced cost: not kept
                found = None
        if found is None:
            counters.status = "optimal"  # no column with negative reduced cost (with transfer: within epsilon)
            break
        work.add(NewPolicy(found.policy, w_hat, found.mu, key, counters.iterations - 1, epsilon), found.evaluation())
        counters.policies_added += 1
    return Run(counters)


def stationary_policy(mdp: MDP, policies: np.ndarray, mixture: np.ndarray) -> np.ndarray:
    """One stationary policy with the mixture's occupancy: ``pi(a|s) ~ sum_i lambda_i d_i(s) [pi_i(s) = a]``.

    ``policies`` is ``(p, N)`` deterministic policies and ``mixture`` their weights; the
    result is ``(N, M)``, each row a distribution. Its discounted occupancy is
    ``sum_i lambda_i d_i`` (occupancy averaging), so its ``mu`` is the mixture's; a state no
    component visits gets the first component's action.
    """
    n, m = mdp.n_states, mdp.n_actions
    mass = np.zeros((n, m))
    states = np.arange(n)
    for policy, share in zip(np.asarray(policies), np.asarray(mixture), strict=True):
        np.add.at(mass, (states, policy), share * occupancy(mdp, policy))
    total = mass.sum(axis=1)
    unvisited = total <= 0.0
    mass[unvisited, np.asarray(policies)[0][unvisited]] = 1.0
    return mass / mass.sum(axis=1, keepdims=True)


def with_transfer(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings) -> Run:
    """LPAL whose columns are the whole library and whose pricing goes through its epsilon-better tests."""
    return column_generation(mdp, work, key, mu_expert, settings, transfer=True)


def from_scratch(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings) -> Run:
    """LPAL from a random column, exact cold pricing, every improving column stored."""
    return column_generation(mdp, work, key, mu_expert, settings, transfer=False)


LEARNER = Learner("lpal", "sup", with_transfer, from_scratch)
