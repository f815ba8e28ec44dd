"""Fuzzing the importers: every outcome is a valid object or an :class:`IrlxError`, never another exception.

Hypothesis drives ``MDP.from_arrays`` with malformed arrays (wrong shapes and dtypes, NaN,
negative or non-stochastic rows, strings, ragged lists), ``read_model_file`` with random
and malformed ``.npz`` and ``.h5`` files, and ``parse_demo_csv`` with malformed text. A
result that *is* returned must satisfy the model or demo contract. The child-process check
of HDF5 files (irlx/store/probe_child.py) runs its complete read in this process here: the same
code, without a process per example (tests/store/test_untrusted_files.py starts real ones).
"""

from __future__ import annotations

import io
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from irlx.demos import CSV_COLUMNS, DemoSet, parse_demo_csv
from irlx.errors import IrlxError
from irlx.model import MDP
from irlx.store import read_model_file
from tests.conftest import dense_transitions, random_mdp

# a warning here is a silent cast (complex to real, NaN to int) or a leaked handle: a failure too
pytestmark = pytest.mark.filterwarnings("error")
FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
BASE = random_mdp(11, n_states=3, n_actions=2, n_features=2)


@pytest.fixture(scope="module", autouse=True)
def _check_in_process() -> Any:
    from irlx.store import probe, probe_child
    from irlx.store.files import parse

    def in_process(data: bytes, path: Path, kind: str) -> None:
        parse(data, path, lambda f: probe_child.complete_read(f, path, kind), store_file=kind != "import")

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(probe, "check", in_process)
        yield


def _assert_valid_model(mdp: MDP) -> None:
    P = mdp.transitions
    n = mdp.n_states
    assert P.shape[1] == n and P.shape[0] % n == 0 and P.shape[0] > 0
    assert np.all(np.isfinite(P.data)) and (P.data.size == 0 or P.data.min() >= 0)
    np.testing.assert_allclose(np.asarray(P.sum(axis=1)).ravel(), 1.0, atol=1e-8)
    assert mdp.features.shape[0] == n and np.all((mdp.features >= 0) & (mdp.features <= 1))
    assert mdp.alpha.shape == (n,) and abs(mdp.alpha.sum() - 1) < 1e-8 and mdp.alpha.min() >= 0
    assert 0 < mdp.gamma < 1
    assert isinstance(mdp.fingerprint, str)


def _outcome(build: Any) -> Any:
    """Call ``build``; an IrlxError is a fine answer, any other exception fails the test."""
    try:
        return build()
    except IrlxError:
        return None


# ---- arrays -----------------------------------------------------------------------------
finite_or_not = st.floats(allow_nan=True, allow_infinity=True, width=64)
small_shapes = hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=4)
numeric_arrays = hnp.arrays(
    dtype=st.sampled_from([np.float64, np.float32, np.int64, np.bool_, np.uint8, np.complex128]),
    shape=small_shapes,
)
odd_values = st.one_of(
    numeric_arrays,
    hnp.arrays(dtype=np.float64, shape=small_shapes, elements=finite_or_not),
    hnp.arrays(dtype=hnp.unicode_string_dtypes(max_len=3), shape=hnp.array_shapes(max_dims=2, max_side=3)),
    st.lists(st.lists(finite_or_not, max_size=3), max_size=3),  # ragged
    st.none(),
    st.text(max_size=4),
    finite_or_not,
    st.just({}),
)


def _mutated(value: np.ndarray, draw: st.DrawFn) -> Any:
    """A near-valid array with one defect: a poked entry, a dropped axis, a transpose, a dtype."""
    kind = draw(st.sampled_from(["poke", "drop", "transpose", "reshape", "dtype", "same"]))
    arr = np.array(value, copy=True)
    if kind == "poke" and arr.size:
        arr = arr.astype(np.float64)
        flat = arr.reshape(-1)
        flat[draw(st.integers(0, arr.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -1.0, 2.0, 0.0, 1e300]))
    elif kind == "drop" and arr.ndim:
        arr = np.take(arr, range(max(arr.shape[0] - 1, 0)), axis=0)
    elif kind == "transpose":
        arr = arr.T
    elif kind == "reshape":
        arr = arr.reshape(-1)
    elif kind == "dtype":
        arr = arr.astype(draw(st.sampled_from([np.int64, np.float32, np.bool_, np.complex128, "U8"])))
    return arr


