"""Damaged store files: every flipped bit is refused in one line naming the file, never a crash.

A child process (a signal death inside HDF5 must not take pytest down) flips one bit at a
time of a small model, library and demo set file and runs a command that reads it, through
the CLI in that process: each must exit 2 with one line that names the file, no traceback,
and nothing must die by a signal. The default suite samples bits across each file; ``make
stress`` flips every bit of the first 4 KB, through the store's loaders (the CLI prints
their IrlxError as its one line). Files that still parse but hold wrong content
(the cases of issue 16) are refused by the validation on load, with the object named.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from irlx.envs.gridworld import gridworld
from irlx.store import Store
from tests.helpers_reliability import REPO_ROOT, cli_env, edit_store_file, run_cli, store_state

COMMANDS = {
    "mdp/g.h5": [["mdp", "show", "g"], ["mdp", "list"], ["learn", "g", "--mu", "1,1,1,1,1", "--max-iter", "2"]],
    "libraries/g/default.h5": [["library", "show", "g"], ["library", "list", "g"], ["match", "g", "--mu", "1,1,1,1,1"],
                               ["learn", "g", "--mu", "1,1,1,1,1", "--max-iter", "2"]],
    "demos/d.h5": [["demo", "show", "d"], ["demo", "list"], ["match", "g", "d"]],
}
WORKER = """
import json, sys
from pathlib import Path
from tests.helpers_reliability import run_cli
from irlx.errors import IrlxError
from irlx.store import Store
store, commands = Path(sys.argv[1]), json.loads(sys.argv[2])
plan = json.loads(sys.stdin.read())  # relative path -> bits to flip
opened = Store.open(store)
model = opened.load_model("g")
loaders = {"mdp/g.h5": lambda: (opened.model_info("g"), opened.load_model("g")),
           "libraries/g/default.h5": lambda: opened.load_library("g", mdp=model),
           "demos/d.h5": lambda: opened.load_demos("d")}
