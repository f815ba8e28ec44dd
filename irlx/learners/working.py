"""What every learner asks of the library while it learns (docs/algorithm.md, sections 4 and 9).

A learner sees the library through :class:`WorkingLibrary`: the stored policies' ``mu``
and unit-L1 weights, their cached evaluations (a free warm start), and ``add`` for a policy
it keeps. Its only question to the library is :func:`epsilon_better_policy`: for a unit-L1
weight, the library's best policy ``pi_init`` (eq. 3) and, only when the distance test
(eq. 10), the LP test (eq. 11) and Lemma 1 (eq. 4) allow, a new optimal policy
epsilon-better than it. Every learner stores the same thing: a deterministic policy optimal
for its unit-L1 weight, with its certified ``mu``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from irlx.hull import epsilon_better_possible
from irlx.library import Library
from irlx.model import MDP
from irlx.planning import Evaluation, Solution, evaluate, optimal_policy_above
from irlx.projection import NewPolicy, StrategyCounters

#: Rounding allowance on a searched upper bound, times the value scale ``1 / (1 - gamma)``.
BOUND_MARGIN = 1e-9
#: The searched bounds the LP test takes as rows beside the stored policies': those nearest the weight asked.
LP_BOUNDS = 10


class UpperBounds:
    """Certified upper bounds ``max_pi w_j^T mu_pi <= u_j`` that earlier searches proved, for unit-L1 ``w_j``.

    Every Lemma 1 search yields one (its Bellman bound when it stops early, else the optimum's
    value). They hold for every policy of the model, so any later question may use them: with
    ``mu`` in ``[0, upper]^k``, ``w^T mu <= u_j + upper sum_i max(0, w_i - w_ji)`` (docs/algorithm.md, section 4).
    """

    def __init__(self) -> None:
        self.weights: list[np.ndarray] = []
        self.values: list[float] = []

    def __len__(self) -> int:
        return len(self.values)

    def add(self, w: np.ndarray, value: float) -> None:
        self.weights.append(np.asarray(w, dtype=np.float64))
        self.values.append(float(value))

    def at(self, w_hat: np.ndarray, upper: float) -> np.ndarray:
        """Each bound carried to ``w_hat``: ``u_j + upper sum_i max(0, w_hat_i - w_ji)`` (plus the margin)."""
        gaps = np.clip(w_hat[None, :] - np.asarray(self.weights).reshape(-1, w_hat.shape[0]), 0.0, None).sum(axis=1)
        return np.asarray(self.values) + upper * (gaps + BOUND_MARGIN)

    def best(self, w_hat: np.ndarray, upper: float) -> float:
        """The least bound they give on ``max_pi w_hat^T mu_pi`` (infinite when there are none)."""
        return float(np.min(self.at(w_hat, upper))) if self.values else float("inf")

    def nearest(self, w_hat: np.ndarray, upper: float, count: int) -> np.ndarray:
        """The indices of the ``count`` bounds that carry to the least at ``w_hat``."""
        carried = self.at(w_hat, upper)
        return np.argsort(carried, kind="stable")[:count]


class WorkingLibrary:
    """The library being grown during one run: arrays appended in place, evaluations cached.

    The cached :class:`Evaluation` of a policy (its per-state feature expectations) makes
    a warm start from it free: ``V = Psi w`` for any new weight.
    """

    def __init__(self, library: Library, mu_tol: float | None = None) -> None:
        self.base, self.mu_tol = library, mu_tol
        self.policies = list(library.policies)
        self.weights = list(library.weights)
        self.mu = list(library.mu)
        self.new: list[NewPolicy] = []
        self.evaluations: dict[int, Evaluation] = {}
        self.bounds = UpperBounds()

    def __len__(self) -> int:
        return len(self.policies)

    def mus(self) -> np.ndarray:
        return np.asarray(self.mu).reshape(len(self), -1)

    def weight_matrix(self) -> np.ndarray:
        return np.asarray(self.weights).reshape(len(self), -1)

    def add(self, new: NewPolicy, evaluation: Evaluation | None = None) -> int:
        self.policies.append(new.policy)
        self.weights.append(new.weight)
        self.mu.append(new.mu)
        self.new.append(new)
        index = len(self) - 1
        if evaluation is not None:
            self.evaluations[index] = evaluation
        return index

    def evaluation(self, mdp: MDP, index: int) -> Evaluation:
        if index not in self.evaluations:
            self.evaluations[index] = evaluate(mdp, self.policies[index], mu_tol=self.mu_tol)
        return self.evaluations[index]

    def epsilon_better(self, mdp: MDP, w_hat: np.ndarray, *, epsilon: float, counters: StrategyCounters,
                       solver_tol: float) -> tuple[int, Solution | None]:
        """:func:`epsilon_better_policy` over this library: its ``mu`` and weights, its cached evaluations as
        warm starts, the upper bounds this run's searches proved, and its tolerance."""
        return epsilon_better_policy(mdp, self.mus(), self.weight_matrix(), w_hat, epsilon=epsilon,
                                     start=lambda i: self.evaluation(mdp, i), counters=counters, bounds=self.bounds,
                                     solver_tol=solver_tol, mu_tol=self.mu_tol)

    def result(self) -> Library:
        if not self.new:
            return self.base
        n = self.base.n_states
        k = self.base.n_features
        added = Library(
            name=self.base.name,
            fingerprint=self.base.fingerprint,
            n_states=n,
            n_features=k,
            policies=np.asarray([p.policy for p in self.new], dtype=np.int64).reshape(-1, n),
            weights=np.asarray([p.weight for p in self.new]).reshape(-1, k),
            mu=np.asarray([p.mu for p in self.new]).reshape(-1, k),
            values=np.asarray([p.weight @ p.mu for p in self.new]),
            epsilon=np.asarray([p.epsilon for p in self.new]),
            added_by=tuple(p.added_by for p in self.new),
            iteration=np.asarray([p.iteration for p in self.new], dtype=np.int64),
            added_at=np.asarray([p.added_at for p in self.new]),
        )
        return self.base.with_policies(added)


