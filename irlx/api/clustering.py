"""``irlx demo cluster`` over the store (docs/clustering.md): EM's outcome written as a labelled demo set."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from irlx.api.demos import demos_source, load_demos
from irlx.clustering import DEFAULT_MAX_ITER as DEFAULT_CLUSTER_ITER
from irlx.clustering import (
    DEFAULT_MAX_STRATEGIES,
    Clustering,
    ClusterProgress,
    EMSettings,
    adjusted_rand_index,
    check_steps,
    choose_strategies,
    cluster_demonstrations,
    labelled_set,
)
from irlx.clustering import DEFAULT_TOL as DEFAULT_CLUSTER_TOL
from irlx.demos import DemoSet
from irlx.errors import DemoError, ExistsError, ParameterError
from irlx.library import DEFAULT_LIBRARY, Library
from irlx.model import MDP
from irlx.planning import resolve_mu_tol
from irlx.streams import EM, purpose_key

if TYPE_CHECKING:
    from irlx.store import Store

__all__ = ["DEFAULT_CLUSTER_ITER", "DEFAULT_CLUSTER_TOL", "ClusteredSet", "cluster", "fitted_strategies",
           "kept_log_likelihood"]


@dataclass(frozen=True, eq=False)
class ClusteredSet:
    """``irlx demo cluster``'s outcome: the labelled demo set it made and the clustering behind it.

    Attributes:
        name: the new demo set's name.
        demos: the labelled set, trajectories in the source's order, with their posteriors.
        clustering: the chosen fit (its policy ids are those of ``library`` as stored).
        criterion: BIC per ``K`` when ``K`` was chosen (``--strategies auto``), else None.
        source_agreement: the adjusted Rand index against the source set's own labels when
            it had more than one, else None.
    """

    name: str
    mdp_name: str
    library: str
    demos: DemoSet
    clustering: Clustering
    added_ids: list[int]
    criterion: dict[int, float] | None = None
    source_agreement: float | None = None

    def as_json(self) -> dict[str, Any]:
        """The outcome as ``demo cluster --json`` prints it (docs/clustering.md)."""
        counts = np.bincount(self.demos.strategy, minlength=len(self.demos.labels))
        fit = self.clustering
        return {
            "name": self.name,
            "mdp": self.mdp_name,
            "library": self.library,
            "strategies": [
                {"name": label, "episodes": int(count), "weight": c.share, "policy_id": c.policy_id,
                 "reward_weight": c.weight.tolist(), "beta": c.beta, "mu": c.mu.tolist()}
                for label, count, c in zip(self.demos.labels, counts, fit.clusters, strict=True)
            ],
            "assignment": [self.demos.labels[i] for i in self.demos.strategy],
            "log_likelihood": fit.log_likelihood,
            "iterations": fit.iterations,
            "bic": fit.bic(),
            "criterion": None if self.criterion is None else {str(k): v for k, v in self.criterion.items()},
            "source_agreement": self.source_agreement,
            "restart_log_likelihoods": list(fit.restart_log_likelihoods),
            "policies_added": len(self.added_ids),
            "added_ids": self.added_ids,
            "solves": fit.counters.solves,
            "seconds": fit.seconds,
        }


def cluster(
    store: Store,
    mdp_name: str,
    demos: str,
    new: str,
    *,
    strategies: int | str,
    max_strategies: int = DEFAULT_MAX_STRATEGIES,
    library: str = DEFAULT_LIBRARY,
    settings: EMSettings | None = None,
    force: bool = False,
    progress: ClusterProgress | None = None,
    mu_tol: float | None = None,
) -> ClusteredSet:
    """Cluster the trajectories of ``demos`` into ``strategies`` (a number, or ``"auto"``: by BIC) as set ``new``.

    The policies EM adds go into the stored library, merged under its lock as ``learn``
    merges; ``irlx learn MDP NEW`` then learns the clusters from them. EM draws from
    ``settings.seed`` (``EMSettings.drawing_from(SEED)``: ``--seed SEED``'s own ``em`` stream,
    :mod:`irlx.streams`, unrelated to ``demo generate``'s or ``learn``'s); by default seed 0's.
    ``mu_tol`` is the relative error every solve certifies mu to (None: ``irlx.planning.MU_TOL``).
    """
    settings = EMSettings.drawing_from(0) if settings is None else settings
    resolve_mu_tol(mu_tol)
    if strategies != "auto" and (isinstance(strategies, bool) or not isinstance(strategies, int | np.integer)):
        raise ParameterError("strategies", f"takes a whole number or 'auto', got {strategies!r}")
    if store.demos_path(new).exists() and not force:
        raise ExistsError(f"demo set {new!r} already exists in {store.root} (remove it first, or {{force=True}})",
                          parameter="force")
    store.library_path(mdp_name, library)  # refuse a bad library name before the long work
    with store.using_model(mdp_name) as mdp:
        source = load_demos(store, mdp_name, mdp, demos)
        try:
            check_steps(source.trajectories)  # before the store's checks and any computing
        except DemoError as exc:
            raise DemoError(f"demo set {demos!r}: {exc}") from None
        for path in (store.demos_path(new), store.library_path(mdp_name, library)):
            store.check_writable(path)  # refuse a read-only store before computing
        return _cluster(store, mdp_name, mdp, source, demos_source(store, demos), new, strategies=strategies,
                        max_strategies=max_strategies, library=library, force=force, settings=settings,
                        progress=progress, mu_tol=mu_tol)


def _cluster(store: Store, mdp_name: str, mdp: MDP, source: DemoSet, source_name: str, new: str, *,
             strategies: int | str, max_strategies: int, library: str, force: bool, settings: EMSettings,
             progress: ClusterProgress | None, mu_tol: float | None) -> ClusteredSet:
    snapshot = store.load_or_empty_library(mdp_name, mdp, library)
    criterion = None
    began = time.perf_counter()
    if strategies == "auto":
        choice = choose_strategies(mdp, source.trajectories, snapshot, max_strategies=max_strategies,
                                   settings=settings, source=new, progress=progress, mu_tol=mu_tol)
        fit, criterion = choice.chosen, choice.criterion
    else:
        fit = cluster_demonstrations(mdp, source.trajectories, snapshot, strategies=int(strategies),
                                     settings=settings, source=new, progress=progress, mu_tol=mu_tol)
    fit = replace(fit, seconds=time.perf_counter() - began)  # EM's time in all: under auto, every K's fits
    added = fit.library.tail(len(snapshot))
    first = len(snapshot)
    if len(added):
        def merge(current: Library) -> Library:
            nonlocal first
            first = len(current)
            return current.with_policies(added)

        store.update_library(mdp_name, mdp, library, merge)
    # ids the run added move to where the merge put them (others may have added policies meanwhile)
    moved = [replace(c, policy_id=c.policy_id + (first - len(snapshot) if c.policy_id >= len(snapshot) else 0))
             for c in fit.clusters]
    fitted = len(moved)
    fit = replace(fit, clusters=tuple(moved), log_likelihood=kept_log_likelihood(fit))
    params = {"source": source_name, "clustered": {
        "strategies": strategies, "fitted_strategies": fitted, "library": library, "seed": _seed_param(settings.seed),
        "restarts": settings.restarts, "log_likelihood": fit.log_likelihood, "iterations": fit.iterations}}
    demo_set, fit = labelled_set(source, fit, params)
    agreement = adjusted_rand_index(source.strategy, demo_set.strategy) if len(source.labels) > 1 else None
    store.save_demos(new, demo_set, mdp_name=mdp_name, overwrite=force)
    return ClusteredSet(new, mdp_name, library, demo_set, fit, list(range(first, first + len(added))), criterion,
                        agreement)


def _seed_param(sequence: np.random.SeedSequence) -> int | dict[str, Any]:
    """The seed a set's params name: ``--seed``'s number when EM drew from its ``em`` stream, else the sequence."""
    if sequence.spawn_key == (purpose_key(EM),) and isinstance(sequence.entropy, int):
        return sequence.entropy
    return {"entropy": sequence.entropy, "spawn_key": list(sequence.spawn_key)}


def kept_log_likelihood(fit: Clustering) -> float:
    """The log-likelihood of the mixture the labelled set keeps: ``fit``'s without the clusters no trajectory prefers.

    With ``r_nc = pi_c p(tau_n | c) / Z_n`` the posterior and ``T`` the kept clusters' total share,
    the kept mixture's ``sum_n log sum_{c kept} (pi_c / T) p(tau_n | c)`` is
    ``log_likelihood + sum_n log sum_{c kept} r_nc - m log T``: exact from the posterior, and
    ``fit.log_likelihood`` itself when every cluster is some trajectory's most probable.
    """
    kept = np.unique(fit.assignment)
    if kept.size == fit.n_strategies:
        return fit.log_likelihood
    total = sum(fit.clusters[c].share for c in kept)
    kept_posterior = fit.posterior[:, kept].sum(axis=1)  # at least 1/K: each trajectory's argmax is kept
    return float(fit.log_likelihood + np.log(kept_posterior).sum() - fit.posterior.shape[0] * np.log(total))


def fitted_strategies(outcome: ClusteredSet) -> int:
    """How many clusters the written set's fit had before those no trajectory prefers were dropped."""
    return int(outcome.demos.params["clustered"]["fitted_strategies"])
