"""The store: a folder of HDF5 files holding models, demo sets and policy libraries.

This is the only module that imports h5py. Layout under the root (default ``./store``,
else ``--store`` or ``IRLX_STORE``)::

    mdp/<name>.h5                 a model
    demos/<name>.h5               a demonstration set
    libraries/<mdp>/<name>.h5     a policy library of that model

Every file's root group carries ``irlx_type`` and ``irlx_format`` attributes; sparse
matrices are groups with ``data``/``indices``/``indptr`` datasets and a ``shape``
attribute. A library's learned strategies are groups ``strategies/NNNNN`` with a ``name``
and a ``source`` attribute (files written before sources were kept have none: the record
loads with an unknown source; format 1 either way). Writes are atomic: a new file in the
same folder, flushed and fsynced, then renamed over the old one, so a crash leaves the old
file or the new one. A library's read-modify-write holds an exclusive ``flock`` on a side
lock file, so concurrent learners lose nothing.
"""

from __future__ import annotations

import contextlib
import fcntl
import glob
import json
import os
import re
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import scipy.sparse as sp

from irlx.demos import DemoSet
from irlx.errors import FingerprintError, IrlxError, ModelError, NotFoundError, StoreError
from irlx.library import DEFAULT_LIBRARY, LearnedStrategy, Library, StrategyKey
from irlx.model import MDP

#: The format this version writes; it reads every version up to this one.
FORMAT_VERSION = 1
STORE_ENV = "IRLX_STORE"
DEFAULT_STORE = "store"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")
_MODEL_KEYS = ("P", "phi", "alpha", "gamma")


def check_name(name: str, what: str) -> str:
    """Names become file names: letters, digits, ``_.-``, not starting with a dot."""
    if not _NAME.match(name or ""):
        raise IrlxError(f"invalid {what} name {name!r}: use letters, digits, '_', '.', '-' (not starting with '.')")
    return name


