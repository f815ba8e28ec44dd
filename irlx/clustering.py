"""Strategies from unlabelled demonstrations: EM over trajectories that draws its policies from the library.

A mixture of ``K`` strategies in the manner of Babes-Vroman et al. (2011), "Apprenticeship
learning about multiple intentions" (the paper's reference [9]); docs/clustering.md argues
each choice. Cluster ``c`` is a share ``pi_c`` and a soft policy: Boltzmann over the optimal
action values of one library policy's own reward weight ``w_c``, at a fitted inverse
temperature ``beta_c`` (:mod:`irlx.boltzmann`).

- E-step: each trajectory's posterior over the clusters from its log-likelihood under each
  cluster's soft policy.
- M-step: ``pi_c`` is the mean posterior. Cluster ``c``'s responsibility-weighted
  empirical feature expectation ``mu_c`` is learned into the library by Algorithm 1 (eq. 3,
  the tests of eq. 10 and 11, Lemma 1), which solves only where an epsilon-better policy
  can exist; then ``(w_c, beta_c)`` is the library weight and temperature of the highest
  responsibility-weighted log-likelihood. The previous choice is a candidate too, so no
  M-step lowers the expected complete log-likelihood and the log-likelihood never falls
  (generalised EM).

The library is the hypothesis space and grows where the clusters need it; every restart
and every ``K`` of :func:`choose_strategies` reuses what the others added.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.special import logsumexp

from irlx.boltzmann import (
    BETA_GRID,
    fit_scaled_weight,
    lookahead,
    observed_steps,
    policy_log_likelihoods,
    trajectory_log_likelihoods,
)
from irlx.errors import IrlxError
from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.partitions import canonical_order, kmeans
from irlx.planning import Evaluation, evaluate, optimal_policy
from irlx.projection import StrategyCounters, normalise
from irlx.sampling import discounts
from irlx.transfer import DEFAULT_EPSILON, epsilon_better_policy, learn_strategies

DEFAULT_RESTARTS = 4
DEFAULT_MAX_ITER = 100
#: EM stops when an iteration raises the log-likelihood by no more than this fraction of its magnitude.
DEFAULT_TOL = 1e-4
DEFAULT_MAX_STRATEGIES = 8

#: ``progress(K, restart, iteration, log_likelihood)`` after each EM iteration.
ClusterProgress = Callable[[int, int, int, float], None]


@dataclass(frozen=True, eq=False)
class ClusterModel:
    """One cluster: its share, the library policy whose reward it follows, and how softly.

    Attributes:
        share: ``pi_c``, the mixture weight (mean posterior).
        policy_id: the library policy whose reward weight ``w_c`` the soft policy maximises.
        weight: ``w_c`` (L1-normalised; the library's stored weight of ``policy_id``).
        beta: the fitted inverse temperature of the Boltzmann policy.
        mu: the responsibility-weighted empirical feature expectation.
    """

    share: float
    policy_id: int
    weight: np.ndarray
    beta: float
    mu: np.ndarray


@dataclass
class EMCounters(StrategyCounters):
    """What the M-steps cost: Algorithm 1's counters summed, feature expectations learned, policies evaluated."""

    learned: int = 0
    evaluations: int = 0


@dataclass(frozen=True, eq=False)
class Clustering:
    """The best of several EM restarts, its clusters in canonical order (see :func:`canonical_order`).

    Attributes:
        posterior: ``(m, K)`` each trajectory's posterior over the clusters.
        clusters: the ``K`` cluster models, in the posterior's column order.
        log_likelihood: ``sum_n log sum_c pi_c p(tau_n | c)``, each trajectory given its first state.
        trace: the log-likelihood after each iteration of the kept restart (non-decreasing).
        restart_log_likelihoods: the final log-likelihood of every restart.
        library: the library with every policy the M-steps added.
    """

    posterior: np.ndarray
    clusters: tuple[ClusterModel, ...]
    log_likelihood: float
    trace: tuple[float, ...]
    restart: int
    restart_log_likelihoods: tuple[float, ...]
    library: Library
    counters: EMCounters = field(default_factory=EMCounters)
    seconds: float = 0.0

    @property
    def n_strategies(self) -> int:
        return len(self.clusters)

    @property
    def iterations(self) -> int:
        return len(self.trace)

    @property
    def assignment(self) -> np.ndarray:
        """``(m,)`` each trajectory's most probable cluster (ties to the lowest index)."""
        return np.argmax(self.posterior, axis=1)

    def n_parameters(self) -> int:
        """Free parameters: per cluster a weight on the unit L1 sphere (k - 1), a temperature and a share, less one."""
        k = self.library.n_features
        return self.n_strategies * (k + 1) - 1

    def bic(self) -> float:
        """Schwarz's criterion on the trajectory log-likelihood, ``-2 LL + p ln m`` (lower is better)."""
        m = self.posterior.shape[0]
        return -2.0 * self.log_likelihood + self.n_parameters() * float(np.log(m))


@dataclass(frozen=True, eq=False)
class StrategyChoice:
    """``--strategies auto``: a clustering for each ``K`` and the BIC that chose one."""

    fits: tuple[Clustering, ...]

    @property
    def criterion(self) -> dict[int, float]:
        return {fit.n_strategies: fit.bic() for fit in self.fits}

    @property
    def chosen(self) -> Clustering:
        """The fit of the lowest BIC (ties: the smaller ``K``)."""
        return min(self.fits, key=lambda fit: (fit.bic(), fit.n_strategies))


def trajectory_feature_expectations(mdp: MDP, trajectories: np.ndarray) -> np.ndarray:
    """``(m, k)`` each trajectory's discounted feature sum ``sum_t gamma^t phi(s_t)`` (padding ``-1`` adds 0)."""
    trajectories = np.asarray(trajectories)
    weights = discounts(mdp.gamma, trajectories.shape[1])[None, :] * (trajectories >= 0)
    return np.einsum("it,itk->ik", weights, mdp.features[np.maximum(trajectories, 0)])


def mean_features(mdp: MDP, trajectories: np.ndarray) -> np.ndarray:
    """``(m, k)`` each trajectory's undiscounted mean feature vector: where it spends its time.

    What k-means starts each restart from: a strategy shows in where its trajectories go
    and stay, which the discounted sums, dominated by the first states, hide.
    """
    trajectories = np.asarray(trajectories)
    valid = trajectories >= 0
    totals = np.einsum("it,itk->ik", valid.astype(np.float64), mdp.features[np.maximum(trajectories, 0)])
    return totals / valid.sum(axis=1, keepdims=True)


class _Candidates:
    """The library as EM's hypothesis space: each policy's ``Psi`` and log-likelihood table, computed once.

    ``tables[i, b, n]`` is trajectory ``n``'s log-likelihood under the soft policy of
    policy ``i``'s own weight at ``BETA_GRID[b]``, so an M-step's search over the whole
    library is one product with the responsibilities.
    """

    def __init__(self, mdp: MDP, trajectories: np.ndarray, library: Library, source: str | None) -> None:
        self.mdp, self.source, self.counters = mdp, source, EMCounters()
        self.steps = steps = observed_steps(mdp, trajectories)
        self.library = library.tail(len(library))
        self.state_mu: list[np.ndarray] = []
        self.searched: list[np.ndarray] = []
        self.visits = mean_features(mdp, trajectories)
        self.tables = np.zeros((0, BETA_GRID.size, steps.n_trajectories))
        self.extend(library)

    def extend(self, library: Library, state_mu: np.ndarray | None = None) -> None:
        """Take in the policies of ``library`` beyond those already known (ids stay those of ``library``)."""
        first = len(self.library)
        self.library = library
        tables = []
        for i in range(first, len(library)):
            if state_mu is not None and i == len(library) - 1:
                psi = state_mu
            else:
                psi = evaluate(self.mdp, library.policies[i]).state_mu
                self.counters.evaluations += 1
            self.state_mu.append(psi)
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

    def table_best(self, responsibility: np.ndarray, count: int = 1) -> list[tuple[int, np.ndarray]]:
        """The ``count`` library policies of the highest ``sum_n r_n log p(tau_n)`` at their own weights.

        Each comes with ``beta w`` for its best ``beta`` of ``BETA_GRID``; best first.
        """
        scores = self.tables @ responsibility
        best_beta = np.argmax(scores, axis=1)
        order = np.argsort(-scores[np.arange(scores.shape[0]), best_beta], kind="stable")[:count]
        return [(int(i), BETA_GRID[best_beta[i]] * self.library.weights[i]) for i in order]

    def fit(self, policy_id: int, start: np.ndarray, step_weights: np.ndarray, steps: int) -> tuple[np.ndarray, float]:
        """The maximum-likelihood ``beta w`` for one policy's ``Q^pi`` (:func:`fit_scaled_weight`)."""
        features = lookahead(self.mdp, self.state_mu[policy_id], self.steps)
        return fit_scaled_weight(features, self.steps.log_transition, step_weights, start, max_iter=steps)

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
                                                   epsilon=epsilon, start=self.evaluation, counters=found)
            _count(self.counters, found)
            if solution is None:
                return init
        else:
            solution = optimal_policy(self.mdp, w_hat)
            self.counters.solves += 1
        return self.add(solution.policy, w_hat, solution.mu, solution.state_mu, origin=origin,
                        epsilon=epsilon if transfer else float("nan"))


