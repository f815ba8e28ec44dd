"""The store: round-trips, the user model formats, refusal of damaged or foreign files, atomic writes."""

from __future__ import annotations

import json
import tempfile
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import irlx.store as store_module
from irlx.demos import DemoSet
from irlx.errors import IrlxError, ModelError, NotFoundError, StorageError, StoreError
from irlx.library import MU_SOURCE, LearnedStrategy, Library, StrategyKey
from irlx.model import MDP
from irlx.store import Store, read_model_file, write_model_npz
from tests.conftest import dense_transitions, random_mdp
from tests.helpers_reliability import edit_store_file, run_cli


@pytest.fixture
def store(tmp_path: Path) -> Store:
    return Store.open(tmp_path / "store")


def _assert_same_model(a: MDP, b: MDP) -> None:
    assert a.fingerprint == b.fingerprint
    assert (a.transitions != b.transitions).nnz == 0
    np.testing.assert_array_equal(a.transitions.indptr, b.transitions.indptr)
    np.testing.assert_array_equal(a.transitions.indices, b.transitions.indices)
    np.testing.assert_array_equal(a.transitions.data, b.transitions.data)
    np.testing.assert_array_equal(a.features, b.features)
    np.testing.assert_array_equal(a.alpha, b.alpha)
    assert a.gamma == b.gamma


def _leftovers(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.endswith(".tmp") or (p.name.startswith(".") and p.is_file())]


models = st.builds(
    random_mdp,
    seed=st.integers(0, 2**31 - 1),
    n_states=st.integers(1, 8),
    n_actions=st.integers(1, 4),
    n_features=st.integers(1, 4),
    gamma=st.floats(0.01, 0.99),
    sparsity=st.floats(0.0, 0.9),
)


@settings(max_examples=25, deadline=None)
@given(mdp=models, params=st.dictionaries(st.text(min_size=1, max_size=5), st.integers() | st.text(max_size=5),
                                          max_size=3))
def test_model_round_trip(mdp: MDP, params: dict[str, object]) -> None:
    mdp = MDP(mdp.transitions, mdp.features, mdp.alpha, mdp.gamma, kind="custom", params=params)
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(tmp)
        store.save_model("m", mdp)
        loaded = store.load_model("m")
        _assert_same_model(loaded, mdp)
        assert loaded.params == params and loaded.kind == "custom"
        with h5py.File(store.model_path("m"), "r") as f:  # positions in 32 bits: a quarter less to write
            assert f["transitions/indices"].dtype == np.int32 and f["transitions/indptr"].dtype == np.int32
        info = store.model_info("m")
        assert info["fingerprint"] == mdp.fingerprint
        assert (info["states"], info["actions"], info["features"]) == (mdp.n_states, mdp.n_actions, mdp.n_features)
        assert info["nnz"] == mdp.nnz
        # the npz export reads back exactly
        write_model_npz(Path(tmp) / "m.npz", mdp)
        _assert_same_model(read_model_file(Path(tmp) / "m.npz"), mdp)
        assert not _leftovers(Path(tmp))


@st.composite
def demo_sets(draw: st.DrawFn) -> DemoSet:
    m = draw(st.integers(1, 6))
    length = draw(st.integers(1, 8))
    n_labels = draw(st.integers(1, m))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    traj = rng.integers(0, 50, size=(m, length))
    ends = rng.integers(1, length + 1, size=m)
    traj[np.arange(length)[None, :] >= ends[:, None]] = -1
    label = st.text(st.characters(exclude_characters="\x00", exclude_categories=("Cs",)), min_size=1, max_size=6)
    labels = tuple(draw(st.lists(label, min_size=n_labels, max_size=n_labels, unique=True)))
    weights = rng.uniform(-1, 1, size=(n_labels, 3)) if draw(st.booleans()) else None
    posterior = rng.dirichlet(np.ones(n_labels), size=m) if draw(st.booleans()) else None
    return DemoSet(traj, np.arange(m) % n_labels, labels, "abc123", expert_weights=weights,
                   params={"source": "hypothesis", "seed": seed}, posterior=posterior)


@settings(max_examples=25, deadline=None)
@given(demos=demo_sets())
def test_demo_set_round_trip(demos: DemoSet) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(tmp)
        store.save_demos("d", demos, mdp_name="grid")
        loaded, mdp_name = store.load_demos("d")
        assert mdp_name == "grid"
        np.testing.assert_array_equal(loaded.trajectories, demos.trajectories)
        np.testing.assert_array_equal(loaded.strategy, demos.strategy)
        assert loaded.labels == demos.labels
        assert loaded.fingerprint == demos.fingerprint
        assert loaded.params == demos.params
        if demos.expert_weights is None:
            assert loaded.expert_weights is None
        else:
            np.testing.assert_array_equal(loaded.expert_weights, demos.expert_weights)
        if demos.posterior is None:
            assert loaded.posterior is None
        else:
            np.testing.assert_array_equal(loaded.posterior, demos.posterior)
        np.testing.assert_array_equal(loaded.lengths(), demos.lengths())
        assert store.demo_names() == ["d"]


