"""A fitted mixture of strategies: its clusters, their posteriors, and the labelled set they make.

EM (:mod:`irlx.clustering.em`) returns a :class:`Clustering`; ``--strategies auto`` a
:class:`StrategyChoice` over several ``K`` (docs/clustering.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from irlx.clustering.candidates import EMCounters
from irlx.demos import DemoSet
from irlx.library import Library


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


@dataclass(frozen=True, eq=False)
class Clustering:
    """The best of several EM restarts, its clusters in canonical order (see :func:`canonical_order`).

    Attributes:
        posterior: ``(m, K)`` each trajectory's posterior over the clusters.
        clusters: the ``K`` cluster models, in the posterior's column order.
        log_likelihood: ``sum_n log sum_c pi_c p(tau_n | c)``, each trajectory given its first state.
        trace: the log-likelihood after each iteration of the kept restart (non-decreasing).
        restart: the index in ``restart_log_likelihoods`` of the kept run.
        restart_log_likelihoods: the final log-likelihood of every restart (the kept one's after
            its exact phase), then of every split-and-merge move (after the exact phase for the
            move each round judged; docs/clustering.md, "Split and merge").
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


def labelled_set(source: DemoSet, fit: Clustering, params: Mapping[str, object]) -> tuple[DemoSet, Clustering]:
    """The source's trajectories labelled ``cluster-0 ...`` by their most probable cluster, posteriors kept.

    A cluster that is no trajectory's most probable one cannot be a strategy of a demo set:
    it is dropped, with its column of the posteriors and its share (the rest renormalised, so
    the shares still sum to 1), and so from the returned clustering.
    """
    assignment = fit.assignment
    kept = np.unique(assignment)  # the canonical order numbers clusters with members first
    posterior = fit.posterior[:, kept]
    posterior = posterior / posterior.sum(axis=1, keepdims=True)
    labels = tuple(f"cluster-{c}" for c in range(kept.size))
    demos = DemoSet(source.trajectories, np.searchsorted(kept, assignment), labels, source.fingerprint,
                    params=dict(params), posterior=posterior)
    total = float(sum(fit.clusters[c].share for c in kept))
    clusters = tuple(replace(fit.clusters[c], share=fit.clusters[c].share / total if total > 0 else 1.0 / kept.size)
                     for c in kept)
    return demos, replace(fit, posterior=posterior, clusters=clusters)
