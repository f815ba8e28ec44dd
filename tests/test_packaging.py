"""irlx as a user installs it: a wheel (not an editable install) in a fresh environment, run outside a checkout.

The quick test installs the wheel alone into a fresh virtual environment and lets it find its
dependencies in this environment's site-packages (through a ``.pth`` file, which adds the folder
but none of its own ``.pth`` files, so this checkout's editable irlx stays out of reach); the
slow test installs the wheel with its dependencies from the package index, as ``pip install .``
does.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from irlx.envs.minigolf import PAPER_FIELD

ROOT = Path(__file__).resolve().parents[1]


def run(args: list[str | Path], *, cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "IRLX_STORE", "VIRTUAL_ENV")}
    result = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True,
                            timeout=timeout, check=False)
    assert result.returncode == 0, (args, result.stdout, result.stderr)
    return result


def source_copy(folder: Path) -> Path:
    """What a clean checkout holds for building: pip builds in the source folder, whose ``build/`` would
    otherwise keep files of modules since removed and ship them."""
    for name in ("pyproject.toml", "README.md"):
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ROOT / name, folder / name)
    shutil.copytree(ROOT / "irlx", folder / "irlx", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return folder


def build_wheel(out: Path) -> tuple[Path, str]:
    """The wheel ``pip wheel .`` builds from a copy of this checkout, and pip's output."""
    source = source_copy(out / "source")
    built = run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--wheel-dir", out, source], cwd=out)
    (wheel,) = out.glob("irlx-*.whl")
    return wheel, built.stdout + built.stderr


def own_warnings(output: str) -> list[str]:
    """Warnings in pip's output, but for this machine's pip configuration naming index folders it lacks."""
    return [line for line in output.splitlines()
            if "warn" in line.lower() and "is ignored: it is neither a file nor a directory" not in line]


def fresh_environment(folder: Path) -> Path:
    venv.create(folder, with_pip=False)
    return folder / "bin" / "python"


def check_installed(python: Path, tmp_path: Path) -> None:
    """The installed ``irlx`` is the wheel's, builds the paper's mini-golf model from another folder."""
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    where = run([python, "-c", "import irlx, irlx.envs.minigolf as m; print(irlx.__file__); print(m.PAPER_FIELD)"],
                cwd=elsewhere).stdout.split()
    assert all(Path(p).is_relative_to(python.parents[1]) for p in where), where  # not this checkout's
    assert Path(where[1]).read_bytes() == PAPER_FIELD.read_bytes()
    irlx = python.parent / "irlx"
    created = run([irlx, "mdp", "create", "minigolf", "golf", "--store", "store"], cwd=elsewhere)
    assert "created model golf" in created.stdout
    shown = json.loads(run([irlx, "mdp", "show", "golf", "--store", "store", "--json"], cwd=elsewhere).stdout)
    assert shown["kind"] == "minigolf" and shown["params"]["field"] == "paper.toml"
    assert shown["params"]["field_toml"] == PAPER_FIELD.read_text(encoding="utf-8")
    assert (shown["states"], shown["actions"], shown["features"]) == (81 * 56, 24, 13)


def test_the_wheel_works_outside_a_checkout(tmp_path: Path) -> None:
    wheel, output = build_wheel(tmp_path)
    assert own_warnings(output) == []
    python = fresh_environment(tmp_path / "env")
    installed = run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", wheel],
                    cwd=tmp_path)
    assert own_warnings(installed.stdout + installed.stderr) == []
    site = Path(run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                    cwd=tmp_path).stdout.strip())
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    check_installed(python, tmp_path)


@pytest.mark.slow
def test_pip_install_into_a_fresh_environment(tmp_path: Path) -> None:
    """``pip install .`` with every dependency from the index (or pip's cache), then the same checks."""
    folder = tmp_path / "env"
    venv.create(folder, with_pip=True)
    python = folder / "bin" / "python"
    installed = run([python, "-m", "pip", "install", source_copy(tmp_path / "source")], cwd=tmp_path)
    assert own_warnings(installed.stdout + installed.stderr) == []
    check_installed(python, tmp_path)
