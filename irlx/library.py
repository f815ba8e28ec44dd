"""The epsilon-better policy library ``Pi_A`` (paper Sec. III-C) and the strategies learned into it.

A library is plain data: ``T`` deterministic policies, each optimal for its stored
L1-normalised weight ``w_hat_i``, with its exact feature expectation ``mu_i`` and value
``w_hat_i^T mu_i``, the epsilon it was admitted under and its provenance. It belongs to
one model fingerprint. The store persists it; the learners return new libraries.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple, TypeVar

import numpy as np

from irlx import defaults
from irlx.errors import AmbiguousNameError, FingerprintError, ModelError
from irlx.model import MDP

DEFAULT_LIBRARY = defaults.LIBRARY
#: The learners a strategy may be recorded as learned by (irlx.learners), the default first.
LEARNER_NAMES = defaults.LEARNER_NAMES

#: The source of a strategy given as ``--mu`` (not a valid demo set name, so never one).
MU_SOURCE = "--mu"


class StrategyKey(NamedTuple):
    """What names a strategy: its ``source`` and its ``name`` there.

    ``source`` is the name of the stored demo set whose label is ``name``,
    :data:`MU_SOURCE` for a ``--mu`` (named by a hash of its values), the absolute path of a
    demo CSV, or ``None`` where unknown (records written before irlx kept sources). Demo
    sets that share labels give different strategies.
    """

    source: str | None
    name: str

    @property
    def qualified_name(self) -> str:
        """``SOURCE/NAME``, the name no other strategy of a library shares (``/NAME`` without a source)."""
        return f"{self.source or ''}/{self.name}"

    def label(self) -> str:
        """``SOURCE/NAME`` where the source is known, else the bare name (tables, the policies' provenance)."""
        return self.qualified_name if self.source else self.name


class Expert(NamedTuple):
    """One expert strategy to learn or match: its key and its (empirical) feature expectation ``mu_E``."""

    key: StrategyKey
    mu: np.ndarray


#: a library's record of a learned strategy: a hard one (eq. 2's mixture) or a soft one (MCE's fit)
_Record = TypeVar("_Record", "LearnedStrategy", "SoftStrategy")


def _relearns(recorded: StrategyKey, recorded_mu: np.ndarray, key: StrategyKey, expert_mu: np.ndarray) -> bool:
    """The one rule of which record learning ``(key, expert_mu)`` replaces (``LearnedStrategy.is_relearned_by``)."""
    if key.name != recorded.name:
        return False
    if key.source is not None and recorded.source is not None:
        return key.source == recorded.source
    return key.source == recorded.source or np.array_equal(expert_mu, recorded_mu)


def _replaced(records: Sequence[_Record], expert: Expert) -> _Record | None:
    """The record of ``records`` that learning ``expert`` replaces: the one of its key, else one it relearns."""
    exact = next((r for r in records if r.key == expert.key), None)
    return exact if exact is not None else next((r for r in records if r.is_relearned_by(*expert)), None)


@dataclass(frozen=True, eq=False)
class LearnedStrategy:
    """A strategy as its library records it: eq. (2)'s mixture over the library and its exact error."""

    key: StrategyKey
    expert_mu: np.ndarray
    policy_ids: np.ndarray
    mixture: np.ndarray
    error: float
    epsilon: float
    learned_at: float
    #: the learner that learned it (irlx.learners); its mixture and ``error`` are in that learner's norm
    learner: str = "projection"

    def is_relearned_by(self, key: StrategyKey, expert_mu: np.ndarray) -> bool:
        """Whether learning the expert ``(key, expert_mu)`` replaces this record: the same name from the same source.

        Where either side has no source (an older file, or a caller that gave none), the
        expert ``mu`` must be bit-identical too, so another expert's record is never replaced.
        """
        return _relearns(self.key, self.expert_mu, key, expert_mu)


@dataclass(frozen=True, eq=False)
class SoftStrategy:
    """A strategy learned by maximum causal entropy IRL (docs/algorithm.md, section 9): a library entry of kind soft.

    Its answer is one stochastic policy, the soft-optimal policy of ``r = Phi theta``, which
    ``theta`` determines; ``theta`` is unnormalised (``||theta||_1`` the inverse temperature).
    ``mu`` and ``entropy`` (the discounted causal entropy) are that policy's exact ones;
    ``error`` is ``||mu - mu_E||_2``; ``status`` the fit's (``matched``, ``capped``, ``stopped``).
    """

    key: StrategyKey
    expert_mu: np.ndarray
    theta: np.ndarray
    mu: np.ndarray
    entropy: float
    error: float
    status: str
    learned_at: float

    def is_relearned_by(self, key: StrategyKey, expert_mu: np.ndarray) -> bool:
        """Whether learning ``(key, expert_mu)`` by MCE replaces this entry (``LearnedStrategy``'s rule)."""
        return _relearns(self.key, self.expert_mu, key, expert_mu)

    @property
    def inverse_temperature(self) -> float:
        """``||theta||_1``."""
        return float(np.abs(self.theta).sum())

    @property
    def slack(self) -> float:
        """``H / ||theta||_1``: by how much any policy can beat this one at its unit-L1 weight."""
        return float(self.entropy) / self.inverse_temperature if np.any(self.theta) else float("inf")


def describe_source(source: str | None) -> str:
    """A source as the user knows it, for messages."""
    if source is None:
        return "no recorded source"
    if source == MU_SOURCE:
        return "--mu"
    if source.startswith("/"):
        return f"file {source}"
    return f"demo set {source!r}"


@dataclass(frozen=True, eq=False)
class Library:
    """``Pi_A``: arrays indexed by policy id ``0..T-1``.

    Attributes:
        policies: ``(T, N)`` actions.
        weights: ``(T, k)`` L1-normalised weights, each policy optimal for its own.
        mu: ``(T, k)`` exact feature expectations.
        values: ``(T,)`` ``w_hat_i^T mu_i``.
        epsilon: ``(T,)`` the epsilon under which each policy was admitted (NaN: no transfer).
        added_by: ``(T,)`` the key of the strategy that added each policy (its source ``None``
            where unknown: libraries written before sources were kept).
        iteration: ``(T,)`` projection iteration that added it (0: the initial random weight).
        added_at: ``(T,)`` Unix time it was added.
        strategies: the strategies learned into the library; one per key, last learning wins.
        soft: the strategies learned by maximum causal entropy IRL, each with its soft policy's
            ``theta`` (a library of format 3: docs/store-format.md); one per key, last learning wins.
    """

    name: str
    fingerprint: str
    n_states: int
    n_features: int
    policies: np.ndarray
    weights: np.ndarray
    mu: np.ndarray
    values: np.ndarray
    epsilon: np.ndarray
    added_by: tuple[StrategyKey, ...]
    iteration: np.ndarray
    added_at: np.ndarray
    strategies: tuple[LearnedStrategy, ...] = field(default=())
    soft: tuple[SoftStrategy, ...] = field(default=())

    @classmethod
    def empty(cls, name: str, mdp: MDP) -> Library:
        n, k = mdp.n_states, mdp.n_features
        return cls(
            name=name,
            fingerprint=mdp.fingerprint,
            n_states=n,
            n_features=k,
            policies=np.zeros((0, n), dtype=np.int64),
            weights=np.zeros((0, k)),
            mu=np.zeros((0, k)),
            values=np.zeros(0),
            epsilon=np.zeros(0),
            added_by=(),
            iteration=np.zeros(0, dtype=np.int64),
            added_at=np.zeros(0),
        )

    def __len__(self) -> int:
        return int(self.policies.shape[0])

    def check_model(self, mdp: MDP) -> None:
        """A library belongs to one model fingerprint and refuses any other."""
        if self.fingerprint != mdp.fingerprint:
            raise FingerprintError(
                f"library {self.name!r} belongs to model {self.fingerprint}, not to this model ({mdp.fingerprint})"
            )

    def check_mu(self, mu: np.ndarray, what: str = "mu") -> np.ndarray:
        arr = np.asarray(mu, dtype=np.float64)
        if arr.shape != (self.n_features,) or not np.all(np.isfinite(arr)):
            raise ModelError(f"{what} must be {self.n_features} finite numbers (one per feature), got {arr.shape}")
        return arr

    def strategy(self, name: str) -> LearnedStrategy | None:
        """The learned strategy that ``name`` names: a bare ``NAME`` or ``SOURCE/NAME``; None if none does.

        Raises:
            AmbiguousNameError: several strategies answer to ``name`` (demo sets sharing a
                label); the message lists their ``SOURCE/NAME`` forms.
        """
        found = [s for s in self.strategies if name in (s.key.name, s.key.qualified_name)]
        if len(found) > 1:
            sources = ", ".join(describe_source(s.key.source) for s in found)
            forms = ", ".join(s.key.qualified_name for s in found)
            raise AmbiguousNameError(
                f"library {self.name!r} has {len(found)} strategies named {name!r} (from {sources});"
                f" name one as SOURCE/NAME: {forms}"
            )
        return found[0] if found else None

    def learned(self, expert: Expert) -> LearnedStrategy | None:
        """The record that learning ``expert`` would replace (same key; see ``is_relearned_by``), if any."""
        return _replaced(self.strategies, expert)

    def learned_soft(self, expert: Expert) -> SoftStrategy | None:
        """The soft strategy that learning ``expert`` by MCE would replace (``learned``'s rule), if any."""
        return _replaced(self.soft, expert)

    def learner_of(self, expert: Expert) -> str | None:
        """The learner that last learned ``expert`` into this library (``mce`` for a soft strategy), if any."""
        hard, soft = self.learned(expert), self.learned_soft(expert)
        if soft is not None and (hard is None or soft.learned_at >= hard.learned_at):
            return "mce"
        return hard.learner if hard is not None else None

    def with_policies(self, added: Library) -> Library:
        """This library followed by the policies of ``added`` (same model), ids renumbered after ours."""
        if added.fingerprint != self.fingerprint:
            raise FingerprintError("cannot merge libraries of different models")
        return replace(
            self,
            policies=np.concatenate([self.policies, added.policies]),
            weights=np.concatenate([self.weights, added.weights]),
            mu=np.concatenate([self.mu, added.mu]),
            values=np.concatenate([self.values, added.values]),
            epsilon=np.concatenate([self.epsilon, added.epsilon]),
            added_by=self.added_by + added.added_by,
            iteration=np.concatenate([self.iteration, added.iteration]),
            added_at=np.concatenate([self.added_at, added.added_at]),
        )

    def with_strategies(self, learned: tuple[LearnedStrategy, ...]) -> Library:
        """Record learned strategies; one learned again from the same source replaces its earlier entry.

        The same name from another source is another strategy: both records are kept. A
        record given without a source keeps the source of the one it replaces.
        """
        recorded = list(self.strategies)
        for new in learned:
            replaced = [s for s in recorded if s.is_relearned_by(new.key, new.expert_mu)]
            known = next((s.key.source for s in replaced if s.key.source is not None), None)
            if new.key.source is None and known is not None:
                new = replace(new, key=new.key._replace(source=known))
            recorded = [s for s in recorded if all(s is not r for r in replaced)] + [new]
        return replace(self, strategies=tuple(recorded))

    def with_soft(self, learned: tuple[SoftStrategy, ...]) -> Library:
        """Record soft strategies; one learned again (``LearnedStrategy.is_relearned_by``'s rule) replaces its entry."""
        recorded = list(self.soft)
        for new in learned:
            recorded = [s for s in recorded if not s.is_relearned_by(new.key, new.expert_mu)] + [new]
        return replace(self, soft=tuple(recorded))

    def tail(self, start: int) -> Library:
        """The policies with ids ``start..T-1``, as a library of their own (what a run added)."""
        sl = slice(start, None)
        return replace(
            self,
            policies=self.policies[sl],
            weights=self.weights[sl],
            mu=self.mu[sl],
            values=self.values[sl],
            epsilon=self.epsilon[sl],
            added_by=self.added_by[sl],
            iteration=self.iteration[sl],
            added_at=self.added_at[sl],
            strategies=(),
            soft=(),
        )

    def as_json(self) -> dict[str, object]:
        """The library as ``library show --json`` prints it: every policy and every learned strategy.

        A policy's ``strategy`` and ``source`` name the strategy that added it (``source``
        ``None`` where unknown); ``added_by`` is the two as one ``SOURCE/NAME`` label.
        """
        policies = [
            {"id": i, "weight": self.weights[i].tolist(), "mu": self.mu[i].tolist(), "value": float(self.values[i]),
             "epsilon": _number_or_none(self.epsilon[i]), "strategy": self.added_by[i].name,
             "source": self.added_by[i].source, "added_by": self.added_by[i].label(),
             "iteration": int(self.iteration[i]), "added_at": float(self.added_at[i])}
            for i in range(len(self))
        ]
        strategies = [
            {"name": s.key.name, "source": s.key.source, "qualified_name": s.key.qualified_name, "error": s.error,
             "policy_ids": s.policy_ids.tolist(), "lambda": s.mixture.tolist(), "expert_mu": s.expert_mu.tolist(),
             "epsilon": _number_or_none(s.epsilon), "learner": s.learner}
            for s in self.strategies
        ]
        document: dict[str, object] = {"library": self.name, "fingerprint": self.fingerprint, "policies": policies,
                                       "strategies": strategies}
        if self.soft:
            document["soft"] = [soft_json(s) for s in self.soft]
        return document

    def value_surface(self, w: np.ndarray) -> np.ndarray:
        """``max_i w^T mu_i`` for each row of ``w`` (the paper's Fig. 2 value surface)."""
        return (np.atleast_2d(w) @ self.mu.T).max(axis=1)


def soft_json(s: SoftStrategy) -> dict[str, object]:
    """A soft strategy as ``library show --json`` and ``learn --json`` print it."""
    return {"name": s.key.name, "source": s.key.source, "qualified_name": s.key.qualified_name,
            "learner": "mce", "kind": "soft", "theta": s.theta.tolist(), "inverse_temperature": s.inverse_temperature,
            "mu": s.mu.tolist(), "entropy": s.entropy, "slack": s.slack if np.isfinite(s.slack) else None,
            "error": s.error, "status": s.status, "expert_mu": s.expert_mu.tolist()}


def _number_or_none(value: float) -> float | None:
    """NaN (no epsilon: the no-transfer baseline) as JSON's null."""
    return None if np.isnan(value) else float(value)
