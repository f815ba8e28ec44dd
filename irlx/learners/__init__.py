"""The feature-matching learners behind one protocol (docs/algorithm.md, section 9).

A learner is one module here exposing a :class:`Learner`: how it learns one strategy with
the paper's transfer (through :class:`~irlx.learners.working.WorkingLibrary` and its
epsilon-better tests) and without it, and the norm its mixtures are matched in. Every
learner stores the same thing, a deterministic policy optimal for its unit-L1 weight with
its certified ``mu``, so every learner's policies share one library. (``mce`` holds maximum
causal entropy IRL's solver and soft tests, and ``soft`` runs it per strategy as ``learn
--learner mce``, storing each stochastic answer as the library's soft kind; it is not behind
this protocol, which stores deterministic policies.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from irlx.errors import UsageError
from irlx.hull import HullPoint, closest_point, closest_point_sup
from irlx.learners.working import WorkingLibrary, epsilon_better_policy
from irlx.library import LEARNER_NAMES, Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.projection import Progress, StrategyCounters

DEFAULT_LEARNER = LEARNER_NAMES[0]
#: The norms a learner matches in: eq. (2)'s L2, or the sup norm of MWAL's game and LPAL's LP.
NORMS = ("l2", "sup")


@dataclass(frozen=True, eq=False)
class Settings:
    """The settings of one learning run, shared by its strategies."""

    epsilon: float
    max_iter: int
    tol: float
    rng: np.random.Generator
    solver_tol: float = 1e-8
    progress: Progress | None = None
    step: str = "segment"
    #: the relative error every solve certifies mu to (None: ``irlx.planning.MU_TOL``)
    mu_tol: float | None = None


@dataclass
class Run:
    """What learning one strategy did: its counters and, for MWAL, Syed's uniform mixture of its iterates.

    ``uniform`` holds ids into the working library and its error in the learner's norm.
    """

    counters: StrategyCounters
    uniform: HullPoint | None = None


#: ``(mdp, work, key, mu_E, settings) -> Run``: one strategy learned into the working library in place.
Learn = Callable[[MDP, WorkingLibrary, StrategyKey, np.ndarray, Settings], Run]


@dataclass(frozen=True, eq=False)
class Learner:
    """One learner: its name, its norm, and how it learns a strategy with and without transfer.

    ``with_transfer`` may reuse any stored policy and stores a new one only when the
    epsilon-better tests allow; ``from_scratch`` (the baseline) solves cold and stores every
    policy it computes. ``options`` names the ``learn`` options beyond the common ones that apply.
    """

    name: str
    norm: str
    with_transfer: Learn
    from_scratch: Learn
    options: frozenset[str] = frozenset()

    def match(self, mus: np.ndarray, target: np.ndarray) -> HullPoint:
        """The mixture of the rows of ``mus`` closest to ``target`` in this learner's norm."""
        return match_in(self.norm, mus, target)


def match_in(norm: str, mus: np.ndarray, target: np.ndarray) -> HullPoint:
    """Eq. (2) in ``norm``: the L2 closest point (a QP), or the sup-norm one (an LP)."""
    if norm == "l2":
        return closest_point(mus, target)
    return closest_point_sup(mus, target).point


def learner_for(name: str | None, library: Library | None = None, expert: Expert | None = None) -> Learner:
    """The learner called ``name``; None: the one that learned ``expert`` into ``library``, else the projection.

    An unknown name is refused in one line.
    """
    from irlx.learners import lpal, mwal, projection

    known = {module.LEARNER.name: module.LEARNER for module in (projection, mwal, lpal)}
    assert tuple(known) == LEARNER_NAMES
    if name is None:
        recorded = library.learned(expert) if library is not None and expert is not None else None
        name = recorded.learner if recorded is not None else DEFAULT_LEARNER
    if name not in known:
        raise UsageError(f"unknown learner {name!r}: give one of {', '.join(known)}")
    return known[name]


__all__ = ["DEFAULT_LEARNER", "LEARNER_NAMES", "NORMS", "Learner", "Run", "Settings", "WorkingLibrary",
           "epsilon_better_policy", "learner_for", "match_in"]
