"""The one exception family for what a user can get wrong.

The CLI turns every :class:`IrlxError` into one line on stderr and exit status 2;
anything else escaping the library is a bug.
"""

from __future__ import annotations


class IrlxError(Exception):
    """Base class: bad input, a missing name, a file irlx cannot use."""


class UsageError(IrlxError):
    """Options that do not go together or a value out of its range (``--episodes 0``, ``--jobs 0``)."""


class ModelError(IrlxError):
    """An MDP that violates the model contract (shapes, stochastic rows, feature range, ...)."""


class DemoError(IrlxError):
    """Demonstrations that do not fit their MDP or are malformed."""


class NotFoundError(IrlxError):
    """An unknown model, demo set or library name."""


class AmbiguousNameError(IrlxError):
    """A strategy name that several learned strategies share (learned from different sources)."""


class StoreError(IrlxError):
    """A store file that is corrupt, foreign, of an unknown format version, or locked."""


class FingerprintError(IrlxError):
    """A library or demo set used with a model whose fingerprint differs."""


class SolverError(IrlxError):
    """A QP or LP that did not solve (its status is reported)."""


class FieldError(IrlxError):
    """A mini-golf field file that cannot be read or describes an impossible field."""
