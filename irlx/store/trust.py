"""Which file contents this user's irlx wrote or has checked: the list of trusted digests.

A store file's checksum proves its bytes are the ones its writer sealed, not who the writer
was: a file crafted elsewhere can carry a valid one. So irlx parses a file in-process only
when its content digest is on this user's list, kept outside every store (docs/store-format.md,
"What is trusted"): irlx adds the digest of every file it writes, and of every file that passed
the check in a child process (:mod:`irlx.store.probe`). Anything else (a format-1 file, a store
copied from another machine, a file given to ``mdp import``) is checked in a child first, once.

The list is ``$IRLX_TRUST_FILE``, else ``$XDG_STATE_HOME/irlx/trusted-digests``, else
``~/.local/state/irlx/trusted-digests``: one ``<sha256 hex> <kind>`` line per entry, appended
(an append of one short line is atomic), compacted to its newest :data:`KEEP` lines when it
passes twice that. Where no such file can be written (no home folder, a read-only one) the
list lives in this process only: every file irlx did not write in this process is checked.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import re
from pathlib import Path

TRUST_ENV = "IRLX_TRUST_FILE"
#: Lines kept when the list is compacted (about 70 bytes each).
KEEP = 20_000
_LINE = re.compile(r"([0-9a-f]{64}) ([a-z0-9_-]{1,32})")


class _Known:
    entries: set[tuple[str, str]] = set()  # noqa: RUF012 (one process-wide cache)
    loaded_size = -1


_known = _Known()


def list_path() -> Path | None:
    """Where the list is kept, or None when there is no home folder to keep it in."""
    chosen = os.environ.get(TRUST_ENV)
    if chosen:
        return Path(chosen)
    state = os.environ.get("XDG_STATE_HOME")
    if state:
        return Path(state) / "irlx" / "trusted-digests"
    try:
        home = Path.home()
    except (RuntimeError, KeyError):
        return None
    return home / ".local" / "state" / "irlx" / "trusted-digests"


def digest(data: bytes | memoryview) -> str:
    """SHA-256 of a file's bytes (of a sealed file: its header, itself a digest of the rest, is enough)."""
    return hashlib.sha256(data).hexdigest()


def is_trusted(key: str, kind: str) -> bool:
    """Whether content ``key`` was written or checked as a file of ``kind`` by this user's irlx."""
    if (key, kind) in _known.entries:
        return True
    _reload()
    return (key, kind) in _known.entries


def remember(key: str, kind: str) -> None:
    """Add content ``key`` of ``kind`` to the list (best effort: without a writable list, this process only)."""
    if (key, kind) in _known.entries:
        return
    _known.entries.add((key, kind))
    path = list_path()
    if path is None:
        return
    with contextlib.suppress(OSError):
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
        try:
            os.write(fd, f"{key} {kind}\n".encode("ascii"))
            size = os.fstat(fd).st_size
        finally:
            os.close(fd)
        if size > 2 * KEEP * 72:
            _compact(path)


def _reload() -> None:
    """Read the list again when it has grown since this process last read it."""
    path = list_path()
    if path is None:
        return
    try:
        size = path.stat().st_size
        if size == _known.loaded_size:
            return
        text = path.read_text("ascii", errors="replace")
    except OSError:
        return
    _known.loaded_size = size
    for line in text.splitlines():
        found = _LINE.fullmatch(line)
        if found:
            _known.entries.add((found[1], found[2]))


def _compact(path: Path) -> None:
    """Keep the newest :data:`KEEP` lines, replaced atomically under a lock (a lost entry costs one check)."""
    with contextlib.suppress(OSError), open(path.with_name(path.name + ".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        lines = [line for line in path.read_text("ascii", errors="replace").splitlines() if _LINE.fullmatch(line)]
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text("".join(line + "\n" for line in lines[-KEEP:]), "ascii")
        os.replace(tmp, path)
