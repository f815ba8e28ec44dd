"""The protocol every feature-matching learner follows: its settings, what one strategy's run returns, its norm.

A :class:`Learner` says how it learns one strategy with the paper's transfer (through
:class:`~irlx.learners.working.WorkingLibrary` and its epsilon-better tests) and without it,
and the norm its mixtures are matched in (docs/algorithm.md, section 9).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from irlx.hull import HullPoint, closest_point, closest_point_sup
from irlx.learners.working import WorkingLibrary
from irlx.library import LEARNER_NAMES, StrategyKey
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
