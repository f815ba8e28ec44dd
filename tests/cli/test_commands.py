"""The command line through typer's CliRunner: help, happy paths, JSON shapes, and bad input."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.main import get_command
from typer.testing import CliRunner

from irlx.cli import app
from tests.helpers_learn import cli_command, cli_env, run_cli

runner = CliRunner()

SOLVE_KEYS = {"policy", "value", "mu", "mu_bound", "iterations", "seconds"}
LEARN_KEYS = {"mdp", "library", "epsilon", "policies", "seconds", "mu_bound", "strategies"}
LEARN_STRATEGY_KEYS = {"name", "error", "iterations", "solves", "skipped_distance", "skipped_lp", "discarded",
                       "policies_added", "seconds", "mu_bound"}
MATCH_KEYS = {"mdp", "library", "strategies"}
MATCH_STRATEGY_KEYS = {"name", "policy_ids", "lambda", "mu", "error", "empirical_error", "noise_floor"}
MDP_SHOW_KEYS = {"name", "kind", "states", "actions", "features", "gamma", "nnz", "fingerprint", "params"}
EXPECTED_COMMANDS = {
    ("mdp", "create", "gridworld"), ("mdp", "import"), ("mdp", "export"), ("mdp", "list"), ("mdp", "show"),
    ("mdp", "remove"), ("demo", "generate"), ("demo", "import"), ("demo", "list"), ("demo", "show"),
    ("demo", "remove"), ("solve",), ("learn",), ("match",), ("library", "list"), ("library", "show"),
    ("library", "export"), ("library", "remove"),
}


def invoke(*args: str, store: Path | None = None):
    full = list(args) + (["--store", str(store)] if store is not None else [])
    return runner.invoke(app, full)


def ok(*args: str, store: Path):
    result = invoke(*args, store=store)
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result


def ok_json(*args: str, store: Path):
    return json.loads(ok(*args, "--json", store=store).stdout)


def all_commands() -> list[tuple[str, ...]]:
    def walk(command, path):
        yield path
        for name, sub in getattr(command, "commands", {}).items():
            yield from walk(sub, (*path, name))

    return list(walk(get_command(app), ()))


def test_version_is_the_packages() -> None:
    """``irlx --version`` prints the version pyproject.toml declares, and nothing else."""
    import tomllib

    declared = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())["project"]["version"]
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and result.stdout == f"irlx {declared}\n", result.output


def test_every_command_has_help() -> None:
    commands = all_commands()
    assert set(commands) >= EXPECTED_COMMANDS
    for path in commands:
        result = runner.invoke(app, [*path, "--help"])
        assert result.exit_code == 0, path
        assert "Usage" in result.stdout and "--help" in result.stdout, path


@pytest.fixture
def store(tmp_path: Path) -> Path:
    root = tmp_path / "store"
    ok("mdp", "create", "gridworld", "g", "--size", "6", "--features", "3", "--seed", "1", store=root)
    ok("demo", "generate", "g", "d", "--experts", "3", "--demos", "20", "--length", "40", "--seed", "2", store=root)
    return root


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_mdp_commands(store: Path, tmp_path: Path) -> None:
    info = ok_json("mdp", "show", "g", store=store)
    assert set(info) >= MDP_SHOW_KEYS
    assert (info["name"], info["kind"], info["states"], info["actions"], info["features"]) == ("g", "gridworld", 36,
                                                                                                9, 3)
    assert info["gamma"] == 0.9 and info["params"]["size"] == 6
    listed = ok_json("mdp", "list", store=store)
    assert [m["name"] for m in listed] == ["g"]
    assert "g" in ok("mdp", "list", store=store).stdout
    assert info["fingerprint"] in ok("mdp", "show", "g", store=store).stdout
    exported = tmp_path / "g.npz"
    ok("mdp", "export", "g", str(exported), store=store)
    ok("mdp", "import", "g2", str(exported), store=store)
    assert ok_json("mdp", "show", "g2", store=store)["fingerprint"] == info["fingerprint"]
    ok("mdp", "remove", "g2", store=store)
    assert [m["name"] for m in ok_json("mdp", "list", store=store)] == ["g"]


@pytest.mark.parametrize("gamma", ["0.9999999", "0.95", "0.123456789"])
def test_mdp_list_prints_gamma_as_stored(tmp_path: Path, gamma: str) -> None:
    """The table shows the discount the model has: 0.9999999 is not 1, which no model may have."""
    ok("mdp", "create", "gridworld", "g", "--size", "2", "--features", "1", "--gamma", gamma, store=tmp_path)
    row = next(line for line in ok("mdp", "list", store=tmp_path).stdout.splitlines() if line.startswith("g "))
    assert row.split()[5] == gamma, row


def test_demo_commands(store: Path, tmp_path: Path) -> None:
    assert [d["name"] for d in ok_json("demo", "list", store=store)] == ["d"]
    shown = ok_json("demo", "show", "d", store=store)
    assert [s["name"] for s in shown["strategies"]] == ["expert-0", "expert-1", "expert-2"]
    assert all(s["trajectories"] == 20 and len(s["mu"]) == 3 for s in shown["strategies"])
    csv = tmp_path / "demos.csv"
    csv.write_text("strategy,episode,t,state\na,0,0,1\na,0,1,2\nb,0,0,35\nb,1,0,3\nb,1,1,4\n")
    ok("demo", "import", "g", "imported", str(csv), store=store)
    shown = ok_json("demo", "show", "imported", store=store)
    assert [(s["name"], s["trajectories"]) for s in shown["strategies"]] == [("a", 1), ("b", 2)]
    ok("demo", "remove", "imported", store=store)
    assert [d["name"] for d in ok_json("demo", "list", store=store)] == ["d"]


def test_solve_json_and_warm_start_round_trip(store: Path, tmp_path: Path) -> None:
    policy_file = tmp_path / "policy.npy"
    cold = ok_json("solve", "g", "--weights", "0.5,-0.2,0.3", "--out", str(policy_file), store=store)
    assert set(cold) >= SOLVE_KEYS
    assert len(cold["policy"]) == 36 and len(cold["mu"]) == 3
    assert 0.0 <= cold["mu_bound"] <= 1e-10  # mu's certified relative error (docs/planning.md)
    np.testing.assert_array_equal(np.load(policy_file), cold["policy"])
    assert cold["value"] == pytest.approx(np.dot([0.5, -0.2, 0.3], cold["mu"]), abs=1e-10)
    warm = ok_json("solve", "g", "--weights", "0.5,-0.2,0.3", "--start", str(policy_file), store=store)
    assert warm["policy"] == cold["policy"] and warm["value"] == pytest.approx(cold["value"], abs=1e-12)
    assert warm["iterations"] == 1 <= cold["iterations"]  # started at the optimum: one backup confirms it
    human = ok("solve", "g", "--weights", "0.5,-0.2,0.3", store=store).stdout
    assert "value" in human


def test_learn_match_and_library_commands(store: Path, tmp_path: Path) -> None:
    learned = ok_json("learn", "g", "d", "--epsilon", "0.1", "--max-iter", "20", store=store)
    assert set(learned) >= LEARN_KEYS
    assert (learned["mdp"], learned["library"], learned["epsilon"]) == ("g", "default", 0.1)
    assert [s["name"] for s in learned["strategies"]] == ["expert-0", "expert-1", "expert-2"]
    for s in learned["strategies"]:
        assert set(s) >= LEARN_STRATEGY_KEYS
        assert s["solves"] == s["policies_added"] + s["discarded"]
        assert s["iterations"] == s["solves"] + s["skipped_distance"] + s["skipped_lp"]
    assert learned["policies"] == sum(s["policies_added"] for s in learned["strategies"])
    assert 0.0 < learned["mu_bound"] == max(s["mu_bound"] for s in learned["strategies"]) <= 1e-10

    mus = {s["name"]: s["mu"] for s in ok_json("demo", "show", "d", store=store)["strategies"]}
    matched = ok_json("match", "g", "d", store=store)
    assert set(matched) >= MATCH_KEYS
    for s, learned_s in zip(matched["strategies"], learned["strategies"], strict=True):
        assert set(s) >= MATCH_STRATEGY_KEYS
        assert s["empirical_error"] is None
        assert sum(s["lambda"]) == pytest.approx(1.0)
        assert s["error"] == pytest.approx(np.linalg.norm(np.subtract(s["mu"], mus[s["name"]])), abs=1e-9)
        assert s["error"] == pytest.approx(learned_s["error"], abs=1e-6)
    by_mu = ok_json("match", "g", "--mu", ",".join(map(repr, mus["expert-1"])), store=store)
    assert by_mu["strategies"][0]["error"] == pytest.approx(matched["strategies"][1]["error"], abs=1e-9)
    assert "library default of g" in ok("match", "g", "d", store=store).stdout

    assert ok_json("library", "list", "g", store=store) == [{"name": "default", "policies": learned["policies"],
                                                             "strategies": 3}]
    shown = ok_json("library", "show", "g", store=store)
    assert len(shown["policies"]) == learned["policies"]
    assert {s["name"] for s in shown["strategies"]} == {"expert-0", "expert-1", "expert-2"}
    exported = tmp_path / "library.npz"
    ok("library", "export", "g", str(exported), store=store)
    with np.load(exported) as data:
        T = learned["policies"]
        assert data["policies"].shape == (T, 36) and data["policies"].dtype.kind in "iu"
        assert data["weights"].shape == (T, 3) and data["mu"].shape == (T, 3)
        np.testing.assert_array_equal(data["weights"], [p["weight"] for p in shown["policies"]])
        np.testing.assert_array_equal(data["mu"], [p["mu"] for p in shown["policies"]])
    assert "default" in ok("library", "list", "g", store=store).stdout
    ok("library", "show", "g", store=store)
    ok("library", "remove", "g", "default", store=store)
    assert ok_json("library", "list", "g", store=store) == []
    ok("mdp", "remove", "g", store=store)


def test_learn_human_output_and_no_transfer(store: Path) -> None:
    result = ok("learn", "g", "d", "--no-transfer", "--max-iter", "5", "--library", "base", store=store)
    stored = ok_json("library", "list", "g", store=store)[0]["policies"]
    assert f"library base of g: {stored} policies" in result.stdout
    assert f"added {stored} policies" in result.stdout
    learned = ok_json("learn", "g", "d", "--no-transfer", "--max-iter", "5", "--library", "base2", store=store)
    assert learned["epsilon"] is None
    assert all(s["solves"] == s["policies_added"] == s["iterations"] for s in learned["strategies"])


def test_store_from_environment_variable(store: Path) -> None:
    result = runner.invoke(app, ["mdp", "list", "--json"], env={"IRLX_STORE": str(store)})
    assert result.exit_code == 0
    assert [m["name"] for m in json.loads(result.stdout)] == ["g"]


# ---- bad input ---------------------------------------------------------------------------------
def assert_clean_error(result, *words: str) -> None:
    """Exit 2, one line on stderr starting ``irlx: error:``, no traceback, nothing on stdout."""
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("irlx: error:"), lines[0]
    assert "Traceback" not in result.output
    assert result.stdout == ""
    assert result.exception is None or isinstance(result.exception, SystemExit)
    for word in words:
        assert word in lines[0], (word, lines[0])


def model_npz(path: Path, *, row_scale: float = 1.0, phi_high: float = 1.0) -> Path:
    P = np.full((2, 3, 3), 1.0 / 3.0)
    P[1, 0] *= row_scale
    phi = np.array([[0.0, 0.5], [1.0, 0.2], [0.3, phi_high]])
    np.savez(path, P=P, phi=phi, alpha=np.full(3, 1 / 3), gamma=0.9)
    return path


def test_bad_model_files(store: Path, tmp_path: Path) -> None:
    before = snapshot(store)
    bad_rows = model_npz(tmp_path / "rows.npz", row_scale=0.9)
    assert_clean_error(invoke("mdp", "import", "m", str(bad_rows), store=store), "sum to 1", "rows.npz")
    bad_phi = model_npz(tmp_path / "phi.npz", phi_high=1.5)
    assert_clean_error(invoke("mdp", "import", "m", str(bad_phi), store=store), "[0, 1]", "phi.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file")
    assert_clean_error(invoke("mdp", "import", "m", str(corrupt), store=store), "corrupt.npz")
    assert snapshot(store) == before
    ok("mdp", "import", "m", str(model_npz(tmp_path / "good.npz")), store=store)  # the same file, fixed, imports


def test_bad_demo_csv(store: Path, tmp_path: Path) -> None:
    before = snapshot(store)
    csv = tmp_path / "demos.csv"
    csv.write_text("strategy,episode,t,state\na,0,0,1\na,0,1,36\n")
    assert_clean_error(invoke("demo", "import", "g", "bad", str(csv), store=store), "state 36", "demos.csv")
    assert_clean_error(invoke("learn", "g", str(csv), store=store), "state 36")
    assert snapshot(store) == before


def test_unknown_names(store: Path) -> None:
    before = snapshot(store)
    assert_clean_error(invoke("mdp", "show", "nope", store=store), "nope")
    assert_clean_error(invoke("demo", "show", "nope", store=store), "nope")
    assert_clean_error(invoke("learn", "nope", "--mu", "1,2,3", store=store), "nope")
    assert_clean_error(invoke("learn", "g", "nope", store=store), "nope")
    assert_clean_error(invoke("match", "g", "--mu", "1,2,3", "--library", "nope", store=store), "nope")
    assert_clean_error(invoke("library", "show", "g", "--library", "nope", store=store), "nope")
    assert_clean_error(invoke("library", "remove", "g", "nope", store=store), "nope")
    assert_clean_error(invoke("solve", "nope", "--weights", "1,2,3", store=store), "nope")
    assert snapshot(store) == before


def test_wrong_vector_lengths(store: Path) -> None:
    before = snapshot(store)
    assert_clean_error(invoke("learn", "g", "--mu", "1,2", store=store), "3")
    assert_clean_error(invoke("learn", "g", "--mu", "1,x,2", store=store), "--mu")
    assert_clean_error(invoke("solve", "g", "--weights", "1,2", store=store), "3")
    assert_clean_error(invoke("learn", "g", store=store), "--mu")  # nothing to learn
    assert snapshot(store) == before


def test_library_refuses_a_model_with_another_fingerprint(store: Path) -> None:
    ok("learn", "g", "--mu", "1,1,1", "--max-iter", "3", store=store)
    # a library file of another model brought under g's name (copied from another store, say)
    ok("mdp", "create", "gridworld", "h", "--size", "6", "--features", "3", "--seed", "9", store=store)
    ok("learn", "h", "--mu", "1,1,1", "--max-iter", "3", store=store)
    shutil.copyfile(store / "libraries" / "h" / "default.h5", store / "libraries" / "g" / "default.h5")
    before = snapshot(store)
    assert_clean_error(invoke("match", "g", "--mu", "1,1,1", store=store), "belongs to model")
    assert_clean_error(invoke("learn", "g", "--mu", "1,1,2", store=store), "belongs to model")
    assert snapshot(store) == before


def test_force_never_orphans_a_library(tmp_path: Path) -> None:
    """Replacing a model by a different one under --force is refused while libraries were learned on it."""
    store = ["--store", str(tmp_path)]
    assert runner.invoke(app, ["mdp", "create", "gridworld", "g", "--size", "6", *store]).exit_code == 0
    assert runner.invoke(app, ["learn", "g", "--mu", "1,2,3,4,5", "--max-iter", "3", *store]).exit_code == 0
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    refused = runner.invoke(app, ["mdp", "create", "gridworld", "g", "--size", "6", "--seed", "9", "--force", *store])
    assert refused.exit_code == 2
    assert "orphan" in refused.stderr
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    # the same model again (same fingerprint) is harmless
    assert runner.invoke(app, ["mdp", "create", "gridworld", "g", "--size", "6", "--force", *store]).exit_code == 0


# ---- what a user reads first: help and tables ----------------------------------------------
def test_help_shows_types_as_click_does() -> None:
    """No ``<bool>`` on flags, no ``<int>``-style types: INTEGER, FLOAT, TEXT, PATH on values, nothing on flags."""
    for path in all_commands():
        text = runner.invoke(app, [*path, "--help"]).stdout
        assert not re.search(r"<(bool|int|float|str|path|list\[str\])>", text), (path, text)
        for line in text.splitlines():
            if re.search(r"--(help|json|force|no-transfer|relearn|hole-experts|fast)\b", line):
                assert not re.search(r"BOOLEAN|<bool>", line), (path, line)
    learn = runner.invoke(app, ["learn", "--help"]).stdout
    assert re.search(r"--max-iter\s+INTEGER", learn) and re.search(r"--epsilon\s+FLOAT", learn)
    assert re.search(r"--store\s+PATH", learn) and re.search(r"--mu\s+TEXT", learn)
    assert re.search(r"--step\s+\[segment\|hull\]", learn)
    # help text is shown as written, not read as rich markup ("[fast]" is no style)
    assert "small [fast] preset" in runner.invoke(app, ["experiment", "run", "--help"]).stdout


def wide_run(args: list[str], store: Path) -> str:
    """The command's table as an 80-column terminal shows it."""
    result = subprocess.run(cli_command(args, store), env={**cli_env(), "COLUMNS": "80"}, capture_output=True,
                            text=True, timeout=300, check=True)
    lines = result.stdout.splitlines()
    assert all(len(line) <= 80 for line in lines), result.stdout
    assert "…" not in result.stdout, result.stdout
    return result.stdout


