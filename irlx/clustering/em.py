"""Strategies from unlabelled demonstrations: EM over trajectories that draws its policies from the library.

A mixture of ``K`` strategies in the manner of Babes-Vroman et al. (2011), "Apprenticeship
learning about multiple intentions" (the paper's reference [9]); docs/clustering.md argues
each choice. Cluster ``c`` is a share ``pi_c`` and a soft policy: Boltzmann over the optimal
action values of one library policy's own reward weight ``w_c``, at a fitted inverse
temperature ``beta_c`` (:mod:`irlx.clustering.boltzmann`).

- E-step: each trajectory's posterior over the clusters from its log-likelihood under each
  cluster's soft policy.
- M-step: ``pi_c`` is the mean posterior. Cluster ``c``'s responsibility-weighted
  empirical feature expectation ``mu_c`` is learned into the library by Algorithm 1 (eq. 3,
  the tests of eq. 10 and 11, Lemma 1), which solves only where an epsilon-better policy
  can exist; then ``(w_c, beta_c)`` is the library weight and temperature of the highest
  responsibility-weighted log-likelihood. The previous choice is a candidate too, so no
  M-step lowers the expected complete log-likelihood and the log-likelihood never falls
  (generalised EM).

The kept restart ends with an exact phase: each cluster may also take the exact optimal
policy of its fitted weight (:meth:`Candidates.exact_fit`), so that each fit is the
maximum of the model it states; split-and-merge moves, split by visits or by each
trajectory's score, are judged after an exact phase of their own. That is the fit the
choice of ``K`` compares (BIC; each ``K`` also started from the fit of ``K + 1`` less its
weakest cluster).

The library is the hypothesis space (:mod:`irlx.clustering.candidates`) and grows where the
clusters need it; every restart and every ``K`` of :func:`choose_strategies` reuses what
the others added.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.special import logsumexp

from irlx.clustering.candidates import Candidates, add_counts
from irlx.clustering.model import Clustering, ClusterModel, StrategyChoice
from irlx.clustering.partitions import canonical_order, kmeans_starts, partition_key
from irlx.defaults import EM_MAX_ITER as DEFAULT_MAX_ITER
from irlx.defaults import EM_MAX_STRATEGIES as DEFAULT_MAX_STRATEGIES
from irlx.defaults import EM_RESTARTS as DEFAULT_RESTARTS
from irlx.defaults import EM_TOL as DEFAULT_TOL
from irlx.errors import DemoError, IrlxError, ParameterError
from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.projection import normalise
from irlx.sampling import episode_features
from irlx.streams import EM, EM_MOVES, EM_RESTARTS, EM_STARTS, Seed, root, seed_sequence
from irlx.transfer import DEFAULT_EPSILON, learn_strategies

#: ``progress(K, restart, iteration, log_likelihood)`` after each EM iteration; ``restart`` counts on
#: from ``restarts`` for the split-and-merge moves that follow the restarts.
ClusterProgress = Callable[[int, int, int, float], None]


def _e_step(log_likelihoods: np.ndarray, shares: np.ndarray) -> tuple[float, np.ndarray]:
    """The log-likelihood and the ``(m, K)`` posteriors, from ``(m, K)`` per-cluster log-likelihoods."""
    with np.errstate(divide="ignore"):
        joint = log_likelihoods + np.log(shares)[None, :]
    total = logsumexp(joint, axis=1)
    return float(total.sum()), np.exp(joint - total[:, None])


@dataclass(frozen=True)
class EMSettings:
    """How EM fits a mixture: the same for every ``K`` it tries (docs/clustering.md, "EM" and "Restarts").

    Attributes:
        restarts: k-means starts per ``K``; the most likely restart is kept.
        max_iter: EM iterations at most per restart.
        tol: an iteration that raises the log-likelihood by at most this fraction of its magnitude ends a phase.
        epsilon: the epsilon of the library's epsilon-better search (Algorithm 1).
        transfer: False for the no-transfer baseline: every policy from a cold solve, every one stored.
        seed: EM's own stream (``irlx.streams.seed_sequence(SEED, EM)`` for ``--seed SEED``): the fit of
            ``K`` clusters draws from its child ``K``, and below that every start, restart and move from
            its own keyed stream (:func:`_fit`).
    """

    restarts: int = DEFAULT_RESTARTS
    max_iter: int = DEFAULT_MAX_ITER
    tol: float = DEFAULT_TOL
    epsilon: float = DEFAULT_EPSILON
    transfer: bool = True
    seed: np.random.SeedSequence = field(default_factory=lambda: root(0))

    def __post_init__(self) -> None:
        if not isinstance(self.seed, np.random.SeedSequence):
            raise TypeError(f"EM's seed is a numpy SeedSequence (EMSettings.drawing_from(SEED) for a number), got "
                            f"{self.seed!r}")
        if self.restarts < 1 or self.max_iter < 1:
            raise IrlxError(f"{{restarts}} and {{max_iter}} must be at least 1, got {self.restarts} and "
                            f"{self.max_iter}", parameter=("restarts", "max_iter"))
        if not self.tol >= 0:
            raise ParameterError("tol", f"must be non-negative (a fraction of the log-likelihood), got {self.tol}")

    @classmethod
    def drawing_from(cls, seed: Seed, **knobs: Any) -> EMSettings:
        """Settings whose draws are ``seed``'s ``em`` stream (:mod:`irlx.streams`): ``--seed``'s, or an
        experiment unit's root's, unrelated to that seed's demonstrations and learner."""
        return cls(seed=seed_sequence(seed, EM), **knobs)


