"""The per-model planning cache: what a model's solves build once and share (docs/planning.md).

A model (:class:`~irlx.model.MDP`) is frozen; what its solves derive from it, the Bellman
operator, the fill order, the ordered systems and the sampler's cumulative rows, lives in one
:class:`PlanningCache` per model, held weakly by the model's identity: it goes when the model
goes, and nothing is written into the model itself.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from irlx.model import MDP

T = TypeVar("T")


@dataclass(eq=False)
class PlanningCache:
    """What the solves of one model build once: each entry made on first use by its builder.

    Entries (by name): ``operator`` (:class:`~irlx.planning.operator.BellmanOperator`),
    ``fill_order`` (an order or None), ``ordered_systems`` (the ordered rows of ``I - gamma P``),
    ``row_cumsum`` (the sampler's running sum of the transition data), ``soft_pattern_entries`` and
    ``stacked_transpose`` (the soft planner's: :mod:`~irlx.planning.soft`), ``constant_weight`` (MCE's target:
    :func:`irlx.learners.mce.constant_weight`); and the settings of its solves,
    ``krylov`` (whether BiCGSTAB may be tried; :func:`~irlx.planning.certified.use_krylov`). The cache never holds
    the model, so it does not keep it alive.
    """

    entries: dict[str, Any] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def get(self, name: str, build: Callable[[], T]) -> T:
        """The entry ``name``, built by ``build()`` the first time (None is a value like any other)."""
        try:
            return self.entries[name]
        except KeyError:
            pass
        value = build()  # outside the lock: a build may take seconds and need other entries
        with self._lock:
            return self.entries.setdefault(name, value)

    def put(self, name: str, value: Any) -> None:
        """Set an entry (a caller that builds a variant on purpose, such as a test forcing the factored operator)."""
        with self._lock:
            self.entries[name] = value

    def clear(self) -> None:
        with self._lock:
            self.entries.clear()


_CACHES: weakref.WeakKeyDictionary[MDP, PlanningCache] = weakref.WeakKeyDictionary()
_CACHES_LOCK = threading.Lock()


def planning_cache(mdp: MDP) -> PlanningCache:
    """The model's one :class:`PlanningCache`, made on first use."""
    with _CACHES_LOCK:
        cache = _CACHES.get(mdp)
        if cache is None:
            cache = _CACHES[mdp] = PlanningCache()
        return cache
