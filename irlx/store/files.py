"""Store files on disk: the checksummed container, atomic writes, locks, temporaries, OS refusals.

A store file of format 2 is an HDF5 file behind a 512-byte HDF5 *user block* that irlx
fills in last, before the atomic rename (docs/store-format.md, "The container")::

    IRLX-STORE-FILE\\n
    format 2\\n
    sha256 <64 hex digits: SHA-256 of the two lines above and every byte after the block>\\n
    <zero bytes up to 512>

A reader reads the whole file, checks this header and the digest, and only then lets HDF5
parse the bytes, from memory: a damaged file is refused by name before HDF5 reads a byte
of its structure (a flipped bit inside HDF5's metadata can crash the HDF5 library itself).
Bytes this user's irlx neither wrote nor checked (files written before the checksum, format 1
with the HDF5 signature at byte 0; files from elsewhere) are parsed in a child process first
(:mod:`irlx.store.probe`, :mod:`irlx.store.trust`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import io
import mmap
import os
import re
import stat
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import h5py

from irlx import interrupts
from irlx.errors import (
    OS_REASONS,
    IrlxError,
    LockTimeoutError,
    StorageError,
    StoreError,
    os_refusal,
    require_regular,
)
from irlx.store import probe, trust

#: The newest format this version reads (every version up to it) and writes: a library holding soft
#: policies (maximum causal entropy IRL's), which an irlx reading only format 2 must refuse, not rewrite.
FORMAT_VERSION = 3
#: The format of every other file: unchanged, so an older irlx reads it as before.
PLAIN_FORMAT = 2
USER_BLOCK = 512
MAGIC = b"IRLX-STORE-FILE\n"
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_HEADER = re.compile(rb"IRLX-STORE-FILE\nformat (\d{1,6})\nsha256 ([0-9a-f]{64})\n")
#: A write's temporary file: ``.<target name>.<pid>.<ns>.tmp`` beside the target.
_TEMPORARY = re.compile(r"\..+\.(\d+)\.\d+\.tmp")
#: How long a locker waits in silence before it says that it is waiting.
WAIT_NOTICE_SECONDS = 1.0

# ---- the container -----------------------------------------------------------------------
def seal(image: bytes | bytearray, version: int = PLAIN_FORMAT) -> bytes:
    """``image`` (an HDF5 file with a 512-byte user block) with irlx's header, claiming ``version``, in the block."""
    body = memoryview(image)[USER_BLOCK:]
    claim = MAGIC + f"format {version}\n".encode()
    header = claim + f"sha256 {_digest(claim, body)}\n".encode()
    return header.ljust(USER_BLOCK, b"\0") + bytes(body)


def _digest(claim: bytes, body: memoryview) -> str:
    """SHA-256 of the header's first two lines and of every byte after the user block."""
    digest = hashlib.sha256(claim)
    digest.update(body)
    return digest.hexdigest()


def unseal(data: bytes, path: Path) -> bytes:
    """``data`` checked before any parsing: a sealed file's digest, or a pre-checksum HDF5 file as it is."""
    if data.startswith(HDF5_SIGNATURE):
        return data  # format 1, written before files carried a checksum
    if not data.startswith(MAGIC[:8]):
        raise StoreError(f"{path}: not an irlx store file (neither irlx's header nor HDF5's signature)")
    found = _HEADER.match(data[:USER_BLOCK])
    if found is None:
        raise StoreError(f"{path}: damaged (its irlx header is unreadable)")
    version = int(found[1])
    if version > FORMAT_VERSION:
        raise StoreError(
            f"{path}: written in irlx format {version}, newer than this irlx reads ({FORMAT_VERSION}); upgrade irlx"
        )
    body = memoryview(data)[USER_BLOCK:]
    claim = data[:found.start(2) - len(b"sha256 ")]
    if version < 2 or data[found.end():USER_BLOCK].strip(b"\0") or _digest(claim, body).encode() != found[2]:
        raise StoreError(f"{path}: damaged (its bytes do not match the checksum irlx wrote)")
    return data


