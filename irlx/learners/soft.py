"""``irlx learn --learner mce``: maximum causal entropy IRL per strategy, stored as the library's soft kind.

Each strategy's answer is one stochastic policy, the soft-optimal policy of ``r = Phi theta``
fitted by :func:`irlx.learners.mce.fit` (docs/algorithm.md, section 9). The library stores
it as a :class:`~irlx.library.SoftStrategy` (``theta``, the soft policy's exact ``mu``, its
discounted causal entropy, the fit's status), never as deterministic policies: a library
holding one is written in format 3, which an irlx reading only format 2 refuses.

Without transfer the dual is fitted from ``theta = 0`` (the uniform policy). With transfer
the fit starts from the ``theta`` of the stored soft strategy whose ``mu`` is nearest
``mu_E`` (L2); a library without soft strategies starts it from 0, as without transfer. A
deterministic expert has no finite ``theta``: the fit stops at the cap on ``|theta_i|``
(status ``capped``), whose direction ``theta / ||theta||_1`` still makes the expert optimal.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from irlx.errors import ParameterError, UsageError
from irlx.learners.mce import THETA_CAP, fit
from irlx.library import Expert, Library, SoftStrategy, soft_as_record, soft_json
from irlx.limits import check_rollouts
from irlx.model import MDP
from irlx.planning.soft import soft_solve
from irlx.sampling import empirical_feature_expectations, sample_stochastic

if TYPE_CHECKING:
    from irlx.store import Store

#: The fit's tolerance on ``||mu_theta - mu_E||_inf`` (its gradient's sup norm).
DEFAULT_SOFT_TOL = 1e-8


@dataclass(frozen=True, eq=False)
class SoftResult:
    """One strategy's fit: the stored entry, where it started, and the optimiser's counts and CPU."""

    strategy: SoftStrategy
    start: str
    iterations: int
    evaluations: int
    cpu_seconds: float

    def as_json(self) -> dict[str, object]:
        return {**soft_json(self.strategy), "start": self.start, "iterations": self.iterations,
                "evaluations": self.evaluations, "cpu_seconds": self.cpu_seconds}


@dataclass(frozen=True, eq=False)
class SoftOutcome:
    """What ``learn --learner mce`` did: the library after it and one result per strategy."""

    library: Library
    strategies: list[SoftResult]
    transfer: bool
    cap: float
    cpu_seconds: float
    mdp_name: str | None = None

    def as_json(self) -> dict[str, object]:
        return {"mdp": self.mdp_name, "library": self.library.name, "learner": "mce", "transfer": self.transfer,
                "theta_cap": self.cap, "cpu_seconds": self.cpu_seconds,
                "strategies": [s.as_json() for s in self.strategies]}


def nearest_start(library: Library, mu_expert: np.ndarray) -> tuple[np.ndarray | None, str]:
    """The transfer's first ``theta``: the stored soft strategy's whose ``mu`` is nearest ``mu_E``, else None (0)."""
    if not library.soft:
        return None, "zero"
    distances = [float(np.linalg.norm(s.mu - mu_expert)) for s in library.soft]
    nearest = library.soft[int(np.argmin(distances))]
    return nearest.theta.copy(), nearest.key.label()


def learn_soft(mdp: MDP, experts: list[Expert], library: Library, *, transfer: bool = True,
               tol: float = DEFAULT_SOFT_TOL, cap: float = THETA_CAP, max_iter: int = 500) -> SoftOutcome:
    """Fit each expert in turn; each fitted strategy is recorded in the returned library (its soft kind)."""
    library.check_model(mdp)
    if not (tol > 0 and np.isfinite(tol)):
        raise ParameterError("tol", f"must be a positive number for the mce learner, got {tol}")
    if not (cap > 0 and np.isfinite(cap)):
        raise ParameterError("cap", f"must be a positive number, got {cap}")
    if max_iter < 1:
        raise ParameterError("max_iter", f"must be at least 1, got {max_iter}")
    checked = [Expert(key, library.check_mu(mu, f"expert mu of {key.name!r}")) for key, mu in experts]
    began = time.process_time()
    results = []
    for key, mu_expert in checked:
        start, origin = nearest_start(library, mu_expert) if transfer else (None, "zero")
        cpu = time.process_time()
        fitted = fit(mdp, mu_expert, start=start, tol=tol, cap=cap, max_iterations=max_iter)
        entry = SoftStrategy(key, mu_expert, fitted.theta, fitted.solution.mu, fitted.solution.entropy, fitted.error,
                             fitted.status, time.time())
        library = library.with_soft((entry,))
        results.append(SoftResult(entry, origin, fitted.iterations, fitted.evaluations, time.process_time() - cpu))
    return SoftOutcome(library, results, transfer, cap, time.process_time() - began)


def learn_stored(store: Store, mdp_name: str, experts_of: Callable[[MDP], list[Expert]], *, library: str,
                 transfer: bool, tol: float, cap: float, max_iter: int) -> SoftOutcome:
    """:func:`learn_soft` into the stored library: fitted from a snapshot, recorded under the library's lock.

    The model is held (a shared lock) for the whole run; strategies others recorded meanwhile are kept.
    """
    store.library_path(mdp_name, library)  # refuse a bad library name before the long work
    with store.using_model(mdp_name) as mdp:
        experts = experts_of(mdp)
        store.check_writable(store.library_path(mdp_name, library))
        snapshot = store.load_or_empty_library(mdp_name, mdp, library)
        outcome = learn_soft(mdp, experts, snapshot, transfer=transfer, tol=tol, cap=cap, max_iter=max_iter)
        fitted = tuple(result.strategy for result in outcome.strategies)
        final = store.update_library(mdp_name, mdp, library, lambda current: current.with_soft(fitted))
    return replace(outcome, library=final, mdp_name=mdp_name)


def soft_record(library: Library, expert: Expert) -> SoftStrategy | None:
    """The soft strategy that learning ``expert`` would replace (the same key, else its relearning rule)."""
    exact = [s for s in library.soft if s.key == expert.key]
    return next(iter(exact), None) or next(
        (s for s in library.soft if soft_as_record(s).is_relearned_by(*expert)), None)


@dataclass(frozen=True, eq=False)
class SoftMatch:
    """A strategy's stored soft policy against its ``mu_E``: the exact error and, with rollouts, the empirical one."""

    strategy: SoftStrategy
    expert_mu: np.ndarray
    error: float
    empirical_error: float | None

    def as_json(self) -> dict[str, object]:
        return {**soft_json(self.strategy), "expert_mu": self.expert_mu.tolist(), "error": self.error,
                "empirical_error": self.empirical_error}


def match_soft(mdp: MDP, library: Library, experts: list[Expert], *, rollouts: int = 0, length: int = 50,
               rng: np.random.Generator | None = None) -> list[SoftMatch]:
    """Each expert's stored soft policy (``learn --learner mce``); an expert without one is refused in one line."""
    check_rollouts(rollouts, length)
    out = []
    for expert in experts:
        mu_expert = library.check_mu(expert.mu, f"expert mu of {expert.key.name!r}")
        found = soft_record(library, Expert(expert.key, mu_expert))
        if found is None:
            raise UsageError(f"library {library.name!r} holds no soft strategy for {expert.key.label()!r}; "
                             "learn it with `irlx learn --learner mce` first")
        empirical = None
        if rollouts:
            assert rng is not None
            trajectories = sample_stochastic(mdp, soft_solve(mdp, found.theta).policy, rollouts, length, rng)
            empirical = float(np.linalg.norm(mu_expert - empirical_feature_expectations(mdp, trajectories)))
        out.append(SoftMatch(found, mu_expert, float(np.linalg.norm(found.mu - mu_expert)), empirical))
    return out
