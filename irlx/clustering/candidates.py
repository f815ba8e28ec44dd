"""The library as EM's hypothesis space (docs/clustering.md): each policy's ``Psi`` and likelihoods, computed once.

:class:`Candidates` holds, for every library policy, its per-state feature expectations
``Psi`` and the log-likelihood of every trajectory under the soft policy of its own weight
at each inverse temperature of ``BETA_GRID``, so that an M-step searches the whole library
with one product. It draws a cluster's policy by the epsilon-better search (Algorithm 1's
tests) or, in EM's exact phase, by exact solves (:meth:`Candidates.exact_fit`), and stores
the policies it adds in its library.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from irlx.clustering.boltzmann import (
    BETA_GRID,
    fit_scaled_weight,
    lookahead,
    observed_steps,
    policy_log_likelihoods,
    trajectory_log_likelihoods,
    trajectory_scores,
)
from irlx.library import Library, StrategyKey
from irlx.model import MDP
from irlx.planning import Evaluation, Solution, evaluate, optimal_policy
from irlx.projection import StrategyCounters, normalise
from irlx.transfer import epsilon_better_policy

#: Rounds of exact solve and fit per cluster and M-step of the exact phase (:meth:`Candidates.exact_fit`).
EXACT_ROUNDS = 8
#: Inverse temperatures along a fit's direction that the exact phase's fits also start from.
SPREAD_BETAS = (1e1, 1e3, 1e5)


@dataclass
class EMCounters(StrategyCounters):
    """What the M-steps cost: Algorithm 1's counters summed, feature expectations learned, policies evaluated."""

    learned: int = 0
    evaluations: int = 0


def mean_features(mdp: MDP, trajectories: np.ndarray) -> np.ndarray:
    """``(m, k)`` each trajectory's undiscounted mean feature vector: where it spends its time.

    What k-means starts each restart from: a strategy shows in where its trajectories go
    and stay, which the discounted sums, dominated by the first states, hide.
    """
    trajectories = np.asarray(trajectories)
    valid = trajectories >= 0
    totals = np.einsum("it,itk->ik", valid.astype(np.float64), mdp.features[np.maximum(trajectories, 0)])
    return totals / valid.sum(axis=1, keepdims=True)


