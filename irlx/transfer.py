"""Learning many strategies with transfer: Algorithm 1 of the paper (ALGORITHM.md section 5).

Each strategy starts from the point of the library's hull closest to it (eq. 2). Every
projection iteration takes ``pi_init``, the library's best policy for the current
weight (eq. 3), and stores a new policy only when it passes, in order, the distance test
(eq. 10), the LP test (eq. 11) and, after a solve warm-started from ``pi_init``, Lemma 1
(eq. 4). :func:`learn_strategies` runs this, or the no-transfer baseline, over a list of
strategies and returns the grown library with a report; it never touches the disk.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from irlx.errors import IrlxError
from irlx.hull import HullPoint, closest_point, epsilon_better_possible
from irlx.library import LearnedStrategy, Library
from irlx.model import MDP
from irlx.planning import Evaluation, evaluate, optimal_policy, optimal_policy_above
from irlx.projection import (
    NewPolicy,
    Progress,
    StrategyCounters,
    learn_from_scratch,
    next_weight,
    normalise,
    project,
)

DEFAULT_EPSILON = 0.1
DEFAULT_MAX_ITER = 50
DEFAULT_TOL = 1e-3


@dataclass(frozen=True, eq=False)
class StrategyReport:
    """One strategy's outcome: its mixture over the library, exact error and counters."""

    name: str
    expert_mu: np.ndarray
    match: HullPoint
    counters: StrategyCounters

    def as_json(self) -> dict[str, object]:
        c = self.counters
        return {
            "name": self.name,
            "error": self.match.error,
            "iterations": c.iterations,
            "solves": c.solves,
            "skipped_distance": c.skipped_distance,
            "skipped_lp": c.skipped_lp,
            "discarded": c.discarded,
            "policies_added": c.policies_added,
            "seconds": c.seconds,
            "cpu_seconds": c.cpu_seconds,
            "status": c.status,
            "policy_ids": self.match.policy_ids.tolist(),
            "lambda": self.match.mixture.tolist(),
        }


@dataclass(frozen=True, eq=False)
class LearnResult:
    """The library after learning, what was added to it, and a report per strategy."""

    library: Library
    added: int
    strategies: list[StrategyReport] = field(default_factory=list)
    seconds: float = 0.0
    cpu_seconds: float = 0.0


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
            origin=tuple(p.origin for p in self.new),
            iteration=np.asarray([p.iteration for p in self.new], dtype=np.int64),
            added_at=np.asarray([p.added_at for p in self.new]),
        )
        return self.base.with_policies(added)


def learn_strategies(
    mdp: MDP,
    strategies: Sequence[tuple[str, np.ndarray]],
    library: Library,
    *,
    epsilon: float = DEFAULT_EPSILON,
    transfer: bool = True,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = DEFAULT_TOL,
    seed: int = 0,
    relearn: bool = False,
    solver_tol: float = 1e-8,
    progress: Progress | None = None,
    step: str = "segment",
) -> LearnResult:
    """Learn each ``(name, mu_E)`` in turn into ``library`` (Algorithm 1, or the baseline).

    A strategy whose expert ``mu`` the library already records as learned is reused, not
    relearned (no solve), unless ``relearn``. ``step="segment"`` projects as Algorithm 1
    (line 18); ``step="hull"`` moves to the closest point of the grown library's hull
    (eq. 2) after every iteration, so the strategy ends as soon as the tests find nothing
    epsilon-better, instead of zigzagging between library points. With ``transfer=False`` every strategy runs
    the projection algorithm from scratch and every solved policy is stored. The random
    choices (the first weight, the baseline's ``pi_0``) come from ``seed``.
    """
    library.check_model(mdp)
    if transfer and not epsilon > 0:
        raise IrlxError(f"epsilon must be positive, got {epsilon}")
    if max_iter < 1:
        raise IrlxError(f"max-iter must be at least 1, got {max_iter}")
    if step not in ("segment", "hull"):
        raise IrlxError(f"step must be 'segment' or 'hull', got {step!r}")
    if not tol >= 0:
        raise IrlxError(f"tol must be non-negative, got {tol}")
    checked = [(name, library.check_mu(mu, f"expert mu of {name!r}")) for name, mu in strategies]
    began, cpu_began = time.perf_counter(), time.process_time()
    rng = np.random.default_rng(seed)
    work = _WorkingLibrary(library)
    reports: list[StrategyReport] = []
    for name, mu_expert in checked:
        known = library.strategy(name)
        if not relearn and known is not None and np.array_equal(known.expert_mu, mu_expert) and len(work):
            counters = StrategyCounters(status="reused")
            reports.append(StrategyReport(name, mu_expert, closest_point(work.mus(), mu_expert), counters))
            continue
        wall, cpu = time.perf_counter(), time.process_time()
        if transfer:
            counters = _learn_one(mdp, work, name, mu_expert, epsilon=epsilon, max_iter=max_iter, tol=tol,
                                  rng=rng, solver_tol=solver_tol, progress=progress, step=step)
            match = closest_point(work.mus(), mu_expert)
        else:
            first = len(work)
            kept, counters = learn_from_scratch(mdp, name, mu_expert, tol=tol, max_iter=max_iter, rng=rng,
                                                solver_tol=solver_tol, progress=progress)
            for new in kept:
                work.add(new)
            own = closest_point(work.mus()[first:], mu_expert)
            match = HullPoint(own.policy_ids + first, own.mixture, own.mu, own.error)
        counters.seconds = time.perf_counter() - wall
        counters.cpu_seconds = time.process_time() - cpu
        reports.append(StrategyReport(name, mu_expert, match, counters))
    grown = record_strategies(work.result(), reports, epsilon if transfer else float("nan"))
    return LearnResult(grown, len(work.new), reports, time.perf_counter() - began, time.process_time() - cpu_began)


