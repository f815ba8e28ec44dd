"""The child of :mod:`irlx.store.probe`: the complete read of one file's bytes, under CPU limits.

Run as ``python -m irlx.store.probe_child KIND PATH CPU_SECONDS`` with the bytes on standard
input; exits 0, or 2 printing the one-line refusal. Kept apart from the parent's side so that
the store's reading code, which this module imports, never imports it back.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Any

from irlx.errors import IrlxError
from irlx.store import codec
from irlx.store.files import parse
from irlx.store.imports import read_model_h5


def complete_read(f: Any, path: Path, kind: str) -> Any:
    """Everything irlx reads from a file of ``kind``, validated (what the parent may then read in-process)."""
    if kind == "mdp":
        codec.model_info(codec.Reader(f, path, "mdp"), path.stem)
        return codec.read_model(codec.Reader(f, path, "mdp"))
    if kind == "demos":
        return codec.read_demos(codec.Reader(f, path, "demos"))
    if kind == "library":
        return codec.read_library(codec.Reader(f, path, "library"))
    return read_model_h5(f, path)


def _child(argv: list[str]) -> int:
    import resource

    kind, path, limit = argv[0], Path(argv[1]), float(argv[2])
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    seconds = max(1, int(limit + 0.999))
    resource.setrlimit(resource.RLIMIT_CPU, (seconds, seconds + 1))
    data = sys.stdin.buffer.read()
    try:
        parse(data, path, lambda f: complete_read(f, path, kind), store_file=kind != "import")
    except IrlxError as exc:
        sys.stdout.write(" ".join(str(exc).split()) + "\n")
        return 2
    return 0


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    sys.exit(_child(sys.argv[1:]))
