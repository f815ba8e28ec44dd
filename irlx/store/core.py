"""The :class:`Store`: named models, demo sets and libraries in one folder, with their locks.

Locks (docs/store-format.md, "Locks"): a library's read-modify-write holds an exclusive
``flock`` on its side file ``NAME.h5.lock``. A learner holds a *shared* ``flock`` on its
model's file itself for its whole run, and replacing or removing a model takes it
exclusively, so a model never changes or vanishes under a learner (and reading a model
leaves no lock file behind).
Creating a name that exists fails atomically (a hard link, not a check then a rename).
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from irlx.errors import (
    ExistsError,
    FingerprintError,
    IrlxError,
    NotFoundError,
    ParameterError,
    StorageError,
    StoreError,
)
from irlx.library import DEFAULT_LIBRARY, Library
from irlx.model import MDP
from irlx.store import codec
from irlx.store.files import check_writable, locked, names_in, parse, read_file, unlink_lock, write_store_file

if TYPE_CHECKING:  # demonstrations load the planner and the samplers: only what reads a demo set imports them
    from irlx.demos import DemoSet

STORE_ENV = "IRLX_STORE"
DEFAULT_STORE = "store"
NAME_RULE = "1 to 128 letters, digits, '_', '.' or '-', starting with a letter or digit"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")


def check_name(name: str, what: str) -> str:
    """Names become file names: the whole name must follow :data:`NAME_RULE`."""
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise IrlxError(f"invalid {what} name {name!r} ({_why(name)}): a name is {NAME_RULE}")
    return name


def _stored_names(folder: Path) -> list[str]:
    """The names of a store folder's files; a file whose name irlx never writes (``grid (1).h5``) is not one."""
    return [name for name in names_in(folder) if _NAME.fullmatch(name)]


def _why(name: object) -> str:
    if not isinstance(name, str) or not name:
        return "empty"
    if len(name) > 128:
        return f"{len(name)} characters long"
    if not name[0].isascii() or not name[0].isalnum():
        return f"starts with {name[0]!r}"
    bad = next(c for c in name if not (c.isascii() and (c.isalnum() or c in "_.-")))
    return f"contains {bad!r}"