def record_strategies(library: Library, reports: Sequence[StrategyReport], epsilon: float, *,
                      sources: Sequence[str | None] | None = None) -> Library:
    """``library`` with the strategies just learned (not those reused) recorded in it.

    ``sources``, one per report, says where each expert came from (see ``LearnedStrategy``).
    """
    learned_at = time.time()
    sources = [None] * len(reports) if sources is None else sources
    return library.with_strategies(tuple(
        LearnedStrategy(r.name, r.expert_mu, r.match.policy_ids, r.match.mixture, r.match.error, epsilon, learned_at,
                        source)
        for r, source in zip(reports, sources, strict=True) if r.counters.status != "reused"
    ))


def _learn_one(
    mdp: MDP,
    work: _WorkingLibrary,
    name: str,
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
    upper = 1.0 / (1.0 - mdp.gamma)
    radius = epsilon * (1.0 - mdp.gamma) / np.sqrt(k)  # eq. (10)
    if not len(work):
        # step 1: an empty library starts from the optimal policy of a random unit-L1 weight
        w0 = normalise(rng.uniform(-1.0, 1.0, size=k))
        assert w0 is not None
        solution = optimal_policy(mdp, w0, tol=solver_tol)
        work.add(NewPolicy(solution.policy, w0, solution.mu, name, 0, epsilon), solution.evaluation())
        counters.iterations += 1
        counters.solves += 1
        counters.policies_added += 1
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
        mus, weights = work.mus(), work.weight_matrix()
        init = int(np.argmax(mus @ w_hat))  # eq. (3); ties to the lowest id
        mu_new = mus[init]
        if np.min(np.linalg.norm(weights - w_hat, axis=1)) < radius:
            counters.skipped_distance += 1
        elif not epsilon_better_possible(w_hat, mus[init], weights, mus, epsilon, upper):
            counters.skipped_lp += 1
        else:
            # Lemma 1 (eq. 4): keep the optimal policy only if epsilon-better than pi_init; the solver
            # stops early, with None, once its upper bound proves that no policy can be
            floor = float(w_hat @ mus[init]) + epsilon
            solution = optimal_policy_above(mdp, w_hat, floor, start=work.evaluation(mdp, init), tol=solver_tol)
            counters.solves += 1
            if solution is not None and w_hat @ (solution.mu - mus[init]) >= epsilon:
                work.add(NewPolicy(solution.policy, w_hat, solution.mu, name, iteration, epsilon),
                         solution.evaluation())
                counters.policies_added += 1
                mu_new = solution.mu
            else:
                counters.discarded += 1
        if step == "hull":
            moved = closest_point(work.mus(), mu_expert).mu
        else:
            moved = project(mu_bar, mu_new, mu_expert)
        w_new = next_weight(moved, w, mu_expert, counters, name, iteration, progress)
        if w_new is None:
            break
        mu_bar, w = moved, w_new
    else:
        if np.linalg.norm(w) <= tol:
            counters.status = "matched"
    return counters

