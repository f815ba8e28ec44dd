"""HDF5 bytes irlx has not verified are parsed first in a short-lived child process, with limits.

libhdf5 is C: damaged metadata can crash it (SIGSEGV) or send it spinning where Ctrl-C cannot
reach. So a file whose content digest is not on this user's trusted list (:mod:`irlx.store.trust`)
is handed, as the bytes the parent already read, to ``python -m irlx.store.probe_child``, which runs
the complete read of its kind (every group, attribute and dataset irlx would use, validated as
in-process) and exits 0, or 2 printing the one-line refusal. A death by a signal, a parse past
its CPU-time limit (the hangs spin) or past its wall-clock limit is refused in one line naming
the file. Only then does the parent parse the same bytes itself, by the same code.

The child runs in a session of its own (a Ctrl-C in the terminal reaches the parent, which
ends it), with core dumps off and its CPU time limited (:func:`cpu_seconds`).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import irlx
from irlx.errors import StoreError

#: The kinds of complete read the child can run.
KINDS = ("mdp", "demos", "library", "import")
#: CPU seconds the child may use: its imports take about 1, parsing the paper's models well under 1.
BASE_CPU_SECONDS = 3.0
#: Extra CPU seconds per MB of file, and the wall-clock limit's multiple of the CPU limit.
CPU_SECONDS_PER_MB = 0.1
WALL_FACTOR = 8.0
DAMAGED = "damaged or not an irlx file"


def cpu_seconds(size: int) -> float:
    """The child's CPU-time limit for a file of ``size`` bytes."""
    return BASE_CPU_SECONDS + CPU_SECONDS_PER_MB * size / 1e6


def check(data: bytes, path: Path, kind: str) -> None:
    """Parse ``data`` (the file ``path``'s bytes) completely in a child; refuse it in one line if that fails."""
    limit = cpu_seconds(len(data))
    env = dict(os.environ)
    package_root = str(Path(irlx.__file__).resolve().parent.parent)  # the child runs this very irlx
    env["PYTHONPATH"] = os.pathsep.join([package_root, *filter(None, [env.get("PYTHONPATH")])])
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.setdefault("OMP_NUM_THREADS", "1")
    try:
        done = subprocess.run([sys.executable, "-m", "irlx.store.probe_child", kind, str(path), f"{limit:g}"],
                              input=data, capture_output=True, env=env, timeout=WALL_FACTOR * limit,
                              start_new_session=True, check=False)
    except subprocess.TimeoutExpired:
        raise StoreError(f"{path}: {DAMAGED} (HDF5 did not finish parsing it within {WALL_FACTOR * limit:.0f} s)"
                         ) from None
    except OSError as exc:
        raise StoreError(f"{path}: cannot check the file: cannot start a child process ({exc.strerror})") from None
    if done.returncode == 0:
        return
    if done.returncode == 2 and done.stdout.strip():
        raise StoreError(" ".join(done.stdout.decode("utf-8", "replace").split()))
    if done.returncode in (-signal.SIGXCPU, -signal.SIGKILL) or b"CPU time limit" in done.stderr:
        raise StoreError(f"{path}: {DAMAGED} (HDF5 was still parsing it after {limit:.2g} s of CPU time)")
    if done.returncode < 0:
        name = signal.Signals(-done.returncode).name
        raise StoreError(f"{path}: {DAMAGED} (HDF5 crashed on it: {name})")
    raise StoreError(f"{path}: {DAMAGED} (its check ended with status {done.returncode})")