def _e_step(log_likelihoods: np.ndarray, shares: np.ndarray) -> tuple[float, np.ndarray]:
    """The log-likelihood and the ``(m, K)`` posteriors, from ``(m, K)`` per-cluster log-likelihoods."""
    with np.errstate(divide="ignore"):
        joint = log_likelihoods + np.log(shares)[None, :]
    total = logsumexp(joint, axis=1)
    return float(total.sum()), np.exp(joint - total[:, None])


@dataclass(frozen=True)
class _Settings:
    max_iter: int
    tol: float
    epsilon: float
    transfer: bool
    progress: ClusterProgress | None


def cluster_demonstrations(
    mdp: MDP,
    trajectories: np.ndarray,
    library: Library,
    *,
    strategies: int,
    restarts: int = DEFAULT_RESTARTS,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = DEFAULT_TOL,
    epsilon: float = DEFAULT_EPSILON,
    transfer: bool = True,
    seed: int | np.random.SeedSequence = 0,
    source: str | None = None,
    progress: ClusterProgress | None = None,
) -> Clustering:
    """EM for a ``strategies``-cluster mixture over ``(m, L)`` trajectories; the best of ``restarts`` kept.

    Each restart starts from k-means on the trajectories' mean features (:func:`mean_features`), drawn
    from its own ``SeedSequence`` child, and stops when an iteration raises the
    log-likelihood by at most ``tol`` times its magnitude (after a last phase of full
    temperature fits) or after ``max_iter`` iterations. With ``transfer=False`` every policy
    comes from a cold solve and is stored (the no-transfer baseline, docs/algorithm.md section 3).
    The policies EM adds are recorded as added by ``(source, "cluster-c")``.
    """
    trajectories = np.asarray(trajectories)
    _check_settings(trajectories, strategies, restarts, max_iter, tol)
    library.check_model(mdp)
    candidates = _Candidates(mdp, trajectories, library, source)
    settings = _Settings(max_iter, tol, epsilon, transfer, progress)
    return _fit(candidates, trajectory_feature_expectations(mdp, trajectories), strategies, restarts, settings,
                _seed_sequence(seed))


