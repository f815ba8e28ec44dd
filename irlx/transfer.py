"""Learning many strategies with transfer: Algorithm 1 of the paper (docs/algorithm.md, sections 4 and 9).

:func:`learn_strategies` runs one learner of :mod:`irlx.learners` (the projection of
Algorithm 1 by default, MWAL, LPAL, or MCE through :mod:`irlx.learners.soft`) over a list
of strategies, each with the paper's transfer (the library's hull warm start and its
epsilon-better tests: eq. 10, eq. 11 and Lemma 1 after a solve warm-started from
``pi_init``, eq. 3) or as the no-transfer baseline, and returns the grown library with a
report, each strategy matched in its learner's norm; :func:`match_strategies` matches
strategies from a library without learning (eq. 2). Neither touches the disk.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from irlx.defaults import EPSILON as DEFAULT_EPSILON
from irlx.defaults import MATCH_TOL as DEFAULT_TOL
from irlx.defaults import MCE
from irlx.defaults import PROJECTION_MAX_ITER as DEFAULT_MAX_ITER
from irlx.errors import ParameterError, UsageError
from irlx.hull import HullPoint, closest_point
from irlx.learners import DEFAULT_LEARNER, Settings, WorkingLibrary, epsilon_better_policy, learner_for
from irlx.learners.mce import target
from irlx.library import Expert, LearnedStrategy, Library, StrategyKey
from irlx.limits import check_rollouts, check_seed
from irlx.model import MDP
from irlx.projection import Progress, StrategyCounters
from irlx.sampling import empirical_feature_expectations, sample_mixture
from irlx.streams import EVALUATION, LEARNER, Seed, stream

if TYPE_CHECKING:
    from irlx.learners.soft import FitMemo, SoftResult

__all__ = ["DEFAULT_EPSILON", "DEFAULT_MAX_ITER", "DEFAULT_TOL", "MCE", "LearnOutcome", "StrategyResult",
           "epsilon_better_policy", "learn_strategies", "match_strategies", "record_strategies", "rematched",
           "soft_matches", "soft_rematched"]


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
    #: the learner whose norm the mixture is matched in (``point.error`` is in it: L2, or sup for MWAL and LPAL)
    learner: str = DEFAULT_LEARNER
    #: MWAL's output beside the re-match: Syed's uniform mixture of its iterates
    uniform: HullPoint | None = None
    #: MCE's: the strategy's fit (None when the library answered it) and whether it was stored
    fit: SoftResult | None = None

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
            "learner": self.learner,
        }
        if self.uniform is not None:
            u = self.uniform
            doc |= {"uniform_policy_ids": u.policy_ids.tolist(), "uniform_lambda": u.mixture.tolist(),
                    "uniform_error": u.error}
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
        if self.fit is not None:  # MCE's fit (its iterations are L-BFGS-B's)
            doc |= self.fit.fit_json()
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
    learner: str = DEFAULT_LEARNER
    #: MCE's cap on every ``|theta_i|`` (None for the other learners)
    theta_cap: float | None = None

    def as_json(self) -> dict[str, object]:
        """The outcome as ``learn --json`` prints it (docs/cli.md)."""
        soft = {"learner": MCE, "transfer": self.epsilon is not None, "theta_cap": self.theta_cap,
                "soft_policies": len(self.library.soft)} if self.learner == MCE else {}
        return {**soft,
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
    learner: str = DEFAULT_LEARNER,
    mu_tol: float | None = None,
    theta_cap: float | None = None,
    fit_memo: FitMemo | None = None,
) -> LearnOutcome:
    """Learn each expert ``(key, mu_E)`` in turn into ``library`` (Algorithm 1, or the baseline).

    ``learner`` names the feature-matching learner (:mod:`irlx.learners`: ``projection``,
    ``mwal``, ``lpal``, or ``mce``, whose soft policies the library stores as its soft kind,
    see :func:`_learn_mce`); each runs with the paper's transfer or, with ``transfer=False``, from
    scratch storing every policy it computes, and each strategy's mixture is matched in its norm.
    A strategy the library records under the expert's key, by the same learner, with the same
    expert ``mu`` is reused, not relearned (no solve), unless ``relearn``. ``step="segment"`` projects as Algorithm 1
    (line 18); ``step="hull"`` moves to the closest point of the grown library's hull
    (eq. 2) after every iteration, so the strategy ends as soon as the tests find nothing
    epsilon-better, instead of zigzagging between library points (the projection only). The random
    choices (the first weight, the baseline's ``pi_0``) come from ``seed``'s learner stream
    (:mod:`irlx.streams`), never from the streams that drew the demonstrations. ``theta_cap`` is
    MCE's cap on every ``|theta_i|`` (None: :data:`irlx.learners.mce.THETA_CAP`); MCE fits every
    strategy each run (with transfer, the library may answer it), so it takes no ``relearn``;
    ``fit_memo`` lends it fits already made with the same inputs (:class:`irlx.learners.soft.FitMemo`).
    """
    library.check_model(mdp)
    if learner == MCE:
        given = [name for name, used in (("step", step != "segment"), ("relearn", relearn)) if used]
        if given:
            raise UsageError(f"{', '.join('{' + g + '}' for g in given)}: not for {{learner}} 'mce', which fits "
                             "every strategy's theta each run (with transfer the library may answer it)",
                             parameter=(*given, "learner"))
    elif theta_cap is not None:
        raise UsageError(f"{{theta_cap}} belongs to the mce learner; {{learner}} {learner!r} has no theta",
                         parameter=("theta_cap", "learner"))
    chosen = None if learner == MCE else learner_for(learner)
    if transfer and not 0 < epsilon < math.inf:  # an infinite epsilon would be recorded as no epsilon (null)
        raise ParameterError("epsilon", f"must be positive and finite, got {epsilon}")
    if chosen is None:
        return _learn_mce(mdp, experts, library, epsilon=epsilon, transfer=transfer, max_iter=max_iter, tol=tol,
                          cap=theta_cap, progress=progress, memo=fit_memo)
    if max_iter < 1:
        raise ParameterError("max_iter", f"must be at least 1, got {max_iter}")
    if step not in ("segment", "hull"):
        raise ParameterError("step", f"must be 'segment' or 'hull', got {step!r}")
    if step != "segment" and "step" not in chosen.options:
        raise UsageError(f"{{step}} {step!r} belongs to the projection learner; {{learner}} {learner!r} has no step",
                         parameter=("step", "learner"))
    if not tol >= 0:
        raise ParameterError("tol", f"must be non-negative, got {tol}")
    checked = [Expert(key, library.check_mu(mu, f"expert mu of {key.name!r}")) for key, mu in experts]
    began, cpu_began = time.perf_counter(), time.process_time()
    settings = Settings(epsilon, max_iter, tol, stream(seed, LEARNER), solver_tol, progress, step, mu_tol)
    work = WorkingLibrary(library, mu_tol)
    reports: list[StrategyResult] = []
    for expert in checked:
        key, mu_expert = expert
        known = library.learned(expert)
        if (not relearn and known is not None and known.learner == learner
                and np.array_equal(known.expert_mu, mu_expert) and len(work)):
            counters = StrategyCounters(status="reused")
            reports.append(StrategyResult(key, mu_expert, chosen.match(work.mus(), mu_expert), counters,
                                          learner=learner))
            continue
        wall, cpu = time.perf_counter(), time.process_time()
        first = 0 if transfer else len(work)  # the baseline's mixture is over its own policies only
        run = (chosen.with_transfer if transfer else chosen.from_scratch)(mdp, work, key, mu_expert, settings)
        own = chosen.match(work.mus()[first:], mu_expert)
        match = HullPoint(own.policy_ids + first, own.mixture, own.mu, own.error)
        counters = run.counters
        counters.seconds = time.perf_counter() - wall
        counters.cpu_seconds = time.process_time() - cpu
        reports.append(StrategyResult(key, mu_expert, match, counters, learner=learner, uniform=run.uniform))
    grown = record_strategies(work.result(), reports, epsilon if transfer else float("nan"))
    return LearnOutcome(grown, list(range(len(library), len(grown))), reports, epsilon if transfer else None,
                        time.perf_counter() - began, time.process_time() - cpu_began)


def _learn_mce(mdp: MDP, experts: Sequence[Expert], library: Library, *, epsilon: float, transfer: bool,
               max_iter: int, tol: float, cap: float | None, progress: Progress | None = None,
               memo: FitMemo | None = None) -> LearnOutcome:
    """Maximum causal entropy IRL behind :func:`learn_strategies` (:func:`irlx.learners.soft.learn_soft`).

    With transfer, the warm start and the soft epsilon-better tests at ``epsilon``; without, a
    fit from 0 per strategy. Each result's mixture is over the returned library's soft entries
    (``policy_ids`` index ``library.soft``), L2; its counters' solves are soft solves.
    """
    from irlx.learners.mce import THETA_CAP
    from irlx.learners.soft import learn_soft

    cap = THETA_CAP if cap is None else cap
    began = time.perf_counter()
    outcome = learn_soft(mdp, list(experts), library, transfer=transfer, epsilon=epsilon if transfer else None,
                         tol=tol if tol > 0 else DEFAULT_TOL, cap=cap, max_iter=max_iter, progress=progress,
                         memo=memo)
    reports = []
    for result in outcome.strategies:
        result.counters.seconds = result.cpu_seconds
        reports.append(StrategyResult(result.key, result.expert_mu, result.point, result.counters, learner=MCE,
                                      fit=result))
    return LearnOutcome(outcome.library, [], reports, epsilon if transfer else None, time.perf_counter() - began,
                        outcome.cpu_seconds, learner=MCE, theta_cap=cap)


def soft_matches(mdp: MDP, library: Library, experts: Sequence[Expert],
                 points: Sequence[HullPoint] | None = None) -> list[StrategyResult]:
    """Eq. (2) over the library's soft policies (L2) for each strategy, or the ``points`` given (MCE's own answers).

    A mixture of soft policies picks one per episode, as a mixture of deterministic ones
    does (section 1), so its exact ``mu`` is the mixture of theirs. Each is matched to MCE's
    target for its ``mu_E`` (:func:`irlx.learners.mce.target`: ``mu_E`` at the model's mass).
    """
    mus = np.array([s.mu for s in library.soft]).reshape(-1, library.n_features)
    if not len(mus):
        raise UsageError(f"library {library.name!r} holds no soft policy to match over; "
                         "learn with `irlx learn --learner mce` first")
    return [StrategyResult(key, mu, closest_point(mus, target(mdp, mu)) if points is None else points[i], learner=MCE)
            for i, (key, mu) in enumerate(experts)]


def soft_rematched(mdp: MDP, results: Sequence[StrategyResult], merged: Library, *,
                   transfer: bool) -> list[StrategyResult]:
    """MCE's ``results`` over ``merged``: the run's soft policies merged into the library as stored now.

    A baseline's answer stays its own soft policy (renumbered); every other strategy is
    matched again (eq. 2, L2) over all of ``merged``'s soft policies, others' included.
    """
    index = {id(s): i for i, s in enumerate(merged.soft)}
    out = []
    for report in results:
        own = report.fit.strategy if report.fit is not None and report.fit.stored else None
        if not transfer and own is not None and id(own) in index:
            point = HullPoint(np.array([index[id(own)]]), np.ones(1), own.mu.copy(), own.error)
        else:
            point = soft_matches(mdp, merged, [Expert(report.key, report.expert_mu)])[0].point
        out.append(replace(report, point=point))
    return out


def rematched(results: Sequence[StrategyResult], merged: Library, first: int, offset: int, *,
              transfer: bool) -> list[StrategyResult]:
    """``results`` over ``merged``: the run's library with ``offset`` policies stored by others before its own.

    The run's own policies began at id ``first``. A baseline's mixture stays over the
    policies it computed itself (renumbered); every other strategy is matched again over
    the whole of ``merged`` in its learner's norm. MWAL's uniform mixture is renumbered.
    """
    out = []
    for report in results:
        assert report.counters is not None
        if not transfer and report.counters.status != "reused":
            point = replace(report.point, policy_ids=report.point.policy_ids + offset)
        else:
            point = learner_for(report.learner).match(merged.mu, report.expert_mu)
        uniform = report.uniform
        if uniform is not None:
            ids = uniform.policy_ids
            uniform = replace(uniform, policy_ids=np.where(ids >= first, ids + offset, ids))
        out.append(replace(report, point=point, uniform=uniform))
    return out


def record_strategies(library: Library, results: Sequence[StrategyResult], epsilon: float) -> Library:
    """``library`` with the strategies just learned (not those reused) recorded in it, under their keys."""
    learned_at = time.time()
    return library.with_strategies(tuple(
        LearnedStrategy(r.key, r.expert_mu, r.point.policy_ids, r.point.mixture, r.point.error, epsilon, learned_at,
                        r.learner)
        for r in results if r.counters is None or r.counters.status != "reused"
    ))


def match_strategies(
    mdp: MDP,
    library: Library,
    experts: Sequence[Expert],
    *,
    rollouts: int = 0,
    length: int = 50,
    seed: Seed = 0,
    points: Sequence[HullPoint] | None = None,
    learner: str | None = None,
) -> list[StrategyResult]:
    """Eq. (2) for each strategy in ``learner``'s norm (None: the one that learned it, over the soft policies
    for MCE or where the library holds soft policies alone); the empirical error is ``||mu_E - mu_hat_A||``
    over ``rollouts`` episodes.

    ``points`` gives each strategy's mixture instead (the baseline's, over its own policies).
    The episodes come from ``seed``'s evaluation stream (:mod:`irlx.streams`), never a demonstration's.
    """
    library.check_model(mdp)
    check_rollouts(rollouts, length)
    rng = stream(check_seed(seed), EVALUATION)
    if learner is None and not len(library) and library.soft:
        learner = MCE  # soft policies alone: whoever learned a strategy, they are all there is to match over
    if learner == MCE:
        return _match_soft(mdp, library, experts, rollouts=rollouts, length=length, rng=rng, points=points)
    results = []
    for index, (key, mu_expert) in enumerate(experts):
        mu_expert = library.check_mu(mu_expert, f"expert mu of {key.name!r}")
        if learner is None and library.learner_of(Expert(key, mu_expert)) == MCE:
            # learned by MCE: matched over the soft policies, as `--learner mce` would
            results += _match_soft(mdp, library, [Expert(key, mu_expert)], rollouts=rollouts, length=length, rng=rng,
                                   points=None if points is None else [points[index]])
            continue
        chosen = learner_for(learner, library, Expert(key, mu_expert))
        point = chosen.match(library.mu, mu_expert) if points is None else points[index]
        empirical_error = empirical_mu = None
        if rollouts:
            trajectories, _ = sample_mixture(mdp, library.policies[point.policy_ids], point.mixture, rollouts,
                                             length, rng)
            empirical_mu = empirical_feature_expectations(mdp, trajectories)
            empirical_error = float(np.linalg.norm(mu_expert - empirical_mu))
        results.append(StrategyResult(key, mu_expert, point, empirical_mu=empirical_mu,
                                      empirical_error=empirical_error, learner=chosen.name))
    return results


def _match_soft(mdp: MDP, library: Library, experts: Sequence[Expert], *, rollouts: int, length: int,
                rng: np.random.Generator, points: Sequence[HullPoint] | None) -> list[StrategyResult]:
    """:func:`match_strategies` for MCE: eq. (2) over the soft policies (L2); an episode plays one of them."""
    from irlx.learners.soft import sample_soft_mixture, soft_solutions

    checked = [Expert(key, library.check_mu(mu, f"expert mu of {key.name!r}")) for key, mu in experts]
    results = soft_matches(mdp, library, checked, points)
    if not rollouts:
        return results
    out = []
    for result in results:
        trajectories = sample_soft_mixture(mdp, soft_solutions(mdp, library, result.point), result.point.mixture,
                                           rollouts, length, rng)
        empirical_mu = empirical_feature_expectations(mdp, trajectories)
        out.append(replace(result, empirical_mu=empirical_mu,
                           empirical_error=float(np.linalg.norm(result.expert_mu - empirical_mu))))
    return out
