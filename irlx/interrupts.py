"""Ctrl-C in the command line: one line that says what the interrupted command wrote, then exit 130.

The entry point (:func:`irlx.cli.main`) calls :func:`install` as its first instruction, before
numpy, scipy, h5py, typer or rich are imported. What an interrupt does depends on the phase:

- *starting* (imports, parsing the arguments): nothing can have been written yet, so the handler
  writes the line and ends the process at once (``os._exit``): no import machinery can swallow or
  half-handle a ``KeyboardInterrupt``, and no traceback can be printed.
- *running* (a command's body, between :func:`begin` and :func:`end`): the handler raises
  ``KeyboardInterrupt``, so the command's cleanup runs (temporaries removed, locks released,
  progress bars closed) and the CLI prints :func:`message`. Inside :func:`atomic` (an atomic
  replace and its record) the interrupt waits until both are done, so the line never says
  "unchanged" of a file that was replaced. A second interrupt while the first unwinds ends the
  process at once, with the same truthful line.
- *ending* (the command has returned, its line printed): ignored; the exit status is the command's.

Every atomic replace of a store or output file is recorded (:func:`atomic`), so :func:`message`
tells "interrupted before writing: the store is unchanged" from "interrupted after the write:
the library ... now holds ...". This module imports nothing heavy: it runs before the imports.
"""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator
from typing import Any

STARTING, RUNNING, ENDING = "starting", "running", "ending"
BEFORE = "irlx: interrupted before writing: the store is unchanged"
AFTER = "irlx: interrupted after the write: "


class _State:
    installed = False
    phase = STARTING
    depth = 0  # atomic replaces under way
    pending = False  # an interrupt arrived during one
    interrupted = False  # a KeyboardInterrupt has been raised and is unwinding
    written: list[str] = []  # noqa: RUF012 (one process-wide record)


_state = _State()


def install() -> None:
    """Install the handler, unless SIGINT is ignored (``nohup``, a background job): then it stays ignored."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        return
    signal.signal(signal.SIGINT, _on_interrupt)
    _state.installed, _state.phase = True, STARTING


def _on_interrupt(signum: int, frame: Any) -> None:
    if _state.phase == ENDING:
        return
    if _state.depth:
        _state.pending = True
        return
    if _state.phase == STARTING or _state.interrupted:
        exit_now()
    _state.interrupted = True
    raise KeyboardInterrupt


def exit_now() -> None:
    """Write :func:`message` to stderr and end the process with status 130, running nothing else."""
    with contextlib.suppress(OSError):
        os.write(2, (message() + "\n").encode("utf-8", "replace"))
    os._exit(130)


def begin() -> None:
    """A command's body starts: forget earlier writes (in-process callers run several commands)."""
    _state.written = []
    _state.interrupted = _state.pending = False
    if _state.installed:
        _state.phase = RUNNING


def end() -> None:
    """A command's body has returned or is reporting its end: later interrupts are ignored."""
    if _state.installed:
        _state.phase = ENDING


@contextlib.contextmanager
def atomic(done: str, *, replaces: str | None = None) -> Iterator[None]:
    """Around an atomic replace: ``done`` (what is now on disk) is recorded when the block completes.

    An interrupt arriving inside the block is delivered when the block ends, after the record.
    A record starting with ``replaces`` is replaced by ``done`` (a log's count of lines, say).
    """
    _state.depth += 1
    try:
        yield
        if replaces is not None:
            _state.written = [line for line in _state.written if not line.startswith(replaces)]
        _state.written.append(done)
    finally:
        _state.depth -= 1
        if not _state.depth and _state.pending:
            _state.pending, _state.interrupted = False, True
            raise KeyboardInterrupt


def written() -> list[str]:
    """What this command has written so far, one phrase per atomic replace."""
    return list(_state.written)


def message() -> str:
    """The line for an interrupt now: nothing written, or what the writes so far left on disk."""
    if not _state.written:
        return BEFORE
    return AFTER + "; ".join(_state.written) + "; nothing else was written"