def choose_strategies(
    mdp: MDP,
    trajectories: np.ndarray,
    library: Library,
    *,
    max_strategies: int = DEFAULT_MAX_STRATEGIES,
    restarts: int = DEFAULT_RESTARTS,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = DEFAULT_TOL,
    epsilon: float = DEFAULT_EPSILON,
    transfer: bool = True,
    seed: int | np.random.SeedSequence = 0,
    source: str | None = None,
    progress: ClusterProgress | None = None,
) -> StrategyChoice:
    """Cluster for every ``K`` from 1 to ``min(max_strategies, m)`` and choose by BIC (:meth:`Clustering.bic`).

    Each ``K`` draws from its own ``SeedSequence`` child, and starts from the library the
    smaller ``K`` grew. Once all are fitted, every fit is refined over the final library, so
    that the log-likelihoods the criterion compares are maxima over the same policies.
    """
    trajectories = np.asarray(trajectories)
    if max_strategies < 1:
        raise IrlxError(f"the most strategies to try must be at least 1, got {max_strategies}")
    top = min(max_strategies, trajectories.shape[0])
    _check_settings(trajectories, top, restarts, max_iter, tol)
    library.check_model(mdp)
    candidates = _Candidates(mdp, trajectories, library, source)
    settings = _Settings(max_iter, tol, epsilon, transfer, progress)
    sums = trajectory_feature_expectations(mdp, trajectories)
    streams = _seed_sequence(seed).spawn(top)
    fits = [_fit(candidates, sums, k, restarts, settings, stream)
            for k, stream in zip(range(1, top + 1), streams, strict=True)]
    return StrategyChoice(tuple(_refine(candidates, sums, fit, settings) for fit in fits))


