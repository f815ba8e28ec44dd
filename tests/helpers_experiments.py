"""Shared helpers of the experiment and report tests: the CLI in a child process, records, pictures.

The experiment runner is run the way a user runs it, ``python -m irlx experiment run FILE
--fast --results DIR`` in a fresh process, from a scratch working directory so that
nothing (no ``store/``, no ``results/``) is written into the repository.
"""

from __future__ import annotations

import os
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parent.parent
EXPERIMENTS = REPO_ROOT / "experiments"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class Outcome:
    returncode: int
    stdout: str
    stderr: str
    seconds: float


def irlx(args: list[str | Path], cwd: Path, *, timeout: float = 300) -> Outcome:
    """``python -m irlx ARGS`` in a child process run in ``cwd``, this checkout first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env.pop("IRLX_STORE", None)
    began = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "irlx", *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout, check=False)
    return Outcome(done.returncode, done.stdout, done.stderr, time.perf_counter() - began)


def run_fast(experiment: str, results: Path, cwd: Path, *extra: str) -> Outcome:
    """The fast preset of ``experiments/<experiment>.toml`` into ``results``; fails the test on an error."""
    outcome = irlx(["experiment", "run", EXPERIMENTS / f"{experiment}.toml", "--fast", "--results", results, *extra],
                   cwd)
    assert outcome.returncode == 0, outcome.stderr
    return outcome


def without_timing(value: Any) -> Any:
    """A record with every timing field (``cpu_seconds``, ``wall_seconds``, any ``*seconds``) removed."""
    if isinstance(value, dict):
        return {k: without_timing(v) for k, v in value.items() if not k.endswith("seconds")}
    if isinstance(value, list):
        return [without_timing(v) for v in value]
    return value


def by_run_id(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Records keyed by ``run_id`` without timing fields (each id exactly once)."""
    keyed = {r["run_id"]: without_timing(r) for r in records}
    assert len(keyed) == len(records), "a run_id is logged twice"
    return keyed


def png_size(path: Path) -> tuple[int, int]:
    """Width and height of a PNG file, read from its header; fails unless the file is a PNG."""
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


def assert_picture(path: Path, *, min_bytes: int = 10_000) -> None:
    """``path`` is a PNG of a sensible size that is not one flat colour."""
    import matplotlib.image

    assert path.is_file(), f"{path.name} was not written"
    width, height = png_size(path)
    assert width >= 300 and height >= 200, (width, height)
    assert path.stat().st_size >= min_bytes, path.stat().st_size
    pixels = matplotlib.image.imread(path)
    assert pixels[..., :3].std() > 0.02, f"{path.name} is (almost) blank"


def library_of(mdp: Any, weights: Any, name: str = "lib") -> Any:
    """A library of the optimal policies of ``weights`` (each L1-normalised): a learner that *is* those experts."""
    from dataclasses import replace

    import numpy as np

    from irlx.library import Library, StrategyKey
    from irlx.planning import optimal_policy
    from irlx.projection import normalise

    w = np.array([normalise(np.asarray(x, dtype=np.float64)) for x in np.atleast_2d(weights)])
    solutions = [optimal_policy(mdp, x) for x in w]
    mu = np.array([s.mu for s in solutions])
    return replace(Library.empty(name, mdp), policies=np.array([s.policy for s in solutions]), weights=w, mu=mu,
                   values=np.einsum("ij,ij->i", w, mu), epsilon=np.full(len(w), np.nan),
                   added_by=(StrategyKey("test", "w"),) * len(w), iteration=np.zeros(len(w), dtype=np.int64),
                   added_at=np.zeros(len(w)))
