"""The HDF5 content of store files, format 2: every group typed and versioned, every read validated.

Each group carries ``encoding-type`` and ``encoding-version`` attributes (the convention of
anndata, whose ``csr_matrix`` encoding the transitions follow exactly); the root group also
keeps ``irlx_type`` and ``irlx_format``, which every irlx has checked, so an irlx of
format 1 refuses a format-2 file instead of rewriting it without what it does not know.
Readers check each group's type, each dataset's shape and dtype and each attribute's kind
before anything is built from them (docs/store-format.md documents every group).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import h5py
import numpy as np
import scipy.sparse as sp

from irlx.errors import DemoError, ModelError, StoreError
from irlx.library import LEARNER_NAMES, LearnedStrategy, Library, SoftStrategy, StrategyKey
from irlx.limits import require_memory
from irlx.model import MDP
from irlx.store.files import FORMAT_VERSION, PLAIN_FORMAT

if TYPE_CHECKING:  # demonstrations load the planner and the samplers: read_demos imports them
    from irlx.demos import DemoSet

#: ``encoding-type`` of each group irlx writes, and the ``encoding-version`` it reads.
ENCODINGS = {
    "mdp": ("irlx.mdp", "2"),
    "demos": ("irlx.demo_set", "2"),
    "library": ("irlx.library", "2"),
    "policy_set": ("irlx.policy_set", "2"),
    "strategy_list": ("irlx.strategy_list", "2"),
    "strategy": ("irlx.strategy", "2"),
    "soft_list": ("irlx.soft_strategy_list", "3"),
    "soft_strategy": ("irlx.soft_strategy", "3"),
    "csr_matrix": ("csr_matrix", "0.1.0"),
}


#: The kinds of store file in words, for messages.
_KIND_NAMES = {"mdp": "model", "demos": "demo set", "library": "library"}


class Reader:
    """Validated access to one open file: every failure names the file and the object."""

    def __init__(self, f: h5py.File, path: Path, kind: str) -> None:
        self.f, self.path = f, path
        if "irlx_type" not in f.attrs or "irlx_format" not in f.attrs:
            raise StoreError(f"{path}: not an irlx file (no irlx_type/irlx_format attributes)")
        found = self.text(f, "irlx_type")
        if found != kind:
            raise StoreError(f"{path}: holds an irlx {_KIND_NAMES.get(found, repr(found))}, not a {_KIND_NAMES[kind]}")
        self.version = self.integer(f, "irlx_format")
        if self.version > FORMAT_VERSION:
            raise StoreError(f"{path}: written in irlx format {self.version}, newer than this irlx reads"
                             f" ({FORMAT_VERSION}); upgrade irlx")
        if self.version < 1:
            raise StoreError(f"{path}: unknown irlx format version {self.version}")
        self.typed(f, kind)

    def fail(self, what: str) -> StoreError:
        return StoreError(f"{self.path}: {what} (file damaged or not written by irlx)")

    def typed(self, group: h5py.Group, encoding: str) -> None:
        """Format 2 and later: the group's ``encoding-type``/``encoding-version`` are the expected ones."""
        if self.version < 2:
            return
        expected, version = ENCODINGS[encoding]
        found = (group.attrs.get("encoding-type"), group.attrs.get("encoding-version"))
        if tuple(_as_str(x) for x in found) != (expected, version):
            raise self.fail(f"group {group.name} is {found[0]!r} version {found[1]!r}, expected {expected!r}"
                            f" version {version!r}")

    def group(self, parent: h5py.Group, key: str, encoding: str | None = None) -> h5py.Group:
        if key not in parent or not isinstance(parent[key], h5py.Group):
            raise self.fail(f"{parent.name.rstrip('/')}/{key} is missing or not a group")
        group = parent[key]
        if encoding is not None:
            self.typed(group, encoding)
        return group

    def array(self, parent: h5py.Group, key: str, shape: tuple[int | None, ...], kinds: str) -> np.ndarray:
        """A dataset of the given shape (``None``: any length) and dtype kinds, read only once both check."""
        name = f"{parent.name.rstrip('/')}/{key}"
        if key not in parent or not isinstance(parent[key], h5py.Dataset):
            raise self.fail(f"{name} is missing or not a dataset")
        data = parent[key]
        if len(data.shape) != len(shape) or any(e is not None and e != n for e, n in zip(shape, data.shape,
                                                                                       strict=True)):
            want = "(" + ", ".join("any" if e is None else str(e) for e in shape) + ")"
            raise self.fail(f"{name} has shape {data.shape}, expected {want}")
        kind = "O" if h5py.check_string_dtype(data.dtype) is not None else data.dtype.kind
        if kind not in kinds:
            raise self.fail(f"{name} holds {data.dtype} values")
        # a dataset's size comes from its header: an unallocated one of 10^10 entries reads as fill values
        require_memory(2.0 * data.size * data.dtype.itemsize, f"{self.path}: reading {name} of shape {data.shape}")
        values = data[()]
        if kind == "f" and not np.all(np.isfinite(values[~np.isnan(values)] if "n" in kinds else values)):
            raise self.fail(f"{name} holds infinite or NaN values")
        return values

    def text(self, obj: h5py.HLObject, key: str) -> str:
        value = obj.attrs.get(key)
        if not isinstance(value, str | bytes):
            raise self.fail(f"attribute {key} of {obj.name} is missing or not text")
        return _as_str(value)

    def integer(self, obj: h5py.HLObject, key: str, minimum: int | None = None) -> int:
        value = obj.attrs.get(key)
        if not isinstance(value, int | np.integer) or isinstance(value, bool) or (
                minimum is not None and value < minimum):
            wanted = "an integer" if minimum is None else f"an integer >= {minimum}"
            raise self.fail(f"attribute {key} of {obj.name} is missing or not {wanted}")
        return int(value)

    def number(self, obj: h5py.HLObject, key: str, *, nan: bool = False, infinite: bool = False) -> float:
        value = obj.attrs.get(key)
        if not isinstance(value, float | int | np.floating | np.integer) or not (
                np.isfinite(value) or (nan and np.isnan(value)) or (infinite and np.isinf(value))):
            raise self.fail(f"attribute {key} of {obj.name} is missing or not a finite number")
        return float(value)

    def mapping(self, obj: h5py.HLObject, key: str) -> dict[str, Any]:
        try:
            value = json.loads(self.text(obj, key))
        except ValueError:
            value = None
        if not isinstance(value, dict):
            raise self.fail(f"attribute {key} of {obj.name} is not a JSON object")
        return value


