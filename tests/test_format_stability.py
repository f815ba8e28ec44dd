"""Format stability: the committed format-1 store still loads, and a newer format is refused clearly.

``tests/data/store-v1`` was written by ``tests/data/make_store.py`` (a 3 x 3 grid world,
a demo set of two experts, a library learned from both plus one ``--mu``). Every store
file is stamped with ``irlx_type``/``irlx_format``; opening one of a newer format must
fail with a message that names the file, both versions and the way out.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from irlx.errors import StoreError
from irlx.planning import feature_expectations
from irlx.store import FORMAT_VERSION, Store
from tests.helpers_reliability import check_library, run_cli

DATA = Path(__file__).resolve().parent / "data" / "store-v1"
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


def test_format_1_store_loads_with_its_content() -> None:
    store = Store.open(DATA)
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
    with h5py.File(path, "r+") as f:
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
    with h5py.File(path, "r+") as f:
        f.attrs["irlx_format"] = version
    with pytest.raises(StoreError, match=f"unknown irlx format version {version}"):
        store_copy.load_model("grid")


def test_missing_stamp_is_refused(store_copy: Store) -> None:
    path = store_copy.root / FILES["library"]
    with h5py.File(path, "r+") as f:
        del f.attrs["irlx_format"]
    with pytest.raises(StoreError, match="not an irlx file"):
        store_copy.load_library("grid")