@st.composite
def model_arrays(draw: st.DrawFn) -> tuple[Any, Any, Any, Any]:
    valid = [dense_transitions(BASE), np.asarray(BASE.features), np.asarray(BASE.alpha), BASE.gamma]
    out = []
    for value in valid:
        choice = draw(st.sampled_from(["valid", "mutated", "odd"]))
        if choice == "valid":
            out.append(value)
        elif choice == "mutated":
            out.append(_mutated(np.asarray(value), draw))
        else:
            out.append(draw(odd_values))
    return tuple(out)


@FUZZ
@given(arrays=model_arrays())
def test_from_arrays_is_valid_or_refused(arrays: tuple[Any, Any, Any, Any]) -> None:
    mdp = _outcome(lambda: MDP.from_arrays(*arrays))
    if mdp is not None:
        _assert_valid_model(mdp)


@FUZZ
@given(blocks=st.lists(odd_values | numeric_arrays, min_size=0, max_size=3), phi=st.sampled_from([BASE.features]))
def test_from_arrays_with_a_list_of_matrices(blocks: list[Any], phi: np.ndarray) -> None:
    mdp = _outcome(lambda: MDP.from_arrays(blocks, phi, BASE.alpha, 0.9))
    if mdp is not None:
        _assert_valid_model(mdp)