@dataclass(frozen=True)
class Store:
    """A store folder. Methods raise :class:`NotFoundError` for unknown names."""

    root: Path

    @classmethod
    def open(cls, root: str | Path | None = None) -> Store:
        """``root``, else ``$IRLX_STORE``, else ``./store``; created on first write, not here."""
        chosen = root if root is not None else os.environ.get(STORE_ENV) or DEFAULT_STORE
        path = Path(chosen)
        if path.exists() and not path.is_dir():
            raise StoreError(f"store {path} exists and is not a folder")
        return cls(path)

    # ---- paths -------------------------------------------------------------------------
    def model_path(self, name: str) -> Path:
        return self.root / "mdp" / f"{check_name(name, 'model')}.h5"

    def demos_path(self, name: str) -> Path:
        return self.root / "demos" / f"{check_name(name, 'demo set')}.h5"

    def library_path(self, mdp_name: str, name: str) -> Path:
        return self.root / "libraries" / check_name(mdp_name, "model") / f"{check_name(name, 'library')}.h5"

    # ---- models ------------------------------------------------------------------------
    def save_model(self, name: str, mdp: MDP, *, overwrite: bool = False) -> Path:
        path = self.model_path(name)
        if path.exists() and not overwrite:
            raise IrlxError(f"model {name!r} already exists in {self.root} (remove it first, or --force)")
        libraries = self.library_names(name) if path.exists() else []
        if libraries and self.model_info(name)["fingerprint"] != mdp.fingerprint:
            raise IrlxError(
                f"model {name!r} has libraries ({', '.join(libraries)}) learned on it; replacing it by a different"
                " model would orphan them: save under another name"
            )

        def write(f: h5py.File) -> None:
            _stamp(f, "mdp")
            f.attrs["name"] = name
            _write_csr(f, "transitions", mdp.transitions)
            f.create_dataset("features", data=mdp.features)
            f.create_dataset("alpha", data=mdp.alpha)
            f.attrs["gamma"] = mdp.gamma
            f.attrs["kind"] = mdp.kind
            f.attrs["params"] = json.dumps(mdp.params)
            f.attrs["fingerprint"] = mdp.fingerprint

        _atomic_write(path, write)
        return path

    def load_model(self, name: str) -> MDP:
        path = self.model_path(name)
        if not path.exists():
            raise NotFoundError(f"no model {name!r} in store {self.root} (see `irlx mdp list`)")

        def read(f: h5py.File) -> MDP:
            _check_stamp(f, path, "mdp")
            try:
                mdp = MDP(
                    _read_csr(f, "transitions"),
                    np.asarray(f["features"][()], dtype=np.float64),
                    np.asarray(f["alpha"][()], dtype=np.float64),
                    float(f.attrs["gamma"]),
                    kind=str(f.attrs["kind"]),
                    params=json.loads(f.attrs["params"]),
                )
            except ModelError as exc:
                raise StoreError(f"{path}: stored model is invalid: {exc}") from exc
            if mdp.fingerprint != f.attrs["fingerprint"]:
                raise StoreError(f"{path}: stored model does not match its fingerprint (file damaged)")
            return mdp

        return _read(path, read)

    def model_names(self) -> list[str]:
        return _names(self.root / "mdp")

    def model_info(self, name: str) -> dict[str, Any]:
        """What ``mdp list``/``show`` print, read from attributes without building the model."""
        path = self.model_path(name)
        if not path.exists():
            raise NotFoundError(f"no model {name!r} in store {self.root} (see `irlx mdp list`)")

        def read(f: h5py.File) -> dict[str, Any]:
            _check_stamp(f, path, "mdp")
            shape = tuple(int(x) for x in f["transitions"].attrs["shape"])
            return {
                "name": name,
                "kind": str(f.attrs["kind"]),
                "states": shape[1],
                "actions": shape[0] // shape[1],
                "features": int(f["features"].shape[1]),
                "gamma": float(f.attrs["gamma"]),
                "nnz": int(f["transitions/data"].shape[0]),
                "fingerprint": str(f.attrs["fingerprint"]),
                "params": json.loads(f.attrs["params"]),
            }

        return _read(path, read)

    def remove_model(self, name: str) -> None:
        """Remove a model; its libraries go with it only if none exists (they would be orphaned)."""
        path = self.model_path(name)
        if not path.exists():
            raise NotFoundError(f"no model {name!r} in store {self.root} (see `irlx mdp list`)")
        libraries = self.library_names(name)
        if libraries:
            raise IrlxError(
                f"model {name!r} still has libraries ({', '.join(libraries)}); remove them first"
                f" with `irlx library remove {name} NAME`"
            )
        path.unlink()

    # ---- demos -------------------------------------------------------------------------
    def save_demos(self, name: str, demos: DemoSet, *, mdp_name: str, overwrite: bool = False) -> Path:
        path = self.demos_path(name)
        if path.exists() and not overwrite:
            raise IrlxError(f"demo set {name!r} already exists in {self.root} (remove it first)")

        def write(f: h5py.File) -> None:
            _stamp(f, "demos")
            f.attrs["name"] = name
            f.attrs["mdp"] = mdp_name
            f.attrs["fingerprint"] = demos.fingerprint
            f.attrs["params"] = json.dumps(demos.params)
            f.create_dataset("trajectories", data=demos.trajectories, compression="gzip", shuffle=True)
            f.create_dataset("strategy", data=demos.strategy)
            f.create_dataset("labels", data=np.array(demos.labels, dtype=object), dtype=h5py.string_dtype())
            if demos.expert_weights is not None:
                f.create_dataset("expert_weights", data=demos.expert_weights)

        _atomic_write(path, write)
        return path

    def load_demos(self, name: str) -> tuple[DemoSet, str]:
        """The demo set and the name of the model it was recorded on."""
        path = self.demos_path(name)
        if not path.exists():
            raise NotFoundError(f"no demo set {name!r} in store {self.root} (see `irlx demo list`)")

        def read(f: h5py.File) -> tuple[DemoSet, str]:
            _check_stamp(f, path, "demos")
            weights = np.asarray(f["expert_weights"][()]) if "expert_weights" in f else None
            labels = tuple(x.decode() if isinstance(x, bytes) else str(x) for x in f["labels"][()])
            demos = DemoSet(
                trajectories=np.asarray(f["trajectories"][()], dtype=np.int64),
                strategy=np.asarray(f["strategy"][()], dtype=np.int64),
                labels=labels,
                fingerprint=str(f.attrs["fingerprint"]),
                expert_weights=weights,
                params=json.loads(f.attrs["params"]),
            )
            return demos, str(f.attrs["mdp"])

        return _read(path, read)

    def demo_names(self) -> list[str]:
        return _names(self.root / "demos")

    def remove_demos(self, name: str) -> None:
        path = self.demos_path(name)
        if not path.exists():
            raise NotFoundError(f"no demo set {name!r} in store {self.root} (see `irlx demo list`)")
        path.unlink()

    # ---- libraries ---------------------------------------------------------------------
    def library_names(self, mdp_name: str) -> list[str]:
        return _names(self.root / "libraries" / check_name(mdp_name, "model"))

    def load_library(self, mdp_name: str, name: str = DEFAULT_LIBRARY, *, mdp: MDP | None = None) -> Library:
        """The stored library, checked against ``mdp``'s fingerprint when given."""
        path = self.library_path(mdp_name, name)
        if not path.exists():
            raise NotFoundError(
                f"no library {name!r} for model {mdp_name!r} in store {self.root} (see `irlx library list {mdp_name}`)"
            )
        library = _read(path, lambda f: _read_library(f, path))
        if mdp is not None:
            try:
                library.check_model(mdp)
            except FingerprintError as exc:
                raise FingerprintError(f"{path}: {exc}") from exc
        return library

    def load_or_empty_library(self, mdp_name: str, mdp: MDP, name: str = DEFAULT_LIBRARY) -> Library:
        if self.library_path(mdp_name, name).exists():
            return self.load_library(mdp_name, name, mdp=mdp)
        return Library.empty(name, mdp)

    @contextlib.contextmanager
    def locked_library(self, mdp_name: str, name: str = DEFAULT_LIBRARY) -> Iterator[Path]:
        """Hold the library's exclusive lock for a read-modify-write."""
        path = self.library_path(mdp_name, name)
        path.parent.mkdir(parents=True, exist_ok=True)
        lock_path = path.with_name(path.name + ".lock")
        with open(lock_path, "a+b") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                _remove_stale_temporaries(path)
                yield path
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def update_library(
        self, mdp_name: str, mdp: MDP, name: str, change: Callable[[Library], Library]
    ) -> Library:
        """Under the library's lock: load it (or start empty), apply ``change``, save atomically."""
        with self.locked_library(mdp_name, name) as path:
            current = self.load_or_empty_library(mdp_name, mdp, name)
            updated = change(current)
            updated.check_model(mdp)
            _atomic_write(path, lambda f: _write_library(f, updated))
            return updated

    def save_library(self, mdp_name: str, library: Library) -> Path:
        """Replace the stored library by ``library`` (under its lock)."""
        with self.locked_library(mdp_name, library.name) as path:
            _atomic_write(path, lambda f: _write_library(f, library))
        return path

    def remove_library(self, mdp_name: str, name: str) -> None:
        path = self.library_path(mdp_name, name)
        if not path.exists():
            raise NotFoundError(f"no library {name!r} for model {mdp_name!r} in store {self.root}")
        with self.locked_library(mdp_name, name):
            path.unlink()
        with contextlib.suppress(OSError):
            path.with_name(path.name + ".lock").unlink()


