"""``irlx learn --learner`` and ``irlx match --learner`` through the CLI, the store's record of each learner,
and bad input refused with exit 2, one line and the store unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from irlx.cli import app
from irlx.store import Store

runner = CliRunner()


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    store = tmp_path / "store"
    for args in (["mdp", "create", "gridworld", "g", "--size", "6", "--seed", "2"],
                 ["demo", "generate", "g", "d", "--experts", "2", "--demos", "20", "--length", "30", "--seed", "4"]):
        result = runner.invoke(app, [*args, "--store", str(store)])
        assert result.exit_code == 0, result.output
    return store


def run(store: Path, *args: str):
    result = runner.invoke(app, [*args, "--store", str(store)])
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result


def run_json(store: Path, *args: str) -> dict:
    return json.loads(run(store, *args, "--json").stdout)


def files(store: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in store.rglob("*") if p.is_file()}


@pytest.mark.parametrize("learner", ["mwal", "lpal"])
def test_a_sup_norm_learner_is_recorded_and_matched_in_its_norm(grid: Path, learner: str) -> None:
    learned = run_json(grid, "learn", "g", "d", "--learner", learner, "--max-iter", "30")
    shown = run_json(grid, "library", "show", "g")
    assert {s["learner"] for s in shown["strategies"]} == {learner}
    mus = np.array([p["mu"] for p in shown["policies"]])
    matched = run_json(grid, "match", "g", "d")  # the recorded learner's norm by default
    l2 = run_json(grid, "match", "g", "d", "--learner", "projection")
    for strategy, again, closest in zip(learned["strategies"], matched["strategies"], l2["strategies"], strict=True):
        assert strategy["learner"] == again["learner"] == learner and closest["learner"] == "projection"
        target = np.array(next(s["expert_mu"] for s in shown["strategies"] if s["name"] == strategy["name"]))
        mixture = np.array(again["lambda"]) @ mus[again["policy_ids"]]
        assert again["error"] == pytest.approx(np.abs(mixture - target).max(), abs=1e-12)  # a sup-norm error
        assert again["error"] == pytest.approx(strategy["error"], abs=1e-9)
        np.testing.assert_allclose(strategy["mu"], mixture, atol=1e-12)  # learn printed the mixture's mu
        # each norm's optimum beats the other's mixture in that norm
        l2_mixture = np.array(closest["lambda"]) @ mus[closest["policy_ids"]]
        assert again["error"] <= np.abs(l2_mixture - target).max() + 1e-9
        assert closest["error"] <= np.linalg.norm(mixture - target) + 1e-9
    if learner == "mwal":
        assert all(s["uniform_error"] >= s["error"] - 1e-12 for s in learned["strategies"])
    library = Store.open(grid).load_library("g", "default")
    assert {s.learner for s in library.strategies} == {learner}


def test_without_transfer_each_learner_keeps_its_own_policies(grid: Path) -> None:
    learned = run_json(grid, "learn", "g", "d", "--learner", "lpal", "--no-transfer")
    assert learned["epsilon"] is None
    first = learned["strategies"][0]["policies_added"]
    second_ids = learned["strategies"][1]["policy_ids"]
    assert min(second_ids) >= first  # the baseline's mixture is over its own policies only
    assert learned["policies"] == sum(s["policies_added"] for s in learned["strategies"])


def test_learning_again_with_another_learner_replaces_the_record(grid: Path) -> None:
    run(grid, "learn", "g", "d", "--max-iter", "10")
    again = run_json(grid, "learn", "g", "d", "--learner", "mwal", "--max-iter", "10")
    assert {s["status"] for s in again["strategies"]} != {"reused"}  # another learner relearns
    shown = run_json(grid, "library", "show", "g")
    assert sorted(s["learner"] for s in shown["strategies"]) == ["mwal", "mwal"]
    reused = run_json(grid, "learn", "g", "d", "--learner", "mwal", "--max-iter", "10")
    assert {s["status"] for s in reused["strategies"]} == {"reused"}


@pytest.mark.parametrize("args", [
    ["learn", "g", "d", "--learner", "maxent"],
    ["learn", "g", "d", "--learner", "mwal", "--step", "hull"],
    ["learn", "g", "d", "--learner", "lpal", "--no-transfer", "--epsilon", "0.2"],
    ["match", "g", "d", "--learner", "maxent"],
])
def test_bad_learner_input_is_one_line_exit_2_and_changes_nothing(grid: Path, args: list[str]) -> None:
    run(grid, "learn", "g", "d", "--max-iter", "5")
    before = files(grid)
    result = runner.invoke(app, [*args, "--store", str(grid)])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("irlx: error:"), result.stderr
    assert files(grid) == before


def test_match_writes_each_mixture_as_one_stationary_policy_with_its_mu(grid: Path, tmp_path: Path) -> None:
    run(grid, "learn", "g", "d", "--learner", "lpal")
    out = tmp_path / "pi.npz"
    matched = run_json(grid, "match", "g", "d", "--stationary", str(out))
    mdp = Store.open(grid).load_model("g")
    P = mdp.transitions.toarray().reshape(mdp.n_actions, mdp.n_states, mdp.n_states)
    with np.load(out) as written:
        assert sorted(written) == sorted(s["name"] for s in matched["strategies"])
        for strategy in matched["strategies"]:
            pi = written[strategy["name"]]
            np.testing.assert_allclose(pi.sum(axis=1), 1.0)
            d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * np.einsum("sa,ast->st", pi, P).T, mdp.alpha)
            np.testing.assert_allclose(mdp.features.T @ d, strategy["mu"], atol=1e-9)


def test_a_stationary_file_of_another_format_is_refused_before_any_work(grid: Path, tmp_path: Path) -> None:
    run(grid, "learn", "g", "d", "--max-iter", "5")
    before = files(grid)
    result = runner.invoke(app, ["match", "g", "d", "--stationary", str(tmp_path / "pi.npy"), "--store", str(grid)])
    assert result.exit_code == 2 and "npz" in result.stderr
    assert files(grid) == before and not (tmp_path / "pi.npy").exists()


def test_a_strategy_of_a_learner_this_irlx_does_not_know_is_refused_naming_the_file(grid: Path) -> None:
    """A newer irlx's learner (say, a soft one) in a library file: refused on load in one line, never misread."""
    from dataclasses import replace

    run(grid, "learn", "g", "d", "--learner", "mwal", "--max-iter", "5")
    store = Store.open(grid)
    library = store.load_library("g", "default")
    store.save_library("g", replace(library, strategies=(replace(library.strategies[0], learner="future"),)))
    result = runner.invoke(app, ["match", "g", "d", "--store", str(grid)])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "'future'" in lines[0] and "default.h5" in lines[0], result.stderr