def cluster_demonstrations(
    mdp: MDP,
    trajectories: np.ndarray,
    library: Library,
    *,
    strategies: int,
    settings: EMSettings = EMSettings(),
    source: str | None = None,
    progress: ClusterProgress | None = None,
    mu_tol: float | None = None,
) -> Clustering:
    """EM for a ``strategies``-cluster mixture over ``(m, L)`` trajectories; the best of ``settings.restarts`` kept.

    Each restart starts from another of the best distinct k-means partitions of the trajectories'
    mean features (:func:`~irlx.clustering.partitions.kmeans_starts`), and stops when an iteration raises the
    log-likelihood by at most ``tol`` times its magnitude (after a last phase of full
    temperature fits) or after ``max_iter`` iterations (:class:`EMSettings`); the kept restart then
    runs the exact phase (docs/clustering.md, "The exact phase"), and split-and-merge moves follow,
    each judged after an exact phase of its own ("Split and merge"). With ``transfer`` False every policy
    comes from a cold solve and is stored (the no-transfer baseline, docs/algorithm.md section 3).
    The policies EM adds are recorded as added by ``(source, "cluster-c")``.
    """
    candidates, sums = _prepare(mdp, np.asarray(trajectories), library, strategies, settings, source, mu_tol)
    return _fit(candidates, sums, strategies, settings, root(settings.seed, strategies), progress)


def choose_strategies(
    mdp: MDP,
    trajectories: np.ndarray,
    library: Library,
    *,
    max_strategies: int = DEFAULT_MAX_STRATEGIES,
    settings: EMSettings = EMSettings(),
    source: str | None = None,
    progress: ClusterProgress | None = None,
    mu_tol: float | None = None,
) -> StrategyChoice:
    """Cluster for every ``K`` from 1 to ``min(max_strategies, m)`` and choose by BIC (:meth:`Clustering.bic`).

    ``K`` draws from child ``K`` of ``settings.seed``, as :func:`cluster_demonstrations` of ``K`` strategies
    does at the same seed (so both start EM alike), starts from the library the
    smaller ``K`` grew and ends with the exact phase. Then, from the largest ``K`` down, the
    fit of ``K + 1`` less its weakest cluster starts ``K`` again (:func:`_without_weakest`);
    the better fit of ``K`` is kept.
    """
    trajectories = np.asarray(trajectories)
    if max_strategies < 1:
        raise ParameterError("max_strategies", f"must be at least 1, got {max_strategies}")
    top = min(max_strategies, trajectories.shape[0])
    candidates, sums = _prepare(mdp, trajectories, library, top, settings, source, mu_tol)
    fits = [_fit(candidates, sums, k, settings, root(settings.seed, k), progress) for k in range(1, top + 1)]
    for smaller in range(top - 2, -1, -1):
        reduced = _without_weakest(candidates, sums, fits[smaller + 1], settings)
        if reduced.log_likelihood > fits[smaller].log_likelihood:
            fits[smaller] = reduced
    return StrategyChoice(tuple(fits))


def _prepare(mdp: MDP, trajectories: np.ndarray, library: Library, strategies: int, settings: EMSettings,
             source: str | None, mu_tol: float | None) -> tuple[Candidates, np.ndarray]:
    """What every fit starts from, once the input is checked: the candidates and each trajectory's feature sums."""
    _check_input(trajectories, strategies)
    library.check_model(mdp)
    return Candidates(mdp, trajectories, library, source, mu_tol), episode_features(mdp, trajectories)


