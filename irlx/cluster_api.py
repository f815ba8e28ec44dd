"""``irlx.api.cluster``: ``irlx demo cluster`` over the store (docs/clustering.md), re-exported by :mod:`irlx.api`."""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from irlx.clustering import DEFAULT_MAX_ITER as DEFAULT_CLUSTER_ITER
from irlx.clustering import (
    DEFAULT_MAX_STRATEGIES,
    DEFAULT_RESTARTS,
    Clustering,
    ClusterProgress,
    check_steps,
    choose_strategies,
    cluster_demonstrations,
)
from irlx.clustering import DEFAULT_TOL as DEFAULT_CLUSTER_TOL
from irlx.demos import DemoSet
from irlx.errors import DemoError, IrlxError, UsageError
from irlx.library import DEFAULT_LIBRARY, Library
from irlx.limits import check_seed
from irlx.model import MDP
from irlx.partitions import ClusteredSet, adjusted_rand_index, labelled_set
from irlx.streams import EM, seed_sequence
from irlx.transfer import DEFAULT_EPSILON

if TYPE_CHECKING:
    from irlx.store import Store

__all__ = ["DEFAULT_CLUSTER_ITER", "DEFAULT_CLUSTER_TOL", "cluster", "fitted_strategies", "kept_log_likelihood"]


def cluster(
    store: Store,
    mdp_name: str,
    demos: str,
    new: str,
    *,
    strategies: int | str,
    max_strategies: int = DEFAULT_MAX_STRATEGIES,
    library: str = DEFAULT_LIBRARY,
    restarts: int = DEFAULT_RESTARTS,
    max_iter: int = DEFAULT_CLUSTER_ITER,
    tol: float = DEFAULT_CLUSTER_TOL,
    epsilon: float = DEFAULT_EPSILON,
    transfer: bool = True,
    seed: int = 0,
    force: bool = False,
    progress: ClusterProgress | None = None,
) -> ClusteredSet:
    """Cluster the trajectories of ``demos`` into ``strategies`` (a number, or ``"auto"``: by BIC) as set ``new``.

    The policies EM adds go into the stored library, merged under its lock as ``learn``
    merges; ``irlx learn MDP NEW`` then learns the clusters from them. EM draws from ``seed``'s
    own ``em`` stream (:mod:`irlx.streams`), unrelated to ``demo generate``'s or ``learn``'s.
    """
    if strategies != "auto" and isinstance(strategies, (str, bool)):
        raise UsageError(f"--strategies takes a number or 'auto', got {strategies!r}")
    if store.demos_path(new).exists() and not force:
        raise IrlxError(f"demo set {new!r} already exists in {store.root} (remove it first, or --force)")
    store.library_path(mdp_name, library)  # refuse a bad library name before the long work
    check_seed(seed)
    with store.using_model(mdp_name) as mdp:
        from irlx.api import demos_source, load_demos  # irlx.api re-exports this module's function

        source = load_demos(store, mdp_name, mdp, demos)
        try:
            check_steps(source.trajectories)  # before the store's checks and any computing
        except DemoError as exc:
            raise DemoError(f"demo set {demos!r}: {exc}") from None
        for path in (store.demos_path(new), store.library_path(mdp_name, library)):
            store.check_writable(path)  # refuse a read-only store before computing
        return _cluster(store, mdp_name, mdp, source, demos_source(store, demos), new, strategies=strategies,
                        max_strategies=max_strategies, library=library, force=force, seed=seed,
                        settings={"restarts": restarts, "max_iter": max_iter, "tol": tol, "epsilon": epsilon,
                                  "transfer": transfer, "seed": seed_sequence(seed, EM), "source": new,
                                  "progress": progress})


def _cluster(store: Store, mdp_name: str, mdp: MDP, source: DemoSet, source_name: str, new: str, *,
             strategies: int | str, max_strategies: int, library: str, force: bool, seed: int,
             settings: dict[str, Any]) -> ClusteredSet:
    snapshot = store.load_or_empty_library(mdp_name, mdp, library)
    criterion = None
    began = time.perf_counter()
    if strategies == "auto":
        choice = choose_strategies(mdp, source.trajectories, snapshot, max_strategies=max_strategies,
                                   mu_tol=store.mu_tol, **settings)
        fit, criterion = choice.chosen, choice.criterion
    else:
        fit = cluster_demonstrations(mdp, source.trajectories, snapshot, strategies=int(strategies),
                                     mu_tol=store.mu_tol, **settings)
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
        "strategies": strategies, "fitted_strategies": fitted, "library": library, "seed": seed,
        "restarts": settings["restarts"], "log_likelihood": fit.log_likelihood, "iterations": fit.iterations}}
    demo_set, fit = labelled_set(source, fit, params)
    agreement = adjusted_rand_index(source.strategy, demo_set.strategy) if len(source.labels) > 1 else None
    store.save_demos(new, demo_set, mdp_name=mdp_name, overwrite=force)
    return ClusteredSet(new, mdp_name, library, demo_set, fit, list(range(first, first + len(added))), criterion,
                        agreement)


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