def read_file(path: Path, read: Callable[[h5py.File], Any], *, kind: str, store_file: bool = True,
              upgrade: Callable[[bytes], None] | None = None) -> Any:
    """Verify ``path`` (a store file) and apply ``read`` to it; every failure is one IrlxError naming the file.

    Bytes whose digest is not on this user's trusted list (:mod:`irlx.store.trust`: files this
    irlx wrote or has checked) are first parsed completely, as a file of ``kind``, in a child
    process (:mod:`irlx.store.probe`); the parent parses them only once that succeeded. A
    format-1 store file, checked, is handed to ``upgrade`` (its bytes) to be rewritten in
    format 2. A user's HDF5 file (``store_file=False``) has no irlx header to verify.
    """
    require_regular(path, "an HDF5 file")
    try:
        with open(path, "rb") as handle:
            data = read_regular(handle, path)
    except FileNotFoundError:
        raise StoreError(f"{path}: vanished while being read (removed by another irlx process?)") from None
    except OSError as exc:
        raise os_refusal(exc, path, "read it") from None
    if store_file:
        unseal(data, path)
    key = content_key(data)
    if not trust.is_trusted(key, kind):
        probe.check(data, path, kind)
        trust.remember(key, kind)
    if store_file and upgrade is not None and data.startswith(HDF5_SIGNATURE):
        upgrade(data)
    return parse(data, path, read, store_file=store_file)


def read_regular(handle: Any, path: Path) -> bytes:
    """All of an open file, refused first if it is no regular file (a pipe never ends) or past the memory."""
    from irlx.limits import require_memory

    info = os.fstat(handle.fileno())
    if not stat.S_ISREG(info.st_mode):
        raise IrlxError(f"{path}: not a regular file (a device, a pipe or a socket), so not an HDF5 file")
    require_memory(2.0 * info.st_size, f"{path}: reading its {info.st_size} bytes")
    return handle.read()


def content_key(data: bytes) -> str:
    """What the trusted list knows a file's content by: a sealed file's own digest, else the bytes' SHA-256."""
    found = _HEADER.match(data[:USER_BLOCK]) if data.startswith(MAGIC) else None
    return found[2].decode("ascii") if found else trust.digest(data)


def parse(data: bytes, path: Path, read: Callable[[h5py.File], Any], *, store_file: bool = True) -> Any:
    """Apply ``read`` to the HDF5 file ``data`` (from memory); any failure is one StoreError naming ``path``."""
    try:
        with h5py.File(io.BytesIO(data), "r") as f:
            return read(f)
    except IrlxError:
        raise
    except KeyError as exc:
        key = exc.args[0] if exc.args else "key"
        raise StoreError(f"{path}: missing {key} (not an irlx file, or damaged)") from None
    except Exception as exc:  # the store's boundary: h5py raises many types for odd content
        detail = " ".join(str(exc).split())[:200]
        what = "an irlx store file" if store_file else "HDF5"
        raise StoreError(f"{path}: damaged or not {what} ({type(exc).__name__}: {detail})") from None


# ---- atomic writes -----------------------------------------------------------------------
def write_store_file(path: Path, write: Callable[[h5py.File], None], *, kind: str, replace: bool = True,
                     done: str | None = None) -> None:
    """Write the HDF5 file into a temporary beside ``path``, seal it there, move it over (or beside) ``path``.

    The arrays go from memory into the file once: no image of the file is held in memory, and the
    digest is taken over the written body where the kernel holds it (mapped, a window at a time, not
    copied out) before the header goes into the user block.
    The digest joins this user's trusted list as a file of ``kind``; ``done`` says what the store
    holds once it is in place (the line of an interrupt just after the write).
    """
    def make(tmp: Path) -> None:
        try:
            with h5py.File(tmp, "x", userblock_size=USER_BLOCK) as f:
                write(f)
                version = int(f.attrs.get("irlx_format", PLAIN_FORMAT))  # the header claims the root's format
        except IrlxError:
            raise
        except Exception as exc:  # the store's boundary: h5py refuses some content with many types
            refusal = _os_error(exc)
            if refusal is not None:
                raise refusal from None  # the disk, not the content: atomic_write names the reason
            detail = " ".join(str(exc).split())[:200]
            raise StoreError(f"{path}: cannot encode the file ({type(exc).__name__}: {detail}); nothing written") \
                from None
        with open(tmp, "r+b") as handle:
            header = _sealed_header(handle, version)
            handle.write(header)
        trust.remember(content_key(header), kind)

    atomic_write(path, make, replace=replace, done=done)