def epsilon_better_policy(
    mdp: MDP,
    mus: np.ndarray,
    weights: np.ndarray,
    w_hat: np.ndarray,
    *,
    epsilon: float,
    start: Callable[[int], Evaluation],
    counters: StrategyCounters,
    solver_tol: float = 1e-8,
    bounds: UpperBounds | None = None,
    mu_tol: float | None = None,
) -> tuple[int, Solution | None]:
    """Steps 2a and 2b of Algorithm 1 for one unit-L1 weight: ``pi_init`` and, if one exists, a better policy.

    ``pi_init = argmax_i w_hat^T mu_i`` (eq. 3, ties to the lowest id) over the library's
    ``(T, k)`` ``mus`` and ``weights``. The distance test (eq. 10) and the LP test (eq. 11)
    decide, in that order, whether an epsilon-better policy can exist; only then is the
    optimal policy solved, warm-started from ``start(init)``, and returned if it is
    epsilon-better than ``pi_init`` (Lemma 1, eq. 4), else None. ``counters`` records which
    test ended the search, the solve, the certified bounds of the ``mu`` compared, and a discard.
    Whatever the answer, the policy returned (the new one, else ``pi_init``) is within
    ``epsilon`` of optimal at ``w_hat``: the guarantee MWAL and LPAL build on (section 9).
    With ``bounds`` (the upper bounds earlier searches proved) the LP test also has their rows
    ``w_j^T mu <= u_j``, after the one-row check :meth:`UpperBounds.best`; the search's own bound joins them.
    """
    upper = 1.0 / (1.0 - mdp.gamma)
    radius = epsilon * (1.0 - mdp.gamma) / np.sqrt(mdp.n_features)  # eq. (10)
    init = int(np.argmax(mus @ w_hat))
    floor = float(w_hat @ mus[init]) + epsilon
    if np.min(np.linalg.norm(weights - w_hat, axis=1)) < radius:
        counters.skipped_distance += 1
        return init, None
    if bounds is not None and bounds.best(w_hat, upper) < floor:
        counters.skipped_lp += 1
        return init, None
    rows_w, rows_mu, slack = weights, mus, None
    if bounds is not None and len(bounds):  # the nearest bounds' rows as stored rows: mu_j = 0, slack u_j
        near = bounds.nearest(w_hat, upper, LP_BOUNDS)
        rows_w = np.vstack([weights, np.asarray(bounds.weights)[near]])
        rows_mu = np.vstack([mus, np.zeros((len(near), mus.shape[1]))])
        slack = np.concatenate([np.zeros(len(mus)), np.asarray(bounds.values)[near] + BOUND_MARGIN * upper])
    if not epsilon_better_possible(w_hat, mus[init], rows_w, rows_mu, epsilon, upper, slack=slack):
        counters.skipped_lp += 1
        return init, None
    # Lemma 1 (eq. 4): keep the optimal policy only if epsilon-better than pi_init; the solver
    # stops early, with None, once its upper bound proves that no policy can be
    start_evaluation = start(init)
    proved: list[float] = []
    solution = optimal_policy_above(mdp, w_hat, floor, start=start_evaluation, tol=solver_tol, upper=proved,
                                    mu_tol=mu_tol)
    if bounds is not None:
        bounds.add(w_hat, proved[0])
    counters.solves += 1
    counters.certified(start_evaluation.mu_bound)
    if solution is not None:
        counters.certified(solution.mu_bound)
    if solution is not None and w_hat @ (solution.mu - mus[init]) >= epsilon:
        return init, solution
    counters.discarded += 1
    return init, None
