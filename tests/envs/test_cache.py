"""The cache of an experiment's costly inputs (irlx.envs.cache, irlx.envs.minigolf.cached).

An entry is used only when irlx wrote exactly its bytes (their digest on the trusted list) and
it names its own key: a changed byte, a file irlx did not write, an entry under another entry's
name or one of other code is recomputed, and what is read is what the computation gives. The
mini-golf model is the paper's field with two noise draws per shot (a second's build).
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from irlx.envs import cache as entries
from irlx.envs.minigolf import Field
from irlx.envs.minigolf import cached as golf_cache
from irlx.envs.minigolf.experts import hole_experts
from irlx.envs.minigolf.model import build_minigolf
from irlx.model import MDP
from irlx.store import trust

KIND = "test-entry"
SELECTION = {"candidates": 20, "episodes": 5, "length": 30, "max_candidates": 20}  # one round: a third of a second


@pytest.fixture(scope="module")
def small_field(paper_field: Field) -> Field:
    return dataclasses.replace(paper_field, physics=dataclasses.replace(paper_field.physics, noise_samples=2))


@pytest.fixture(scope="module")
def small_golf(small_field: Field) -> MDP:
    return build_minigolf(small_field, gamma=0.9, seed=0)


def arrays() -> dict[str, np.ndarray]:
    return {"a": np.arange(12.0).reshape(3, 4), "b": np.array([1, 2, 3])}


def assert_arrays(got: dict[str, np.ndarray] | None) -> None:
    assert got is not None
    assert set(got) == {"a", "b"}
    for name, value in arrays().items():
        np.testing.assert_array_equal(got[name], value)


def only_entry(folder: Path) -> Path:
    (path,) = folder.glob("*.npz")
    return path


def test_an_entry_irlx_wrote_is_read_back(tmp_path: Path) -> None:
    key = entries.entry_key(KIND, {"x": 1})
    entries.save(tmp_path, KIND, key, arrays())
    assert_arrays(entries.load(tmp_path, KIND, key))
    assert entries.load(tmp_path, KIND, entries.entry_key(KIND, {"x": 2})) is None  # other inputs: no entry
    assert entries.load(None, KIND, key) is None


def test_a_changed_byte_is_not_trusted(tmp_path: Path) -> None:
    key = entries.entry_key(KIND, {"x": 1})
    entries.save(tmp_path, KIND, key, arrays())
    path = only_entry(tmp_path)
    data = bytearray(path.read_bytes())
    offset = data.index(np.arange(12.0).tobytes())  # a byte of array a's values: the archive still opens
    data[offset + 7] ^= 0x40
    path.write_bytes(bytes(data))
    assert entries.load(tmp_path, KIND, key) is None


def test_a_file_irlx_did_not_write_is_not_trusted(tmp_path: Path) -> None:
    key = entries.entry_key(KIND, {"x": 1})
    path = entries.entry_path(tmp_path, KIND, key)
    # well-formed and naming its key, but bytes irlx never wrote (numpy writes equal arrays as equal bytes)
    np.savez(path, key=np.array(key), a=np.full((3, 4), np.pi), b=np.array([1, 2, 3]))
    assert entries.load(tmp_path, KIND, key) is None
    entries.save(tmp_path, KIND, key, arrays())  # recomputed and written: now it is
    assert_arrays(entries.load(tmp_path, KIND, key))


def test_an_entry_under_another_name_or_kind_is_not_used(tmp_path: Path) -> None:
    key, other = entries.entry_key(KIND, {"x": 1}), entries.entry_key(KIND, {"x": 2})
    entries.save(tmp_path, KIND, key, arrays())
    shutil.copy(entries.entry_path(tmp_path, KIND, key), entries.entry_path(tmp_path, KIND, other))
    assert entries.load(tmp_path, KIND, other) is None  # trusted bytes, but the key inside is not this one
    shutil.copy(entries.entry_path(tmp_path, KIND, key), entries.entry_path(tmp_path, "other-kind", key))
    assert entries.load(tmp_path, "other-kind", key) is None  # trusted as a KIND entry only


def test_other_code_has_other_keys(monkeypatch: pytest.MonkeyPatch) -> None:
    key = entries.entry_key(KIND, {"x": 1})
    assert len(entries.code_digest()) == 64
    monkeypatch.setattr(entries, "code_digest", lambda: "0" * 64)
    assert entries.entry_key(KIND, {"x": 1}) != key


def test_a_symlink_is_not_followed(tmp_path: Path) -> None:
    key = entries.entry_key(KIND, {"x": 1})
    entries.save(tmp_path / "real", KIND, key, arrays())
    (tmp_path / "link").mkdir()
    entries.entry_path(tmp_path / "link", KIND, key).symlink_to(entries.entry_path(tmp_path / "real", KIND, key))
    assert entries.load(tmp_path / "link", KIND, key) is None


def test_an_unwritable_folder_leaves_the_result_uncached(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    key = entries.entry_key(KIND, {"x": 1})
    entries.save(blocker, KIND, key, arrays())  # no error: the result is just not kept
    assert entries.load(blocker, KIND, key) is None


def test_the_cached_model_is_the_built_one_and_a_tampered_entry_is_rebuilt(
        tmp_path: Path, small_field: Field, small_golf: MDP) -> None:
    first = golf_cache.cached_minigolf(small_field, gamma=0.9, seed=0, cache=tmp_path)
    assert first.fingerprint == small_golf.fingerprint
    path = only_entry(tmp_path)
    read = golf_cache.cached_minigolf(small_field, gamma=0.9, seed=0, cache=tmp_path)
    assert read.fingerprint == small_golf.fingerprint and read.params == small_golf.params
    assert (read.transitions != small_golf.transitions).nnz == 0
    np.testing.assert_array_equal(read.features, small_golf.features)
    # another seed or another field is another entry
    other = dataclasses.replace(small_field, physics=dataclasses.replace(small_field.physics, noise_samples=1))
    assert golf_cache.cached_minigolf(other, gamma=0.9, seed=0, cache=tmp_path).fingerprint != first.fingerprint
    # a transition probability changed, the file re-sealed by no one: not read, the model rebuilt and rewritten
    data = bytearray(path.read_bytes())
    offset = data.index(small_golf.transitions.data[:4].tobytes())
    data[offset + 6] ^= 0x01
    path.write_bytes(bytes(data))
    assert not trust.is_trusted(trust.digest(bytes(data)), "cache-" + golf_cache.MODEL_KIND)
    rebuilt = golf_cache.cached_minigolf(small_field, gamma=0.9, seed=0, cache=tmp_path)
    assert rebuilt.fingerprint == small_golf.fingerprint
    assert path.read_bytes() != bytes(data)


def test_a_trusted_entry_whose_arrays_do_not_make_the_model_is_rebuilt(
        tmp_path: Path, small_field: Field, small_golf: MDP, monkeypatch: pytest.MonkeyPatch) -> None:
    key = entries.entry_key(golf_cache.MODEL_KIND, {"field": repr(small_field), "gamma": 0.9, "seed": 0})
    P = small_golf.transitions
    wrong = {"indptr": P.indptr, "indices": P.indices, "data": P.data, "features": small_golf.features,
             "alpha": small_golf.alpha, "gamma": np.float64(0.95), "params": np.array("{}"),
             "fingerprint": np.array(small_golf.fingerprint)}  # another gamma than its fingerprint's
    entries.save(tmp_path, golf_cache.MODEL_KIND, key, wrong)
    assert entries.load(tmp_path, golf_cache.MODEL_KIND, key) is not None  # trusted, and its key: read...
    got = golf_cache.cached_minigolf(small_field, gamma=0.9, seed=0, cache=tmp_path)
    assert got.fingerprint == small_golf.fingerprint and got.gamma == 0.9  # ... but refused and rebuilt


def test_cached_experts_are_the_selected_ones_and_leave_the_generator_where_selection_does(
        tmp_path: Path, small_field: Field, small_golf: MDP) -> None:
    fresh_rng = np.random.default_rng(1)
    fresh = hole_experts(small_golf, small_field, rng=fresh_rng, **SELECTION)
    after = fresh_rng.integers(1 << 62, size=4)
    for _ in range(2):  # computed and written, then read
        rng = np.random.default_rng(1)
        got = golf_cache.cached_hole_experts(small_golf, small_field, rng=rng, cache=tmp_path, **SELECTION)
        assert [e.hole for e in got] == [e.hole for e in fresh]
        for mine, theirs in zip(got, fresh, strict=True):
            np.testing.assert_array_equal(mine.policy, theirs.policy)
            np.testing.assert_array_equal(mine.weight, theirs.weight)
            np.testing.assert_array_equal(mine.mu, theirs.mu)
            np.testing.assert_array_equal(mine.counts, theirs.counts)
            assert mine.value == theirs.value
        np.testing.assert_array_equal(rng.integers(1 << 62, size=4), after)
    # another generator state is another selection
    other = golf_cache.cached_hole_experts(small_golf, small_field, rng=np.random.default_rng(2), cache=tmp_path,
                                           **SELECTION)
    assert any(not np.array_equal(a.weight, b.weight) for a, b in zip(other, fresh, strict=True))


def test_a_tampered_experts_entry_is_recomputed(tmp_path: Path, small_field: Field, small_golf: MDP) -> None:
    golf_cache.cached_hole_experts(small_golf, small_field, rng=np.random.default_rng(1), cache=tmp_path,
                                   **SELECTION)
    path = only_entry(tmp_path)
    fresh = hole_experts(small_golf, small_field, rng=np.random.default_rng(1), **SELECTION)
    data = bytearray(path.read_bytes())
    offset = data.index(fresh[0].policy.tobytes()[:64])
    data[offset] = (data[offset] + 1) % small_golf.n_actions  # another action in hole 1's expert policy
    path.write_bytes(bytes(data))
    got = golf_cache.cached_hole_experts(small_golf, small_field, rng=np.random.default_rng(1), cache=tmp_path,
                                         **SELECTION)
    np.testing.assert_array_equal(got[0].policy, fresh[0].policy)
