"""HDF5 bytes irlx did not write or check are parsed in a child process first (issue 25, item 1).

``tests/data/damaged`` holds two format-1 files of ``tests/data/store-v1`` with one byte
changed, found by the issue's bit-flip sweep: ``grid-segv.h5`` (``mdp/grid.h5``, byte 17409
XOR 4) crashes libhdf5 with SIGSEGV, ``default-hang.h5`` (``libraries/grid/default.h5``,
byte 2336 XOR 0x40) sends it spinning. Each must be refused in one line naming the file,
exit 2, by a process that stays alive; a file crafted to carry a valid checksum over the
crashing bytes too. A format-1 file that passes is rewritten as format 2 with the same content,
so its check runs once; a store copied from elsewhere is checked once, then trusted.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

import irlx.store.probe as probe
from irlx.errors import StoreError
from irlx.store import Store, trust
from irlx.store.files import HDF5_SIGNATURE, seal
from tests.helpers_reliability import run_subprocess, store_state

DATA = Path(__file__).resolve().parents[1] / "data"
V1, V2, DAMAGED = DATA / "store-v1", DATA / "store-v2", DATA / "damaged"
SEGV, HANG = DAMAGED / "grid-segv.h5", DAMAGED / "default-hang.h5"


@pytest.fixture
def untrusted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh, empty trusted list (in this process and its children): nothing has been checked yet."""
    listing = tmp_path / "trust" / "trusted-digests"
    monkeypatch.setenv(trust.TRUST_ENV, str(listing))
    monkeypatch.setattr(trust._known, "entries", set())
    monkeypatch.setattr(trust._known, "loaded_size", -1)
    return listing


@pytest.fixture
def checks(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[str, str]]]:
    """Every child-process check this process starts, as (file name, kind)."""
    seen: list[tuple[str, str]] = []
    real = probe.check

    def counting(data: bytes, path: Path, kind: str) -> None:
        seen.append((path.name, kind))
        real(data, path, kind)

    monkeypatch.setattr(probe, "check", counting)
    yield seen


def _store_with(tmp_path: Path, relative: str, damaged: bytes) -> Path:
    root = tmp_path / "store"
    shutil.copytree(V1, root)
    (root / relative).write_bytes(damaged)
    return root


