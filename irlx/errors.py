"""The one exception family for what a user can get wrong.

The CLI turns every :class:`IrlxError` into one line on stderr and the error's
``exit_status``: 2 for what the user gave (the default), 3 when the surroundings refuse
(a full disk, a read-only or forbidden folder, a folder where a file belongs, a Dask
scheduler that does not answer), 4 when a
``--wait`` limit ran out on another process's lock; an interrupt exits 130. Anything
else escaping the library is a bug (docs/store-format.md, "Failures").

An error about a value given for a parameter names the parameter as Python spells it
(``rollouts must be >= 0, got -1``) and carries it in ``parameter``; the CLI words the same
error with the flag the user typed (``--rollouts must be >= 0, got -1``) through
:meth:`IrlxError.worded`.
"""

from __future__ import annotations

import errno
import os
import re
import stat
from collections.abc import Mapping, Sequence
from pathlib import Path


class IrlxError(Exception):
    """Base class: bad input, a missing name, a file irlx cannot use.

    ``parameter`` names the parameters whose values the error is about (one name or several);
    the message says ``{name}`` where it names one, so that each caller can call it as its
    user knows it: Python by the parameter's name (``str(error)``), the CLI by its flag
    (:meth:`worded`).
    """

    exit_status = 2

    def __init__(self, message: str = "", *, parameter: str | Sequence[str] = ()) -> None:
        self.template = message
        self.parameters: tuple[str, ...] = (parameter,) if isinstance(parameter, str) else tuple(parameter)
        super().__init__(self.worded({}))

    @property
    def parameter(self) -> str | None:
        """The (first) parameter the error is about, as Python spells it; None when it is about no parameter."""
        return self.parameters[0] if self.parameters else None

    def worded(self, names: Mapping[str, str]) -> str:
        """The message with each parameter called by ``names`` (the CLI's flags), else as Python spells it.

        ``{force=True}`` in the message is ``force=True`` from Python and the flag (``--force``) by ``names``.
        """
        if not self.parameters:
            return self.template
        placeholder = re.compile(r"\{(" + "|".join(map(re.escape, self.parameters)) + r")(=[^{}]*)?\}")
        return placeholder.sub(lambda m: names.get(m[1]) or m[1] + (m[2] or ""), self.template)

    def __reduce__(self) -> tuple[object, ...]:
        # rebuilt with its parameters after a trip through pickle (an experiment unit's worker process)
        return _rebuilt, (type(self), self.template, self.parameters)


def _rebuilt(cls: type[IrlxError], template: str, parameters: tuple[str, ...]) -> IrlxError:
    error = cls.__new__(cls)
    IrlxError.__init__(error, template, parameter=parameters)
    return error


class UsageError(IrlxError):
    """Arguments that do not go together or a value out of its range (``episodes=0``, ``jobs=0``)."""


class ParameterError(UsageError):
    """A value refused for the parameter it was given for: ``ParameterError("rollouts", "must be >= 0, got -1")``.

    Its message is the parameter's name and what is wrong with the value: ``rollouts must be
    >= 0, got -1`` from Python, ``--rollouts must be >= 0, got -1`` from the CLI.
    """

    def __init__(self, parameter: str, problem: str) -> None:
        super().__init__("{" + parameter + "} " + problem, parameter=parameter)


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


class ExistsError(IrlxError):
    """A model or demo set created under a name that is taken (another process may just have taken it)."""


class StorageError(IrlxError):
    """The operating system refused a read or write: no space, read-only, permission, a folder in the way."""

    exit_status = 3


class UnreachableError(IrlxError):
    """A service irlx was pointed at did not answer (a Dask scheduler at a well-formed address)."""

    exit_status = 3


class LockTimeoutError(StoreError):
    """Another process held a lock for longer than ``--wait`` allowed."""

    exit_status = 4


class FingerprintError(IrlxError):
    """A library or demo set used with a model whose fingerprint differs."""


class SolverError(IrlxError):
    """A QP or LP that did not solve (its status is reported)."""


class FieldError(IrlxError):
    """A mini-golf field file that cannot be read or describes an impossible field."""


OS_REASONS = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "the file system is read-only",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted (an immutable file or folder?)",
    errno.EISDIR: "it is a folder, not a file",
    errno.ENOTDIR: "a part of the path is a file, not a folder",
    errno.ENAMETOOLONG: "the path is too long",
    errno.EIO: "input/output error from the device",
}


def os_refusal(exc: OSError, path: Path | str, doing: str) -> StorageError:
    """One line for an OS error while ``doing`` something to ``path`` (exit status of StorageError)."""
    reason = OS_REASONS.get(exc.errno or 0) or (exc.strerror or str(exc)).strip().splitlines()[0]
    return StorageError(f"{path}: cannot {doing}: {reason}")


def require_regular(path: Path | str, what: str) -> None:
    """Refuse, before opening it, an input that is a device, a pipe or a socket (a pipe's open blocks forever).

    A missing path or a folder is left to the open, which names it (see :func:`unreadable`).
    """
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise IrlxError(f"{path}: not a regular file (a device, a pipe or a socket), so not {what}")


def unreadable(exc: OSError | UnicodeDecodeError, path: Path | str, what: str,
               error: type[IrlxError] = IrlxError) -> IrlxError:
    """One line for an input file the user named that cannot be read as ``what`` (``a demo CSV``).

    Missing, a folder or not UTF-8 text is the input's fault (an ``error``, status 2); any other
    refusal is the surroundings' (a StorageError, status 3: permission, an I/O error).
    """
    if isinstance(exc, UnicodeDecodeError):
        return error(f"{path}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start}),"
                     f" so not {what}")
    if isinstance(exc, FileNotFoundError):
        return error(f"{path}: no such file")
    if isinstance(exc, IsADirectoryError):
        return error(f"{path}: a folder, not {what}")
    return os_refusal(exc, path, "read it")