sources = st.none() | st.just(MU_SOURCE) | st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,20}", fullmatch=True) | st.text(
    st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), min_size=1, max_size=30)


def _one_policy_library(mdp: MDP) -> Library:
    """A library holding one policy (action 0 everywhere), which the strategies of these tests cite as id 0."""
    empty = Library.empty("lib", mdp)
    k = mdp.n_features
    return replace(empty, policies=np.zeros((1, mdp.n_states), dtype=np.int64), weights=np.ones((1, k)) / k,
                   mu=np.zeros((1, k)), values=np.zeros(1), epsilon=np.full(1, 0.1),
                   added_by=(StrategyKey(None, "expert-0"),), iteration=np.zeros(1, dtype=np.int64),
                   added_at=np.zeros(1))


@settings(max_examples=25, deadline=None)
@given(picked=st.lists(st.tuples(sources, st.sampled_from(["expert-0", "expert-1", "mu-0123456789"])), max_size=6,
                       unique=True))
def test_learned_strategies_round_trip_with_their_sources(picked: list[tuple[str | None, str]]) -> None:
    mdp = random_mdp(4)
    rng = np.random.default_rng(len(picked))
    strategies = tuple(
        LearnedStrategy(StrategyKey(source, name), rng.random(mdp.n_features), np.array([0]), np.array([1.0]),
                        float(rng.random()), 0.1, float(i))
        for i, (source, name) in enumerate(picked)
    )
    library = replace(_one_policy_library(mdp), strategies=strategies)
    with tempfile.TemporaryDirectory() as tmp:
        store = Store.open(tmp)
        store.save_library("m", library)
        loaded = store.load_library("m", "lib", mdp=mdp)
    assert [tuple(s.key) for s in loaded.strategies] == picked
    for before, after in zip(strategies, loaded.strategies, strict=True):
        np.testing.assert_array_equal(after.expert_mu, before.expert_mu)
        assert (after.error, after.learned_at, after.key.qualified_name) == (before.error, before.learned_at,
                                                                          before.key.qualified_name)


def test_a_strategy_without_source_attribute_loads_with_none(store: Store) -> None:
    mdp = random_mdp(4)
    learned = LearnedStrategy(StrategyKey("a", "e"), np.zeros(mdp.n_features), np.array([0]), np.array([1.0]), 0.0,
                              0.1, 0.0)
    path = store.save_library("m", replace(_one_policy_library(mdp), strategies=(learned,)))
    with edit_store_file(path) as f:
        assert f["strategies/00000"].attrs["source"] == "a"
        del f["strategies/00000"].attrs["source"]
    assert [tuple(s.key) for s in store.load_library("m", "lib").strategies] == [(None, "e")]


def test_names_listing_and_removal(store: Store) -> None:
    mdp = random_mdp(1)
    store.save_model("b", mdp)
    store.save_model("a", mdp)
    assert store.model_names() == ["a", "b"]
    with pytest.raises(IrlxError, match="already exists"):
        store.save_model("a", mdp)
    store.save_model("a", random_mdp(2), overwrite=True)
    assert store.load_model("a").fingerprint == random_mdp(2).fingerprint
    store.remove_model("a")
    assert store.model_names() == ["b"]
    with pytest.raises(NotFoundError, match="no model 'a'"):
        store.load_model("a")
    with pytest.raises(IrlxError, match="invalid model name"):
        store.save_model("../evil", mdp)
    assert not _leftovers(store.root)


def test_listings_skip_files_whose_names_irlx_never_writes(store: Store) -> None:
    """A browser's ``grid (1).h5`` copied into the store made ``mdp list`` refuse the whole store."""
    mdp = random_mdp(1)
    store.save_model("g", mdp)
    store.save_library("g", Library.empty("default", mdp))
    for folder in ("mdp", "demos", "libraries/g"):
        (store.root / folder).mkdir(parents=True, exist_ok=True)
        for stray in ("grid (1).h5", "ümlaut.h5", "-dash.h5"):
            (store.root / folder / stray).write_bytes(b"not ours")
    assert store.model_names() == ["g"] and store.library_names("g") == ["default"] and store.demo_names() == []
    for args in (["mdp", "list"], ["library", "list", "g"], ["demo", "list"]):
        listed = run_cli(args, store.root)
        assert listed.exit_code == 0, (args, listed.stderr)
    assert [m["name"] for m in json.loads(run_cli(["mdp", "list", "--json"], store.root).stdout)] == ["g"]