def _as_str(value: Any) -> str:
    return value.decode("utf-8", "replace") if isinstance(value, bytes) else str(value)


def _strings(values: np.ndarray) -> tuple[str, ...]:
    """An HDF5 string dataset as Python strings (h5py gives bytes)."""
    return tuple(_as_str(x) for x in values)


def stamp(group: h5py.Group, encoding: str, kind: str | None = None) -> None:
    """Type ``group``; the root of a file (``kind`` given) also gets irlx's stamp and the write time."""
    group.attrs["encoding-type"], group.attrs["encoding-version"] = ENCODINGS[encoding]
    if kind is not None:
        group.attrs["irlx_type"] = kind
        group.attrs["irlx_format"] = PLAIN_FORMAT
        group.attrs["written_at"] = time.time()


# ---- models ------------------------------------------------------------------------------
def write_model(f: h5py.File, name: str, mdp: MDP) -> None:
    stamp(f, "mdp", "mdp")
    f.attrs["name"] = name
    write_csr(f, "transitions", mdp.transitions)
    f.create_dataset("features", data=mdp.features)
    f.create_dataset("alpha", data=mdp.alpha)
    f.attrs["gamma"] = mdp.gamma
    f.attrs["kind"] = mdp.kind
    f.attrs["params"] = json.dumps(mdp.params)
    f.attrs["fingerprint"] = mdp.fingerprint