load = lambda relative: loaders[relative]()
failures, flips = [], 0
for relative, bits in plan.items():
    original = (store / relative).read_bytes()
    for n, bit in enumerate(bits):
        damaged = bytearray(original)
        damaged[bit // 8] ^= 1 << (bit % 8)
        (store / relative).write_bytes(bytes(damaged))
        if commands:
            outcome = run_cli(commands[relative][n % len(commands[relative])], store)
            code, stderr = outcome.exit_code, outcome.stderr
        else:  # the store's loaders directly (the stress scan): an IrlxError is what the CLI prints in one line
            try:
                load(relative)
                code, stderr = 0, "loaded"
            except IrlxError as exc:
                code, stderr = 2, f"irlx: error: {exc}\\n"
        lines = stderr.splitlines()
        if code != 2 or len(lines) != 1 or str(store / relative) not in lines[0] or "Traceback" in stderr:
            failures.append([relative, bit, code, stderr[-300:]])
        flips += 1
    (store / relative).write_bytes(original)
print(json.dumps({"flips": flips, "failures": failures}))
"""


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``mdp create gridworld g --size 5``, a demo set, ``learn g --mu 1,1,1,1,1`` (the issue's small store)."""
    root = tmp_path_factory.mktemp("damage") / "store"
    Store.open(root).save_model("g", gridworld(5, n_features=5, seed=0))
    for args in (["demo", "generate", "g", "d", "--experts", "2", "--demos", "3", "--length", "5"],
                 ["learn", "g", "--mu", "1,1,1,1,1"]):
        assert run_cli(args, root).exit_code == 0
    return root


def _scan(template: Path, tmp_path: Path, plan: dict[str, list[int]], *, cli: bool = True) -> dict[str, object]:
    """Run ``plan``'s flips in one child process (a signal death fails the test, naming the signal).

    Through the CLI's commands, or (``cli=False``, fast enough for every bit) the store's loaders.
    """
    store = tmp_path / "store"
    shutil.copytree(template, store)
    commands = json.dumps(COMMANDS if cli else {})
    done = subprocess.run([sys.executable, "-c", WORKER, str(store), commands], input=json.dumps(plan),
                          env=cli_env(), cwd=REPO_ROOT, capture_output=True, text=True, timeout=3600, check=False)
    assert done.returncode == 0, f"the scan died (signal {-done.returncode}): {done.stderr[-2000:]}"
    return json.loads(done.stdout.splitlines()[-1])


def _sample(size: int, count: int, seed: int) -> list[int]:
    """``count`` bits: a seeded draw over the whole file, and some of the first 64 bytes (header, superblock)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    return sorted({*range(3, 64 * 8, 61), *rng.choice(size * 8, size=count, replace=False).tolist()})


def test_sampled_bit_flips_are_refused_in_one_line(template: Path, tmp_path: Path) -> None:
    plan = {relative: _sample((template / relative).stat().st_size, 24, seed=i)
            for i, relative in enumerate(sorted(COMMANDS))}
    report = _scan(template, tmp_path, plan)
    assert report["failures"] == [] and report["flips"] >= 3 * 24


@pytest.mark.stress
@pytest.mark.parametrize("relative", sorted(COMMANDS))
def test_every_bit_of_the_first_4kb_is_refused_stress(template: Path, tmp_path: Path, relative: str) -> None:
    size = (template / relative).stat().st_size
    report = _scan(template, tmp_path, {relative: list(range(min(size, 4096) * 8))}, cli=False)
    assert report["failures"] == [] and report["flips"] == min(size, 4096) * 8


# ---- content that parses but is wrong ------------------------------------------------------
def _edit_library(f: object, case: str) -> None:
    policies = f["policies"]  # type: ignore[index]
    if case == "strategies-a-dataset":
        del f["strategies"]  # type: ignore[attr-defined]
        f.create_dataset("strategies", data=np.zeros(3))  # type: ignore[attr-defined]
    elif case == "actions-1-d":
        actions = policies["actions"][()]
        del policies["actions"]
        policies.create_dataset("actions", data=actions.ravel())
    elif case == "wrong-n-states":
        f.attrs["n_states"] = 7  # type: ignore[attr-defined]
    elif case == "action-out-of-range":
        actions = policies["actions"][()]
        actions[0, 0] = 200
        policies["actions"][...] = actions
    elif case == "mixture-cites-missing-policy":
        ids = f["strategies/00000/policy_ids"]  # type: ignore[index]
        ids[0] = 99


@pytest.mark.parametrize(("case", "expect"), [
    ("strategies-a-dataset", "/strategies is missing or not a group"),
    ("actions-1-d", "policies/actions has shape"),
    ("wrong-n-states", "policies/actions has shape"),
    ("action-out-of-range", "actions outside [0, 9)"),
    ("mixture-cites-missing-policy", "cites policies outside"),
])
def test_wrong_library_content_is_refused_never_used_or_resaved(template: Path, tmp_path: Path, case: str,
                                                                   expect: str) -> None:
    store = tmp_path / "store"
    shutil.copytree(template, store)
    with edit_store_file(store / "libraries/g/default.h5") as f:
        _edit_library(f, case)
    before = store_state(store)
    commands = [["learn", "g", "--mu", "0.5,1,1,1,1", "--max-iter", "2"], ["match", "g", "--mu", "1,1,1,1,1"]]
    if case != "action-out-of-range":  # show and list read no model, so cannot know the action count
        commands += [["library", "show", "g"], ["library", "list", "g"]]
    for args in commands:
        outcome = run_cli(args, store)
        assert outcome.exit_code == 2, (args, outcome.stderr)
        assert len(outcome.stderr.splitlines()) == 1 and expect in outcome.stderr, outcome.stderr
    assert store_state(store) == before


@pytest.mark.parametrize("shape", [[15, 0], [0, 5], [7, 5], [25]])
def test_a_model_with_an_impossible_shape_is_refused(template: Path, tmp_path: Path, shape: list[int]) -> None:
    store = tmp_path / "store"
    shutil.copytree(template, store)
    with edit_store_file(store / "mdp/g.h5") as f:
        f["transitions"].attrs["shape"] = np.array(shape, dtype=np.int64)
    for args in (["mdp", "show", "g"], ["mdp", "list"], ["learn", "g", "--mu", "1,1,1,1,1"]):
        outcome = run_cli(args, store)
        assert outcome.exit_code == 2 and len(outcome.stderr.splitlines()) == 1, outcome.stderr
        assert "transitions shape" in outcome.stderr
