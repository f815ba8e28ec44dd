"""Messages a person reads, waiting, interrupts and leftovers (issue 16's last classes).

BOMs in CSV files are accepted; tiny rewards stop the solver as quickly as unit ones; JSON
never holds Infinity or NaN; a solver failure is named in words; a held lock is announced
after a second and ``--wait`` gives up with exit status 4; Ctrl-C ends with one line and
exit 130, the store unchanged; a killed writer's temporaries go with the next write of
their folder, whatever the folder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from irlx import api
from irlx.cli import app
from irlx.envs.gridworld import gridworld
from irlx.errors import SolverError
from irlx.hull import closest_point
from irlx.store import Store
from tests.helpers_reliability import (
    REPO_ROOT,
    CliOutcome,
    cli_command,
    cli_env,
    edit_store_file,
    run_cli,
    run_subprocess,
    store_state,
)


@pytest.fixture
def store(tmp_path: Path) -> Store:
    root = Store.open(tmp_path / "store")
    root.save_model("g", gridworld(5, n_features=5, seed=0))
    return root


def test_a_csv_with_a_byte_order_mark_imports(store: Store, tmp_path: Path) -> None:
    csv = tmp_path / "bom.csv"
    csv.write_bytes("\ufeffstrategy,episode,t,state\na,0,0,0\na,0,1,1\n".encode())
    outcome = run_cli(["demo", "import", "g", "d", csv], store.root)
    assert outcome.exit_code == 0, outcome.stderr
    demos, _ = store.load_demos("d")
    assert demos.labels == ("a",)


def test_tiny_weights_stop_as_quickly_as_unit_weights(store: Store) -> None:
    unit = api.solve(store, "g", [1.0, 0, 0, 0, 0])
    tiny = api.solve(store, "g", [1e-300, 0, 0, 0, 0])
    np.testing.assert_array_equal(tiny.policy, unit.policy)  # the optimal policy does not depend on the scale
    assert tiny.iterations == unit.iterations
    np.testing.assert_allclose(tiny.value, 1e-300 * unit.value, rtol=1e-12)
    np.testing.assert_array_equal(tiny.mu, unit.mu)


def test_json_never_holds_infinity_or_nan(store: Store) -> None:
    assert run_cli(["learn", "g", "--mu", "1,1,1,1,1"], store.root).exit_code == 0
    with edit_store_file(store.library_path("g", "default")) as f:
        f["strategies/00000"].attrs["error"] = np.inf
    shown = run_cli(["library", "show", "g", "--json"], store.root)
    assert shown.exit_code == 0, shown.stderr

    def refuse(constant: str) -> None:
        raise AssertionError(f"{constant} in JSON output")

    document = json.loads(shown.stdout, parse_constant=refuse)
    assert document["strategies"][0]["error"] is None


def test_a_hull_solver_failure_is_named_in_words(monkeypatch: pytest.MonkeyPatch) -> None:
    import qpsolvers

    import irlx.hull

    def failing(problem: object, **kwargs: object) -> qpsolvers.Solution:
        import piqp

        solution = qpsolvers.Solution(problem)
        info = piqp.SparseSolver().result.info if hasattr(piqp, "SparseSolver") else None
        solution.found, solution.extras = False, {"info": info}
        return solution

    monkeypatch.setattr(irlx.hull.qpsolvers, "solve_problem", failing)
    with pytest.raises(SolverError) as failed:
        closest_point(np.array([[0.0, 1.0], [1.0, 0.0], [1.0, 1.0]]), np.array([0.2, 0.3]))
    message = str(failed.value)
    assert message.startswith("hull QP (eq. 2) failed in PIQP: ") and "object at 0x" not in message
    assert "feature expectations up to 1" in message


def test_waiting_on_a_held_lock_says_so_and_wait_gives_up(store: Store) -> None:
    with store.locked_library("g", "default"):
        started = time.monotonic()
        done = subprocess.run(cli_command(["learn", "g", "--mu", "1,1,1,1,1", "--wait", "2"], store.root),
                              env=cli_env(), capture_output=True, text=True, timeout=120, check=False)
        waited = time.monotonic() - started
    lines = done.stderr.splitlines()
    assert done.returncode == 4, done.stderr
    assert lines[0] == "irlx: waiting for library 'default' of model 'g': another irlx process is using it" \
                       " (giving up after 2 s)"
    assert lines[1].startswith("irlx: error: gave up after 2 s waiting for library 'default' of model 'g'")
    assert len(lines) == 2 and waited >= 2


def test_ctrl_c_ends_with_one_line_and_the_store_unchanged(store: Store) -> None:
    """Interrupted while it waits for a library another process holds: one line, exit 130, nothing written."""
    with store.locked_library("g", "default"):
        before = store_state(store.root)
        # a child of a background job inherits SIGINT ignored, and Python then never turns it into
        # KeyboardInterrupt: give the command the disposition a terminal's foreground job has
        child = subprocess.Popen(cli_command(["learn", "g", "--mu", "1,1,1,1,1"], store.root), env=cli_env(),
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                 preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        assert child.stderr is not None
        waiting = child.stderr.readline()  # its learning is done: it waits to merge
        time.sleep(0.2)
        child.send_signal(signal.SIGINT)
        try:
            _, rest = child.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            child.kill()
            raise
        after = store_state(store.root)
    assert waiting.startswith("irlx: waiting for library 'default' of model 'g'")
    assert child.returncode == 130, (waiting, rest)
    assert rest.splitlines() == ["irlx: interrupted before writing: the store is unchanged"], (waiting, rest)
    assert after == before


def _dead_pid() -> int:
    child = subprocess.Popen(["true"])
    child.wait()
    return child.pid


def test_temporaries_of_every_kind_go_with_the_next_write_of_their_folder(store: Store) -> None:
    dead, live = _dead_pid(), os.getppid()
    stale = [store.root / "mdp" / f".h.h5.{dead}.1.tmp", store.root / "demos" / f".d.h5.{dead}.2.tmp"]
    alive = store.root / "mdp" / f".k.h5.{live}.3.tmp"  # a writer still running: left alone
    (store.root / "demos").mkdir()
    for path in [*stale, alive]:
        path.write_bytes(b"\0" * 100)
    assert run_cli(["mdp", "create", "gridworld", "h2", "--size", "3"], store.root).exit_code == 0
    assert not stale[0].exists() and stale[1].exists() and alive.exists()
    assert run_cli(["demo", "generate", "g", "d2", "--experts", "1", "--demos", "1", "--length", "3"],
                   store.root).exit_code == 0
    assert not stale[1].exists()


# ---- issue 25, item 6: one clear line naming the file or the value -------------------------------
@pytest.mark.parametrize(("args", "what"), [
    (["demo", "import", "g", "d", "{tmp}/nowhere.csv"], "nowhere.csv"),
    (["learn", "g", "{tmp}/nowhere.csv"], "nowhere.csv"),
    (["solve", "g", "-w", "1,0,0,0,0", "--start", "{tmp}/nowhere.npy"], "nowhere.npy"),
    (["experiment", "run", "{tmp}/nowhere.toml"], "nowhere.toml"),
], ids=["demo-import", "learn", "solve-start", "experiment"])
def test_a_missing_input_file_is_named_once(store: Store, tmp_path: Path, args: list[str], what: str) -> None:
    outcome = _run([a.format(tmp=tmp_path) for a in args], store)
    assert outcome.exit_code == 2
    assert outcome.stderr.splitlines() == [f"irlx: error: {tmp_path / what}: no such file"]


def _run(args: list[str], store: Store) -> Any:
    """The command through the CLI, with ``--store`` where it takes one (``experiment run`` has none)."""
    if args[0] == "experiment":
        return CliRunner().invoke(app, args)
    return run_cli(args, store.root)


@pytest.mark.parametrize(("args", "what"), [
    (["demo", "import", "g", "d", "{tmp}/folder.csv"], "a demo CSV"),
    (["learn", "g", "{tmp}/folder.csv"], "a demo CSV"),
    (["experiment", "run", "{tmp}/folder.csv"], "an experiment file"),
], ids=["demo-import", "learn", "experiment"])
def test_a_folder_given_as_an_input_file_is_bad_input(store: Store, tmp_path: Path, args: list[str],
                                                      what: str) -> None:
    """Exit 2, as docs/cli.md states it: a folder named where a file is wanted is the argument's fault."""
    (tmp_path / "folder.csv").mkdir()
    outcome = _run([a.format(tmp=tmp_path) for a in args], store)
    assert outcome.exit_code == 2
    assert outcome.stderr.splitlines() == [f"irlx: error: {tmp_path / 'folder.csv'}: a folder, not {what}"]
    statuses = (REPO_ROOT / "docs" / "cli.md").read_text().split("## Exit statuses")[1]
    row = next(line for line in statuses.splitlines() if line.startswith("| 2 |"))
    assert "a folder given where a file is wanted" in row


