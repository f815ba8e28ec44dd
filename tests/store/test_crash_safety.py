"""Crash safety: ``irlx learn`` killed with SIGKILL at seeded random moments never leaves a broken store.

After each kill every ``.h5`` file of the store must open through the store's loaders,
and the library must be the one from before that run or a later consistent one (the
earlier policies unchanged as its prefix, every array of one length, stored ``mu``
exact, strategies citing existing ids), never a partial one. Temporary files of a
killed write must not confuse listing or loading, and the next library write removes
them. The default suite makes at least 10 kills; ``make stress`` makes 50.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest

from irlx.envs.gridworld import gridworld
from irlx.library import Library
from irlx.store import Store
from tests.helpers_reliability import check_library, cli_command, cli_env, is_temporary, run_subprocess

GRID_SIZE = 50


@dataclass
class KillTally:
    kills: int = 0  # SIGKILL delivered to a running learner
    finished_first: int = 0  # the learner had already exited: its run completed
    left_temporaries: int = 0  # kills that left a temporary file (landed inside a write)
    grew: int = 0  # the library had grown by the time of the check (a completed merge)


def _strategy_args(rng: np.random.Generator) -> list[str]:
    """Three expert mus (out of reach, so the baseline runs all its iterations) learned without transfer."""
    args = ["--no-transfer", "--max-iter", "12", "--seed", str(int(rng.integers(1 << 30)))]
    for _ in range(3):
        args += ["--mu", ",".join(f"{x:.4f}" for x in rng.uniform(0.0, 9.0, size=5))]
    return args


def _assert_store_opens(store: Store) -> Library | None:
    """Every model, demo set and library file loads; the learned model's library is returned."""
    for name in store.model_names():
        store.load_model(name)
    for name in store.demo_names():
        store.load_demos(name)
    library = None
    for name in store.model_names():
        for lib_name in store.library_names(name):
            loaded = store.load_library(name, lib_name)
            if (name, lib_name) == ("g", "default"):
                library = loaded
    for path in store.root.rglob("*.h5"):
        with h5py.File(path, "r") as f:
            assert "irlx_format" in f.attrs
    return library


def _assert_before_or_later(before: Library | None, after: Library | None, mdp_store: Store) -> bool:
    """``after`` is ``before`` or extends it consistently; True when it grew."""
    mdp = mdp_store.load_model("g")
    if after is None:
        assert before is None, "the library disappeared"
        return False
    check_library(after, mdp, sample=2)
    if before is None:
        return True
    assert len(after) >= len(before)
    for name in ("policies", "weights", "mu", "values", "iteration", "added_at"):
        np.testing.assert_array_equal(getattr(after, name)[: len(before)], getattr(before, name))
    assert after.added_by[: len(before)] == before.added_by
    assert {s.key.name for s in before.strategies} <= {s.key.name for s in after.strategies}
    return len(after) > len(before) or len(after.strategies) > len(before.strategies)


def _signature(folder: Path) -> tuple[object, ...]:
    """What changes the moment a write of the library starts: a temporary appears, or the file changes."""
    entries = []
    for path in sorted(folder.iterdir()) if folder.is_dir() else []:
        with contextlib.suppress(FileNotFoundError):
            info = path.stat()
            entries.append((path.name, info.st_ino, info.st_size, info.st_mtime_ns))
    return tuple(entries)


def _wait_for_write(child: subprocess.Popen[bytes], folder: Path, duration: float) -> None:
    """Poll until the library folder changes (a write has begun) or the child exits."""
    start = _signature(folder)
    deadline = time.perf_counter() + 3 * duration
    while child.poll() is None and time.perf_counter() < deadline and _signature(folder) == start:
        time.sleep(0.0002)


def _kill_runs(tmp_path: Path, kills_wanted: int, seed: int) -> KillTally:
    root = tmp_path / "store"
    store = Store.open(root)
    store.save_model("g", gridworld(GRID_SIZE, n_features=5, seed=3))
    rng = np.random.default_rng(seed)
    began = time.perf_counter()
    calibration = run_subprocess(["learn", "g", *_strategy_args(rng), "--json"], root)
    assert calibration.exit_code == 0, calibration.stderr
    duration = time.perf_counter() - began
    tally = KillTally()
    attempts = 0
    while tally.kills < kills_wanted:
        attempts += 1
        assert attempts < 4 * kills_wanted, f"only {tally.kills} kills landed in {attempts} attempts"
        before = _assert_store_opens(store)
        child = subprocess.Popen(cli_command(["learn", "g", *_strategy_args(rng), "--json"], root), env=cli_env(),
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        # half the kills anywhere in the run, half hunting the library write itself
        if rng.random() < 0.5:
            _wait_for_write(child, root / "libraries" / "g", duration)
            time.sleep(float(rng.uniform(0.0, 0.004)))
        else:
            time.sleep(float(rng.uniform(0.05, 1.1)) * duration)
        if child.poll() is None:
            os.kill(child.pid, signal.SIGKILL)
            tally.kills += 1
        else:
            tally.finished_first += 1
        child.communicate(timeout=60)
        if child.returncode not in (0, -signal.SIGKILL):
            pytest.fail(f"learner failed with status {child.returncode}")
        temporaries = [p for p in root.rglob("*") if is_temporary(p)]
        tally.left_temporaries += bool(temporaries)
        after = _assert_store_opens(store)  # leftovers must not confuse loading or listing
        assert store.library_names("g") == ["default"]
        tally.grew += _assert_before_or_later(before, after, store)
    # one more run completes; its write, under the lock, removes what killed writes left
    final = run_subprocess(["learn", "g", *_strategy_args(rng), "--json"], root)
    assert final.exit_code == 0, final.stderr
    assert not [p for p in (root / "libraries").rglob("*") if is_temporary(p)]
    check_library(store.load_library("g"), store.load_model("g"), sample=5)
    return tally


def test_sigkill_during_learn_never_corrupts(tmp_path: Path) -> None:
    tally = _kill_runs(tmp_path, kills_wanted=10, seed=20240601)
    assert tally.kills == 10


@pytest.mark.stress
def test_sigkill_during_learn_never_corrupts_stress(tmp_path: Path) -> None:
    tally = _kill_runs(tmp_path, kills_wanted=50, seed=7)
    assert tally.kills == 50


def test_stale_temporary_files_are_ignored_then_removed(tmp_path: Path) -> None:
    """A half-written temporary (as a kill mid-write leaves) is invisible to listing and loading."""
    from tests.conftest import random_mdp

    root = tmp_path / "store"
    store = Store.open(root)
    mdp = random_mdp(2)
    store.save_model("m", mdp)
    store.update_library("m", mdp, "default", lambda lib: lib)
    library_dir = root / "libraries" / "m"
    stale = [library_dir / ".default.h5.999999.1.tmp", root / "mdp" / ".m.h5.999999.2.tmp"]
    for path in stale:
        path.write_bytes((library_dir / "default.h5").read_bytes()[:100])  # a truncated HDF5 start
    assert store.model_names() == ["m"]
    assert store.library_names("m") == ["default"]
    store.load_model("m")
    assert len(store.load_library("m", mdp=mdp)) == 0
    store.update_library("m", mdp, "default", lambda lib: lib)
    assert not stale[0].exists(), "the library write should remove its stale temporaries"
    assert store.model_names() == ["m"]
