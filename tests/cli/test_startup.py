"""A command imports only what it calls into: cheap commands never load EM, Algorithm 1 or the learners.

Each case runs the console script's own lines (``from irlx.cli import main; main()``) in a fresh
interpreter and reads the modules it holds once the command is done (docs/cli.md, "Start-up").
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from irlx.envs.gridworld import gridworld
from irlx.store import Store
from tests.helpers_reliability import REPO_ROOT, cli_env

LAUNCHER = """
import json, sys
out, args = sys.argv[1], sys.argv[2:]
sys.argv = ["irlx", *args]
from irlx.cli import main
try:
    main()
except SystemExit as stop:
    status = stop.code
else:
    status = 0
with open(out, "w") as f:
    json.dump({"status": status, "modules": sorted(sys.modules)}, f)
"""

#: What only learning, matching and clustering need.
LEARNING = ("irlx.clustering", "irlx.learners", "irlx.transfer", "irlx.hull", "irlx.projection", "irlx.noise",
            "scipy.optimize", "qpsolvers")
#: What a command that reads no array needs none of.
ARRAYS = ("numpy", "scipy", "h5py", "irlx.model", "irlx.store", "irlx.planning")


def loaded(args: list[str], tmp_path: Path) -> set[str]:
    """The modules an ``irlx ARGS`` process holds when its command has run (which must succeed)."""
    out = tmp_path / "modules.json"
    done = subprocess.run([sys.executable, "-c", LAUNCHER, str(out), *args], env=cli_env(), cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=120, check=False)
    report = json.loads(out.read_text())
    assert report["status"] in (0, None), done.stderr[-2000:]
    return set(report["modules"])


def _held(modules: set[str], packages: tuple[str, ...]) -> list[str]:
    return sorted(m for m in modules if any(m == p or m.startswith(p + ".") for p in packages))


@pytest.fixture
def store(tmp_path: Path) -> Path:
    root = tmp_path / "store"
    Store.open(root).save_model("g", gridworld(5, n_features=3, seed=0))
    return root


@pytest.mark.parametrize("args", [["--help"], ["mdp", "--help"], ["learn", "--help"], ["demo", "cluster", "--help"],
                                  ["--version"]])
def test_help_loads_no_array_library(args: list[str], tmp_path: Path) -> None:
    assert _held(loaded(args, tmp_path), ARRAYS + LEARNING) == []


@pytest.mark.parametrize("args", [["mdp", "list"], ["mdp", "show", "g"], ["mdp", "remove", "g"],
                                  ["library", "list", "g"], ["demo", "list"]])
def test_a_command_that_reads_the_store_loads_no_learning(args: list[str], store: Path, tmp_path: Path) -> None:
    assert _held(loaded([*args, "--store", str(store)], tmp_path), LEARNING) == []


def test_listing_models_loads_no_planner(store: Path, tmp_path: Path) -> None:
    assert _held(loaded(["mdp", "list", "--store", str(store)], tmp_path), ("irlx.planning", "irlx.demos")) == []


def test_creating_and_solving_a_model_load_no_learning(store: Path, tmp_path: Path) -> None:
    created = loaded(["mdp", "create", "gridworld", "h", "--size", "4", "--store", str(store)], tmp_path)
    solved = loaded(["solve", "g", "--weights", "1,0,0", "--store", str(store)], tmp_path)
    assert (_held(created, LEARNING), _held(solved, LEARNING)) == ([], [])
    assert "irlx.envs.gridworld" in created and "irlx.planning" in solved  # what they do need, they load


def test_learning_loads_the_learners(store: Path, tmp_path: Path) -> None:
    """The check above can see a learner's import: the command that learns holds them."""
    modules = loaded(["learn", "g", "--mu", "1,1,1", "--store", str(store)], tmp_path)
    assert {"irlx.transfer", "irlx.learners"} <= modules


def test_the_defaults_the_cli_shows_are_the_modules_own() -> None:
    from irlx import defaults, planning

    assert defaults.MU_TOL == planning.MU_TOL == 1e-10  # docs/cli.md's documented default


def test_the_api_resolves_every_name_on_first_use() -> None:
    code = ("import sys, irlx.api as api; before = [m for m in sys.modules if m.startswith('irlx.api.')]; "
            "print(before, [n for n in api.__all__ if not hasattr(api, n)], 'irlx.api.clustering' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], env=cli_env(), cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=120, check=True)
    assert done.stdout.split() == ["[]", "[]", "True"]  # nothing until asked; then every name, from its module
    import irlx.api

    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = irlx.api.nothing