def _check_input(trajectories: np.ndarray, strategies: int) -> None:
    m = trajectories.shape[0] if trajectories.ndim == 2 else 0
    if m < 2:
        raise IrlxError(f"clustering needs at least two trajectories, the demo set has {m}")
    check_steps(trajectories)
    if not 1 <= strategies <= m:
        raise ParameterError("strategies", f"must lie in 1..{m} (one per trajectory at most), got {strategies}")


def check_steps(trajectories: np.ndarray) -> None:
    """Refuse ``(m, L)`` trajectories none of which makes a step: the likelihoods are of steps, so nothing to fit."""
    if not np.any(trajectories[:, 1:] >= 0):
        raise DemoError("every trajectory is a single state, so none makes a step that EM could tell strategies "
                        "apart by")


def _fit(candidates: Candidates, sums: np.ndarray, strategies: int, settings: EMSettings,
         seed: np.random.SeedSequence, progress: ClusterProgress | None) -> Clustering:
    """The restarts, the exact phase of the best, then split-and-merge moves judged after their own exact phase.

    Every draw is keyed by its name and place under ``seed`` (:mod:`irlx.streams`): the
    k-means runs of the starts by ``em-starts``, restart ``r``'s learner by ``em-restarts``
    and ``r``, the moves' splits by ``em-moves`` and their round; none depends on how many
    restarts, runs or moves came before it.
    """
    began = time.perf_counter()
    best: tuple[float, int, np.ndarray, list[ClusterModel], list[float]] | None = None
    finals: list[float] = []
    starts = kmeans_starts(candidates.visits, strategies, settings.restarts, seed, EM_STARTS)

    def reporter(shown: int) -> Callable[[int, float], None] | None:
        if progress is None:
            return None
        return lambda iteration, log_likelihood: progress(strategies, shown, iteration, log_likelihood)

    for restart, labels in enumerate(starts):
        models, trace = _em(candidates, sums, np.eye(strategies)[labels], None, settings,
                            seed_sequence(seed, EM_RESTARTS, restart), reporter(restart))
        log_likelihood, posterior = _posterior(candidates, models)
        finals.append(log_likelihood)
        if best is None or log_likelihood > best[0]:
            best = (log_likelihood, restart, posterior, models, trace)
    assert best is not None
    _, restart, posterior, models, trace = best
    refined = _refine(candidates, sums, _result(candidates, posterior, models, trace, restart=restart,
                                                finals=tuple(finals), seconds=0.0), settings)
    finals[restart] = refined.log_likelihood  # what the moves are judged against
    best = (refined.log_likelihood, restart, refined.posterior, list(refined.clusters), list(refined.trace))
    for split_round in range(SPLIT_ROUNDS):
        # each move's EM keeps the other clusters' models, with full fits from its first M-step; the exact
        # phase then judges the round's most likely move, or the first already more likely than the fit
        screened = []
        for labels, models in _split_merge_starts(candidates, best[2], best[3], seed, split_round):
            models, trace = _em(candidates, sums, np.eye(strategies)[labels], models, settings, None,
                                reporter(len(finals)), polishing=True)
            log_likelihood, posterior = _posterior(candidates, models)
            finals.append(log_likelihood)
            screened.append((log_likelihood, len(finals) - 1, posterior, models, trace))
            if log_likelihood - best[0] > settings.tol * abs(best[0]):
                break
        if not screened:
            break
        _, move, posterior, models, trace = max(screened, key=lambda run: run[0])
        models, polished = _em(candidates, sums, posterior, models, settings, None, None, polishing=True,
                               exact=True)
        log_likelihood, posterior = _posterior(candidates, models)
        finals[move] = log_likelihood
        held = best[0]
        if log_likelihood > held:
            best = (log_likelihood, move, posterior, models, trace + polished)
        if log_likelihood - held <= settings.tol * abs(held):
            break  # no gain beyond EM's own tolerance: another round would find the same moves
    _, restart, posterior, models, trace = best
    return _result(candidates, posterior, models, trace, restart=restart, finals=tuple(finals),
                   seconds=time.perf_counter() - began)


#: Rounds of split-and-merge moves after the restarts, and the clusters each round tries to split.
SPLIT_ROUNDS, SPLIT_TRIES = 3, 2


