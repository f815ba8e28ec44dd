"""Format stability: the committed format-1 and format-2 stores load, and a newer format is refused clearly.

``tests/data/store-v1`` was written by ``tests/data/make_store.py`` (a 3 x 3 grid world,
a demo set of two experts, a library learned from both plus one ``--mu``). Every store
file is stamped with ``irlx_type``/``irlx_format``; opening one of a newer format must
fail with a message that names the file, both versions and the way out.
"""

from __future__ import annotations

import hashlib
import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from irlx.errors import StoreError
from irlx.planning import feature_expectations
from irlx.store import FORMAT_VERSION, Store
from irlx.store.files import PLAIN_FORMAT, USER_BLOCK
from tests.helpers_reliability import check_library, edit_store_file, run_cli

DATA = Path(__file__).resolve().parents[1] / "data" / "store-v1"
FILES = {"mdp": "mdp/grid.h5", "demos": "demos/experts.h5", "library": "libraries/grid/default.h5"}
FINGERPRINT = "697b51e44e9a3067"


@pytest.fixture
def store_copy(tmp_path: Path) -> Store:
    shutil.copytree(DATA, tmp_path / "store")
    return Store.open(tmp_path / "store")


def test_committed_files_are_format_1_and_stamped() -> None:
    for kind, relative in FILES.items():
        with h5py.File(DATA / relative, "r") as f:
            assert int(f.attrs["irlx_format"]) == 1
            assert str(f.attrs["irlx_type"]) == kind
        assert (DATA / relative).stat().st_size < 32_000  # small files only


def test_format_1_store_loads_with_its_content(store_copy: Store) -> None:
    store = store_copy  # a copy: loading rewrites format-1 files as format 2
    assert store.model_names() == ["grid"] and store.demo_names() == ["experts"]
    assert store.library_names("grid") == ["default"]
    mdp = store.load_model("grid")
    assert (mdp.n_states, mdp.n_actions, mdp.n_features, mdp.gamma) == (9, 9, 3, 0.9)
    assert mdp.fingerprint == FINGERPRINT and mdp.kind == "gridworld"
    demos, recorded_on = store.load_demos("experts")
    assert recorded_on == "grid" and demos.labels == ("expert-0", "expert-1")
    assert demos.trajectories.shape == (6, 6) and demos.expert_weights is not None
    demos.check_model(mdp)
    library = store.load_library("grid", mdp=mdp)
    assert len(library) == 3 and library.fingerprint == FINGERPRINT
    check_library(library, mdp, sample=3)
    for policy, mu in zip(library.policies, library.mu, strict=True):
        np.testing.assert_allclose(feature_expectations(mdp, policy), mu, rtol=1e-9, atol=1e-12)
    assert library.added_by[0].name == "expert-0"
    assert [s.key.name for s in library.strategies][:2] == ["expert-0", "expert-1"]
    assert len(library.strategies) == 3
    np.testing.assert_allclose([s.mixture.sum() for s in library.strategies], 1.0)
    assert [s.key.source for s in library.strategies] == [None] * 3  # written before strategies kept a source


def test_format_1_store_works_through_the_cli(store_copy: Store) -> None:
    shown = run_cli(["mdp", "show", "grid", "--json"], store_copy.root)
    assert shown.exit_code == 0 and FINGERPRINT in shown.stdout
    matched = run_cli(["match", "grid", "experts", "--json"], store_copy.root)
    assert matched.exit_code == 0, matched.stderr
    learned = run_cli(["learn", "grid", "experts", "--json"], store_copy.root)
    assert learned.exit_code == 0, learned.stderr
    assert '"added_ids": []' in learned.stdout  # learned before: reused from the v1 library


def test_format_1_strategies_survive_another_demo_set_with_the_same_labels(store_copy: Store) -> None:
    before = store_copy.load_library("grid")
    generated = run_cli(["demo", "generate", "grid", "others", "--experts", "2", "--demos", "3", "--length", "6",
                         "--seed", "7"], store_copy.root)
    assert generated.exit_code == 0, generated.stderr
    learned = run_cli(["learn", "grid", "others", "--max-iter", "3"], store_copy.root)
    assert learned.exit_code == 0, learned.stderr
    after = store_copy.load_library("grid")
    assert [tuple(s.key) for s in after.strategies] == [(None, s.key.name) for s in before.strategies] + [
        ("others", "expert-0"), ("others", "expert-1")]
    for old, kept in zip(before.strategies, after.strategies, strict=False):
        np.testing.assert_array_equal(kept.expert_mu, old.expert_mu)
    assert after.strategy("/expert-0") is after.strategies[0]
    assert after.strategy("others/expert-0") is after.strategies[3]
    ambiguous = run_cli(["render", "grid", store_copy.root / "x.png", "--library", "default", "--strategy",
                         "expert-0"], store_copy.root)
    assert ambiguous.exit_code == 2 and "no recorded source" in ambiguous.stderr and "/expert-0" in ambiguous.stderr
    again = run_cli(["learn", "grid", "experts", "--json"], store_copy.root)
    assert again.exit_code == 0 and '"added_ids": []' in again.stdout  # the v1 records are still reused