def test_a_csv_with_lone_carriage_returns_imports_as_with_newlines(store: Store, tmp_path: Path) -> None:
    rows = ["strategy,episode,t,state", "a,0,0,0", "a,0,1,1", "b,3,0,4", "b,3,1,3"]
    for name, end in (("lf", "\n"), ("cr", "\r")):
        (tmp_path / f"{name}.csv").write_bytes(end.join(rows).encode() + end.encode())
        outcome = run_cli(["demo", "import", "g", name, tmp_path / f"{name}.csv"], store.root)
        assert outcome.exit_code == 0, outcome.stderr
    (lf, _), (cr, _) = store.load_demos("lf"), store.load_demos("cr")
    assert cr.labels == lf.labels == ("a", "b")
    np.testing.assert_array_equal(cr.trajectories, lf.trajectories)


def test_a_file_not_in_utf8_is_named_in_one_line(store: Store, tmp_path: Path) -> None:
    (tmp_path / "latin.csv").write_bytes(b"strategy,episode,t,state\n\xe9,0,0,0\n")
    outcome = run_cli(["demo", "import", "g", "d", tmp_path / "latin.csv"], store.root)
    assert outcome.exit_code == 2
    assert outcome.stderr.splitlines() == [
        f"irlx: error: {tmp_path / 'latin.csv'}: not UTF-8 text (byte 0xe9 at offset 25), so not a demo CSV"]