def _check_settings(trajectories: np.ndarray, strategies: int, restarts: int, max_iter: int, tol: float) -> None:
    m = trajectories.shape[0] if trajectories.ndim == 2 else 0
    if m < 2:
        raise IrlxError(f"clustering needs at least two trajectories, the demo set has {m}")
    if not 1 <= strategies <= m:
        raise IrlxError(f"the number of strategies must lie in 1..{m} (one per trajectory at most), got {strategies}")
    if restarts < 1 or max_iter < 1:
        raise IrlxError(f"restarts and max-iter must be at least 1, got {restarts} and {max_iter}")
    if not tol >= 0:
        raise IrlxError(f"the log-likelihood tolerance must be non-negative, got {tol}")


def _seed_sequence(seed: int | np.random.SeedSequence) -> np.random.SeedSequence:
    return seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)


def _fit(candidates: _Candidates, sums: np.ndarray, strategies: int, restarts: int, settings: _Settings,
         seed: np.random.SeedSequence) -> Clustering:
    began = time.perf_counter()
    best: tuple[float, int, np.ndarray, list[ClusterModel], list[float]] | None = None
    finals: list[float] = []
    for restart, stream in enumerate(seed.spawn(restarts)):
        start_stream, learner_stream = stream.spawn(2)
        labels = kmeans(candidates.visits, strategies, np.random.default_rng(start_stream))
        learner_seed = int(learner_stream.generate_state(1)[0])
        report = None
        if settings.progress is not None:
            def report(iteration: int, log_likelihood: float, r: int = restart) -> None:
                settings.progress(strategies, r, iteration, log_likelihood)
        models, trace = _em(candidates, sums, np.eye(strategies)[labels], None, settings, learner_seed, report)
        log_likelihood, posterior = _posterior(candidates, models)
        finals.append(log_likelihood)
        if best is None or log_likelihood > best[0]:
            best = (log_likelihood, restart, posterior, models, trace)
    assert best is not None
    log_likelihood, restart, posterior, models, trace = best
    return _result(candidates, posterior, models, trace, restart=restart, finals=tuple(finals),
                   seconds=time.perf_counter() - began)