@pytest.mark.parametrize("kind", sorted(FILES))
def test_newer_format_is_refused_with_a_clear_message(store_copy: Store, kind: str) -> None:
    path = store_copy.root / FILES[kind]
    with edit_store_file(path) as f:
        f.attrs["irlx_format"] = FORMAT_VERSION + 1
    load = {"mdp": lambda: store_copy.load_model("grid"), "demos": lambda: store_copy.load_demos("experts"),
            "library": lambda: store_copy.load_library("grid")}[kind]
    with pytest.raises(StoreError) as refused:
        load()
    message = str(refused.value)
    assert str(path) in message
    assert f"irlx format {FORMAT_VERSION + 1}" in message and f"({FORMAT_VERSION})" in message
    assert "upgrade irlx" in message


@pytest.mark.parametrize("version", [0, -3])
def test_unknown_older_format_is_refused(store_copy: Store, version: int) -> None:
    path = store_copy.root / FILES["mdp"]
    with edit_store_file(path) as f:
        f.attrs["irlx_format"] = version
    with pytest.raises(StoreError, match=f"unknown irlx format version {version}"):
        store_copy.load_model("grid")


def test_missing_stamp_is_refused(store_copy: Store) -> None:
    path = store_copy.root / FILES["library"]
    with edit_store_file(path) as f:
        del f.attrs["irlx_format"]
    with pytest.raises(StoreError, match="not an irlx file"):
        store_copy.load_library("grid")


# ---- format 2 ------------------------------------------------------------------------------
DATA_V2 = DATA.parent / "store-v2"


@pytest.fixture
def store_v2(tmp_path: Path) -> Store:
    shutil.copytree(DATA_V2, tmp_path / "store")
    return Store.open(tmp_path / "store")


def _groups(f: h5py.File) -> list[h5py.Group]:
    found = [f]
    f.visititems(lambda _, obj: found.append(obj) if isinstance(obj, h5py.Group) else None)
    return found


def test_committed_format_2_files_are_sealed_and_every_group_typed() -> None:
    # format 3 is only a library holding soft strategies (tests/learners/test_soft.py); every other file stays 2
    assert (FORMAT_VERSION, PLAIN_FORMAT) == (3, 2)
    for kind, relative in FILES.items():
        data = (DATA_V2 / relative).read_bytes()
        assert len(data) < 32_000
        header, body = data[:USER_BLOCK], data[USER_BLOCK:]
        assert header.startswith(b"IRLX-STORE-FILE\nformat 2\nsha256 ")
        claim = header[:header.index(b"sha256 ")]
        assert hashlib.sha256(claim + body).hexdigest().encode() in header  # the header's claim and every byte after
        with h5py.File(DATA_V2 / relative, "r") as f:
            assert (int(f.attrs["irlx_format"]), str(f.attrs["irlx_type"])) == (2, kind)
            for group in _groups(f):
                assert {"encoding-type", "encoding-version"} <= set(group.attrs), group.name


def test_format_2_store_loads_with_its_sources() -> None:
    store = Store.open(DATA_V2)
    mdp = store.load_model("grid")
    assert mdp.fingerprint == FINGERPRINT  # the same model as the format-1 store's
    library = store.load_library("grid", mdp=mdp)
    check_library(library, mdp, sample=4)
    assert [tuple(s.key) for s in library.strategies][:2] == [("experts", "expert-0"), ("experts", "expert-1")]
    assert library.strategies[2].key.source == "--mu"
    assert {k.source for k in library.added_by} == {"experts", "--mu"}
    demos, recorded_on = store.load_demos("experts")
    assert recorded_on == "grid" and demos.labels == ("expert-0", "expert-1")