# ---- model files brought by users ------------------------------------------------------
def read_model_file(path: str | Path, *, kind: str = "imported") -> MDP:
    """An MDP from a user's ``.npz`` or ``.h5``: ``P`` (dense ``(A, S, S)`` or CSR parts), ``phi``, ``alpha``,
    ``gamma``.

    CSR parts are ``P_data``, ``P_indices``, ``P_indptr``, ``P_shape`` in an npz, or a group
    ``P`` with ``data``/``indices``/``indptr`` and a ``shape`` attribute in HDF5; the
    stacked matrix is ``(A*S, S)`` with row ``a*S + s`` (as ``irlx mdp export`` writes).
    """
    path = Path(path)
    if not path.exists():
        raise IrlxError(f"{path}: no such file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            arrays = _read_npz(path)
        elif suffix in (".h5", ".hdf5"):
            arrays = _read_model_h5(path)
        else:
            raise IrlxError(f"{path}: model files must be .npz or .h5, not {suffix or 'extensionless'}")
        return MDP.from_arrays(arrays["P"], arrays["phi"], arrays["alpha"], arrays["gamma"], kind=kind,
                               params={"source": path.name})
    except ModelError as exc:
        raise ModelError(f"{path}: {exc}") from exc


def write_model_npz(path: str | Path, mdp: MDP) -> None:
    """The arrays :func:`read_model_file` reads, CSR parts of the stacked transitions (round-trips exactly)."""
    P = mdp.transitions

    def make(tmp: Path) -> None:
        with open(tmp, "wb") as handle:
            np.savez(handle, P_data=P.data, P_indices=P.indices, P_indptr=P.indptr, P_shape=np.array(P.shape),
                     phi=mdp.features, alpha=mdp.alpha, gamma=np.float64(mdp.gamma))

    write_output(path, make)


def write_output(path: str | Path, make: Callable[[Path], None]) -> Path:
    """Write a user's output file (an export, a policy, a picture) atomically, exactly at ``path``.

    ``make`` writes the content into the temporary path it is given (beside ``path``, so
    the final rename stays on one file system); a failure leaves ``path`` as it was.
    """
    target = Path(path)
    _atomic_replace(target, make)
    return target


def _read_npz(path: Path) -> dict[str, Any]:
    try:
        # our own handle: np.load leaks the one it opens when the file is not a zip
        with open(path, "rb") as handle, np.load(handle, allow_pickle=False) as data:
            keys = set(data.files)
            out = {k: data[k] for k in keys}
    except Exception as exc:  # numpy raises many types for a damaged zip
        raise IrlxError(f"{path}: not a readable .npz file: {exc}") from exc
    if "P" not in out and {"P_data", "P_indices", "P_indptr", "P_shape"} <= keys:
        out["P"] = _csr_from_parts(out["P_data"], out["P_indices"], out["P_indptr"], out["P_shape"])
    return _require(out, path)


def _read_model_h5(path: Path) -> dict[str, Any]:
    def read(f: h5py.File) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key in ("phi", "alpha", "gamma"):
            if key in f:
                out[key] = f[key][()]
            elif key in f.attrs:
                out[key] = f.attrs[key]
        if "P" in f:
            if isinstance(f["P"], h5py.Group):
                group = f["P"]
                if "shape" not in group.attrs or not {"data", "indices", "indptr"} <= set(group):
                    raise IrlxError(f"{path}: group P needs data, indices, indptr datasets and a shape attribute")
                out["P"] = _csr_from_parts(group["data"][()], group["indices"][()], group["indptr"][()],
                                           group.attrs["shape"])
            else:
                out["P"] = f["P"][()]
        return _require(out, path)

    return _read(path, read)


def _require(arrays: dict[str, Any], path: Path) -> dict[str, Any]:
    missing = [k for k in _MODEL_KEYS if k not in arrays]
    if missing:
        raise IrlxError(f"{path}: missing {', '.join(missing)} (a model file holds P, phi, alpha, gamma)")
    return arrays


def _csr_from_parts(data: Any, indices: Any, indptr: Any, shape_parts: Any) -> sp.csr_matrix:
    """The stacked transitions from CSR parts; the caller's ModelError handler adds the file name."""
    try:
        shape_array = np.asarray(shape_parts)
        if shape_array.dtype.kind not in "iuf":
            raise ValueError(f"shape must be two integers, got {shape_array.dtype} values")
        shape = tuple(int(x) for x in shape_array.ravel())
        if len(shape) != 2:
            raise ValueError(f"shape must have two entries, got {shape}")
        indices, indptr = np.asarray(indices), np.asarray(indptr)
        if indices.dtype.kind not in "iu" or indptr.dtype.kind not in "iu":
            raise ValueError(f"indices and indptr must be integer arrays, got {indices.dtype} and {indptr.dtype}")
        if np.asarray(data).dtype.kind not in "biuf":
            raise ValueError(f"data must be real numbers, got {np.asarray(data).dtype}")
        matrix = sp.csr_matrix((np.asarray(data, dtype=np.float64), indices, indptr), shape=shape)
        matrix.check_format(full_check=True)
    except (ValueError, TypeError, IndexError, OverflowError) as exc:
        raise ModelError(f"transition CSR parts are inconsistent: {exc}") from exc
    return matrix


# ---- library groups --------------------------------------------------------------------
def _write_library(f: h5py.File, library: Library) -> None:
    _stamp(f, "library")
    f.attrs["name"] = library.name
    f.attrs["fingerprint"] = library.fingerprint
    f.attrs["n_states"] = library.n_states
    f.attrs["n_features"] = library.n_features
    policies = f.create_group("policies")
    policies.attrs["irlx_type"] = "policy_set"
    n_actions_max = int(library.policies.max()) if len(library) else 0
    action_type = np.uint8 if n_actions_max < 2**8 else np.uint16 if n_actions_max < 2**16 else np.int64
    policies.create_dataset("actions", data=library.policies.astype(action_type),
                            shape=(len(library), library.n_states))
    policies.create_dataset("weights", data=library.weights.reshape(len(library), library.n_features))
    policies.create_dataset("mu", data=library.mu.reshape(len(library), library.n_features))
    policies.create_dataset("values", data=library.values)
    policies.create_dataset("epsilon", data=library.epsilon)
    # the strategy that added each policy, as two string columns ("" for an unknown source)
    policies.create_dataset("origin", data=np.array([k.name for k in library.added_by], dtype=object),
                            dtype=h5py.string_dtype(), shape=(len(library),))
    policies.create_dataset("origin_source", data=np.array([k.source or "" for k in library.added_by], dtype=object),
                            dtype=h5py.string_dtype(), shape=(len(library),))
    policies.create_dataset("iteration", data=library.iteration)
    policies.create_dataset("added_at", data=library.added_at)
    strategies = f.create_group("strategies")
    strategies.attrs["irlx_type"] = "strategy_list"
    for index, learned in enumerate(library.strategies):
        group = strategies.create_group(f"{index:05d}")
        group.attrs["name"] = learned.key.name
        group.attrs["error"] = learned.error
        group.attrs["epsilon"] = learned.epsilon
        group.attrs["learned_at"] = learned.learned_at
        if learned.key.source is not None:
            group.attrs["source"] = learned.key.source
        group.create_dataset("expert_mu", data=learned.expert_mu)
        group.create_dataset("policy_ids", data=learned.policy_ids.astype(np.int64))
        group.create_dataset("mixture", data=learned.mixture)


def _read_library(f: h5py.File, path: Path) -> Library:
    _check_stamp(f, path, "library")
    group = f["policies"]
    strategies = []
    for key in sorted(f["strategies"]):
        s = f["strategies"][key]
        source = str(s.attrs["source"]) if "source" in s.attrs else None  # absent in files before sources
        strategies.append(LearnedStrategy(
            key=StrategyKey(source, str(s.attrs["name"])),
            expert_mu=np.asarray(s["expert_mu"][()], dtype=np.float64),
            policy_ids=np.asarray(s["policy_ids"][()], dtype=np.int64),
            mixture=np.asarray(s["mixture"][()], dtype=np.float64),
            error=float(s.attrs["error"]),
            epsilon=float(s.attrs["epsilon"]),
            learned_at=float(s.attrs["learned_at"]),
        ))
    names = _strings(group["origin"][()])
    # absent in files written before per-policy sources: unknown
    sources = _strings(group["origin_source"][()]) if "origin_source" in group else ("",) * len(names)
    library = Library(
        name=str(f.attrs["name"]),
        fingerprint=str(f.attrs["fingerprint"]),
        n_states=int(f.attrs["n_states"]),
        n_features=int(f.attrs["n_features"]),
        policies=np.asarray(group["actions"][()], dtype=np.int64),
        weights=np.asarray(group["weights"][()], dtype=np.float64),
        mu=np.asarray(group["mu"][()], dtype=np.float64),
        values=np.asarray(group["values"][()], dtype=np.float64),
        epsilon=np.asarray(group["epsilon"][()], dtype=np.float64),
        added_by=tuple(StrategyKey(source or None, name) for source, name in zip(sources, names, strict=False)),
        iteration=np.asarray(group["iteration"][()], dtype=np.int64),
        added_at=np.asarray(group["added_at"][()], dtype=np.float64),
        strategies=tuple(strategies),
    )
    counts = {a.shape[0] for a in (library.policies, library.weights, library.mu, library.values, library.epsilon,
                                   library.iteration, library.added_at)} | {len(names), len(sources)}
    if len(counts) != 1:
        raise StoreError(f"{path}: library arrays disagree in length (file damaged)")
    return library


# ---- HDF5 plumbing ---------------------------------------------------------------------
def _strings(values: np.ndarray) -> tuple[str, ...]:
    """An HDF5 string dataset as Python strings (h5py gives bytes)."""
    return tuple(x.decode() if isinstance(x, bytes) else str(x) for x in values)


def _stamp(f: h5py.File, kind: str) -> None:
    f.attrs["irlx_type"] = kind
    f.attrs["irlx_format"] = FORMAT_VERSION
    f.attrs["written_at"] = time.time()


def _check_stamp(f: h5py.File, path: Path, kind: str) -> None:
    if "irlx_type" not in f.attrs or "irlx_format" not in f.attrs:
        raise StoreError(f"{path}: not an irlx file (no irlx_type/irlx_format attributes)")
    found = str(f.attrs["irlx_type"])
    if found != kind:
        raise StoreError(f"{path}: holds an irlx {found}, not a {kind}")
    version = int(f.attrs["irlx_format"])
    if version > FORMAT_VERSION:
        raise StoreError(
            f"{path}: written in irlx format {version}, newer than this irlx reads ({FORMAT_VERSION}); upgrade irlx"
        )
    if version < 1:
        raise StoreError(f"{path}: unknown irlx format version {version}")


def _write_csr(f: h5py.File, key: str, matrix: sp.csr_matrix) -> None:
    group = f.create_group(key)
    group.attrs["irlx_type"] = "csr_matrix"
    group.attrs["shape"] = np.array(matrix.shape, dtype=np.int64)
    group.create_dataset("data", data=matrix.data)
    group.create_dataset("indices", data=matrix.indices)
    group.create_dataset("indptr", data=matrix.indptr)


def _read_csr(f: h5py.File, key: str) -> sp.csr_matrix:
    group = f[key]
    shape = tuple(int(x) for x in group.attrs["shape"])
    matrix = sp.csr_matrix(
        (np.asarray(group["data"][()], dtype=np.float64), np.asarray(group["indices"][()], dtype=np.int64),
         np.asarray(group["indptr"][()], dtype=np.int64)),
        shape=shape,
    )
    matrix.check_format(full_check=True)
    return matrix


def _read(path: Path, read: Callable[[h5py.File], Any]) -> Any:
    """Open ``path`` read-only and apply ``read``; any damage becomes a StoreError naming the file and key."""
    try:
        with h5py.File(path, "r") as f:
            return read(f)
    except IrlxError:
        raise
    except KeyError as exc:
        key = exc.args[0] if exc.args else "key"
        raise StoreError(f"{path}: missing {key} (not an irlx file, or damaged)") from exc
    except (OSError, ValueError, TypeError, IndexError, json.JSONDecodeError) as exc:
        raise StoreError(f"{path}: cannot read ({type(exc).__name__}: {exc}); the file is damaged or not HDF5") from exc


def _atomic_write(path: Path, write: Callable[[h5py.File], None]) -> None:
    def make(tmp: Path) -> None:
        with h5py.File(tmp, "w") as f:
            write(f)

    _atomic_replace(path, make)


def _atomic_replace(path: Path, make: Callable[[Path], None]) -> None:
    """Write through ``make`` into a temporary file beside ``path``, fsync it, rename it over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{time.monotonic_ns()}.tmp")
    try:
        make(tmp)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def _remove_stale_temporaries(path: Path) -> None:
    """Delete temporary files of ``path`` left by a writer killed mid-write.

    Called under the library's lock: every write of a library holds it, so no live
    writer owns a temporary of that library at this moment.
    """
    for stale in path.parent.glob(f".{glob.escape(path.name)}.*.tmp"):
        with contextlib.suppress(OSError):
            stale.unlink()


def _names(folder: Path) -> list[str]:
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.h5") if not p.name.startswith("."))