def model_shape(r: Reader) -> tuple[int, int, int, int]:
    """States, actions, features and stored transitions, from the attributes and dataset shapes alone."""
    group = r.group(r.f, "transitions", "csr_matrix")
    shape = group.attrs.get("shape")
    shape = np.asarray(shape) if shape is not None else np.zeros(0)
    if shape.shape != (2,) or shape.dtype.kind not in "iu" or shape[1] < 1 or shape[0] < shape[1] or \
            shape[0] % shape[1]:
        raise r.fail(f"transitions shape {shape.tolist()} is not (actions * states, states) with states >= 1")
    n_states, n_actions = int(shape[1]), int(shape[0] // shape[1])
    if "features" not in r.f or not isinstance(r.f["features"], h5py.Dataset) or r.f["features"].ndim != 2:
        raise r.fail("features is missing or not a 2-D dataset")
    nnz = group["data"].shape[0] if isinstance(group.get("data"), h5py.Dataset) and group["data"].ndim == 1 else -1
    if nnz < 0:
        raise r.fail("transitions/data is missing or not a 1-D dataset")
    return n_states, n_actions, int(r.f["features"].shape[1]), nnz


def model_info(r: Reader, name: str) -> dict[str, Any]:
    n_states, n_actions, n_features, nnz = model_shape(r)
    return {"name": name, "kind": r.text(r.f, "kind"), "states": n_states, "actions": n_actions,
            "features": n_features, "gamma": r.number(r.f, "gamma"), "nnz": nnz,
            "fingerprint": r.text(r.f, "fingerprint"), "params": r.mapping(r.f, "params")}


def read_model(r: Reader) -> MDP:
    n_states, n_actions, n_features, nnz = model_shape(r)
    group = r.f["transitions"]
    rows = n_states * n_actions
    try:
        transitions = sp.csr_matrix(
            (r.array(group, "data", (nnz,), "f").astype(np.float64, copy=False),
             _positions(r.array(group, "indices", (nnz,), "iu")),
             _positions(r.array(group, "indptr", (rows + 1,), "iu"))), shape=(rows, n_states))
        transitions.check_format(full_check=True)
    except ValueError as exc:
        raise r.fail(f"transitions are not a valid CSR matrix ({exc})") from None
    try:
        mdp = MDP(transitions, r.array(r.f, "features", (n_states, n_features), "f").astype(np.float64),
                  r.array(r.f, "alpha", (n_states,), "f").astype(np.float64), r.number(r.f, "gamma"),
                  kind=r.text(r.f, "kind"), params=r.mapping(r.f, "params"))
    except ModelError as exc:
        raise StoreError(f"{r.path}: stored model is invalid: {exc}") from None
    if mdp.fingerprint != r.text(r.f, "fingerprint"):
        raise StoreError(f"{r.path}: stored model does not match its fingerprint (file damaged)")
    return mdp


def _positions(values: np.ndarray) -> np.ndarray:
    """CSR positions as read, if signed 32 or 64 bits (scipy keeps 32, or narrows 64 where they fit), else 64."""
    return values if values.dtype in (np.int32, np.int64) else values.astype(np.int64)


def write_csr(f: h5py.Group, key: str, matrix: sp.csr_matrix) -> None:
    group = f.create_group(key)
    stamp(group, "csr_matrix")
    group.attrs["irlx_type"] = "csr_matrix"
    group.attrs["shape"] = np.array(matrix.shape, dtype=np.int64)
    group.create_dataset("data", data=matrix.data)
    # 32-bit positions where they fit (the reader widens them): a quarter less to write and checksum, and HDF5
    # converts through its own small buffer, so no narrowed copy of the arrays is made (a valid CSR's indices lie
    # below its columns, its indptr at most its entries)
    narrow = max(matrix.shape[1], matrix.nnz) <= np.iinfo(np.int32).max
    group.create_dataset("indices", data=matrix.indices, dtype=np.int32 if narrow else matrix.indices.dtype)
    group.create_dataset("indptr", data=matrix.indptr, dtype=np.int32 if narrow else matrix.indptr.dtype)


# ---- demo sets ---------------------------------------------------------------------------
def write_demos(f: h5py.File, name: str, demos: DemoSet, mdp_name: str) -> None:
    stamp(f, "demos", "demos")
    f.attrs["name"] = name
    f.attrs["mdp"] = mdp_name
    f.attrs["fingerprint"] = demos.fingerprint
    f.attrs["params"] = json.dumps(demos.params)
    f.create_dataset("trajectories", data=demos.trajectories, compression="gzip", shuffle=True)
    f.create_dataset("strategy", data=demos.strategy)
    f.create_dataset("labels", data=np.array(demos.labels, dtype=object), dtype=h5py.string_dtype())
    if demos.expert_weights is not None:
        f.create_dataset("expert_weights", data=demos.expert_weights)
    if demos.posterior is not None:
        f.create_dataset("posterior", data=demos.posterior)


def read_demos(r: Reader) -> tuple[DemoSet, str]:
    from irlx.demos import DemoSet

    f = r.f
    trajectories = r.array(f, "trajectories", (None, None), "iu")
    labels = _strings(r.array(f, "labels", (None,), "O"))
    weights = r.array(f, "expert_weights", (len(labels), None), "f") if "expert_weights" in f else None
    posterior = (r.array(f, "posterior", (trajectories.shape[0], len(labels)), "f").astype(np.float64)
                 if "posterior" in f else None)
    try:
        demos = DemoSet(trajectories=trajectories.astype(np.int64),
                        strategy=r.array(f, "strategy", (trajectories.shape[0],), "iu").astype(np.int64),
                        labels=labels, fingerprint=r.text(f, "fingerprint"),
                        expert_weights=None if weights is None else weights.astype(np.float64),
                        params=r.mapping(f, "params"), posterior=posterior)
    except DemoError as exc:
        raise StoreError(f"{r.path}: stored demo set is invalid: {exc}") from None
    return demos, r.text(f, "mdp")


# ---- libraries ---------------------------------------------------------------------------
def write_library(f: h5py.File, library: Library) -> None:
    stamp(f, "library", "library")
    f.attrs["name"] = library.name
    f.attrs["fingerprint"] = library.fingerprint
    f.attrs["n_states"] = library.n_states
    f.attrs["n_features"] = library.n_features
    t, n, k = len(library), library.n_states, library.n_features
    policies = f.create_group("policies")
    stamp(policies, "policy_set")
    policies.attrs["irlx_type"] = "policy_set"
    n_actions_max = int(library.policies.max()) if t else 0
    action_type = np.uint8 if n_actions_max < 2**8 else np.uint16 if n_actions_max < 2**16 else np.int64
    policies.create_dataset("actions", data=library.policies.astype(action_type), shape=(t, n))
    policies.create_dataset("weights", data=library.weights.reshape(t, k))
    policies.create_dataset("mu", data=library.mu.reshape(t, k))
    policies.create_dataset("values", data=library.values)
    policies.create_dataset("epsilon", data=library.epsilon)
    # the strategy that added each policy, as two string columns ("" for an unknown source)
    policies.create_dataset("origin", data=np.array([k.name for k in library.added_by], dtype=object),
                            dtype=h5py.string_dtype(), shape=(t,))
    policies.create_dataset("origin_source", data=np.array([k.source or "" for k in library.added_by], dtype=object),
                            dtype=h5py.string_dtype(), shape=(t,))
    policies.create_dataset("iteration", data=library.iteration)
    policies.create_dataset("added_at", data=library.added_at)
    strategies = f.create_group("strategies")
    stamp(strategies, "strategy_list")
    strategies.attrs["irlx_type"] = "strategy_list"
    for index, learned in enumerate(library.strategies):
        group = strategies.create_group(f"{index:05d}")
        stamp(group, "strategy")
        group.attrs["name"] = learned.key.name
        group.attrs["error"] = learned.error
        group.attrs["epsilon"] = learned.epsilon
        group.attrs["learned_at"] = learned.learned_at
        if learned.key.source is not None:
            group.attrs["source"] = learned.key.source
        if learned.learner != "projection":  # absent: the projection, as in every file before other learners
            group.attrs["learner"] = learned.learner
        group.create_dataset("expert_mu", data=learned.expert_mu)
        group.create_dataset("policy_ids", data=learned.policy_ids.astype(np.int64))
        group.create_dataset("mixture", data=learned.mixture)
    if library.soft:
        write_soft(f, library.soft)


def write_soft(f: h5py.File, soft: tuple[SoftStrategy, ...]) -> None:
    """The soft strategies (maximum causal entropy IRL's); the file becomes format 3, which format-2 irlx refuses."""
    f.attrs["irlx_format"] = FORMAT_VERSION
    entries = f.create_group("soft")
    stamp(entries, "soft_list")
    for index, learned in enumerate(soft):
        group = entries.create_group(f"{index:05d}")
        stamp(group, "soft_strategy")
        group.attrs["name"] = learned.key.name
        if learned.key.source is not None:
            group.attrs["source"] = learned.key.source
        group.attrs["entropy"], group.attrs["error"] = learned.entropy, learned.error
        group.attrs["status"], group.attrs["learned_at"] = learned.status, learned.learned_at
        for name in ("expert_mu", "theta", "mu"):
            group.create_dataset(name, data=getattr(learned, name))


def read_soft(r: Reader, k: int) -> tuple[SoftStrategy, ...]:
    if "soft" not in r.f:
        return ()
    if r.version < FORMAT_VERSION:
        raise r.fail(f"group /soft belongs to format {FORMAT_VERSION}, not to this file's format {r.version}")
    entries = r.group(r.f, "soft", "soft_list")
    out = []
    for key in sorted(entries):
        s = r.group(entries, key, "soft_strategy")
        source = r.text(s, "source") if "source" in s.attrs else None
        status = r.text(s, "status")
        if status not in ("matched", "capped", "stopped"):
            raise r.fail(f"soft strategy {s.name} has status {status!r}")
        entropy = r.number(s, "entropy")
        if entropy < 0:
            raise r.fail(f"soft strategy {s.name} has a negative entropy {entropy}")
        out.append(SoftStrategy(
            key=StrategyKey(source, r.text(s, "name")),
            expert_mu=r.array(s, "expert_mu", (k,), "f").astype(np.float64),
            theta=r.array(s, "theta", (k,), "f").astype(np.float64),
            mu=r.array(s, "mu", (k,), "f").astype(np.float64),
            entropy=entropy, error=r.number(s, "error"), status=status, learned_at=r.number(s, "learned_at")))
    return tuple(out)


def read_library(r: Reader, n_actions: int | None = None) -> Library:
    """The library, validated; with ``n_actions`` (its model's) every stored action is checked to be one."""
    f = r.f
    n, k = r.integer(f, "n_states", 1), r.integer(f, "n_features", 1)
    group = r.group(f, "policies", "policy_set")
    actions = r.array(group, "actions", (None, n), "iu")
    t = actions.shape[0]
    if t and (actions.min() < 0 or (n_actions is not None and actions.max() >= n_actions)):
        raise r.fail(f"policies/actions hold actions outside [0, {n_actions or 'A'})")
    names = _strings(r.array(group, "origin", (t,), "O"))
    # absent in files written before per-policy sources: unknown
    sources = _strings(r.array(group, "origin_source", (t,), "O")) if "origin_source" in group else ("",) * t
    library = Library(
        name=r.text(f, "name"), fingerprint=r.text(f, "fingerprint"), n_states=n, n_features=k,
        policies=actions.astype(np.int64),
        weights=r.array(group, "weights", (t, k), "f").astype(np.float64),
        mu=r.array(group, "mu", (t, k), "f").astype(np.float64),
        values=r.array(group, "values", (t,), "f").astype(np.float64),
        epsilon=r.array(group, "epsilon", (t,), "fn").astype(np.float64),
        added_by=tuple(StrategyKey(source or None, name) for source, name in zip(sources, names, strict=True)),
        iteration=r.array(group, "iteration", (t,), "iu").astype(np.int64),
        added_at=r.array(group, "added_at", (t,), "f").astype(np.float64),
        strategies=read_strategies(r, t, k),
        soft=read_soft(r, k),
    )
    return library


def read_strategies(r: Reader, t: int, k: int) -> tuple[LearnedStrategy, ...]:
    strategies = r.group(r.f, "strategies", "strategy_list")
    out = []
    for key in sorted(strategies):
        s = r.group(strategies, key, "strategy")
        ids = r.array(s, "policy_ids", (None,), "iu").astype(np.int64)
        if ids.size and (ids.min() < 0 or ids.max() >= t):
            raise r.fail(f"strategy {s.name} cites policies outside 0..{t - 1}")
        source = r.text(s, "source") if "source" in s.attrs else None  # absent in files before sources
        learner = r.text(s, "learner") if "learner" in s.attrs else "projection"
        if learner not in LEARNER_NAMES:
            raise r.fail(f"strategy {s.name} was learned by {learner!r}, a learner this irlx does not know"
                         f" ({', '.join(LEARNER_NAMES)}); upgrade irlx")
        out.append(LearnedStrategy(
            key=StrategyKey(source, r.text(s, "name")),
            expert_mu=r.array(s, "expert_mu", (k,), "f").astype(np.float64),
            policy_ids=ids,
            mixture=r.array(s, "mixture", (ids.size,), "f").astype(np.float64),
            error=r.number(s, "error", infinite=True),  # older irlx stored inf for an unreachable --mu
            epsilon=r.number(s, "epsilon", nan=True),
            learned_at=r.number(s, "learned_at"),
            learner=learner,
        ))
    return tuple(out)
