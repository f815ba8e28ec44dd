"""Learn strategies into a stored library and match them from it.

``learn`` holds its model (a shared lock: nobody removes or replaces it meanwhile), reads
the library once, learns without holding the library's lock (the long part), then merges
what it added into the library as it is *now*, under the library's lock, so two processes
learning into one library at once both keep every policy they add.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from irlx.api.demos import demos_source, load_demos
from irlx.errors import IrlxError
from irlx.learners import DEFAULT_LEARNER
from irlx.learners.lpal import stationary_policy
from irlx.learners.soft import soft_solutions, soft_stationary_policy
from irlx.library import DEFAULT_LIBRARY, MU_SOURCE, Expert, Library, StrategyKey
from irlx.limits import check_mu, check_seed
from irlx.model import MDP
from irlx.noise import bootstrap_sampler, noise_floor
from irlx.planning import resolve_mu_tol
from irlx.projection import Progress
from irlx.store import Store, write_npz
from irlx.streams import NOISE_FLOOR, stream
from irlx.transfer import (
    DEFAULT_EPSILON,
    DEFAULT_MAX_ITER,
    DEFAULT_TOL,
    MCE,
    LearnOutcome,
    StrategyResult,
    learn_strategies,
    match_strategies,
    record_strategies,
    rematched,
    soft_rematched,
)


def mu_strategy_name(mu: np.ndarray) -> str:
    """The name of a strategy given as ``--mu``: from its values, so the same ``mu`` always gets the same name.

    A library records strategies by source and name, and a name learned again from the same
    source replaces its entry: named by its values, a different ``mu`` gets an entry of its
    own in whichever run, or concurrent run, learns it, where a name by position (``mu-0`` for
    every run's first ``--mu``) would overwrite the record of a different strategy.
    """
    digest = hashlib.sha256(np.ascontiguousarray(mu, dtype=np.float64).tobytes()).hexdigest()
    return f"mu-{digest[:10]}"


def strategies_from(
    store: Store, mdp_name: str, mdp: MDP, *, demos: str | None = None, mus: Sequence[Sequence[float]] = ()
) -> list[Expert]:
    """The expert strategies to learn or match: one per demo label (its empirical mu), one per ``--mu``."""
    strategies: list[Expert] = []
    if demos is not None:
        demo_set = load_demos(store, mdp_name, mdp, demos)
        source = demos_source(store, demos)
        strategies += [Expert(StrategyKey(source, label), mu)
                       for label, mu in demo_set.feature_expectations(mdp).items()]
    for mu in mus:
        arr = np.asarray(mu, dtype=np.float64)
        if arr.shape != (mdp.n_features,) or not np.all(np.isfinite(arr)):
            raise IrlxError(f"{{mu}} must have {mdp.n_features} finite numbers (one per feature), got {arr.size}",
                            parameter="mu")
        strategies.append(Expert(StrategyKey(MU_SOURCE, mu_strategy_name(arr)), check_mu(arr, mdp.gamma)))
    if not strategies:
        raise IrlxError("give a demo set (name or .csv path) or at least one {mu}", parameter="mu")
    labels = {s.key.name for s in strategies if s.key.source != MU_SOURCE}
    clash = next((s.key.name for s in strategies if s.key.source == MU_SOURCE and s.key.name in labels), None)
    if clash is not None:
        raise IrlxError(f"demo label {clash!r} of {demos!r} is also the name of a {{mu}} strategy; rename the label",
                        parameter="mu")
    return strategies


def learn(
    store: Store,
    mdp_name: str,
    *,
    demos: str | None = None,
    mus: Sequence[Sequence[float]] = (),
    library: str = DEFAULT_LIBRARY,
    epsilon: float = DEFAULT_EPSILON,
    transfer: bool = True,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = DEFAULT_TOL,
    seed: int = 0,
    relearn: bool = False,
    step: str = "segment",
    progress: Progress | None = None,
    learner: str = DEFAULT_LEARNER,
    theta_cap: float | None = None,
    mu_tol: float | None = None,
) -> LearnOutcome:
    """Learn the strategies of ``demos`` and ``mus`` into the stored library (created if absent).

    The model is held (a shared lock) for the whole run: nobody removes or replaces it under the learner.
    ``learner="mce"`` stores soft policies (the library's soft kind); ``theta_cap`` is its cap on ``|theta_i|``.
    ``mu_tol`` is the relative error every solve certifies mu to (None: ``irlx.planning.MU_TOL``).
    """
    store.library_path(mdp_name, library)  # refuse a bad library name before the long work
    check_seed(seed)
    resolve_mu_tol(mu_tol)
    with store.using_model(mdp_name) as mdp:
        experts = strategies_from(store, mdp_name, mdp, demos=demos, mus=mus)
        store.check_writable(store.library_path(mdp_name, library))  # refuse a read-only store before computing
        return _learn(store, mdp_name, mdp, experts, library=library, epsilon=epsilon, transfer=transfer,
                      max_iter=max_iter, tol=tol, seed=seed, relearn=relearn, step=step, progress=progress,
                      learner=learner, theta_cap=theta_cap, mu_tol=mu_tol)


def _learn(store: Store, mdp_name: str, mdp: MDP, experts: list[Expert], *, library: str, epsilon: float,
           transfer: bool, max_iter: int, tol: float, seed: int, relearn: bool, step: str,
           progress: Progress | None, learner: str, theta_cap: float | None,
           mu_tol: float | None) -> LearnOutcome:
    snapshot = store.load_or_empty_library(mdp_name, mdp, library)
    result = learn_strategies(mdp, experts, snapshot, epsilon=epsilon, transfer=transfer, max_iter=max_iter,
                              tol=tol, seed=seed, relearn=relearn, step=step, progress=progress, learner=learner,
                              theta_cap=theta_cap, mu_tol=mu_tol)
    if learner == MCE:
        return _merge_soft(store, mdp_name, mdp, library, snapshot, result, transfer=transfer)
    added = result.library.tail(len(snapshot))
    final, first, reports = snapshot, len(snapshot), list(result.strategies)

    def merge(current: Library) -> Library:
        nonlocal first, reports
        merged = current.with_policies(added)
        # each strategy's mixture over the library as stored (others may have added policies meanwhile)
        first, reports = len(current), rematched(result.strategies, merged, len(snapshot), len(current) - len(snapshot),
                                                 transfer=transfer)
        return record_strategies(merged, reports, epsilon if transfer else float("nan"))

    if len(added) or any(r.counters is not None and r.counters.status != "reused" for r in result.strategies):
        final = store.update_library(mdp_name, mdp, library, merge)
    return replace(result, library=final, added_ids=list(range(first, first + len(added))), strategies=reports,
                   mdp_name=mdp_name)


def _merge_soft(store: Store, mdp_name: str, mdp: MDP, library: str, snapshot: Library, result: LearnOutcome, *,
                transfer: bool) -> LearnOutcome:
    """MCE's stored fits merged into the library as it is now, under its lock; others' soft policies are kept.

    Each strategy's answer is matched again over the merged soft policies (a baseline's stays its own).
    """
    before = {id(s) for s in snapshot.soft}
    fitted = tuple(s for s in result.library.soft if id(s) not in before)
    final, reports = snapshot, list(result.strategies)

    def merge(current: Library) -> Library:
        nonlocal reports
        merged = current.with_soft(fitted)
        reports = soft_rematched(mdp, result.strategies, merged, transfer=transfer)
        return merged

    if fitted:
        final = store.update_library(mdp_name, mdp, library, merge)
    return replace(result, library=final, strategies=reports, mdp_name=mdp_name)


def match(
    store: Store,
    mdp_name: str,
    *,
    demos: str | None = None,
    mus: Sequence[Sequence[float]] = (),
    library: str = DEFAULT_LIBRARY,
    rollouts: int = 0,
    length: int = 50,
    seed: int = 0,
    learner: str | None = None,
) -> tuple[Library, list[StrategyResult]]:
    """Match each strategy from the stored library; with ``rollouts`` also execute the mixture.

    The mixture is found in ``learner``'s norm (None: that of the learner that learned the strategy, else L2);
    with ``learner="mce"`` (or None for a strategy MCE learned, or a library of soft policies alone), over
    the library's soft policies (L2), each episode playing one of them.
    """
    mdp = store.load_model(mdp_name)
    experts = strategies_from(store, mdp_name, mdp, demos=demos, mus=mus)
    lib = store.load_library(mdp_name, library, mdp=mdp)
    if not len(lib) and learner != MCE:
        if not lib.soft:
            raise IrlxError(f"library {library!r} of model {mdp_name!r} holds no policy yet; run `irlx learn` first")
        if learner is not None:
            raise IrlxError(f"library {library!r} of model {mdp_name!r} holds soft policies alone (learned by mce), "
                            f"none for {learner}")
    results = match_strategies(mdp, lib, experts, rollouts=rollouts, length=length, seed=seed, learner=learner)
    if not rollouts or demos is None:
        return lib, results
    # a demo set's strategy is known by its demonstrations alone: they stand in for the expert's own
    # strategy, resampled (irlx.noise); a --mu strategy has no samples and no floor
    demo_set = load_demos(store, mdp_name, mdp, demos)
    floors: list[float | None] = []
    for index, expert in enumerate(experts):
        floor = None
        if expert.key.source != MU_SOURCE:
            recorded = demo_set.strategy_trajectories(expert.key.name)
            floor = noise_floor(mdp, bootstrap_sampler(mdp, recorded), demos=recorded.shape[0],
                                demo_length=recorded.shape[1], rollouts=rollouts, rollout_length=length,
                                draws=MATCH_NOISE_DRAWS, rng=stream(seed, NOISE_FLOOR, index))
        floors.append(floor)
    return lib, [replace(r, noise_floor=f) for r, f in zip(results, floors, strict=True)]


#: sample pairs behind the noise floor ``irlx match --rollouts`` prints
MATCH_NOISE_DRAWS = 20


def write_stationary_policies(path: str | Path, mdp: MDP, library: Library,
                              strategies: Sequence[StrategyResult]) -> Path:
    """Each strategy's mixture as one stationary policy (occupancy averaging), in an ``.npz``.

    One ``(N, M)`` array ``pi(a | s)`` per strategy, keyed by its name, written atomically at
    ``path``; a strategy matched by ``mce`` mixes the library's soft policies, the others its
    deterministic ones.
    """
    arrays = {}
    for r in strategies:
        if r.learner == MCE:
            arrays[r.key.name] = soft_stationary_policy(mdp, soft_solutions(mdp, library, r.point), r.point.mixture)
        else:
            arrays[r.key.name] = stationary_policy(mdp, library.policies[r.point.policy_ids], r.point.mixture)
    return write_npz(path, arrays, what="the stationary policies")