#: Bytes of a written file mapped at a time while its digest is computed. The digest reads the file's pages
#: where the kernel holds them: read() would first copy every byte (0.45 CPU s for the 1.05 GB of a 10^6-state
#: grid world, a third of the digest's own cost; docs/planning.md); the window bounds what the mapping adds to
#: the resident memory.
_DIGEST_WINDOW = 1 << 26


def _sealed_header(handle: Any, version: int) -> bytes:
    """irlx's user block of format ``version`` for the open file ``handle`` (HDF5 after it), its digest streamed."""
    claim = MAGIC + f"format {version}\n".encode()
    digest = hashlib.sha256(claim)
    size = os.fstat(handle.fileno()).st_size
    try:
        for start in range(0, size, _DIGEST_WINDOW):
            with mmap.mmap(handle.fileno(), min(_DIGEST_WINDOW, size - start), offset=start,
                           access=mmap.ACCESS_READ) as window, memoryview(window) as view:
                digest.update(view[USER_BLOCK:] if start == 0 else view)
    except OSError:  # a file system that cannot map files: the same bytes, read
        digest = hashlib.sha256(claim)
        handle.seek(USER_BLOCK)
        while block := handle.read(_DIGEST_WINDOW):
            digest.update(block)
    handle.seek(0)
    return (claim + f"sha256 {digest.hexdigest()}\n".encode()).ljust(USER_BLOCK, b"\0")


def _os_error(exc: BaseException) -> OSError | None:
    """The operating system's refusal behind an h5py write error (a full disk, a quota), if it names one."""
    if isinstance(exc, OSError) and exc.errno in OS_REASONS:
        return exc
    found = re.search(r"errno = (\d+)", str(exc))
    if found is not None and int(found[1]) in OS_REASONS:
        number = int(found[1])
        return OSError(number, os.strerror(number))
    return None


def atomic_write_bytes(path: Path, fill: Callable[[Any], Any], *, replace: bool = True,
                       what: str = "write it", done: str | None = None) -> None:
    """``fill`` an open binary temporary file beside ``path``, then :func:`atomic_write` it into place."""
    def make(tmp: Path) -> None:
        with open(tmp, "xb") as handle:
            fill(handle)

    atomic_write(path, make, replace=replace, what=what, done=done)