class Candidates:
    """The library as EM's hypothesis space: each policy's ``Psi`` and log-likelihood table, computed once.

    ``tables[i, b, n]`` is trajectory ``n``'s log-likelihood under the soft policy of
    policy ``i``'s own weight at ``BETA_GRID[b]``, so an M-step's search over the whole
    library is one product with the responsibilities.
    """

    def __init__(self, mdp: MDP, trajectories: np.ndarray, library: Library, source: str | None,
                 mu_tol: float | None = None) -> None:
        self.mdp, self.source, self.counters, self.mu_tol = mdp, source, EMCounters(), mu_tol
        self.steps = steps = observed_steps(mdp, trajectories)
        self.library = library.tail(len(library))
        self.state_mu: list[np.ndarray] = []
        self.searched: list[np.ndarray] = []
        self.visits = mean_features(mdp, trajectories)
        self.tables = np.zeros((0, BETA_GRID.size, steps.n_trajectories))
        self.ids: dict[bytes, int] = {}
        self.extend(library)

    def extend(self, library: Library, state_mu: np.ndarray | None = None) -> None:
        """Take in the policies of ``library`` beyond those already known (ids stay those of ``library``).

        ``state_mu``, when given, is the last policy's ``Psi`` (just solved); the others are evaluated.
        """
        first = len(self.library)
        self.library = library
        tables = []
        for i in range(first, len(library)):
            if state_mu is not None and i == len(library) - 1:
                psi = state_mu
            else:
                psi = evaluate(self.mdp, library.policies[i], mu_tol=self.mu_tol).state_mu
                self.counters.evaluations += 1
            self.state_mu.append(psi)
            self.ids.setdefault(library.policies[i].tobytes(), i)
            ahead = lookahead(self.mdp, psi @ library.weights[i], self.steps)
            tables.append(trajectory_log_likelihoods(ahead, self.steps, BETA_GRID))
        if tables:
            self.tables = np.concatenate([self.tables, np.asarray(tables)])

    def add(self, policy: np.ndarray, w_hat: np.ndarray, mu: np.ndarray, state_mu: np.ndarray, *,
            origin: str, epsilon: float) -> int:
        """Store one solved policy (optimal for ``w_hat``) in the library; its id."""
        one = replace(self.library.tail(len(self.library)), policies=policy[None, :].astype(np.int64),
                      weights=w_hat[None, :], mu=mu[None, :], values=np.array([w_hat @ mu]),
                      epsilon=np.array([epsilon]), added_by=(StrategyKey(self.source, origin),),
                      iteration=np.zeros(1, dtype=np.int64), added_at=np.array([time.time()]))
        self.extend(self.library.with_policies(one), state_mu)
        self.counters.policies_added += 1
        return len(self.library) - 1

    def evaluation(self, policy_id: int) -> Evaluation:
        return Evaluation(self.library.policies[policy_id], self.state_mu[policy_id], self.library.mu[policy_id])

    def log_likelihoods(self, policy_id: int, scaled: np.ndarray) -> np.ndarray:
        """``(m,)`` every trajectory's log-likelihood under Boltzmann over ``Q^pi`` of ``scaled = beta w``."""
        return policy_log_likelihoods(self.mdp, self.state_mu[policy_id] @ scaled, self.steps)

    def scores(self, policy_id: int, scaled: np.ndarray) -> np.ndarray:
        """``(m, k)`` every trajectory's gradient of its log-likelihood in ``beta w`` (:func:`trajectory_scores`)."""
        features = lookahead(self.mdp, self.state_mu[policy_id], self.steps)
        return trajectory_scores(features, self.steps.log_transition, self.steps.counts, scaled)

    def table_best(self, responsibility: np.ndarray, count: int = 1) -> list[tuple[int, np.ndarray]]:
        """The ``count`` library policies of the highest ``sum_n r_n log p(tau_n)`` at their own weights.

        Each comes with ``beta w`` for its best ``beta`` of ``BETA_GRID``; best first.
        """
        scores = self.tables @ responsibility
        best_beta = np.argmax(scores, axis=1)
        order = np.argsort(-scores[np.arange(scores.shape[0]), best_beta], kind="stable")[:count]
        return [(int(i), BETA_GRID[best_beta[i]] * self.library.weights[i]) for i in order]

    def fit(self, policy_id: int, start: np.ndarray, step_weights: np.ndarray, steps: int, *,
            spread: bool = False) -> tuple[np.ndarray, float]:
        """The maximum-likelihood ``beta w`` for one policy's ``Q^pi`` (:func:`fit_scaled_weight`).

        With ``spread``, the ascent also starts from ``start``'s direction at each of
        ``SPREAD_BETAS`` and the best end is kept: for a fixed policy the likelihood is not
        concave in ``beta w`` and its ascents end on distinct maxima (docs/clustering.md).
        """
        return self._fit(self.state_mu[policy_id], start, step_weights, steps, spread=spread)

    def _fit(self, state_mu: np.ndarray, start: np.ndarray, step_weights: np.ndarray,
             steps: int, *, spread: bool = False) -> tuple[np.ndarray, float]:
        features = lookahead(self.mdp, state_mu, self.steps)
        starts = [np.asarray(start, dtype=np.float64)]
        direction = normalise(starts[0])
        if spread and direction is not None:
            starts.extend(beta * direction for beta in SPREAD_BETAS)
        fits = [fit_scaled_weight(features, self.steps.log_transition, step_weights, s, max_iter=steps)
                for s in starts]
        return max(fits, key=lambda fit: fit[1])

    def exact_fit(self, policy_id: int, scaled: np.ndarray, responsibility: np.ndarray, step_weights: np.ndarray,
                  *, transfer: bool, fit_steps: int, origin: str) -> tuple[Solution, np.ndarray, np.ndarray, float,
                                                                          int | None] | None:
        """From ``(policy_id, beta w)``: the optimal policy for the fitted weight, ``beta w`` fitted for it, again.

        Each round solves exactly for ``w = v / |v|_1`` (warm from the current policy; with
        ``transfer`` off cold, and every solution stored, as the no-transfer baseline stores
        every solve) and fits ``v`` for the solution's ``Q``, until the solution is the policy
        the weight was fitted for (a fixed point: the soft policy is Boltzmann over the optimal
        action values of its own reward) or ``EXACT_ROUNDS`` rounds. Returns the best round's
        solution, the weight it is optimal for, its ``v``, weighted log-likelihood and library
        id if stored; None if no round moved the policy.
        """
        current: Evaluation | Solution = self.evaluation(policy_id)
        best = None
        for _ in range(EXACT_ROUNDS):
            w_hat = normalise(scaled)
            if w_hat is None:
                break
            solution = optimal_policy(self.mdp, w_hat, start=current if transfer else None, mu_tol=self.mu_tol)
            self.counters.solves += 1
            stored = None if transfer else self.add(solution.policy, w_hat, solution.mu, solution.state_mu,
                                                    origin=origin, epsilon=float("nan"))
            if np.array_equal(solution.policy, current.policy):
                break
            scaled, _ = self._fit(solution.state_mu, scaled, step_weights, fit_steps, spread=True)
            value = float(responsibility @ policy_log_likelihoods(self.mdp, solution.state_mu @ scaled, self.steps))
            if best is None or value > best[3]:
                best = (solution, w_hat, scaled, value, stored)
            current = solution
        return best

    def adopt(self, solution: Solution, w_hat: np.ndarray, *, origin: str) -> int:
        """The id of a solved policy: the library's own if it holds the same actions, else newly stored.

        Stored with epsilon 0: it is optimal for ``w_hat``, so at least as good there as
        every library policy (Lemma 1's test at epsilon 0).
        """
        known = self.ids.get(solution.policy.tobytes())
        if known is not None:
            return known
        return self.add(solution.policy, w_hat, solution.mu, solution.state_mu, origin=origin, epsilon=0.0)

    def policy_for(self, w_hat: np.ndarray, *, epsilon: float, transfer: bool, origin: str) -> int:
        """The library's policy for ``w_hat``: drawn by the epsilon-better search, or a cold solve stored.

        A weight within eq. (10)'s radius of one searched before needs no new search: that
        search found the library's policy within epsilon of the optimum, and the library has
        only grown since, so ``pi_init`` (eq. 3) is drawn at once.
        """
        radius = epsilon * (1.0 - self.mdp.gamma) / np.sqrt(self.mdp.n_features)
        if transfer and self.searched and np.min(np.linalg.norm(np.asarray(self.searched) - w_hat, axis=1)) < radius:
            self.counters.skipped_distance += 1
            return int(np.argmax(self.library.mu @ w_hat))
        self.searched.append(w_hat)
        if transfer:
            found = StrategyCounters()
            init, solution = epsilon_better_policy(self.mdp, self.library.mu, self.library.weights, w_hat,
                                                   epsilon=epsilon, start=self.evaluation, counters=found,
                                                   mu_tol=self.mu_tol)
            add_counts(self.counters, found)
            if solution is None:
                return init
        else:
            solution = optimal_policy(self.mdp, w_hat, mu_tol=self.mu_tol)
            self.counters.solves += 1
        return self.add(solution.policy, w_hat, solution.mu, solution.state_mu, origin=origin,
                        epsilon=epsilon if transfer else float("nan"))


def add_counts(counters: EMCounters, learned: StrategyCounters) -> None:
    for name in ("solves", "skipped_distance", "skipped_lp", "discarded", "policies_added"):
        setattr(counters, name, getattr(counters, name) + getattr(learned, name))