@dataclass(frozen=True)
class Store:
    """A store folder. Methods raise :class:`NotFoundError` for unknown names.

    ``wait`` bounds how long an operation waits for another process's lock (None: as long
    as it takes); ``on_wait`` is told, once, when a wait has lasted a second.
    """

    root: Path
    wait: float | None = None
    on_wait: Callable[[str], None] | None = None

    @classmethod
    def open(cls, root: str | Path | None = None, *, wait: float | None = None,
             on_wait: Callable[[str], None] | None = None) -> Store:
        """``root``, else ``$IRLX_STORE``, else ``./store``; created on first write, not here."""
        chosen = root if root is not None else os.environ.get(STORE_ENV) or DEFAULT_STORE
        path = Path(chosen)
        if path.exists() and not path.is_dir():
            raise StorageError(f"{path}: a file where the store's folder belongs")  # as for its sub-folders
        if wait is not None and not wait >= 0:
            raise ParameterError("wait", f"must be a number of seconds >= 0, got {wait}")
        return cls(path, wait, on_wait)

    # ---- paths and locks ---------------------------------------------------------------
    def model_path(self, name: str) -> Path:
        return self.root / "mdp" / f"{check_name(name, 'model')}.h5"

    def demos_path(self, name: str) -> Path:
        return self.root / "demos" / f"{check_name(name, 'demo set')}.h5"

    def library_path(self, mdp_name: str, name: str) -> Path:
        return self.root / "libraries" / check_name(mdp_name, "model") / f"{check_name(name, 'library')}.h5"

    def _lock(self, path: Path, what: str) -> contextlib.AbstractContextManager[None]:
        return locked(path.with_name(path.name + ".lock"), shared=False, what=what, wait=self.wait,
                      on_wait=self.on_wait)

    @contextlib.contextmanager
    def _model_lock(self, name: str, *, shared: bool) -> Iterator[Path]:
        """The model file itself locked (shared: to use it; exclusive: to replace or remove it)."""
        path = self._require(self.model_path(name), "model", name, "irlx mdp list")
        try:
            with locked(path, shared=shared, what=f"model {name!r}", wait=self.wait, on_wait=self.on_wait,
                        create=False):
                yield path
        except FileNotFoundError:
            raise NotFoundError(f"model {name!r} was removed from store {self.root} meanwhile") from None

    @contextlib.contextmanager
    def using_model(self, name: str) -> Iterator[MDP]:
        """The model, held (shared) for the block: nobody replaces or removes it meanwhile."""
        with self._model_lock(name, shared=True):
            yield self.load_model(name)

    def check_writable(self, path: Path) -> Path:
        """Refuse now, before long work, a store file (its folder) that could not be written at the end."""
        check_writable(path.parent)
        return path

    def _require(self, path: Path, what: str, name: str, listing: str) -> Path:
        if not path.is_file():
            if path.is_dir():
                raise StoreError(f"{path}: a folder where the store file of {what} {name!r} belongs")
            raise NotFoundError(f"no {what} {name!r} in store {self.root} (see `{listing}`)")
        return path

    # ---- models ------------------------------------------------------------------------
    def save_model(self, name: str, mdp: MDP, *, overwrite: bool = False) -> Path:
        path = self.model_path(name)
        if not overwrite:
            self._create(path, lambda f: codec.write_model(f, name, mdp), f"model {name!r}", "mdp")
            return path
        done = f"model {name!r} is saved in {self.root}"
        if not path.is_file():
            write_store_file(path, lambda f: codec.write_model(f, name, mdp), kind="mdp", done=done)
            return path
        with self._model_lock(name, shared=False):  # waits for the model's learners
            libraries = self.library_names(name)
            if libraries and self.model_info(name)["fingerprint"] != mdp.fingerprint:
                raise IrlxError(
                    f"model {name!r} has libraries ({', '.join(libraries)}) learned on it; replacing it by a"
                    " different model would orphan them: save under another name"
                )
            write_store_file(path, lambda f: codec.write_model(f, name, mdp), kind="mdp", done=done)
        return path

    def _create(self, path: Path, write: Callable[[Any], None], what: str, kind: str) -> None:
        try:
            write_store_file(path, write, kind=kind, replace=False, done=f"{what} is saved in {self.root}")
        except ExistsError:
            raise ExistsError(f"{what} already exists in {self.root} (remove it first, or {{force=True}})",
                              parameter="force") from None

    def load_model(self, name: str) -> MDP:
        path = self._require(self.model_path(name), "model", name, "irlx mdp list")
        mdp = read_file(path, lambda f: codec.read_model(codec.Reader(f, path, "mdp")), kind="mdp",
                        upgrade=lambda data: self._upgrade(path, "mdp", data))
        return mdp

    def model_names(self) -> list[str]:
        return _stored_names(self.root / "mdp")

    def model_info(self, name: str) -> dict[str, Any]:
        """What ``mdp list``/``show`` print, read from attributes without building the model."""
        path = self._require(self.model_path(name), "model", name, "irlx mdp list")
        return read_file(path, lambda f: codec.model_info(codec.Reader(f, path, "mdp"), name), kind="mdp",
                         upgrade=lambda data: self._upgrade(path, "mdp", data))

    def remove_model(self, name: str) -> None:
        """Remove a model, waiting for its learners; refused while it has libraries (they would be orphaned)."""
        with self._model_lock(name, shared=False) as path:  # waits for the model's learners
            libraries = self.library_names(name)
            if libraries:
                raise IrlxError(
                    f"model {name!r} still has libraries ({', '.join(libraries)}); remove them first"
                    f" with `irlx library remove {name} NAME`"
                )
            _unlink(path)

    # ---- demos -------------------------------------------------------------------------
    def save_demos(self, name: str, demos: DemoSet, *, mdp_name: str, overwrite: bool = False) -> Path:
        path = self.demos_path(name)
        if not overwrite:
            self._create(path, lambda f: codec.write_demos(f, name, demos, mdp_name), f"demo set {name!r}", "demos")
        else:
            with self._file_lock(path, f"demo set {name!r}"):  # not under a format-1 rewrite of the old one
                write_store_file(path, lambda f: codec.write_demos(f, name, demos, mdp_name), kind="demos",
                                 done=f"demo set {name!r} is saved in {self.root}")
        return path

    @contextlib.contextmanager
    def _file_lock(self, path: Path, what: str) -> Iterator[None]:
        """The existing file ``path`` itself locked exclusively for the block (nothing to lock if it is absent)."""
        with contextlib.ExitStack() as stack:
            with contextlib.suppress(FileNotFoundError):
                stack.enter_context(locked(path, shared=False, what=what, wait=self.wait, on_wait=self.on_wait,
                                           create=False))
            yield

    def load_demos(self, name: str) -> tuple[DemoSet, str]:
        """The demo set and the name of the model it was recorded on."""
        path = self._require(self.demos_path(name), "demo set", name, "irlx demo list")
        return read_file(path, lambda f: codec.read_demos(codec.Reader(f, path, "demos")), kind="demos",
                         upgrade=lambda data: self._upgrade(path, "demos", data))

    def demo_names(self) -> list[str]:
        return _stored_names(self.root / "demos")

    def remove_demos(self, name: str) -> None:
        path = self._require(self.demos_path(name), "demo set", name, "irlx demo list")
        with self._file_lock(path, f"demo set {name!r}"):
            _unlink(path)

    # ---- libraries ---------------------------------------------------------------------
    def library_names(self, mdp_name: str) -> list[str]:
        return _stored_names(self.root / "libraries" / check_name(mdp_name, "model"))

    def load_library(self, mdp_name: str, name: str = DEFAULT_LIBRARY, *, mdp: MDP | None = None) -> Library:
        """The stored library, checked against ``mdp`` (fingerprint, action range) when given."""
        path = self._require(self.library_path(mdp_name, name), "library", name,
                             f"irlx library list {mdp_name}")
        n_actions = None if mdp is None else mdp.n_actions
        library = read_file(path, lambda f: codec.read_library(codec.Reader(f, path, "library"), n_actions),
                            kind="library", upgrade=lambda data: self._upgrade(path, "library", data))
        if mdp is not None:
            try:
                library.check_model(mdp)
            except FingerprintError as exc:
                raise FingerprintError(f"{path}: {exc}") from None
        return library

    def load_or_empty_library(self, mdp_name: str, mdp: MDP, name: str = DEFAULT_LIBRARY) -> Library:
        if self.library_path(mdp_name, name).exists():
            return self.load_library(mdp_name, name, mdp=mdp)
        return Library.empty(name, mdp)

    @contextlib.contextmanager
    def locked_library(self, mdp_name: str, name: str = DEFAULT_LIBRARY) -> Iterator[Path]:
        """Hold the library's exclusive lock for a read-modify-write."""
        path = self.library_path(mdp_name, name)
        with self._lock(path, f"library {name!r} of model {mdp_name!r}"):
            yield path

    def update_library(
        self, mdp_name: str, mdp: MDP, name: str, change: Callable[[Library], Library]
    ) -> Library:
        """Under the library's lock: load it (or start empty), apply ``change``, save atomically."""
        with self.locked_library(mdp_name, name) as path:
            current = self.load_or_empty_library(mdp_name, mdp, name)
            updated = change(current)
            updated.check_model(mdp)
            write_store_file(path, lambda f: codec.write_library(f, updated), kind="library",
                             done=_holds(mdp_name, updated))
            return updated

    def save_library(self, mdp_name: str, library: Library) -> Path:
        """Replace the stored library by ``library`` (under its lock)."""
        with self.locked_library(mdp_name, library.name) as path:
            write_store_file(path, lambda f: codec.write_library(f, library), kind="library",
                             done=_holds(mdp_name, library))
        return path

    def remove_library(self, mdp_name: str, name: str) -> None:
        path = self._require(self.library_path(mdp_name, name), "library", name,
                             f"irlx library list {mdp_name}")
        with self.locked_library(mdp_name, name):
            _unlink(self._require(path, "library", name, f"irlx library list {mdp_name}"))
            unlink_lock(path.with_name(path.name + ".lock"))  # held exclusively: waiters re-check


    # ---- format 1 ------------------------------------------------------------------------
    def _upgrade(self, path: Path, kind: str, data: bytes) -> None:
        """Rewrite a format-1 file that passed the check in format 2, its content unchanged (best effort).

        Skipped, the file left as it is, when its lock is busy (a learner uses the model, or this
        process holds it), when the file changed since ``data`` was read, or when the store cannot
        be written (a read-only copy): the file still loads, through the check.
        """
        if kind == "mdp":
            lock: contextlib.AbstractContextManager[Any] = locked(path, shared=False, what=f"model {path.stem!r}",
                                                                   wait=0, create=False)
        elif kind == "library":
            lock = locked(path.with_name(path.name + ".lock"), shared=False, what=f"library {path.stem!r}", wait=0)
        else:  # a demo set's writers and remover lock its file itself
            lock = locked(path, shared=False, what=f"demo set {path.stem!r}", wait=0, create=False)
        try:
            with lock:
                if path.read_bytes() != data:
                    return
                write = parse(data, path, lambda f: _rewriter(f, path, kind))
                write_store_file(path, write, kind=kind, done=f"{path} is rewritten in format 2 (the same content)")
        except (IrlxError, OSError):
            return