def _result(candidates: _Candidates, posterior: np.ndarray, models: list[ClusterModel], trace: list[float], *,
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


def _refine(candidates: _Candidates, sums: np.ndarray, fit: Clustering, settings: _Settings) -> Clustering:
    """Full temperature fits over the final library from where ``fit`` ended, until the tolerance holds again."""
    began = time.perf_counter()
    models, trace = _em(candidates, sums, fit.posterior, list(fit.clusters), settings, 0, None, polishing=True)
    _, posterior = _posterior(candidates, models)
    return _result(candidates, posterior, models, list(fit.trace) + trace, restart=fit.restart,
                   finals=fit.restart_log_likelihoods, seconds=fit.seconds + time.perf_counter() - began)


def _posterior(candidates: _Candidates, models: list[ClusterModel]) -> tuple[float, np.ndarray]:
    per_cluster = np.stack([candidates.log_likelihoods(c.policy_id, c.beta * c.weight) for c in models], axis=1)
    return _e_step(per_cluster, np.array([c.share for c in models]))


#: Steps of each temperature-and-weight fit while the partition settles, and in the final phase.
FIT_STEPS, POLISH_STEPS = 15, 200
#: Library policies (best at their own weights) whose fits the final phase tries beside the kept one.
POLISH_CANDIDATES = 3


def _em(
    candidates: _Candidates,
    sums: np.ndarray,
    posterior: np.ndarray,
    models: list[ClusterModel] | None,
    settings: _Settings,
    learner_seed: int,
    report: Callable[[int, float], None] | None,
    *,
    polishing: bool = False,
) -> tuple[list[ClusterModel], list[float]]:
    """Alternate M- and E-steps from a posterior; the models and the log-likelihood after each iteration.

    Short fits while the partition settles; once an iteration gains no more than the
    tolerance, full fits until it holds again, so that the log-likelihood of every fit is
    a maximum that fits of other ``K`` can be compared with.
    """
    trace: list[float] = []
    for iteration in range(1, settings.max_iter + 1):
        models = _m_step(candidates, sums, posterior, models, epsilon=settings.epsilon, transfer=settings.transfer,
                         learner_seed=learner_seed + iteration, fit_steps=POLISH_STEPS if polishing else FIT_STEPS)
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
    candidates: _Candidates,
    sums: np.ndarray,
    posterior: np.ndarray,
    previous: list[ClusterModel] | None,
    *,
    epsilon: float,
    transfer: bool,
    learner_seed: int,
    fit_steps: int,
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
            expert = Expert(StrategyKey(candidates.source, f"cluster-{c}"), mu)
            result = learn_strategies(candidates.mdp, [expert], candidates.library, epsilon=epsilon,
                                      transfer=transfer, seed=learner_seed + c, step="hull")
            learned = result.strategies[0].counters
            assert learned is not None
            _count(candidates.counters, learned)
            candidates.counters.learned += 1
            # the learner records mu_c as a learned strategy: a transient of this M-step, not kept
            candidates.extend(replace(result.library, strategies=()))
        policy_id, scaled = _fit_cluster(candidates, responsibility, kept, epsilon=epsilon, transfer=transfer,
                                         origin=f"cluster-{c}", fit_steps=fit_steps)
        beta = float(np.abs(scaled).sum())
        weight = scaled / beta if beta > 0 else candidates.library.weights[policy_id]
        models.append(ClusterModel(float(shares[c]), policy_id, weight, beta, mu))
    return models


def _fit_cluster(candidates: _Candidates, responsibility: np.ndarray, kept: ClusterModel | None, *,
                 epsilon: float, transfer: bool, origin: str, fit_steps: int) -> tuple[int, np.ndarray]:
    """One cluster's ``(policy_id, beta w)``: never of a lower weighted log-likelihood than ``kept``'s.

    Fits start from ``kept`` and from the library's best policies at their own weights
    (one while the partition settles, ``POLISH_CANDIDATES`` in the final phase); the best
    fit's weight then draws the library's policy for it (eq. 3 and the epsilon-better
    search), which is fitted too.
    """
    step_weights = candidates.steps.counts.T @ responsibility
    starts = candidates.table_best(responsibility, POLISH_CANDIDATES if fit_steps == POLISH_STEPS else 1)
    if kept is not None:
        starts.insert(0, (kept.policy_id, kept.beta * kept.weight))
    best: tuple[int, np.ndarray, float] = (starts[0][0], starts[0][1], -np.inf)

    def consider(candidate: int, start: np.ndarray) -> None:
        """Fit ``beta w`` for one policy; keep it if its exact weighted log-likelihood is higher."""
        nonlocal best
        if candidate == best[0] and best[2] > -np.inf and np.array_equal(start, best[1]):
            return
        fitted, _ = candidates.fit(candidate, start, step_weights, fit_steps)
        value = float(responsibility @ candidates.log_likelihoods(candidate, fitted))
        if value > best[2]:
            best = (candidate, fitted, value)

    for candidate, start in starts:
        consider(candidate, start)
    w_hat = normalise(best[1])
    if w_hat is not None:
        drawn = candidates.policy_for(w_hat, epsilon=epsilon, transfer=transfer, origin=origin)
        if drawn != best[0]:
            consider(drawn, best[1])
    return best[0], best[1]


def _count(counters: EMCounters, learned: StrategyCounters) -> None:
    for name in ("solves", "skipped_distance", "skipped_lp", "discarded", "policies_added"):
        setattr(counters, name, getattr(counters, name) + getattr(learned, name))
