"""The Python API over the store: learn strategies into a library, match strategies from it.

These are what the CLI calls, one function per command, for notebook users as well::

    from irlx.api import learn, match
    from irlx.store import Store
    store = Store.open("store")
    outcome = learn(store, "grid", demos="experts", epsilon=0.1)

``learn`` reads the library once, learns without holding any lock (the long part), then
merges what it added into the library as it is *now*, under the library's lock, so two
processes learning into one library at once both keep every policy they add.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from irlx.demos import DemoSet, read_demo_csv
from irlx.errors import IrlxError
from irlx.hull import closest_point
from irlx.library import DEFAULT_LIBRARY, MU_SOURCE, Library
from irlx.model import MDP
from irlx.projection import Progress
from irlx.sampling import empirical_feature_expectations, sample_mixture
from irlx.store import Store
from irlx.transfer import (
    DEFAULT_EPSILON,
    DEFAULT_MAX_ITER,
    DEFAULT_TOL,
    StrategyReport,
    learn_strategies,
    record_strategies,
)


@dataclass(frozen=True, eq=False)
class LearnOutcome:
    """What ``irlx learn`` reports: the stored library and, per strategy, its match and counters."""

    mdp_name: str
    library: Library
    epsilon: float | None
    added_ids: list[int]
    strategies: list[StrategyReport]
    seconds: float
    cpu_seconds: float
    sources: tuple[str, ...] = ()

    def as_json(self) -> dict[str, object]:
        sources = self.sources or (None,) * len(self.strategies)
        return {
            "mdp": self.mdp_name,
            "library": self.library.name,
            "epsilon": self.epsilon,
            "policies": len(self.library),
            "added_ids": self.added_ids,
            "seconds": self.seconds,
            "cpu_seconds": self.cpu_seconds,
            "strategies": [{**s.as_json(), "source": source}
                           for s, source in zip(self.strategies, sources, strict=True)],
        }


@dataclass(frozen=True, eq=False)
class MatchResult:
    """One strategy matched from a library (eq. 2), with the empirical error of executing it."""

    name: str
    policy_ids: np.ndarray
    mixture: np.ndarray
    mu: np.ndarray
    error: float
    empirical_error: float | None
    empirical_mu: np.ndarray | None = None
    source: str | None = None

    def as_json(self) -> dict[str, object]:
        return {
            "name": self.name,
            "source": self.source,
            "policy_ids": self.policy_ids.tolist(),
            "lambda": self.mixture.tolist(),
            "mu": self.mu.tolist(),
            "error": self.error,
            "empirical_error": self.empirical_error,
        }


class Expert(NamedTuple):
    """One expert strategy to learn or match: its name, expert ``mu`` and source (see ``LearnedStrategy``)."""

    name: str
    mu: np.ndarray
    source: str


def _is_demo_file(store: Store, demos: str) -> bool:
    return demos.lower().endswith(".csv") or (Path(demos).is_file() and demos not in store.demo_names())


def demos_source(store: Store, demos: str) -> str:
    """The source recorded for the strategies of ``demos``: the stored set's name, or the CSV's absolute path."""
    return str(Path(demos).resolve()) if _is_demo_file(store, demos) else demos


def load_demos(store: Store, mdp_name: str, mdp: MDP, demos: str) -> DemoSet:
    """A stored demo set by name, or a demo CSV by path, checked against the model."""
    path = Path(demos)
    if _is_demo_file(store, demos):
        return read_demo_csv(path, mdp)
    demo_set, recorded_on = store.load_demos(demos)
    demo_set.check_model(mdp, where=f"demo set {demos!r} (recorded on model {recorded_on!r})")
    return demo_set


def mu_strategy_name(mu: np.ndarray) -> str:
    """The name of a strategy given as ``--mu``: from its values, so the same ``mu`` always gets the same name.

    A library records strategies by source and name, and a name learned again from the same
    source replaces its entry; a positional name (``mu-0`` for the first ``--mu`` of every
    run) made a later run, or a concurrent one, overwrite the record of a different strategy.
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
        strategies += [Expert(label, mu, source) for label, mu in demo_set.feature_expectations(mdp).items()]
    for mu in mus:
        arr = np.asarray(mu, dtype=np.float64)
        if arr.shape != (mdp.n_features,) or not np.all(np.isfinite(arr)):
            raise IrlxError(f"--mu must have {mdp.n_features} finite numbers (one per feature), got {arr.size}")
        strategies.append(Expert(mu_strategy_name(arr), arr, MU_SOURCE))
    if not strategies:
        raise IrlxError("give a demo set (name or .csv path) or at least one --mu")
    labels = {s.name for s in strategies if s.source != MU_SOURCE}
    clash = next((s.name for s in strategies if s.source == MU_SOURCE and s.name in labels), None)
    if clash is not None:
        raise IrlxError(f"demo label {clash!r} of {demos!r} is also the name of a --mu strategy; rename the label")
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
) -> LearnOutcome:
    """Learn the strategies of ``demos`` and ``mus`` into the stored library (created if absent)."""
    mdp = store.load_model(mdp_name)
    experts = strategies_from(store, mdp_name, mdp, demos=demos, mus=mus)
    store.library_path(mdp_name, library)  # refuse a bad library name before the long work
    snapshot = store.load_or_empty_library(mdp_name, mdp, library)
    # the learner reuses a strategy by name: show it only the records of these sources, never
    # another demo set's strategy of the same label
    own = snapshot.with_only_strategies_of([(e.source, e.name, e.mu) for e in experts])
    result = learn_strategies(mdp, [(e.name, e.mu) for e in experts], own, epsilon=epsilon, transfer=transfer,
                              max_iter=max_iter, tol=tol, seed=seed, relearn=relearn, step=step, progress=progress)
    added = result.library.tail(len(snapshot))
    source_of = {e.name: e.source for e in experts}  # names are unique within a run
    added = replace(added, origin_source=tuple(source_of.get(name, "") for name in added.origin))
    final, first, reports = snapshot, len(snapshot), list(result.strategies)

    def rematch(current: Library, merged: Library) -> list[StrategyReport]:
        """Each strategy's mixture over the library as stored (others may have added policies meanwhile)."""
        offset = len(current) - len(snapshot)
        out = []
        for report in result.strategies:
            if not transfer and report.counters.status != "reused":
                # the baseline's mixture stays over the policies it computed itself
                point = replace(report.match, policy_ids=report.match.policy_ids + offset)
            else:
                point = closest_point(merged.mu, report.expert_mu)
            out.append(replace(report, match=point))
        return out

    def merge(current: Library) -> Library:
        nonlocal first, reports
        merged = current.with_policies(added)
        first, reports = len(current), rematch(current, merged)
        return record_strategies(merged, reports, epsilon if transfer else float("nan"),
                                 sources=[e.source for e in experts])

    if len(added) or any(r.counters.status != "reused" for r in result.strategies):
        final = store.update_library(mdp_name, mdp, library, merge)
    return LearnOutcome(
        mdp_name=mdp_name,
        library=final,
        epsilon=epsilon if transfer else None,
        added_ids=list(range(first, first + len(added))),
        strategies=reports,
        seconds=result.seconds,
        cpu_seconds=result.cpu_seconds,
        sources=tuple(e.source for e in experts),
    )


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
) -> tuple[Library, list[MatchResult]]:
    """Match each strategy from the stored library; with ``rollouts`` also execute the mixture."""
    mdp = store.load_model(mdp_name)
    experts = strategies_from(store, mdp_name, mdp, demos=demos, mus=mus)
    lib = store.load_library(mdp_name, library, mdp=mdp)
    if not len(lib):
        raise IrlxError(f"library {library!r} of model {mdp_name!r} holds no policy yet; run `irlx learn` first")
    results = match_strategies(mdp, lib, [(e.name, e.mu) for e in experts], rollouts=rollouts, length=length,
                               seed=seed)
    return lib, [replace(r, source=e.source) for r, e in zip(results, experts, strict=True)]


def match_strategies(
    mdp: MDP,
    library: Library,
    strategies: Sequence[tuple[str, np.ndarray]],
    *,
    rollouts: int = 0,
    length: int = 50,
    seed: int = 0,
) -> list[MatchResult]:
    """Eq. (2) for each strategy; the empirical error is ``||mu_E - mu_hat_A||`` over ``rollouts`` episodes."""
    library.check_model(mdp)
    if rollouts < 0 or length < 1:
        raise IrlxError(f"rollouts must be >= 0 and length >= 1, got {rollouts} and {length}")
    rng = np.random.default_rng(seed)
    results = []
    for name, mu_expert in strategies:
        mu_expert = library.check_mu(mu_expert, f"expert mu of {name!r}")
        point = closest_point(library.mu, mu_expert)
        empirical_error = empirical_mu = None
        if rollouts:
            trajectories, _ = sample_mixture(mdp, library.policies[point.policy_ids], point.mixture, rollouts,
                                             length, rng)
            empirical_mu = empirical_feature_expectations(mdp, trajectories)
            empirical_error = float(np.linalg.norm(mu_expert - empirical_mu))
        results.append(MatchResult(name, point.policy_ids, point.mixture, point.mu, point.error, empirical_error,
                                   empirical_mu))
    return results
