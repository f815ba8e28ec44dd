"""Sizes taken from headers are checked before any array is read (issue 25, item 4).

A few-hundred-byte ``.npy`` whose header claims 10^12 entries, an npz member whose header
claims more than the zip holds, a member whose shape disagrees with the others': each is one
line naming the file, exit 2, and no member is inflated (``_read_member`` is never reached).
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

import irlx.limits
import irlx.store.imports as imports
from irlx.envs.gridworld import gridworld
from irlx.store import Store
from tests.conftest import dense_transitions
from tests.helpers_reliability import run_cli

MODEL = gridworld(3, n_features=2, seed=0)  # 9 states, 9 actions


@pytest.fixture
def store(tmp_path: Path) -> Path:
    Store.open(tmp_path / "store").save_model("g", MODEL)
    return tmp_path / "store"


@pytest.fixture
def never_inflated(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object) -> None:
        raise AssertionError("a member was read")

    monkeypatch.setattr(imports, "_read_member", refuse)


def _header_only(shape: tuple[int, ...], dtype: str = "<i8", tail: bytes = b"\0" * 16) -> bytes:
    """An ``.npy`` header claiming ``shape`` of ``dtype``, followed by ``tail`` only."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buffer.getvalue() + tail


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def _npz(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for key, data in members.items():
            archive.writestr(f"{key}.npy", data)
    return path


def _model_members(**replaced: bytes) -> dict[str, bytes]:
    members = {"P": _npy(dense_transitions(MODEL)), "phi": _npy(MODEL.features), "alpha": _npy(MODEL.alpha),
               "gamma": _npy(np.float64(MODEL.gamma))}
    members.update(replaced)
    return members


def _one_line(args: list[object], store: Path, *fragments: str) -> None:
    outcome = run_cli(args, store)
    lines = outcome.stderr.splitlines()
    assert outcome.exit_code == 2 and len(lines) == 1 and "Traceback" not in outcome.stderr, outcome.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_a_start_policy_whose_header_claims_10_to_the_12_entries(store: Path, tmp_path: Path) -> None:
    start = tmp_path / "huge.npy"
    start.write_bytes(_header_only((10**12,)))
    assert start.stat().st_size < 300
    _one_line(["solve", "g", "--weights", "1,0", "--start", start], store, str(start),
              "got shape (1000000000000,)", "from its header")


def test_a_start_policy_shorter_than_its_header_is_truncated(store: Path, tmp_path: Path) -> None:
    start = tmp_path / "short.npy"
    start.write_bytes(_header_only((9,), tail=b"\0" * 8))  # 9 int64 promised, one present
    _one_line(["solve", "g", "--weights", "1,0", "--start", start], store, str(start), "truncated")


def test_a_start_policy_of_python_objects_is_refused_unread(store: Path, tmp_path: Path) -> None:
    start = tmp_path / "objects.npy"
    start.write_bytes(_header_only((9,), dtype="|O"))
    _one_line(["solve", "g", "--weights", "1,0", "--start", start], store, str(start), "pickle")


def test_an_npz_member_claiming_a_huge_shape_is_refused_unread(store: Path, tmp_path: Path,
                                                               never_inflated: None) -> None:
    npz = _npz(tmp_path / "huge.npz", _model_members(P=_header_only((9, 10**6, 10**6), "<f8")))
    assert npz.stat().st_size < 2000
    _one_line(["mdp", "import", "new", npz], store, str(npz), "member P's header claims shape (9, 1000000, 1000000)",
              "the zip declares")


def test_a_member_whose_shape_disagrees_is_refused_before_inflating(store: Path, tmp_path: Path,
                                                                   never_inflated: None) -> None:
    big = np.zeros((1, 2000, 2000))  # 32 MB uncompressed, a few tens of KB in the zip
    npz = _npz(tmp_path / "big.npz", _model_members(P=_npy(big)))
    assert npz.stat().st_size < 200_000
    _one_line(["mdp", "import", "new", npz], store, str(npz), "(1, 2000, 2000)", "to match 9 feature rows")


def test_a_member_past_the_memory_limit_is_refused_without_inflating(store: Path, tmp_path: Path,
                                                                    never_inflated: None,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    npz = _npz(tmp_path / "model.npz", _model_members())
    declared = sum(info.file_size for info in zipfile.ZipFile(npz).infolist())
    monkeypatch.setattr(irlx.limits, "available_memory", lambda: declared)  # reading needs twice the declared size
    _one_line(["mdp", "import", "new", npz], store, str(npz), f"{declared} bytes uncompressed", "of memory")


def test_consistent_headers_still_import(store: Path, tmp_path: Path) -> None:
    npz = _npz(tmp_path / "model.npz", _model_members())
    outcome = run_cli(["mdp", "import", "new", npz], store)
    assert outcome.exit_code == 0, outcome.stderr
    assert Store.open(store).load_model("new").fingerprint == MODEL.fingerprint


def test_an_h5_dataset_declaring_a_huge_shape_is_refused_unread(store: Path, tmp_path: Path) -> None:
    """An unallocated HDF5 dataset reads as fill values: its declared size is checked before the read."""
    import h5py

    path = tmp_path / "huge.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("P", shape=(9, 10**6, 10**6), dtype="f8")  # no data written: a few KB on disk
        f.create_dataset("phi", data=MODEL.features)
        f.create_dataset("alpha", data=MODEL.alpha)
        f.attrs["gamma"] = MODEL.gamma
    assert path.stat().st_size < 100_000
    _one_line(["mdp", "import", "new", path], store, str(path), "/P", "as their headers declare", "of memory")