def _split_merge_starts(candidates: Candidates, posterior: np.ndarray, models: list[ClusterModel],
                        seed: np.random.SeedSequence, split_round: int) -> list[tuple[np.ndarray, list[ClusterModel]]]:
    """Starts for EM that split a poorly fitted cluster in two and merge away the cheapest other one.

    A split-and-merge move (Ueda et al. 2000, "SMEM algorithm for mixture models"): EM
    started from k-means partitions can keep two strategies in one cluster (their
    trajectories visit the same features) while spending another cluster on a fine split
    of one strategy; no restart of the same starts leaves that optimum. The clusters of
    the lowest mean per-step log-likelihood are split first, each by 2-means on its
    trajectories' visits; the cluster dropped to make room is the one whose removal costs
    the least exact log-likelihood, its trajectories going to their next most probable
    cluster (docs/clustering.md, "Split and merge"). The 2-means of the ``t``-th split tried,
    on points ``p`` (0: the scores, 1: the visits), draws from ``em-moves`` at
    ``(split_round, t, p)``.
    """
    strategies = posterior.shape[1]
    if strategies < 2:
        return []
    per_cluster, shares = _per_cluster(candidates, models), np.array([c.share for c in models])
    # what removing each cluster costs does not depend on which is split: computed once
    removal_costs = np.array([-_without(per_cluster, shares, dropped)[0] for dropped in range(strategies)])
    assignment = np.argmax(posterior, axis=1)
    lengths = np.asarray(candidates.steps.counts.sum(axis=1)).ravel()
    fitness = [float(per_cluster[assignment == c, c].sum() / max(lengths[assignment == c].sum(), 1.0))
               if np.count_nonzero(assignment == c) >= 2 else np.inf for c in range(strategies)]
    starts: list[tuple[np.ndarray, list[ClusterModel]]] = []
    tries = [int(c) for c in np.argsort(fitness, kind="stable") if np.isfinite(fitness[c])][:SPLIT_TRIES]
    for tried, split in enumerate(tries):
        costs = removal_costs.copy()
        costs[split] = np.inf
        dropped = int(np.argmin(costs))
        joint = per_cluster + np.log(np.maximum(shares, 1e-300))[None, :]
        joint[:, dropped] = -np.inf
        labels = np.argmax(joint, axis=1)
        members = np.flatnonzero(labels == split)
        if members.size < 2:
            continue
        model = models[split]
        pulls = candidates.scores(model.policy_id, model.beta * model.weight)[members]
        for kind, points in enumerate((pulls / np.maximum(lengths[members], 1.0)[:, None], candidates.visits[members])):
            halves = kmeans_starts(points, 2, 1, seed, EM_MOVES, split_round, tried, kind)[0]
            moved = labels.copy()
            moved[members[halves == 1]] = dropped
            if all(partition_key(moved) != partition_key(start) for start, _ in starts):
                # both halves start from the split cluster's model; EM's exact phase then fits each
                starts.append((moved, [models[split] if c == dropped else model for c, model in enumerate(models)]))
    return starts


def _result(candidates: Candidates, posterior: np.ndarray, models: list[ClusterModel], trace: list[float], *,
            restart: int, finals: tuple[float, ...], seconds: float) -> Clustering:
    order = canonical_order(posterior)
    return Clustering(
        posterior=posterior[:, order],
        clusters=tuple(models[c] for c in order),
        log_likelihood=trace[-1],
        trace=tuple(trace),
        restart=restart,
        restart_log_likelihoods=finals,
        library=candidates.library,
        counters=replace(candidates.counters),
        seconds=seconds,
    )


def _refine(candidates: Candidates, sums: np.ndarray, fit: Clustering, settings: EMSettings) -> Clustering:
    """The exact phase from where ``fit`` ended: full fits and exact solves, until the tolerance holds again."""
    began = time.perf_counter()
    models, trace = _em(candidates, sums, fit.posterior, list(fit.clusters), settings, None, None, polishing=True,
                        exact=True)
    _, posterior = _posterior(candidates, models)
    return _result(candidates, posterior, models, list(fit.trace) + trace, restart=fit.restart,
                   finals=fit.restart_log_likelihoods, seconds=fit.seconds + time.perf_counter() - began)