def test_format_1_library_is_written_back_as_format_2_keeping_everything(store_copy: Store) -> None:
    before = store_copy.load_library("grid")
    learned = run_cli(["learn", "grid", "--mu", "1,1,1", "--max-iter", "3"], store_copy.root)
    assert learned.exit_code == 0, learned.stderr
    path = store_copy.root / FILES["library"]
    assert path.read_bytes().startswith(b"IRLX-STORE-FILE\nformat 2\n")
    after = store_copy.load_library("grid")
    for name in ("policies", "weights", "mu", "values", "iteration"):
        np.testing.assert_array_equal(getattr(after, name)[: len(before)], getattr(before, name))
    assert after.added_by[: len(before)] == before.added_by
    kept = after.strategies[: len(before.strategies)]
    assert [s.key for s in kept] == [s.key for s in before.strategies]
    for old, new in zip(before.strategies, kept, strict=True):
        np.testing.assert_array_equal(new.mixture, old.mixture)
    assert after.strategies[-1].key.source == "--mu"


def _claim_format(path: Path, version: int) -> None:
    data = bytearray(path.read_bytes())
    data[:USER_BLOCK] = data[:USER_BLOCK].replace(b"format 2\n", f"format {version}\n".encode())
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("kind", sorted(FILES))
def test_a_file_claiming_a_newer_format_is_refused_before_parsing(store_v2: Store, kind: str) -> None:
    path = store_v2.root / FILES[kind]
    _claim_format(path, 4)
    command = {"mdp": ["mdp", "show", "grid"], "demos": ["demo", "show", "experts"],
               "library": ["library", "show", "grid"]}[kind]
    outcome = run_cli(command, store_v2.root)
    assert outcome.exit_code == 2 and outcome.stdout == ""
    assert outcome.stderr.splitlines() == [
        f"irlx: error: {path}: written in irlx format 4, newer than this irlx reads (3); upgrade irlx"]


def test_a_newer_format_in_the_hdf5_attributes_is_refused_too(store_v2: Store) -> None:
    path = store_v2.root / FILES["library"]
    with edit_store_file(path) as f:
        f.attrs["irlx_format"] = 4
    with pytest.raises(StoreError, match=r"written in irlx format 4, newer than this irlx reads \(3\); upgrade irlx"):
        store_v2.load_library("grid")


def test_a_format_2_group_of_another_type_is_refused(store_v2: Store) -> None:
    path = store_v2.root / FILES["library"]
    with edit_store_file(path) as f:
        f["policies"].attrs["encoding-version"] = "9"
    with pytest.raises(StoreError, match=re.escape("group /policies is 'irlx.policy_set' version '9'")):
        store_v2.load_library("grid")


@pytest.mark.parametrize("data", [DATA, DATA_V2], ids=["format-1", "format-2"])
def test_another_stores_model_file_imports_as_that_model(data: Path, tmp_path: Path) -> None:
    """``mdp import NAME other-store/mdp/grid.h5``: the model itself, its kind and parameters kept."""
    original = Store.open(data).load_model("grid") if data == DATA_V2 else _copied(data, tmp_path).load_model("grid")
    imported = run_cli(["mdp", "import", "copy", data / "mdp" / "grid.h5"], tmp_path)
    assert imported.exit_code == 0, imported.stderr
    copy = Store.open(tmp_path).load_model("copy")
    assert copy.fingerprint == original.fingerprint == FINGERPRINT
    assert (copy.kind, copy.params) == (original.kind, original.params)
    # the copy is usable with a library learned elsewhere on the same model: the fingerprint is what binds them
    shutil.copytree(data / "libraries" / "grid", tmp_path / "libraries" / "copy")
    matched = run_cli(["match", "copy", "--mu", ",".join(["1"] * copy.n_features)], tmp_path)
    assert matched.exit_code == 0, matched.stderr


@pytest.mark.parametrize(("relative", "fragment"), [
    ("libraries/grid/default.h5", "holds an irlx library, not a model"),
    ("demos/experts.h5", "holds an irlx demo set, not a model"),
])
def test_another_stores_other_files_are_refused_by_mdp_import(relative: str, fragment: str, tmp_path: Path) -> None:
    refused = run_cli(["mdp", "import", "copy", DATA_V2 / relative], tmp_path / "store")
    assert refused.exit_code == 2 and fragment in refused.stderr, refused.stderr
    assert not (tmp_path / "store").exists()


def test_a_damaged_store_model_file_is_refused_by_mdp_import(tmp_path: Path) -> None:
    damaged = tmp_path / "grid.h5"
    data = bytearray((DATA_V2 / "mdp" / "grid.h5").read_bytes())
    data[USER_BLOCK + 1000] ^= 0xFF
    damaged.write_bytes(bytes(data))
    refused = run_cli(["mdp", "import", "copy", damaged], tmp_path / "store")
    assert refused.exit_code == 2 and "do not match the checksum" in refused.stderr, refused.stderr
    assert not (tmp_path / "store").exists()


def _copied(data: Path, tmp_path: Path) -> Store:
    shutil.copytree(data, tmp_path / "copied")
    return Store.open(tmp_path / "copied")
