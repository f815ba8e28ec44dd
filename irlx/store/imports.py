"""Model files brought by users (``.npz``, ``.h5``) and the npz exports irlx writes for them.

Exports are written exactly to the path given, atomically in the target's own folder, and
only as ``.npz`` (the format the extension names); a folder or another extension is refused.
"""

from __future__ import annotations

import math
import os
import stat
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from irlx.errors import IrlxError, ModelError, require_regular
from irlx.library import Library
from irlx.limits import require_memory
from irlx.model import MDP, check_policy
from irlx.store import codec
from irlx.store.files import MAGIC, atomic_write, atomic_write_bytes, os_refusal, read_file

_MODEL_KEYS = ("P", "phi", "alpha", "gamma")
_CSR_KEYS = ("P_data", "P_indices", "P_indptr", "P_shape")


def read_model_file(path: str | Path, *, kind: str = "imported") -> MDP:
    """An MDP from a user's ``.npz`` or ``.h5``: ``P`` (dense ``(A, S, S)`` or CSR parts), ``phi``, ``alpha``,
    ``gamma``; or a store's own model file (``mdp/NAME.h5`` of any store), checked as the store checks it.

    CSR parts are ``P_data``, ``P_indices``, ``P_indptr``, ``P_shape`` in an npz, or a group
    ``P`` with ``data``/``indices``/``indptr`` and a ``shape`` attribute in HDF5; the
    stacked matrix is ``(A*S, S)`` with row ``a*S + s`` (as ``irlx mdp export`` writes).
    """
    path = Path(path)
    if not path.exists():
        raise IrlxError(f"{path}: no such file")
    if path.is_dir():
        raise IrlxError(f"{path}: a folder, not a model file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            arrays = _read_npz(path)
        elif suffix in (".h5", ".hdf5"):
            with open_input(path, "a model file") as handle:
                sealed = handle.read(len(MAGIC)) == MAGIC
            arrays = read_file(path, lambda f: read_model_h5(f, path), kind="import", store_file=sealed)
            if isinstance(arrays, MDP):  # another store's model file: the model itself, kind and params kept
                return arrays
        else:
            raise IrlxError(f"{path}: model files must be .npz or .h5, not {suffix or 'extensionless'}")
        return MDP.from_arrays(arrays["P"], arrays["phi"], arrays["alpha"], arrays["gamma"], kind=kind,
                               params={"source": path.name})
    except ModelError as exc:
        raise ModelError(f"{path}: {exc}") from None


def output_path(path: str | Path, suffixes: tuple[str, ...], what: str = "the output") -> Path:
    """The output path itself, checked before any work: a file (not a folder), its extension one of ``suffixes``.

    The extension names the format; nothing is appended to the path given.
    """
    target = Path(path)
    if target.is_dir():
        raise IrlxError(f"{target}: a folder; give the file to write {what} to, e.g. {target / ('out' + suffixes[0])}")
    if target.suffix.lower() not in suffixes:
        raise IrlxError(f"{target}: the format of {what} is taken from the file's extension, which must be "
                        + " or ".join(suffixes) + f", not {target.suffix or 'none'}")
    return target


def write_output(path: str | Path, make: Callable[[Path], Any], *, suffixes: tuple[str, ...] | None = None,
                 what: str = "the output") -> Path:
    """Write a user's output file (an export, a policy, a picture) atomically, exactly at ``path``.

    ``make`` writes the content into the temporary path it is given (beside ``path``, in the
    target's own folder, so the final rename stays on one file system); a failure leaves
    ``path`` as it was and no temporary behind. ``suffixes``: the extensions accepted.
    """
    target = output_path(path, suffixes, what) if suffixes else Path(path)
    atomic_write(target, make, what=f"write {what}")
    return target


def write_model_npz(path: str | Path, mdp: MDP) -> Path:
    """The arrays :func:`read_model_file` reads, CSR parts of the stacked transitions (round-trips exactly)."""
    P = mdp.transitions
    return write_npz(path, {"P_data": P.data, "P_indices": P.indices, "P_indptr": P.indptr,
                            "P_shape": np.array(P.shape), "phi": mdp.features, "alpha": mdp.alpha,
                            "gamma": np.float64(mdp.gamma)})


def read_policy_file(path: str | Path, mdp: MDP) -> np.ndarray:
    """A policy of ``mdp`` from an ``.npy`` of actions (as :func:`write_policy_file` writes), checked against it.

    Its header (shape, dtype) is checked against the model before a byte of the array is read.
    """
    path = Path(path)
    with open_input(path, "a policy (.npy of actions)") as handle:
        if handle.read(4) == b"PK\x03\x04":
            raise IrlxError(f"{path}: not a policy: {{start}} reads an .npy of actions, as {{out}} writes",
                            parameter=("start", "out"))
        handle.seek(0)
        shape, dtype, offset = npy_header(handle, path, "a policy (.npy of actions)")
        if shape != (mdp.n_states,):
            raise ModelError(f"{path}: a policy must have {mdp.n_states} entries (one action per state), got shape"
                             f" {shape} (from its header; nothing read)")
        size = path.stat().st_size
        if size < offset + dtype.itemsize * mdp.n_states:
            raise IrlxError(f"{path}: truncated: its header promises {mdp.n_states} {dtype} values, the file holds"
                            f" {size - offset} bytes of them")
        handle.seek(0)
        try:
            loaded = np.lib.format.read_array(handle, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise IrlxError(f"{path}: cannot read a policy (.npy of actions): {_detail(exc)}") from None
    try:
        return check_policy(mdp, loaded)
    except ModelError as exc:
        raise ModelError(f"{path}: {exc}") from None


def open_input(path: Path, what: str) -> Any:
    """``path`` opened to read, or one line saying why not (missing, a folder, unreadable)."""
    if path.is_dir():
        raise IrlxError(f"{path}: a folder, not {what}")
    require_regular(path, what)
    try:
        handle = open(path, "rb")  # noqa: SIM115 (the caller's context manager)
    except FileNotFoundError:
        raise IrlxError(f"{path}: no such file") from None
    except OSError as exc:
        raise os_refusal(exc, path, "read it") from None
    if not stat.S_ISREG(os.fstat(handle.fileno()).st_mode):
        handle.close()
        raise IrlxError(f"{path}: not a regular file (a device, a pipe or a socket), so not {what}")
    return handle


def npy_header(handle: Any, path: Path | str, what: str) -> tuple[tuple[int, ...], np.dtype, int]:
    """Shape, dtype and data offset of the ``.npy`` stream ``handle``, from its header alone (no array read)."""
    try:
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, _, dtype = np.lib.format.read_array_header_1_0(handle)
        else:
            shape, _, dtype = np.lib.format.read_array_header_2_0(handle)
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise IrlxError(f"{path}: not {what}: {_detail(exc)}") from None
    if dtype.hasobject:
        raise IrlxError(f"{path}: holds Python objects (a pickle), which irlx does not load; save plain numbers")
    return tuple(int(n) for n in shape), dtype, int(handle.tell())


def _detail(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200]


def write_policy_file(path: str | Path, policy: np.ndarray) -> Path:
    """A policy's actions as an ``.npy`` written exactly at ``path``, atomically."""
    # a handle: np.save given a name would append ".npy" to it
    return write_output(path, lambda tmp: _save_npy(tmp, policy), suffixes=(".npy",), what="the policy")


def _save_npy(path: Path, array: np.ndarray) -> None:
    with open(path, "wb") as handle:
        np.save(handle, array)


def write_library_npz(path: str | Path, library: Library) -> Path:
    """A library's policies ``(T, N)``, weights and mu ``(T, k)`` and values ``(T,)`` as an npz."""
    return write_npz(path, {"policies": library.policies, "weights": library.weights, "mu": library.mu,
                            "values": library.values})


def write_npz(path: str | Path, arrays: Mapping[str, npt.ArrayLike], what: str = "the export") -> Path:
    """Named arrays as an ``.npz`` written atomically, exactly at ``path`` (no object array: nothing is pickled)."""
    target = output_path(path, (".npz",), what)
    atomic_write_bytes(target, lambda handle: np.savez(handle, allow_pickle=False, **arrays), what=f"write {what}")
    return target


def _read_npz(path: Path) -> dict[str, Any]:
    """The model's members of an npz, each refused from its headers before it is inflated.

    The zip's declared uncompressed sizes are checked against the memory available first, then
    each member's ``.npy`` header (shape, dtype) against its declared size and the others'
    shapes (:func:`_check_model_shapes`); only then are the members read.
    """
    handle = open_input(path, "a model file")
    try:
        with handle, zipfile.ZipFile(handle) as archive:
            keys = {name[:-4] for name in archive.namelist() if name.endswith(".npy")}
            wanted = [k for k in _MODEL_KEYS if k in keys]
            if "P" not in keys and set(_CSR_KEYS) <= keys:
                wanted += list(_CSR_KEYS)
            infos = {k: archive.getinfo(f"{k}.npy") for k in wanted}
            declared = sum(info.file_size for info in infos.values())
            require_memory(2 * declared, f"{path}: reading {', '.join(wanted)} ({declared} bytes uncompressed, as the"
                                         " zip declares)")
            shapes = {}
            for k, info in infos.items():
                with archive.open(info) as member:
                    shape, dtype, offset = npy_header(member, f"{path}: member {k}", "an .npy array")
                claimed = offset + dtype.itemsize * math.prod(shape)
                if claimed != info.file_size:
                    raise IrlxError(f"{path}: damaged: member {k}'s header claims shape {shape} of {dtype}"
                                    f" ({claimed} bytes), the zip declares {info.file_size} bytes")
                shapes[k] = shape
            _check_model_shapes(path, shapes)
            out = {k: _read_member(archive, infos[k], path, k) for k in wanted}
    except IrlxError:
        raise
    except (zipfile.BadZipFile, KeyError, OSError, ValueError, EOFError, RuntimeError) as exc:
        raise IrlxError(f"{path}: not a readable .npz file: {_detail(exc)}") from None
    if "P" not in out and set(_CSR_KEYS) <= set(out):
        out["P"] = csr_from_parts(out["P_data"], out["P_indices"], out["P_indptr"], out["P_shape"])
    return _require(out, path)


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path, key: str) -> np.ndarray:
    with archive.open(info) as member:
        return np.lib.format.read_array(member, allow_pickle=False)


def _check_model_shapes(path: Path, shapes: dict[str, tuple[int, ...]]) -> None:
    """The members' shapes, from their headers, agree: ``phi`` (S, k), ``alpha`` (S,), ``P`` (A, S, S) or
    (A*S, S) or CSR parts of one length, ``gamma`` one number (the caller names the file)."""
    def refuse(what: str) -> ModelError:
        return ModelError(f"{what} (from the members' headers, before reading them)")

    phi = shapes.get("phi")
    if phi is not None and len(phi) != 2:
        raise refuse(f"features (phi) must be a (states, features) array, its header says shape {phi}")
    states = phi[0] if phi is not None else None
    if "alpha" in shapes and states is not None and shapes["alpha"] != (states,):
        raise refuse(f"alpha must have {states} entries (one per feature row), its header says shape"
                     f" {shapes['alpha']}")
    if "gamma" in shapes and math.prod(shapes["gamma"]) != 1:
        raise refuse(f"gamma must be a single number, its header says shape {shapes['gamma']}")
    P = shapes.get("P")
    if P is not None and states is not None:
        dense = len(P) == 3 and P[1:] == (states, states)
        stacked = len(P) == 2 and P[1] == states and P[0] >= states and P[0] % states == 0
        if not (dense or stacked):
            raise refuse(f"transitions (P) of shape {P} must be (actions, {states}, {states}) to match {states}"
                         " feature rows")
    if "P_data" in shapes:
        data, indices, indptr = shapes["P_data"], shapes["P_indices"], shapes["P_indptr"]
        if len(data) != 1 or indices != data or len(indptr) != 1 or math.prod(shapes["P_shape"]) != 2:
            raise refuse(f"transition CSR parts must be 1-D (P_data and P_indices of one length, P_shape of 2), their"
                         f" headers say {data}, {indices}, {indptr} and {shapes['P_shape']}")


def read_model_h5(f: h5py.File, path: Path) -> dict[str, Any] | MDP:
    """The model arrays of a user's HDF5 file, each dataset's size checked from its header before it is read."""
    if "irlx_type" in f.attrs:  # a store's file (``mdp/NAME.h5``), copied from another store or machine
        return codec.read_model(codec.Reader(f, path, "mdp"))
    datasets = [f[key] for key in ("phi", "alpha", "gamma", "P") if isinstance(f.get(key), h5py.Dataset)]
    if isinstance(f.get("P"), h5py.Group):
        datasets += [v for v in f["P"].values() if isinstance(v, h5py.Dataset)]
    declared = sum(float(d.size) * d.dtype.itemsize for d in datasets)
    require_memory(2 * declared, f"{path}: reading {', '.join(d.name for d in datasets)} ({declared:.0f} bytes,"
                                 " as their headers declare)")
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
            out["P"] = csr_from_parts(group["data"][()], group["indices"][()], group["indptr"][()],
                                      group.attrs["shape"])
        else:
            out["P"] = f["P"][()]
    return _require(out, path)


def _require(arrays: dict[str, Any], path: Path) -> dict[str, Any]:
    missing = [k for k in _MODEL_KEYS if k not in arrays]
    if missing:
        raise IrlxError(f"{path}: missing {', '.join(missing)} (a model file holds P, phi, alpha, gamma)")
    return arrays


def csr_from_parts(data: Any, indices: Any, indptr: Any, shape_parts: Any) -> sp.csr_matrix:
    """The stacked transitions from CSR parts; the caller's ModelError handler adds the file name."""
    try:
        shape_array = np.asarray(shape_parts)
        if shape_array.dtype.kind not in "iuf":
            raise ValueError(f"shape must be two integers, got {shape_array.dtype} values")
        shape = tuple(int(x) for x in shape_array.ravel())
        if len(shape) != 2 or min(shape) < 1:
            raise ValueError(f"shape must be two positive integers, got {shape}")
        indices, indptr = np.asarray(indices), np.asarray(indptr)
        if indices.dtype.kind not in "iu" or indptr.dtype.kind not in "iu":
            raise ValueError(f"indices and indptr must be integer arrays, got {indices.dtype} and {indptr.dtype}")
        if np.asarray(data).dtype.kind not in "biuf":
            raise ValueError(f"data must be real numbers, got {np.asarray(data).dtype}")
        if indptr.shape != (shape[0] + 1,):
            raise ValueError(f"indptr must have {shape[0] + 1} entries for {shape[0]} rows, got {indptr.shape}")
        matrix = sp.csr_matrix((np.asarray(data, dtype=np.float64), indices, indptr), shape=shape)
        matrix.check_format(full_check=True)
    except (ValueError, TypeError, IndexError, OverflowError) as exc:
        raise ModelError(f"transition CSR parts are inconsistent: {exc}") from None
    return matrix
