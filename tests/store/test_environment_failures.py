"""The surroundings failing: a full disk, a read-only store, forbidden folders, odd layouts.

Each is one line on stderr, exit status 3 (docs/store-format.md, "Failures"), no temporary
or partial file left, the store unchanged. A full disk and a read-only file system are real
ones: a small tmpfs mounted by the test (it runs as root; elsewhere these tests skip);
an immutable folder is ``chattr +i`` (root ignores file modes); a permission refusal on
reading is injected.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

import irlx.store.files as store_files
from irlx.envs.gridworld import gridworld
from irlx.store import Store, write_model_npz
from tests.helpers_reliability import is_temporary, run_cli, store_state

MU = "1,1,1,1,1"


def _write_commands(disk: Path, inputs: Path) -> dict[str, list[str]]:
    """Every command that writes, with its outputs on ``disk`` (the store is ``disk/store``)."""
    return {
        "learn": ["learn", "g", "--mu", "0.5,1,2,1,1", "--max-iter", "3"],
        "mdp create": ["mdp", "create", "gridworld", "h", "--size", "5"],
        "mdp import": ["mdp", "import", "h", inputs / "m.npz"],
        "mdp import --force": ["mdp", "import", "g", inputs / "g.npz", "--force"],
        "demo generate": ["demo", "generate", "g", "d2", "--experts", "1", "--demos", "2", "--length", "4"],
        "demo import": ["demo", "import", "g", "d3", inputs / "demos.csv"],
        "mdp export": ["mdp", "export", "g", disk / "out.npz"],
        "library export": ["library", "export", "g", disk / "lib.npz"],
        "solve --out": ["solve", "g", "--weights", "1,0,0,0,0", "--out", disk / "p.npy"],
        "render": ["render", "g", disk / "g.png"],
    }


@pytest.fixture(scope="module")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("inputs")
    mdp = gridworld(5, n_features=5, seed=0)
    write_model_npz(folder / "g.npz", mdp)
    write_model_npz(folder / "m.npz", gridworld(5, n_features=5, seed=3))
    (folder / "demos.csv").write_text("strategy,episode,t,state\na,0,0,0\na,0,1,1\n")
    root = folder / "template"
    Store.open(root).save_model("g", mdp)
    Store.open(root).save_model("bare", gridworld(3, n_features=5, seed=0))  # a model without libraries
    assert run_cli(["learn", "g", "--mu", MU], root).exit_code == 0
    assert run_cli(["demo", "generate", "g", "d", "--experts", "1", "--demos", "2", "--length", "4"],
                   root).exit_code == 0
    return folder


@contextlib.contextmanager
def tmpfs(where: Path, size: str) -> Iterator[Path]:
    where.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                             capture_output=True, check=False)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def _fill(disk: Path) -> None:
    """Take every free byte of ``disk``."""
    fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        for chunk in (1 << 16, 512, 1):
            with contextlib.suppress(OSError):
                while True:
                    os.write(fd, b"\0" * chunk)
    finally:
        os.close(fd)


def _assert_refused(outcome: object, fragment: str, name: str) -> None:
    lines = outcome.stderr.splitlines()  # type: ignore[attr-defined]
    assert outcome.exit_code == 3, (name, outcome.exit_code, outcome.stderr)  # type: ignore[attr-defined]
    assert len(lines) == 1 and lines[0].startswith("irlx: error: ") and fragment in lines[0], (name, lines)
    assert "Traceback" not in outcome.stderr  # type: ignore[attr-defined]


def _leftovers(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if is_temporary(p)]


def test_a_full_disk_is_one_line_and_leaves_nothing(inputs: Path, tmp_path: Path) -> None:
    with tmpfs(tmp_path / "disk", "2m") as disk:
        shutil.copytree(inputs / "template", disk / "store")
        _fill(disk)
        before = store_state(disk / "store")
        for name, args in _write_commands(disk, inputs).items():
            outcome = run_cli(args, disk / "store")
            _assert_refused(outcome, "no space left on the device", name)
            assert _leftovers(disk) == [], name
            assert store_state(disk / "store") == before, name
        assert sorted(p.name for p in disk.iterdir()) == ["filler", "store"]  # no partial export


def test_a_read_only_store_is_refused_before_any_computing(inputs: Path, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    import irlx.api.demos
    import irlx.api.learning

    def computing(*args: object, **kwargs: object) -> None:
        raise AssertionError("learn computed before finding it could not write")

    import irlx.envs.gridworld

    monkeypatch.setattr(irlx.api.learning, "learn_strategies", computing)
    monkeypatch.setattr(irlx.api.demos, "generate_demos", computing)
    monkeypatch.setattr(irlx.envs.gridworld, "gridworld", computing)
    with tmpfs(tmp_path / "disk", "4m") as disk:
        shutil.copytree(inputs / "template", disk / "store")
        subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
        before = store_state(disk / "store")
        for name, args in _write_commands(disk, inputs).items():
            _assert_refused(run_cli(args, disk / "store"), "read-only", name)
        for args in (["mdp", "remove", "bare"], ["library", "remove", "g", "default"], ["demo", "remove", "d"]):
            _assert_refused(run_cli(args, disk / "store"), "read-only", args[0])
        assert store_state(disk / "store") == before


@pytest.fixture
def immutable() -> Iterator[list[Path]]:
    """Folders to ``chattr +i`` (made mutable again at the end)."""
    folders: list[Path] = []
    yield folders
    for folder in folders:
        subprocess.run(["chattr", "-i", str(folder)], check=False)


def _chattr(folder: Path, immutable: list[Path]) -> None:
    if shutil.which("chattr") is None:
        pytest.skip("no chattr")
    done = subprocess.run(["chattr", "+i", str(folder)], capture_output=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"chattr +i is not supported here: {done.stderr.decode().strip()}")
    immutable.append(folder)


def test_an_immutable_store_is_refused_in_one_line(inputs: Path, tmp_path: Path, immutable: list[Path],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    import irlx.api.demos
    import irlx.api.learning

    monkeypatch.setattr(irlx.api.learning, "learn_strategies", lambda *a, **k: (_ for _ in ()).throw(AssertionError()))
    store = tmp_path / "store"
    shutil.copytree(inputs / "template", store)
    for folder in (store / "mdp", store / "demos", store / "libraries" / "g"):
        _chattr(folder, immutable)
    before = store_state(store)
    for name, args in _write_commands(tmp_path, inputs).items():
        if name in ("mdp export", "library export", "solve --out", "render"):
            continue  # their outputs are outside the store
        _assert_refused(run_cli(args, store), "operation not permitted", name)
    assert store_state(store) == before


def test_an_unreadable_store_file_is_called_unreadable_not_damaged(inputs: Path, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    store = tmp_path / "store"
    shutil.copytree(inputs / "template", store)
    real_open = open

    def refusing(path: object, mode: str = "r", *args: object, **kwargs: object) -> object:
        if str(path).endswith("g.h5") and "r" in mode:
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(path, mode, *args, **kwargs)  # type: ignore[call-overload]

    monkeypatch.setattr(store_files, "open", refusing, raising=False)
    outcome = run_cli(["mdp", "show", "g"], store)
    _assert_refused(outcome, "mdp/g.h5: cannot read it: permission denied", "mdp show")
    assert "damaged" not in outcome.stderr


@pytest.mark.parametrize(("layout", "args", "fragment"), [
    ("mdp-a-file", ["mdp", "create", "gridworld", "h", "--size", "5"], "a file of that name is in the way"),
    ("mdp-a-file", ["mdp", "list"], "a file where the store's folder belongs"),
    ("libraries-g-a-file", ["library", "list", "g"], "a file where the store's folder belongs"),
    ("libraries-g-a-file", ["learn", "g", "--mu", MU], "a file of that name is in the way"),
    ("lock-a-folder", ["learn", "g", "--mu", "0.5,1,2,1,1"], "it is a folder, not a file"),
    ("model-file-a-folder", ["mdp", "create", "gridworld", "x", "--size", "5"], "it is a folder, not a file"),
])
def test_odd_layouts_are_one_line(inputs: Path, tmp_path: Path, layout: str, args: list[str],
                                  fragment: str) -> None:
    store = tmp_path / "store"
    shutil.copytree(inputs / "template", store)
    if layout == "mdp-a-file":
        shutil.rmtree(store / "mdp")
        (store / "mdp").write_text("")
    elif layout == "libraries-g-a-file":
        shutil.rmtree(store / "libraries" / "g")
        (store / "libraries" / "g").write_text("")
    elif layout == "lock-a-folder":
        lock = store / "libraries" / "g" / "default.h5.lock"
        lock.unlink(missing_ok=True)
        lock.mkdir()
    else:
        (store / "mdp" / "x.h5").mkdir()
    before = store_state(store)
    _assert_refused(run_cli(args, store), fragment, layout)
    assert store_state(store) == before


def test_a_model_file_that_is_a_folder_is_named_and_not_listed(inputs: Path, tmp_path: Path) -> None:
    store = tmp_path / "store"
    shutil.copytree(inputs / "template", store)
    (store / "mdp" / "x.h5").mkdir()
    listed = run_cli(["mdp", "list", "--json"], store)
    assert listed.exit_code == 0 and '"x"' not in listed.stdout
    shown = run_cli(["mdp", "show", "x"], store)
    assert shown.exit_code == 2 and "a folder where the store file of model 'x' belongs" in shown.stderr
