"""A content-addressed cache of an experiment's costly inputs, used only where irlx wrote exactly its bytes.

Two experiments on one mini-golf field (``minigolf.toml`` and ``learners-minigolf.toml``) build
the same model in every worker process (6.4 CPU s of shot simulation) and select the same hole
experts for each repetition (hundreds of cold solves): an entry keeps one of these results so
that the next process or experiment reads it instead. An entry is an ``.npz`` (nothing pickled)
named ``KIND-KEY.npz``, ``KEY`` the SHA-256 of everything the result was computed from: the
inputs' description (the field's text, gamma, the seeds, the experts' settings and the seed
sequence of their stream) and :func:`code_digest`, the digest of irlx's own source files and
of the numpy and scipy versions, so that other code never reads an entry this code did not make.

An entry is read only when the SHA-256 of its bytes is on this user's list of trusted digests
(:mod:`irlx.store.trust`) as an entry of its kind: the list holds the digest of every entry
this user's irlx wrote, so a file written by anything else, or changed by one byte, is not
trusted. It must also name its own key inside. Anything else (a stale, truncated, tampered or
foreign file, or no entry) is recomputed and the entry written anew; a folder that cannot be
written leaves the result uncached. docs/experiments.md, "Reproducing".
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from irlx.errors import IrlxError
from irlx.store import trust
from irlx.store.files import atomic_write_bytes

#: Entries larger than this are not read (a mini-golf model's entry is about 12 MB).
MAX_ENTRY_BYTES = 1 << 30
#: The folder under an experiment's results root that holds the cache.
FOLDER = ".cache"


@functools.cache
def code_digest() -> str:
    """SHA-256 of every ``.py`` file of the irlx package (path and bytes) and the numpy and scipy versions."""
    import scipy

    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(f"numpy {np.__version__} scipy {scipy.__version__}\n".encode())
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def entry_key(kind: str, description: Mapping[str, Any]) -> str:
    """The key of a result of ``kind`` computed from ``description`` (JSON) by this code."""
    text = json.dumps({"kind": kind, "code": code_digest(), "inputs": description}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _trust_kind(kind: str) -> str:
    return f"cache-{kind}"


def entry_path(folder: Path, kind: str, key: str) -> Path:
    return Path(folder) / f"{kind}-{key}.npz"


def load(folder: Path | None, kind: str, key: str) -> dict[str, np.ndarray] | None:
    """The arrays of entry ``key``, or None: no folder, no entry, or one this user's irlx did not write."""
    if folder is None:
        return None
    path = entry_path(folder, kind, key)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0))
    except OSError:
        return None
    with open(fd, "rb") as handle:
        info = os.fstat(handle.fileno())
        if not stat.S_ISREG(info.st_mode) or info.st_size > MAX_ENTRY_BYTES:
            return None
        data = handle.read()
    if not trust.is_trusted(trust.digest(data), _trust_kind(kind)):
        return None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except (ValueError, OSError, EOFError, KeyError):  # np.load's refusals of a damaged archive
        return None
    if str(arrays.pop("key", "")) != key:
        return None
    return arrays


def save(folder: Path | None, kind: str, key: str, arrays: Mapping[str, np.ndarray]) -> None:
    """Write entry ``key`` (its digest first on the trusted list); a folder irlx cannot write: no entry."""
    if folder is None:
        return
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, key=np.array(key), **arrays)
    data = buffer.getvalue()
    trust.remember(trust.digest(data), _trust_kind(kind))
    with contextlib.suppress(IrlxError, OSError):
        atomic_write_bytes(entry_path(folder, kind, key), lambda handle: handle.write(data),
                           what=f"write a {kind} cache entry")