@pytest.mark.parametrize("args", [["mdp", "list"], ["mdp", "create", "gridworld", "g", "--size", "2"]])
def test_a_store_that_is_a_file_is_the_surroundings_refusal(tmp_path: Path, args: list[str]) -> None:
    """docs/cli.md: a file where a folder belongs is exit 3, as it already was for the store's sub-folders."""
    (tmp_path / "store").write_text("a file")
    refused = run_cli(args, tmp_path / "store")
    assert refused.exit_code == 3, refused.stderr
    assert refused.stderr.strip() == f"irlx: error: {tmp_path / 'store'}: a file where the store's folder belongs"


def _dense_model_arrays(seed: int = 3) -> tuple[MDP, dict[str, np.ndarray]]:
    mdp = random_mdp(seed)
    return mdp, {"P": dense_transitions(mdp), "phi": np.asarray(mdp.features), "alpha": np.asarray(mdp.alpha),
                 "gamma": np.float64(mdp.gamma)}


def test_read_model_file_dense_and_csr_npz(tmp_path: Path) -> None:
    mdp, arrays = _dense_model_arrays()
    np.savez(tmp_path / "dense.npz", **arrays)
    _assert_same_model(read_model_file(tmp_path / "dense.npz"), mdp)
    P = mdp.transitions
    np.savez(tmp_path / "csr.npz", P_data=P.data, P_indices=P.indices.astype(np.int32),
             P_indptr=P.indptr.astype(np.int32), P_shape=np.array(P.shape), phi=arrays["phi"],
             alpha=arrays["alpha"], gamma=arrays["gamma"])
    loaded = read_model_file(tmp_path / "csr.npz")
    _assert_same_model(loaded, mdp)
    assert loaded.kind == "imported"


def test_read_model_file_dense_and_csr_h5(tmp_path: Path) -> None:
    mdp, arrays = _dense_model_arrays()
    with h5py.File(tmp_path / "dense.h5", "w") as f:
        for key, value in arrays.items():
            f.create_dataset(key, data=value)
    _assert_same_model(read_model_file(tmp_path / "dense.h5"), mdp)
    P = mdp.transitions
    with h5py.File(tmp_path / "csr.h5", "w") as f:
        group = f.create_group("P")
        group.create_dataset("data", data=P.data)
        group.create_dataset("indices", data=P.indices)
        group.create_dataset("indptr", data=P.indptr)
        group.attrs["shape"] = np.array(P.shape)
        f.create_dataset("phi", data=arrays["phi"])
        f.create_dataset("alpha", data=arrays["alpha"])
        f.attrs["gamma"] = mdp.gamma  # gamma may be an attribute
    _assert_same_model(read_model_file(tmp_path / "csr.h5"), mdp)


def test_read_model_file_refusals(tmp_path: Path) -> None:
    mdp, arrays = _dense_model_arrays()
    missing = tmp_path / "missing.npz"
    np.savez(missing, P=arrays["P"], phi=arrays["phi"])
    with pytest.raises(IrlxError, match=r"missing\.npz: missing alpha, gamma"):
        read_model_file(missing)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{**arrays, "phi": arrays["phi"] * 3})
    with pytest.raises(ModelError, match=r"bad\.npz: .*\[0, 1\]"):
        read_model_file(bad)
    inconsistent = tmp_path / "parts.npz"
    P = mdp.transitions
    np.savez(inconsistent, P_data=P.data[:-1], P_indices=P.indices, P_indptr=P.indptr, P_shape=np.array(P.shape),
             phi=arrays["phi"], alpha=arrays["alpha"], gamma=arrays["gamma"])
    with pytest.raises(ModelError, match=r"parts\.npz"):
        read_model_file(inconsistent)
    with pytest.raises(IrlxError, match="no such file"):
        read_model_file(tmp_path / "nowhere.npz")
    (tmp_path / "model.txt").write_text("P")
    with pytest.raises(IrlxError, match=r"model\.txt: model files must be \.npz or \.h5"):
        read_model_file(tmp_path / "model.txt")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(IrlxError, match=r"junk\.npz"):
        read_model_file(tmp_path / "junk.npz")
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all" * 10)
    with pytest.raises(StoreError, match=r"junk\.h5"):
        read_model_file(tmp_path / "junk.h5")
    with h5py.File(tmp_path / "group.h5", "w") as f:
        f.create_group("P").create_dataset("data", data=P.data)
        f.create_dataset("phi", data=arrays["phi"])
    with pytest.raises(IrlxError, match=r"group\.h5: group P needs"):
        read_model_file(tmp_path / "group.h5")


def test_truncated_store_file_is_refused(store: Store) -> None:
    path = store.save_model("m", random_mdp(0))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(StoreError, match=str(path)):
        store.load_model("m")
    with pytest.raises(StoreError, match=str(path)):
        store.model_info("m")


