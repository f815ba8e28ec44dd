"""The feature-matching learners behind one protocol (docs/algorithm.md, section 9).

A learner is one module here exposing a :class:`Learner`: how it learns one strategy with
the paper's transfer (through :class:`~irlx.learners.working.WorkingLibrary` and its
epsilon-better tests) and without it, and the norm its mixtures are matched in. Every
learner stores the same thing, a deterministic policy optimal for its unit-L1 weight with
its certified ``mu``, so every learner's policies share one library. (``mce`` holds maximum
causal entropy IRL's solver and soft tests, and ``soft`` runs it per strategy as ``learn
--learner mce``, storing each stochastic answer as the library's soft kind; it is not behind
this protocol, which stores deterministic policies: ``irlx.transfer.learn_strategies`` runs it
by name, ``mce``.)
"""

from __future__ import annotations

from irlx.errors import UsageError
from irlx.learners import lpal, mwal, projection
from irlx.learners.protocol import DEFAULT_LEARNER, NORMS, Learner, Run, Settings, match_in
from irlx.learners.working import WorkingLibrary, epsilon_better_policy
from irlx.library import LEARNER_NAMES, Expert, Library

#: Every learner behind the protocol, by name, in the order the CLI lists them.
LEARNERS = {module.LEARNER.name: module.LEARNER for module in (projection, mwal, lpal)}
assert tuple(LEARNERS) == LEARNER_NAMES


def learner_for(name: str | None, library: Library | None = None, expert: Expert | None = None) -> Learner:
    """The learner called ``name``; None: the one that learned ``expert`` into ``library``, else the projection.

    An unknown name is refused in one line.
    """
    if name is None:
        recorded = library.learned(expert) if library is not None and expert is not None else None
        name = recorded.learner if recorded is not None else DEFAULT_LEARNER
    if name not in LEARNERS:
        raise UsageError(f"unknown learner {name!r}: give one of {', '.join(LEARNERS)}")
    return LEARNERS[name]


__all__ = ["DEFAULT_LEARNER", "LEARNERS", "LEARNER_NAMES", "NORMS", "Learner", "Run", "Settings", "WorkingLibrary",
           "epsilon_better_policy", "learner_for", "match_in"]
