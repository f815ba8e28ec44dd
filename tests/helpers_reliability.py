"""Shared helpers of the reliability tests: running the CLI, hashing a store, checking a library.

``store_state`` is the honest "store exactly as it was" check: every path under the store
folder (files *and* folders, so a stray ``mkdir`` or lock file counts as a change) with the
SHA-256 of each file's bytes. ``check_library`` is what "a consistent library" means in the
crash and concurrency tests: arrays of one length, policies whose stored ``mu`` is their
exact feature expectation, strategies that reference existing policy ids.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import subprocess
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from typer.testing import CliRunner

from irlx.cli import app
from irlx.library import Library
from irlx.model import MDP
from irlx.planning import feature_expectations
from irlx.store import trust
from irlx.store.files import HDF5_SIGNATURE, content_key, seal

REPO_ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class CliOutcome:
    exit_code: int
    stdout: str
    stderr: str


def run_cli(args: Sequence[str], store: Path) -> CliOutcome:
    """``irlx ARGS --store STORE`` in this process, through typer's ``CliRunner``."""
    result = CliRunner().invoke(app, [*map(str, args), "--store", str(store)], catch_exceptions=True)
    stderr = result.stderr
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        # an exception escaping the CLI is what a user would see as a traceback
        stderr += f"\nTraceback: {type(result.exception).__name__}: {result.exception}"
    return CliOutcome(result.exit_code, result.stdout, stderr)


def cli_env() -> dict[str, str]:
    """The environment of a child ``python -m irlx``: this checkout first on the path."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env.pop("IRLX_STORE", None)
    return env


def cli_command(args: Sequence[str], store: Path) -> list[str]:
    return [sys.executable, "-m", "irlx", *map(str, args), "--store", str(store)]


def run_subprocess(args: Sequence[str], store: Path, *, timeout: float = 120) -> CliOutcome:
    """``python -m irlx ARGS --store STORE`` in a child process."""
    done = subprocess.run(cli_command(args, store), env=cli_env(), capture_output=True, text=True, timeout=timeout,
                          check=False)
    return CliOutcome(done.returncode, done.stdout, done.stderr)


def store_state(root: Path) -> dict[str, str]:
    """Every path under ``root`` mapped to ``"dir"`` or the SHA-256 of its bytes."""
    state: dict[str, str] = {}
    if not root.exists():
        return state
    for path in sorted(root.rglob("*")):
        key = path.relative_to(root).as_posix()
        state[key] = "dir" if path.is_dir() else hashlib.sha256(path.read_bytes()).hexdigest()
    return state


def is_temporary(path: Path) -> bool:
    """A store write's temporary file (``.NAME.PID.NS.tmp``), left behind only by a killed writer."""
    return path.name.startswith(".") and path.name.endswith(".tmp")


def check_library(library: Library, mdp: MDP, *, sample: int = 3, seed: int = 0) -> None:
    """Assert that ``library`` is internally consistent and belongs to ``mdp``.

    ``sample`` stored policies (seeded choice) get their exact ``mu`` recomputed.
    """
    library.check_model(mdp)
    t = len(library)
    assert library.policies.shape == (t, mdp.n_states)
    for array in (library.weights, library.mu):
        assert array.shape == (t, mdp.n_features)
    for array in (library.values, library.epsilon, library.iteration, library.added_at):
        assert array.shape == (t,)
    assert len(library.added_by) == t
    assert np.all(np.isfinite(library.mu)) and np.all(np.isfinite(library.weights))
    if t:
        assert library.policies.min() >= 0 and library.policies.max() < mdp.n_actions
        np.testing.assert_allclose(library.values, np.einsum("ij,ij->i", library.weights, library.mu), atol=1e-9)
        rng = np.random.default_rng(seed)
        for i in rng.choice(t, size=min(sample, t), replace=False):
            np.testing.assert_allclose(feature_expectations(mdp, library.policies[i]), library.mu[i], rtol=1e-7,
                                       atol=1e-9)
    for learned in library.strategies:
        ids = learned.policy_ids
        assert ids.size == learned.mixture.size
        assert ids.size == 0 or (ids.min() >= 0 and ids.max() < t), f"{learned.key.qualified_name} cites missing ids"
        assert learned.expert_mu.shape == (mdp.n_features,)


@contextlib.contextmanager
def edit_store_file(path: Path) -> Iterator[h5py.File]:
    """Open a store file with h5py to change it, then seal it again as irlx would (a deliberate edit, not damage).

    Files of format 1 (no irlx header) are left unsealed, as irlx wrote them then. The edited
    content joins the trusted list (irlx/store/trust.py), as a file irlx wrote would.
    """
    with h5py.File(path, "r+") as f:
        yield f
        kind = str(f.attrs.get("irlx_type", "import"))
    data = path.read_bytes()
    if not data.startswith(HDF5_SIGNATURE):
        data = seal(data)
        path.write_bytes(data)
    trust.remember(content_key(data), kind)