def test_foreign_h5_is_refused(store: Store) -> None:
    path = store.model_path("foreign")
    path.parent.mkdir(parents=True)
    with h5py.File(path, "w") as f:
        f.create_dataset("x", data=np.arange(3))
    with pytest.raises(StoreError, match=rf"{path}: not an irlx file"):
        store.load_model("foreign")


def test_wrong_kind_is_refused(store: Store) -> None:
    demos = DemoSet(np.zeros((1, 2), dtype=np.int64), np.zeros(1, dtype=np.int64), ("a",), "f")
    demo_path = store.save_demos("d", demos, mdp_name="m")
    model_path = store.model_path("d")
    model_path.parent.mkdir(parents=True)
    model_path.write_bytes(demo_path.read_bytes())
    with pytest.raises(StoreError, match="holds an irlx demo set, not a model"):
        store.load_model("d")


def test_newer_format_is_refused(store: Store) -> None:
    path = store.save_model("m", random_mdp(0))
    with edit_store_file(path) as f:
        f.attrs["irlx_format"] = store_module.FORMAT_VERSION + 1
    with pytest.raises(StoreError, match=rf"{path}: written in irlx format {store_module.FORMAT_VERSION + 1}"):
        store.load_model("m")


def test_tampered_arrays_fail_the_fingerprint(store: Store) -> None:
    path = store.save_model("m", random_mdp(0))
    with edit_store_file(path) as f:
        f["features"][0, 0] = 1.0 - f["features"][0, 0]
    with pytest.raises(StoreError, match="fingerprint"):
        store.load_model("m")


def test_failed_write_keeps_the_old_file_and_no_temporary(store: Store, monkeypatch: pytest.MonkeyPatch) -> None:
    old = random_mdp(0)
    store.save_model("m", old)

    def broken(*args: object, **kwargs: object) -> None:
        raise RuntimeError("disk full")

    monkeypatch.setattr(store_module.codec, "write_csr", broken)
    with pytest.raises(StoreError, match=r"cannot encode the file \(RuntimeError: disk full\); nothing written"):
        store.save_model("m", random_mdp(1), overwrite=True)
    monkeypatch.undo()
    assert store.load_model("m").fingerprint == old.fingerprint
    assert not _leftovers(store.root)
    assert sorted(p.name for p in (store.root / "mdp").iterdir()) == ["m.h5"]


def test_npz_export_is_atomic_and_exact(tmp_path: Path) -> None:
    mdp = random_mdp(9, n_states=7)
    target = tmp_path / "out" / "m.npz"
    write_model_npz(target, mdp)
    write_model_npz(target, mdp)  # overwriting is fine
    _assert_same_model(read_model_file(target), mdp)
    assert sorted(p.name for p in target.parent.iterdir()) == ["m.npz"]


def test_store_open_uses_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(store_module.STORE_ENV, str(tmp_path / "env-store"))
    assert Store.open().root == tmp_path / "env-store"
    assert Store.open(tmp_path / "given").root == tmp_path / "given"
    (tmp_path / "file").write_text("x")
    with pytest.raises(StorageError, match="a file where the store's folder belongs"):
        Store.open(tmp_path / "file")


def test_a_file_written_in_place_carries_the_header_sealing_its_bytes_would_give(store: Store) -> None:
    """The digest streamed from the written file is the one computed over its bytes in memory (``seal``)."""
    from irlx.store.files import USER_BLOCK, seal

    mdp = random_mdp(3, n_states=40, n_actions=3)
    data = store.save_model("m", mdp).read_bytes()
    assert data[USER_BLOCK:USER_BLOCK + 8] == b"\x89HDF\r\n\x1a\n"
    assert seal(data) == data
    assert store.load_model("m").fingerprint == mdp.fingerprint
    assert not list(store.root.rglob("*.tmp"))


@pytest.mark.parametrize("route", ["windows", "read"])
def test_the_digest_of_a_written_file_covers_its_bytes_by_any_route(store: Store, route: str,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Mapped a window at a time (a page each here, the user block inside the first) or read where mapping fails."""
    import mmap

    import irlx.store.files as files

    if route == "windows":
        monkeypatch.setattr(files, "_DIGEST_WINDOW", mmap.ALLOCATIONGRANULARITY)
    else:
        def refuse(*args: object, **kwargs: object) -> None:
            raise OSError(19, "No such device")

        monkeypatch.setattr(files.mmap, "mmap", refuse)
    mdp = random_mdp(4, n_states=60, n_actions=3)
    data = store.save_model("m", mdp).read_bytes()
    assert len(data) > 4 * mmap.ALLOCATIONGRANULARITY
    assert files.seal(data) == data  # the header's digest: SHA-256 over the claim and every byte after the block
    assert store.load_model("m").fingerprint == mdp.fingerprint
