"""Learning many strategies with transfer: Algorithm 1 of the paper (docs/algorithm.md, section 4).

Each strategy starts from the point of the library's hull closest to it (eq. 2). Every
projection iteration takes ``pi_init``, the library's best policy for the current
weight (eq. 3), and stores a new policy only when it passes, in order, the distance test
(eq. 10), the LP test (eq. 11) and, after a solve warm-started from ``pi_init``, Lemma 1
(eq. 4). :func:`learn_strategies` runs this, or the no-transfer baseline, over a list of
strategies and returns the grown library with a report; it never touches the disk.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from irlx.errors import IrlxError
from irlx.hull import HullPoint, closest_point, epsilon_better_possible
from irlx.library import Expert, LearnedStrategy, Library, StrategyKey
from irlx.model import MDP
from irlx.planning import Evaluation, Solution, evaluate, optimal_policy, optimal_policy_above
from irlx.projection import (
    NewPolicy,
    Progress,
    StrategyCounters,
    learn_from_scratch,
    next_weight,
    normalise,
    project,
)
from irlx.streams import LEARNER, Seed, stream

DEFAULT_EPSILON = 0.1
DEFAULT_MAX_ITER = 50
DEFAULT_TOL = 1e-3


@dataclass(frozen=True, eq=False)
class StrategyResult:
    """One strategy learned or matched: eq. (2)'s mixture over the library for its expert.

    ``counters`` say what learning it did (``None`` for a match); ``empirical_mu`` and
    ``empirical_error`` are those of executing the mixture (a match with rollouts; else ``None``).
    """

    key: StrategyKey
    expert_mu: np.ndarray
    point: HullPoint
    counters: StrategyCounters | None = None
    empirical_mu: np.ndarray | None = None
    empirical_error: float | None = None
    #: a match's empirical error for a perfect learner with the same sample sizes (irlx.noise)
    noise_floor: float | None = None

    def as_json(self) -> dict[str, object]:
        """The strategy as ``learn --json`` and ``match --json`` print it (docs/cli.md)."""
        doc: dict[str, object] = {
            "name": self.key.name,
            "source": self.key.source,
            "qualified_name": self.key.qualified_name,
            "error": self.point.error,
            "policy_ids": self.point.policy_ids.tolist(),
            "lambda": self.point.mixture.tolist(),
            "mu": self.point.mu.tolist(),
            "empirical_error": self.empirical_error,
        }
        if self.counters is None:
            doc["noise_floor"] = self.noise_floor
        else:
            c = self.counters
            doc |= {
                "status": c.status,
                "iterations": c.iterations,
                "solves": c.solves,
                "skipped_distance": c.skipped_distance,
                "skipped_lp": c.skipped_lp,
                "discarded": c.discarded,
                "policies_added": c.policies_added,
                "seconds": c.seconds,
                "cpu_seconds": c.cpu_seconds,
                "mu_bound": c.mu_bound,
            }
        return doc


@dataclass(frozen=True, eq=False)
class LearnOutcome:
    """What learning did: the library after it, the ids it added, and a result per strategy.

    ``epsilon`` is ``None`` for the no-transfer baseline; ``mdp_name`` is the stored model's
    name where the library is a stored one (``irlx.api.learn``).
    """

    library: Library
    added_ids: list[int]
    strategies: list[StrategyResult]
    epsilon: float | None
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    mdp_name: str | None = None

    def as_json(self) -> dict[str, object]:
        """The outcome as ``learn --json`` prints it (docs/cli.md)."""
        return {
            "mdp": self.mdp_name,
            "library": self.library.name,
            "epsilon": self.epsilon,
            "policies": len(self.library),
            "added_ids": self.added_ids,
            "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "mu_bound": max((s.counters.mu_bound for s in self.strategies if s.counters is not None), default=0.0),
            "strategies": [s.as_json() for s in self.strategies],
        }


class _WorkingLibrary:
    """The library being grown during one run: arrays appended in place, evaluations cached.

    The cached :class:`Evaluation` of a policy (its per-state feature expectations) makes
    a warm start from it free: ``V = Psi w`` for any new weight.
    """

    def __init__(self, library: Library) -> None:
        self.base = library
        self.policies = list(library.policies)
        self.weights = list(library.weights)
        self.mu = list(library.mu)
        self.new: list[NewPolicy] = []
        self.evaluations: dict[int, Evaluation] = {}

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
            self.evaluations[index] = evaluate(mdp, self.policies[index])
        return self.evaluations[index]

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


def learn_strategies(
    mdp: MDP,
    experts: Sequence[Expert],
    library: Library,
    *,
    epsilon: float = DEFAULT_EPSILON,
    transfer: bool = True,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = DEFAULT_TOL,
    seed: Seed = 0,
    relearn: bool = False,
    solver_tol: float = 1e-8,
    progress: Progress | None = None,
    step: str = "segment",
) -> LearnOutcome:
    """Learn each expert ``(key, mu_E)`` in turn into ``library`` (Algorithm 1, or the baseline).

    A strategy the library records under the expert's key with the same expert ``mu`` is
    reused, not relearned (no solve), unless ``relearn``. ``step="segment"`` projects as Algorithm 1
    (line 18); ``step="hull"`` moves to the closest point of the grown library's hull
    (eq. 2) after every iteration, so the strategy ends as soon as the tests find nothing
    epsilon-better, instead of zigzagging between library points. With ``transfer=False`` every strategy runs
    the projection algorithm from scratch and every solved policy is stored. The random
    choices (the first weight, the baseline's ``pi_0``) come from ``seed``'s learner stream
    (:mod:`irlx.streams`), never from the streams that drew the demonstrations.
    """
    library.check_model(mdp)
    if transfer and not 0 < epsilon < math.inf:  # an infinite epsilon would be recorded as no epsilon (null)
        raise IrlxError(f"epsilon must be positive and finite, got {epsilon}")
    if max_iter < 1:
        raise IrlxError(f"max-iter must be at least 1, got {max_iter}")
    if step not in ("segment", "hull"):
        raise IrlxError(f"step must be 'segment' or 'hull', got {step!r}")
    if not tol >= 0:
        raise IrlxError(f"tol must be non-negative, got {tol}")
    checked = [Expert(key, library.check_mu(mu, f"expert mu of {key.name!r}")) for key, mu in experts]
    began, cpu_began = time.perf_counter(), time.process_time()
    rng = stream(seed, LEARNER)
    work = _WorkingLibrary(library)
    reports: list[StrategyResult] = []
    for expert in checked:
        key, mu_expert = expert
        known = library.learned(expert)
        if not relearn and known is not None and np.array_equal(known.expert_mu, mu_expert) and len(work):
            counters = StrategyCounters(status="reused")
            reports.append(StrategyResult(key, mu_expert, closest_point(work.mus(), mu_expert), counters))
            continue
        wall, cpu = time.perf_counter(), time.process_time()
        if transfer:
            counters = _learn_one(mdp, work, key, mu_expert, epsilon=epsilon, max_iter=max_iter, tol=tol,
                                  rng=rng, solver_tol=solver_tol, progress=progress, step=step)
            match = closest_point(work.mus(), mu_expert)
        else:
            first = len(work)
            kept, counters = learn_from_scratch(mdp, key, mu_expert, tol=tol, max_iter=max_iter, rng=rng,
                                                solver_tol=solver_tol, progress=progress)
            for new in kept:
                work.add(new)
            own = closest_point(work.mus()[first:], mu_expert)
            match = HullPoint(own.policy_ids + first, own.mixture, own.mu, own.error)
        counters.seconds = time.perf_counter() - wall
        counters.cpu_seconds = time.process_time() - cpu
        reports.append(StrategyResult(key, mu_expert, match, counters))
    grown = record_strategies(work.result(), reports, epsilon if transfer else float("nan"))
    return LearnOutcome(grown, list(range(len(library), len(grown))), reports, epsilon if transfer else None,
                        time.perf_counter() - began, time.process_time() - cpu_began)


def record_strategies(library: Library, results: Sequence[StrategyResult], epsilon: float) -> Library:
    """``library`` with the strategies just learned (not those reused) recorded in it, under their keys."""
    learned_at = time.time()
    return library.with_strategies(tuple(
        LearnedStrategy(r.key, r.expert_mu, r.point.policy_ids, r.point.mixture, r.point.error, epsilon, learned_at)
        for r in results if r.counters is None or r.counters.status != "reused"
    ))


def _learn_one(
    mdp: MDP,
    work: _WorkingLibrary,
    key: StrategyKey,
    mu_expert: np.ndarray,
    *,
    epsilon: float,
    max_iter: int,
    tol: float,
    rng: np.random.Generator,
    solver_tol: float,
    progress: Progress | None,
    step: str = "segment",
) -> StrategyCounters:
    """Algorithm 1 for one strategy, growing ``work`` in place."""
    counters = StrategyCounters()
    k = mdp.n_features
    if not len(work):
        # step 1: an empty library starts from the optimal policy of a random unit-L1 weight
        w0 = normalise(rng.uniform(-1.0, 1.0, size=k))
        assert w0 is not None
        solution = optimal_policy(mdp, w0, tol=solver_tol)
        work.add(NewPolicy(solution.policy, w0, solution.mu, key, 0, epsilon), solution.evaluation())
        counters.iterations += 1
        counters.solves += 1
        counters.policies_added += 1
        counters.certified(solution.mu_bound)
    mu_bar = closest_point(work.mus(), mu_expert).mu
    w = mu_expert - mu_bar
    counters.status = "max_iter"
    # the initial solve of an empty library is this strategy's first iteration, as in the baseline
    for iteration in range(1, max_iter + 1 - counters.iterations):
        if np.linalg.norm(w) <= tol:
            counters.status = "matched"
            break
        w_hat = normalise(w)
        assert w_hat is not None
        counters.iterations += 1
        init, solution = epsilon_better_policy(mdp, work.mus(), work.weight_matrix(), w_hat, epsilon=epsilon,
                                               start=lambda i: work.evaluation(mdp, i), counters=counters,
                                               solver_tol=solver_tol)
        mu_new = work.mu[init]
        if solution is not None:
            work.add(NewPolicy(solution.policy, w_hat, solution.mu, key, iteration, epsilon), solution.evaluation())
            counters.policies_added += 1
            mu_new = solution.mu
        if step == "hull":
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
    return counters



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
) -> tuple[int, Solution | None]:
    """Steps 2a and 2b of Algorithm 1 for one unit-L1 weight: ``pi_init`` and, if one exists, a better policy.

    ``pi_init = argmax_i w_hat^T mu_i`` (eq. 3, ties to the lowest id) over the library's
    ``(T, k)`` ``mus`` and ``weights``. The distance test (eq. 10) and the LP test (eq. 11)
    decide, in that order, whether an epsilon-better policy can exist; only then is the
    optimal policy solved, warm-started from ``start(init)``, and returned if it is
    epsilon-better than ``pi_init`` (Lemma 1, eq. 4), else None. ``counters`` records which
    test ended the search, the solve, the certified bounds of the ``mu`` compared, and a discard.
    """
    upper = 1.0 / (1.0 - mdp.gamma)
    radius = epsilon * (1.0 - mdp.gamma) / np.sqrt(mdp.n_features)  # eq. (10)
    init = int(np.argmax(mus @ w_hat))
    if np.min(np.linalg.norm(weights - w_hat, axis=1)) < radius:
        counters.skipped_distance += 1
        return init, None
    if not epsilon_better_possible(w_hat, mus[init], weights, mus, epsilon, upper):
        counters.skipped_lp += 1
        return init, None
    # Lemma 1 (eq. 4): keep the optimal policy only if epsilon-better than pi_init; the solver
    # stops early, with None, once its upper bound proves that no policy can be
    floor = float(w_hat @ mus[init]) + epsilon
    start_evaluation = start(init)
    solution = optimal_policy_above(mdp, w_hat, floor, start=start_evaluation, tol=solver_tol)
    counters.solves += 1
    counters.certified(start_evaluation.mu_bound)
    if solution is not None:
        counters.certified(solution.mu_bound)
    if solution is not None and w_hat @ (solution.mu - mus[init]) >= epsilon:
        return init, solution
    counters.discarded += 1
    return init, None