def test_an_attribute_that_is_not_an_integer_says_so_without_a_bound(store: Store) -> None:
    path = store.model_path("g")
    with edit_store_file(path) as f:
        f.attrs["irlx_format"] = "two"
    outcome = run_cli(["mdp", "show", "g"], store.root)
    assert outcome.exit_code == 2
    assert outcome.stderr.splitlines() == [
        f"irlx: error: {path}: attribute irlx_format of / is missing or not an integer (file damaged or not written"
        " by irlx)"]


@pytest.mark.parametrize(("args", "what"), [
    (["demo", "import", "g", "d", "{tmp}/pipe.csv"], "a demo CSV"),
    (["mdp", "import", "m", "{tmp}/pipe.h5"], "a model file"),
    (["mdp", "import", "m", "{tmp}/zero.h5"], "a model file"),
    (["solve", "g", "-w", "1,0,0,0,0", "--start", "{tmp}/pipe.npy"], "a policy (.npy of actions)"),
    (["experiment", "run", "{tmp}/pipe.toml"], "an experiment file"),
], ids=["csv-pipe", "h5-pipe", "h5-device", "start-pipe", "experiment-pipe"])
def test_a_pipe_or_a_device_given_as_a_file_is_refused_without_reading(store: Store, tmp_path: Path,
                                                                       args: list[str], what: str) -> None:
    """A pipe's open would block for ever and /dev/zero never ends: refused from the path's type, in one line."""
    for name in ("pipe.csv", "pipe.h5", "pipe.npy", "pipe.toml"):
        os.mkfifo(tmp_path / name)
    (tmp_path / "zero.h5").symlink_to("/dev/zero")
    args = [a.format(tmp=tmp_path) for a in args]
    if args[0] == "experiment":  # it takes no --store
        done = subprocess.run(cli_command(args, store.root)[:-2], env=cli_env(), capture_output=True, text=True,
                              timeout=60, check=False)
        outcome = CliOutcome(done.returncode, done.stdout, done.stderr)
    else:
        outcome = run_subprocess(args, store.root, timeout=60)
    name = Path(args[-1]).name
    assert outcome.exit_code == 2
    assert outcome.stderr.splitlines() == [
        f"irlx: error: {tmp_path / name}: not a regular file (a device, a pipe or a socket), so not {what}"]