def test_result_tables_fit_80_columns(tmp_path: Path) -> None:
    """Names, statuses and numbers appear whole, as the JSON of the same run gives them."""
    stores = {kind: tmp_path / kind for kind in ("json", "table")}
    mu = "9.1,8.2,9.3,8.4,9.5"
    for root in stores.values():
        ok("mdp", "create", "gridworld", "g", "--size", "8", "--seed", "1", store=root)
        ok("demo", "generate", "g", "d", "--experts", "3", "--demos", "10", "--length", "30", "--seed", "2",
           store=root)
    learned = [ok_json("learn", "g", "d", "--max-iter", "40", store=stores["json"]),
               ok_json("learn", "g", "--mu", mu, "--max-iter", "3", store=stores["json"])]
    tables = [wide_run(["learn", "g", "d", "--max-iter", "40"], stores["table"]),
              wide_run(["learn", "g", "--mu", mu, "--max-iter", "3"], stores["table"])]
    for doc, text in zip(learned, tables, strict=True):
        for s in doc["strategies"]:
            row = next(line for line in text.splitlines() if line.startswith(s["name"] + " "))
            cells = row.split()
            assert cells[:3] == [s["name"], s["status"], f"{s['error']:.4g}"], row
            assert [int(c) for c in cells[3:]] == [s[k] for k in ("iterations", "solves", "skipped_distance",
                                                                   "skipped_lp", "discarded", "policies_added")]
    matched = ok_json("match", "g", "d", store=stores["json"])
    text = wide_run(["match", "g", "d"], stores["table"])
    for s in matched["strategies"]:
        row = next(line for line in text.splitlines() if line.startswith(s["name"] + " "))
        assert f" {s['error']:.4g} " in row + " ", row
    for args in (["mdp", "list"], ["mdp", "show", "g"], ["demo", "list"], ["demo", "show", "d"],
                 ["library", "list", "g"], ["library", "show", "g"]):
        wide_run(args, stores["table"])


@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_a_reader_that_goes_away_ends_the_command_quietly_with_sigpipes_status(tmp_path: Path, json_flag) -> None:
    """``irlx mdp list | head -1`` where head has gone: status 141 (128 + SIGPIPE), no traceback, not 1 (a bug)."""
    run_cli(["mdp", "create", "gridworld", "g", "--size", "3"], tmp_path)
    reader, writer = os.pipe()
    os.close(reader)  # the reader has gone before irlx writes its first line
    try:
        done = subprocess.run(cli_command(["mdp", "list", *json_flag], tmp_path), env=cli_env(), stdout=writer,
                              stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(writer)
    assert done.returncode == 141, done.stderr
    assert done.stderr == ""