def _without_weakest(candidates: Candidates, sums: np.ndarray, fit: Clustering, settings: EMSettings) -> Clustering:
    """``fit`` less the cluster whose removal costs the least log-likelihood, then the exact phase.

    Removing cluster ``b`` leaves the mixture of the others with their shares renormalised;
    its log-likelihood ``sum_n log sum_{c != b} pi_c / (1 - pi_b) p(tau_n | c)`` is exact from
    the clusters' likelihoods, so every ``b`` is tried and the best kept, its posterior the
    start of EM for one cluster fewer (component annihilation, as in Figueiredo and Jain 2002).
    """
    began = time.perf_counter()
    models = list(fit.clusters)
    per_cluster, shares = _per_cluster(candidates, models), np.array([c.share for c in models])
    removals = [_without(per_cluster, shares, removed) for removed in range(len(models))]
    removed = max(range(len(models)), key=lambda b: removals[b][0])  # the first of the best
    posterior = removals[removed][1]
    kept = [replace(c, share=float(share)) for c, share in
            zip(models[:removed] + models[removed + 1:], posterior.mean(axis=0), strict=True)]
    kept, trace = _em(candidates, sums, posterior, kept, settings, None, None, polishing=True, exact=True)
    _, posterior = _posterior(candidates, kept)
    return _result(candidates, posterior, kept, trace, restart=fit.restart, finals=fit.restart_log_likelihoods,
                   seconds=fit.seconds + time.perf_counter() - began)


def _posterior(candidates: Candidates, models: list[ClusterModel]) -> tuple[float, np.ndarray]:
    return _e_step(_per_cluster(candidates, models), np.array([c.share for c in models]))


def _per_cluster(candidates: Candidates, models: list[ClusterModel]) -> np.ndarray:
    """``(m, K)`` each trajectory's log-likelihood under each cluster's soft policy."""
    return np.stack([candidates.log_likelihoods(c.policy_id, c.beta * c.weight) for c in models], axis=1)


def _without(per_cluster: np.ndarray, shares: np.ndarray, removed: int) -> tuple[float, np.ndarray]:
    """The log-likelihood and posteriors of the mixture less cluster ``removed``, the others' shares renormalised.

    ``sum_n log sum_{c != b} pi_c / (1 - pi_b) p(tau_n | c)``: exact from the clusters' likelihoods.
    """
    rest = np.delete(shares, removed)
    rest = rest / rest.sum() if rest.sum() > 0 else np.full(rest.size, 1.0 / rest.size)
    return _e_step(np.delete(per_cluster, removed, axis=1), rest)


#: Steps of each temperature-and-weight fit while the partition settles, and in the final phase.
FIT_STEPS, POLISH_STEPS = 15, 200
#: Library policies (best at their own weights) whose fits the final phase tries beside the kept one.
POLISH_CANDIDATES = 3


def _em(
    candidates: Candidates,
    sums: np.ndarray,
    posterior: np.ndarray,
    models: list[ClusterModel] | None,
    settings: EMSettings,
    learner: np.random.SeedSequence | None,
    report: Callable[[int, float], None] | None,
    *,
    polishing: bool = False,
    exact: bool = False,
) -> tuple[list[ClusterModel], list[float]]:
    """Alternate M- and E-steps from a posterior; the models and the log-likelihood after each iteration.

    Short fits while the partition settles; once an iteration gains no more than the
    tolerance, full fits until it holds again, so that the log-likelihood of every fit is
    a maximum that fits of other ``K`` can be compared with. ``learner`` roots the learner's
    draws of a first M-step (``models`` None), cluster ``c`` at its child ``c``.
    """
    trace: list[float] = []
    for iteration in range(1, settings.max_iter + 1):
        models = _m_step(candidates, sums, posterior, models, settings, learner=learner,
                         fit_steps=POLISH_STEPS if polishing else FIT_STEPS, exact=exact)
        log_likelihood, posterior = _posterior(candidates, models)
        trace.append(log_likelihood)
        if report is not None:
            report(iteration, log_likelihood)
        if len(trace) > 1 and trace[-1] - trace[-2] <= settings.tol * abs(trace[-1]):
            if polishing:
                break
            polishing = True
    assert models is not None
    return models, trace