def atomic_write(path: Path, make: Callable[[Path], Any], *, replace: bool = True, what: str = "write it",
                 done: str | None = None) -> None:
    """``make`` a temporary file (the path it is given, beside ``path``), fsync it, rename it over ``path``.

    The rename and its record for an interrupt's line (``done``, else "PATH is written") are
    one step for Ctrl-C (:func:`irlx.interrupts.atomic`).

    Without ``replace`` the temporary is hard-linked to ``path``, which fails atomically if
    ``path`` exists (two creators of one name: exactly one wins). Any OS error becomes a
    one-line :class:`StorageError`, and no temporary is left behind, whatever ``make`` raised.
    """
    from irlx.errors import ExistsError

    make_folder(path.parent)
    if path.is_dir():
        raise StorageError(f"{path}: cannot {what}: it is a folder, not a file")
    remove_stale_temporaries(path.parent)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{time.monotonic_ns()}.tmp")
    try:
        make(tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        with interrupts.atomic(done or f"{path} is written"):
            if replace:
                os.replace(tmp, path)
            else:
                try:
                    os.link(tmp, path)
                except FileExistsError:
                    raise ExistsError(f"{path.name}") from None
        sync_folder(path.parent)
    except OSError as exc:
        raise os_refusal(exc, path, what) from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def make_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise StorageError(f"{folder}: cannot create the folder: a file of that name is in the way") from None
    except OSError as exc:
        raise os_refusal(exc, folder, "create the folder") from None
    if not folder.is_dir():
        raise StorageError(f"{folder}: cannot create the folder: a file of that name is in the way")


def sync_folder(folder: Path) -> None:
    directory = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


def check_writable(folder: Path) -> None:
    """Refuse now, before long work, a folder that a later write could not create a file in.

    Nothing is left behind: a folder that does not exist yet is not made; its nearest
    existing ancestor is probed instead (a write would create the folder there).
    """
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise StorageError(f"{existing}: cannot create the folder {folder}: a file of that name is in the way")
    probe = existing / f".write-test.{os.getpid()}.{time.monotonic_ns()}.tmp"
    try:
        with open(probe, "xb") as handle:
            handle.write(b"\0")
    except OSError as exc:
        raise os_refusal(exc, existing, "write there") from None
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()


def remove_stale_temporaries(folder: Path) -> None:
    """Delete every temporary in ``folder`` whose writer (by process id) is no longer running.

    A live writer's temporary is left alone, so writers of different files of one folder
    never disturb each other; a killed writer's is gone with the next write of its folder.
    """
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            found = _TEMPORARY.fullmatch(entry.name)
            if found and not _alive(int(found[1])):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True  # exists, owned by another user
    return True


# ---- locks -------------------------------------------------------------------------------
@contextlib.contextmanager
def locked(lock_path: Path, *, shared: bool, what: str, wait: float | None = None,
           on_wait: Callable[[str], None] | None = None, create: bool = True) -> Iterator[None]:
    """Hold a ``flock`` on ``lock_path`` (shared or exclusive) for the block.

    After acquiring, the locker checks that the path still names the file it locked: a
    remover unlinks a lock file only while holding it exclusively, and a writer renames a
    new file over a locked one only while holding it exclusively, so a waiter that woke on
    an unlinked or replaced file retries on the path's current file instead of locking a
    ghost. Without ``create`` the file itself is the lock and FileNotFoundError says it
    is gone. Waiting says so through ``on_wait`` after a second and gives up after ``wait`` s.
    """
    if create:
        make_folder(lock_path.parent)
    mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
    started, told = time.monotonic(), False
    while True:
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666) if create else os.open(lock_path, os.O_RDONLY)
        except FileNotFoundError:
            if create:
                raise os_refusal(FileNotFoundError(errno.ENOENT, "its folder vanished"), lock_path,
                                 "open the lock file") from None
            raise
        except OSError as exc:
            raise os_refusal(exc, lock_path, "open the lock file") from None
        try:
            while True:
                try:
                    fcntl.flock(fd, mode | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    waited = time.monotonic() - started
                    if wait is not None and waited >= wait:
                        raise LockTimeoutError(
                            f"gave up after {wait:g} s waiting for {what} (another irlx process is using it;"
                            f" lock file {lock_path})"
                        ) from None
                    if not told and waited >= WAIT_NOTICE_SECONDS and on_wait is not None:
                        told = True
                        on_wait(f"waiting for {what}: another irlx process is using it"
                                + ("" if wait is None else f" (giving up after {wait:g} s)"))
                    time.sleep(0.05)
            if _still_names(lock_path, fd):
                try:
                    yield
                finally:
                    fcntl.flock(fd, fcntl.LOCK_UN)
                return
        finally:
            os.close(fd)


def _still_names(path: Path, fd: int) -> bool:
    try:
        current = os.stat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (current.st_ino, current.st_dev) == (mine.st_ino, mine.st_dev)


def unlink_lock(lock_path: Path) -> None:
    """Remove a lock file: only while holding it exclusively (waiters re-check and retry)."""
    with contextlib.suppress(OSError):
        lock_path.unlink()


def names_in(folder: Path) -> list[str]:
    """The store names in ``folder``: its ``NAME.h5`` regular files."""
    try:
        entries = list(os.scandir(folder))
    except FileNotFoundError:
        return []
    except NotADirectoryError:
        raise StorageError(f"{folder}: a file where the store's folder belongs") from None
    except OSError as exc:
        raise os_refusal(exc, folder, "list the folder") from None
    return sorted(e.name[:-3] for e in entries
                  if e.name.endswith(".h5") and not e.name.startswith(".") and e.is_file())