def _rewriter(f: Any, path: Path, kind: str) -> Callable[[Any], None]:
    """What writes a format-1 file's content again in format 2: everything irlx reads, and its write time."""
    written_at = f.attrs.get("written_at")
    if kind == "mdp":
        mdp = codec.read_model(codec.Reader(f, path, "mdp"))

        def write(out: Any) -> None:
            codec.write_model(out, path.stem, mdp)
    elif kind == "demos":
        demos, mdp_name = codec.read_demos(codec.Reader(f, path, "demos"))

        def write(out: Any) -> None:
            codec.write_demos(out, path.stem, demos, mdp_name)
    else:
        library = codec.read_library(codec.Reader(f, path, "library"))

        def write(out: Any) -> None:
            codec.write_library(out, library)

    def keeping_time(out: Any) -> None:
        write(out)
        if written_at is not None:
            out.attrs["written_at"] = written_at

    return keeping_time


def _holds(mdp_name: str, library: Library) -> str:
    """What a library write leaves in the store, in words (the line of an interrupt after it)."""
    return (f"the library {library.name!r} of model {mdp_name!r} now holds {len(library)} policies and"
            f" {len(library.strategies)} strategies")


def _unlink(path: Path) -> None:
    from irlx.store.files import os_refusal

    try:
        path.unlink()
    except OSError as exc:
        raise os_refusal(exc, path, "remove it") from None