def _refused_in_one_line(args: list[str], root: Path, path: Path) -> str:
    started = time.monotonic()
    outcome = run_subprocess(args, root, timeout=120)
    lines = outcome.stderr.splitlines()
    assert outcome.exit_code == 2, (outcome.exit_code, outcome.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith(f"irlx: error: {path}: damaged or not an irlx file"), lines
    assert outcome.stdout == ""
    return f"{lines[0]} ({time.monotonic() - started:.1f} s)"


def test_the_committed_damaged_files_are_one_byte_off_the_format_1_files() -> None:
    for damaged, original, offset, mask in ((SEGV, V1 / "mdp/grid.h5", 17409, 4),
                                            (HANG, V1 / "libraries/grid/default.h5", 2336, 0x40)):
        bad, good = bytearray(damaged.read_bytes()), original.read_bytes()
        assert len(bad) == len(good) and bad.startswith(HDF5_SIGNATURE)
        bad[offset] ^= mask
        assert bytes(bad) == good


def test_a_format_1_model_that_crashes_hdf5_is_refused_in_one_line(tmp_path: Path, untrusted: Path) -> None:
    root = _store_with(tmp_path, "mdp/grid.h5", SEGV.read_bytes())
    before = store_state(root)
    for args in (["mdp", "show", "grid"], ["learn", "grid", "--mu", "1,1,1"]):
        line = _refused_in_one_line(args, root, root / "mdp/grid.h5")
        assert "SIGSEGV" in line
    assert store_state(root) == before


def test_a_format_1_library_that_hangs_hdf5_is_refused_in_one_line(tmp_path: Path, untrusted: Path) -> None:
    root = _store_with(tmp_path, "libraries/grid/default.h5", HANG.read_bytes())
    line = _refused_in_one_line(["library", "show", "grid"], root, root / "libraries/grid/default.h5")
    # its CPU-time limit; on a machine too loaded to give it that much, the wall-clock limit
    assert "still parsing it after" in line or "did not finish parsing it within" in line


def test_a_damaged_h5_given_to_mdp_import_is_refused_in_one_line(tmp_path: Path, untrusted: Path) -> None:
    root = tmp_path / "store"
    line = _refused_in_one_line(["mdp", "import", "x", SEGV], root, SEGV)
    assert "SIGSEGV" in line
    assert not (root / "mdp").exists()


def test_a_valid_checksum_over_crashing_bytes_is_refused_in_one_line(tmp_path: Path, untrusted: Path) -> None:
    """The checksum proves the bytes are the sealed ones, not who sealed them: a crafted file is checked too."""
    root = tmp_path / "store"
    (root / "mdp").mkdir(parents=True)
    crafted = root / "mdp/grid.h5"
    crafted.write_bytes(seal(b"\0" * 512 + SEGV.read_bytes()))  # HDF5 finds its superblock after the block
    for args in (["mdp", "list"], ["mdp", "show", "grid"]):
        assert "SIGSEGV" in _refused_in_one_line(args, root, crafted)


def test_a_parse_error_in_the_child_is_the_in_process_message(tmp_path: Path, untrusted: Path) -> None:
    root = _store_with(tmp_path, "mdp/grid.h5", (V1 / "libraries/grid/default.h5").read_bytes())
    with pytest.raises(StoreError) as refused:
        Store.open(root).load_model("grid")
    assert str(refused.value) == f"{root / 'mdp/grid.h5'}: holds an irlx library, not a model"


def _same_library(a: Any, b: Any) -> None:
    for name in ("policies", "weights", "mu", "values", "epsilon", "iteration", "added_at"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (a.name, a.fingerprint, a.added_by) == (b.name, b.fingerprint, b.added_by)
    assert len(a.strategies) == len(b.strategies)
    for x, y in zip(a.strategies, b.strategies, strict=True):
        assert (x.key, x.error, x.learned_at) == (y.key, y.error, y.learned_at)
        for name in ("expert_mu", "policy_ids", "mixture"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name))


def _loads(store: Store) -> dict[str, Callable[[], Any]]:
    return {"mdp/grid.h5": lambda: store.load_model("grid"), "demos/experts.h5": lambda: store.load_demos("experts"),
            "libraries/grid/default.h5": lambda: store.load_library("grid")}


def test_a_format_1_file_that_passes_is_rewritten_as_format_2_and_checked_once(
        tmp_path: Path, untrusted: Path, checks: list[tuple[str, str]]) -> None:
    root = tmp_path / "store"
    shutil.copytree(V1, root)
    store = Store.open(root)
    written_at = {}
    for relative in _loads(store):
        with h5py.File(root / relative, "r") as f:
            written_at[relative] = f.attrs["written_at"]
    first = {relative: load() for relative, load in _loads(store).items()}
    assert sorted(checks) == [("default.h5", "library"), ("experts.h5", "demos"), ("grid.h5", "mdp")]
    for relative in first:
        assert (root / relative).read_bytes().startswith(b"IRLX-STORE-FILE\nformat 2\n"), relative
        with h5py.File(root / relative, "r") as f:
            assert int(f.attrs["irlx_format"]) == 2 and f.attrs["written_at"] == written_at[relative]
    again = {relative: load() for relative, load in _loads(store).items()}
    assert len(checks) == 3  # the rewritten files are trusted: no second check
    model = again["mdp/grid.h5"]
    assert (model.fingerprint, model.kind, model.params) == (first["mdp/grid.h5"].fingerprint, "gridworld",
                                                             first["mdp/grid.h5"].params)
    (demos, on), (demos_before, on_before) = again["demos/experts.h5"], first["demos/experts.h5"]
    assert on == on_before == "grid" and demos.labels == demos_before.labels and demos.params == demos_before.params
    np.testing.assert_array_equal(demos.trajectories, demos_before.trajectories)
    np.testing.assert_array_equal(demos.expert_weights, demos_before.expert_weights)
    _same_library(again["libraries/grid/default.h5"], first["libraries/grid/default.h5"])
    # and the content is that of the committed format-1 files, read independently with h5py
    with h5py.File(V1 / "libraries/grid/default.h5", "r") as f:
        np.testing.assert_array_equal(f["policies/actions"][()], again["libraries/grid/default.h5"].policies)


def test_a_store_copied_from_elsewhere_is_checked_once_then_trusted(
        tmp_path: Path, untrusted: Path, checks: list[tuple[str, str]]) -> None:
    root = tmp_path / "store"
    shutil.copytree(V2, root)
    before = store_state(root)
    for load in _loads(Store.open(root)).values():
        load()
    assert len(checks) == 3 and store_state(root) == before  # format 2: checked, never rewritten
    assert len(untrusted.read_text().splitlines()) == 3
    for load in _loads(Store.open(root)).values():
        load()
    assert len(checks) == 3
    # another process (a later command) trusts them too: the list is shared through the file
    outcome = run_subprocess(["library", "show", "grid", "--json"], root)
    assert outcome.exit_code == 0 and len(untrusted.read_text().splitlines()) == 3


def test_files_this_irlx_writes_are_never_checked(tmp_path: Path, untrusted: Path,
                                                  checks: list[tuple[str, str]]) -> None:
    from tests.conftest import random_mdp

    store = Store.open(tmp_path / "store")
    mdp = random_mdp(1)
    store.save_model("m", mdp)
    store.update_library("m", mdp, "default", lambda library: library)
    store.load_model("m")
    store.load_library("m", mdp=mdp)
    assert checks == []


def test_without_a_writable_trusted_list_files_still_load(tmp_path: Path, untrusted: Path,
                                                          monkeypatch: pytest.MonkeyPatch,
                                                          checks: list[tuple[str, str]]) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv(trust.TRUST_ENV, str(blocker / "trusted-digests"))  # under a file: cannot be created
    root = tmp_path / "store"
    shutil.copytree(V2, root)
    store = Store.open(root)
    store.load_model("grid")
    store.load_model("grid")
    assert len(checks) == 1  # remembered in this process


def test_a_format_1_file_is_not_rewritten_while_its_lock_is_held(tmp_path: Path, untrusted: Path) -> None:
    root = tmp_path / "store"
    shutil.copytree(V1, root)
    store = Store.open(root)
    with store.locked_library("grid", "default"):
        store.load_library("grid")
    assert (root / "libraries/grid/default.h5").read_bytes() == (V1 / "libraries/grid/default.h5").read_bytes()


@pytest.mark.stress
@pytest.mark.parametrize("relative", ["mdp/grid.h5", "libraries/grid/default.h5", "demos/experts.h5"])
def test_sampled_bit_flips_of_format_1_files_load_or_are_refused_stress(tmp_path: Path, untrusted: Path,
                                                                        relative: str) -> None:
    """The issue's sweep, sampled: 300 single-bit flips of each format-1 file, each checked in a child.

    Every outcome is a load or one StoreError naming the file; this process parses only what passed.
    """
    original = (V1 / relative).read_bytes()
    rng = np.random.default_rng(np.random.SeedSequence(25).spawn(1)[0])
    outcomes = {"loaded": 0, "refused": 0}
    for bit in rng.choice(len(original) * 8, size=300, replace=False):
        damaged = bytearray(original)
        damaged[bit // 8] ^= 1 << (bit % 8)
        root = _store_with(tmp_path / f"flip-{bit}", relative, bytes(damaged))
        try:
            _loads(Store.open(root))[relative]()
            outcomes["loaded"] += 1
        except StoreError as exc:
            assert str(root / relative) in str(exc) and "\n" not in str(exc)
            outcomes["refused"] += 1
        shutil.rmtree(root.parent)
    assert sum(outcomes.values()) == 300
