"""Ctrl-C at any moment: one line that tells the truth, exit 130, never a traceback (issue 25, items 2 and 3).

Each test stops a real ``irlx`` process at a point it chooses, not by timing: a small
launcher runs the console script's own two lines (``from irlx.cli import main; main()``)
after installing a trap that sends the process SIGINT when it reaches that point (a module
starting to import, the library's temporary file opened for its fsync, the library's atomic
replace). CPython runs a signal handler as ``os.kill`` returns, so the interrupt lands there.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from irlx.envs.gridworld import gridworld
from irlx.interrupts import BEFORE
from irlx.store import Store
from tests.helpers_reliability import REPO_ROOT, cli_env, is_temporary, store_state

LAUNCHER = """
import importlib.abc, os, signal, sys

moment, target = sys.argv[1], sys.argv[2]
hit = lambda: os.kill(os.getpid(), signal.SIGINT)
if moment == "import":
    class Trap(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target_module=None):
            if name == target:
                sys.meta_path.remove(self)
                hit()
            return None
    sys.meta_path.insert(0, Trap())
elif moment == "before-replace":  # the temporary is complete; it is opened for its fsync, then renamed
    real_open = os.open
    def trapped_open(path, flags, *args, **kwargs):
        if os.path.basename(str(path)).startswith("." + target + ".") and flags == os.O_RDONLY:
            hit()
        return real_open(path, flags, *args, **kwargs)
    os.open = trapped_open
else:  # "in-replace" or "after-replace": during the rename, or as it returns
    real_replace = os.replace
    def trapped_replace(src, dst, *args, **kwargs):
        if os.path.basename(str(dst)) == target and moment == "in-replace":
            hit()
        real_replace(src, dst, *args, **kwargs)
        if os.path.basename(str(dst)) == target and moment == "after-replace":
            hit()
    os.replace = trapped_replace
sys.argv = ["irlx", *sys.argv[3:]]
from irlx.cli import main
sys.exit(main())
"""


def _interrupted(moment: str, target: str, args: list[str], store: Path) -> subprocess.CompletedProcess[str]:
    # a child of a background job inherits SIGINT ignored (and irlx leaves it so): give it a terminal's default
    return subprocess.run([sys.executable, "-c", LAUNCHER, moment, target, *args, "--store", str(store)],
                          env=cli_env(), cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False,
                          preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


@pytest.fixture
def store(tmp_path: Path) -> Store:
    root = Store.open(tmp_path / "store")
    root.save_model("g", gridworld(5, n_features=5, seed=0))
    return root


@pytest.mark.parametrize("module", ["numpy", "scipy.sparse", "h5py", "typer", "rich.console", "irlx.api"])
def test_ctrl_c_while_the_imports_run_is_one_line_and_130(store: Store, module: str) -> None:
    before = store_state(store.root)
    done = _interrupted("import", module, ["learn", "g", "--mu", "1,1,1,1,1"], store.root)
    assert (done.returncode, done.stderr.splitlines(), done.stdout) == (130, [BEFORE], ""), done.stderr[-3000:]
    assert store_state(store.root) == before


def test_ctrl_c_just_before_the_replace_leaves_the_store_unchanged(store: Store) -> None:
    assert _interrupted("import", "nothing", ["learn", "g", "--mu", "1,1,1,1,1"], store.root).returncode == 0
    before = store_state(store.root)
    done = _interrupted("before-replace", "default.h5", ["learn", "g", "--mu", "0.5,1,1,1,1", "--relearn"],
                        store.root)
    assert (done.returncode, done.stderr.splitlines()) == (130, [BEFORE]), done.stderr[-3000:]
    assert store_state(store.root) == before  # the temporary removed, the library as it was
    assert not [p for p in store.root.rglob("*") if is_temporary(p)]


@pytest.mark.parametrize("moment", ["in-replace", "after-replace"])
def test_ctrl_c_at_the_replace_says_what_the_library_now_holds(store: Store, moment: str) -> None:
    before = store_state(store.root)
    done = _interrupted(moment, "default.h5", ["learn", "g", "--mu", "1,1,1,1,1", "--mu", "0,1,0,1,0"],
                        store.root)
    library = store.load_library("g")  # what is on disk, read independently of the message
    assert len(library) >= 1 and len(library.strategies) == 2
    assert done.returncode == 130, done.stderr[-3000:]
    assert done.stderr.splitlines() == [
        f"irlx: interrupted after the write: the library 'default' of model 'g' now holds {len(library)} policies"
        f" and 2 strategies; nothing else was written"]
    assert store_state(store.root) != before


def test_ctrl_c_ignored_by_the_parent_stays_ignored(store: Store) -> None:
    """``nohup irlx ...`` or a background job: SIGINT is ignored on entry, and irlx does not take it back."""
    done = subprocess.run([sys.executable, "-c", LAUNCHER, "import", "typer", "mdp", "list", "--store",
                           str(store.root)], env=cli_env(), cwd=REPO_ROOT, capture_output=True, text=True,
                          timeout=120, check=False, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert done.returncode == 0 and "g" in done.stdout, done.stderr