# ---- model files ------------------------------------------------------------------------
def _npz_bytes(arrays: dict[str, Any]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


@st.composite
def npz_contents(draw: st.DrawFn) -> dict[str, Any]:
    P = BASE.transitions
    candidates: dict[str, Any] = {
        "P": dense_transitions(BASE), "phi": np.asarray(BASE.features), "alpha": np.asarray(BASE.alpha),
        "gamma": np.float64(BASE.gamma), "P_data": P.data, "P_indices": P.indices, "P_indptr": P.indptr,
        "P_shape": np.array(P.shape),
    }
    out: dict[str, Any] = {}
    for key, value in candidates.items():
        choice = draw(st.sampled_from(["valid", "valid", "missing", "mutated", "odd"]))
        if choice == "valid":
            out[key] = value
        elif choice == "mutated":
            out[key] = _mutated(np.asarray(value), draw)
        elif choice == "odd":
            out[key] = draw(numeric_arrays | hnp.arrays(dtype=np.float64, shape=small_shapes, elements=finite_or_not))
    return out


@FUZZ
@given(contents=npz_contents(), damage=st.sampled_from(["none", "truncate", "flip", "rename"]),
       cut=st.floats(0, 1))
def test_read_model_file_npz(contents: dict[str, Any], damage: str, cut: float) -> None:
    data = _npz_bytes(contents)
    if damage == "truncate":
        data = data[: int(len(data) * cut)]
    elif damage == "flip" and data:
        index = int((len(data) - 1) * cut)
        data = data[:index] + bytes([data[index] ^ 0xFF]) + data[index + 1:]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.npz"
        path.write_bytes(data)
        if damage == "rename":
            path = path.rename(Path(tmp) / "model.h5")
        mdp = _outcome(lambda: read_model_file(path))
    if mdp is not None:
        _assert_valid_model(mdp)


@FUZZ
@given(raw=st.binary(max_size=300), suffix=st.sampled_from([".npz", ".h5", ".hdf5", ".NPZ"]))
def test_read_model_file_random_bytes(raw: bytes, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"model{suffix}"
        path.write_bytes(raw)
        assert _outcome(lambda: read_model_file(path)) is None


def test_read_model_file_pickled_npz_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "pickled.npz"
    np.savez(path, P=np.array([{"a": 1}], dtype=object), phi=BASE.features, alpha=BASE.alpha, gamma=0.9)
    with pytest.raises(IrlxError, match=r"pickled\.npz"):
        read_model_file(path)
    with zipfile.ZipFile(tmp_path / "empty.npz", "w"):
        pass
    with pytest.raises(IrlxError, match=r"empty\.npz"):
        read_model_file(tmp_path / "empty.npz")


@st.composite
def h5_layouts(draw: st.DrawFn) -> list[tuple[str, str, Any]]:
    """(where, key, value) items: ``where`` is ``dataset``, ``attr`` or ``group`` (CSR parts)."""
    P = BASE.transitions
    items: list[tuple[str, str, Any]] = []
    p_form = draw(st.sampled_from(["dense", "csr", "csr-no-shape", "csr-bad-shape", "group-empty", "missing", "odd"]))
    if p_form == "dense":
        items.append(("dataset", "P", dense_transitions(BASE)))
    elif p_form.startswith("csr"):
        parts = {"data": P.data, "indices": P.indices, "indptr": P.indptr}
        for key, value in parts.items():
            if draw(st.booleans()):
                items.append(("group", key, value))
            else:
                items.append(("group", key, _mutated(value, draw)))
        if p_form == "csr":
            items.append(("group-attr", "shape", np.array(P.shape)))
        elif p_form == "csr-bad-shape":
            items.append(("group-attr", "shape", draw(numeric_arrays)))
    elif p_form == "group-empty":
        items.append(("group-attr", "shape", np.array(P.shape)))
    elif p_form == "odd":
        items.append(("dataset", "P", draw(numeric_arrays)))
    for key, value in (("phi", BASE.features), ("alpha", BASE.alpha), ("gamma", np.float64(BASE.gamma))):
        where = draw(st.sampled_from(["dataset", "attr", "missing"]))
        if where == "missing":
            continue
        value = draw(st.sampled_from([value, _mutated(np.asarray(value), draw), draw(numeric_arrays)]))
        items.append((where, key, value))
    if draw(st.booleans()):
        items.append(("dataset", draw(st.sampled_from(["x", "phi2"])), np.arange(3)))
    return items


def _write_h5(path: Path, items: list[tuple[str, str, Any]]) -> None:
    with h5py.File(path, "w") as f:
        for where, key, value in items:
            if where == "dataset" and key not in f:
                f.create_dataset(key, data=value)
            elif where == "attr":
                f.attrs[key] = value
            elif where in ("group", "group-attr"):
                group = f.require_group("P") if not isinstance(f.get("P"), h5py.Dataset) else None
                if group is None:
                    continue
                if where == "group" and key not in group:
                    group.create_dataset(key, data=value)
                elif where == "group-attr":
                    group.attrs[key] = value


@FUZZ
@given(items=h5_layouts(), truncate=st.sampled_from([None, 0.1, 0.5, 0.9]))
def test_read_model_file_h5(items: list[tuple[str, str, Any]], truncate: float | None) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.h5"
        try:
            _write_h5(path, items)
        except (TypeError, ValueError):
            return  # h5py cannot store this value at all (e.g. a complex attribute): nothing to read
        if truncate is not None:
            data = path.read_bytes()
            path.write_bytes(data[: int(len(data) * truncate)])
        mdp = _outcome(lambda: read_model_file(path))
    if mdp is not None:
        _assert_valid_model(mdp)


# ---- demo CSV ---------------------------------------------------------------------------
cells = st.one_of(
    st.integers(-3, 5).map(str),
    st.sampled_from(["", " ", "1.5", "nan", "1e3", "0x1", "٣", "+2", " 1 ", "a", "\x00", '"', "9" * 30]),
    st.text(max_size=4),
)


@st.composite
def csv_texts(draw: st.DrawFn) -> str:
    header = draw(st.sampled_from([
        list(CSV_COLUMNS), list(CSV_COLUMNS), ["state", "t", "episode", "strategy"], list(CSV_COLUMNS[:3]),
        [*CSV_COLUMNS, "extra"], ["strategy", "strategy", "t", "state"], [],
    ]))
    rows = draw(st.lists(st.lists(cells, min_size=0, max_size=5), max_size=8))
    lines = [",".join(header)] + [",".join(row) for row in rows]
    text = draw(st.sampled_from(["\n", "\r\n", "\r"])).join(lines)
    if draw(st.booleans()):
        text += draw(st.text(max_size=6))
    return text


@FUZZ
@given(text=csv_texts() | st.text(max_size=60))
def test_parse_demo_csv_is_valid_or_refused(text: str) -> None:
    demos = _outcome(lambda: parse_demo_csv(text, BASE, source="fuzz.csv"))
    if demos is not None:
        assert isinstance(demos, DemoSet)
        demos.check_model(BASE)
        assert demos.trajectories.min() >= -1 and demos.trajectories.max() < BASE.n_states


@FUZZ
@given(
    trajectories=hnp.arrays(np.int64, hnp.array_shapes(min_dims=1, max_dims=3, max_side=4),
                            elements=st.integers(-2, 4)),
    strategy=hnp.arrays(np.int64, hnp.array_shapes(min_dims=0, max_dims=2, max_side=4), elements=st.integers(-1, 3)),
    labels=st.lists(st.text(max_size=3), max_size=3),
)
def test_demo_set_is_valid_or_refused(trajectories: np.ndarray, strategy: np.ndarray, labels: list[str]) -> None:
    demos = _outcome(lambda: DemoSet(trajectories, strategy, tuple(labels), BASE.fingerprint))
    if demos is not None:
        assert demos.lengths().shape == (demos.n_trajectories,)
        _outcome(lambda: demos.feature_expectations(BASE))