def _m_step(
    candidates: Candidates,
    sums: np.ndarray,
    posterior: np.ndarray,
    previous: list[ClusterModel] | None,
    settings: EMSettings,
    *,
    learner: np.random.SeedSequence | None,
    fit_steps: int,
    exact: bool = False,
) -> list[ClusterModel]:
    """Shares, then per cluster its ``mu_c`` and the reward, policy and temperature of the highest likelihood.

    A restart's first M-step learns each ``mu_c`` into the library by Algorithm 1, so that
    the library holds policies for every cluster's feature expectation; later M-steps add
    a policy only where the epsilon-better search finds one for a fitted weight.
    """
    mass = posterior.sum(axis=0)
    shares = mass / mass.sum()
    models = []
    for c in range(posterior.shape[1]):
        kept = previous[c] if previous is not None else None
        if mass[c] <= 0 and kept is not None:
            # an emptied cluster keeps its reward; its zero share gives it no trajectory
            models.append(replace(kept, share=0.0))
            continue
        # a cluster that starts empty (more clusters than distinct starting points) is fitted to all
        # trajectories alike and starts with a zero share
        responsibility = posterior[:, c] if mass[c] > 0 else np.full(posterior.shape[0], 1.0 / posterior.shape[0])
        mu = responsibility @ sums / responsibility.sum()
        if kept is None:
            assert learner is not None, "a first M-step learns, from its restart's stream"
            expert = Expert(StrategyKey(candidates.source, f"cluster-{c}"), mu)
            result = learn_strategies(candidates.mdp, [expert], candidates.library, epsilon=settings.epsilon,
                                      transfer=settings.transfer, seed=root(learner, c), step="hull",
                                      mu_tol=candidates.mu_tol)
            learned = result.strategies[0].counters
            assert learned is not None
            add_counts(candidates.counters, learned)
            candidates.counters.learned += 1
            # the learner records mu_c as a learned strategy: a transient of this M-step, not kept
            candidates.extend(replace(result.library, strategies=()))
        policy_id, scaled = _fit_cluster(candidates, responsibility, kept, settings,
                                         origin=f"cluster-{c}", fit_steps=fit_steps, exact=exact)
        beta = float(np.abs(scaled).sum())
        weight = scaled / beta if beta > 0 else candidates.library.weights[policy_id]
        models.append(ClusterModel(float(shares[c]), policy_id, weight, beta, mu))
    return models


def _fit_cluster(candidates: Candidates, responsibility: np.ndarray, kept: ClusterModel | None,
                 settings: EMSettings, *, origin: str, fit_steps: int,
                 exact: bool = False) -> tuple[int, np.ndarray]:
    """One cluster's ``(policy_id, beta w)``: never of a lower weighted log-likelihood than ``kept``'s.

    Fits start from ``kept`` and from the library's best policies at their own weights
    (one while the partition settles, ``POLISH_CANDIDATES`` in the final phase); the best
    fit's weight then draws the library's policy for it (eq. 3 and the epsilon-better
    search), which is fitted too. In the exact phase (``exact``) the best fit is spread
    (:meth:`Candidates.fit`) and the exact optimal policy of its weight is tried instead
    (:meth:`Candidates.exact_fit`), stored if it is kept.
    """
    step_weights = candidates.steps.counts.T @ responsibility
    starts = candidates.table_best(responsibility, POLISH_CANDIDATES if fit_steps == POLISH_STEPS else 1)
    if kept is not None:
        starts.insert(0, (kept.policy_id, kept.beta * kept.weight))
    best: tuple[int, np.ndarray, float] = (starts[0][0], starts[0][1], -np.inf)

    def consider(candidate: int, start: np.ndarray, spread: bool = False) -> None:
        """Fit ``beta w`` for one policy; keep it if its exact weighted log-likelihood is higher."""
        nonlocal best
        if not spread and candidate == best[0] and best[2] > -np.inf and np.array_equal(start, best[1]):
            return
        fitted, _ = candidates.fit(candidate, start, step_weights, fit_steps, spread=spread)
        value = float(responsibility @ candidates.log_likelihoods(candidate, fitted))
        if value > best[2]:
            best = (candidate, fitted, value)

    for candidate, start in starts:
        consider(candidate, start)
    if exact:
        consider(best[0], best[1], spread=True)  # the best policy's other maxima (docs/clustering.md, "Spread fits")
        solved = candidates.exact_fit(best[0], best[1], responsibility, step_weights, transfer=settings.transfer,
                                      fit_steps=fit_steps, origin=origin)
        if solved is not None and solved[3] > best[2]:
            solution, w_hat, scaled, value, stored = solved
            policy_id = stored if stored is not None else candidates.adopt(solution, w_hat, origin=origin)
            best = (policy_id, scaled, value)
        return best[0], best[1]
    direction = normalise(best[1])
    if direction is not None:
        drawn = candidates.policy_for(direction, epsilon=settings.epsilon, transfer=settings.transfer, origin=origin)
        if drawn != best[0]:
            consider(drawn, best[1])
    return best[0], best[1]
