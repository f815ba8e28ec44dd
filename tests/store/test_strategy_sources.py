"""Strategies are ``(source, name)``: demo sets that share labels never overwrite each other's records.

Two demo sets generated with the same ``--experts`` are both labelled ``expert-0..``; a
library learned from both keeps one record per demo set, relearning from the same demo set
still replaces its own record, and a name that several sources share is refused with the
``SOURCE/NAME`` forms that name each one.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from irlx.cli import app
from irlx.errors import AmbiguousNameError
from irlx.library import MU_SOURCE, Expert, LearnedStrategy, Library, StrategyKey
from tests.conftest import random_mdp
from tests.helpers_reliability import edit_store_file

runner = CliRunner()
LABELS = ["expert-0", "expert-1", "expert-2"]


def invoke(store: Path, *args: str):
    return runner.invoke(app, [*args, "--store", str(store)])


def ok(store: Path, *args: str) -> str:
    result = invoke(store, *args)
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result.stdout


def recorded(store: Path) -> dict[tuple[str | None, str], list[float]]:
    shown = json.loads(ok(store, "library", "show", "g", "--json"))
    keys = [(s["source"], s["name"]) for s in shown["strategies"]]
    assert len(keys) == len(set(keys)), keys
    return {(s["source"], s["name"]): s["expert_mu"] for s in shown["strategies"]}


@pytest.fixture
def store(tmp_path: Path) -> Path:
    """Two demo sets of one model, both labelled expert-0..2, learned into one library."""
    root = tmp_path / "store"
    ok(root, "mdp", "create", "gridworld", "g", "--size", "6", "--features", "3", "--seed", "1")
    ok(root, "demo", "generate", "g", "a", "--experts", "3", "--demos", "10", "--length", "20")
    ok(root, "demo", "generate", "g", "b", "--experts", "3", "--demos", "10", "--length", "20", "--seed", "1")
    for demos in ("a", "b"):
        ok(root, "learn", "g", demos, "--max-iter", "5")
    return root


def demo_mus(store: Path, demos: str) -> dict[str, list[float]]:
    return {s["name"]: s["mu"] for s in json.loads(ok(store, "demo", "show", demos, "--json"))["strategies"]}


def test_demo_sets_sharing_labels_keep_both_records(store: Path) -> None:
    records = recorded(store)
    assert set(records) == {(demos, label) for demos in ("a", "b") for label in LABELS}
    for demos in ("a", "b"):
        for label, mu in demo_mus(store, demos).items():
            np.testing.assert_array_equal(records[demos, label], mu)
    assert records["a", "expert-0"] != records["b", "expert-0"]
    table = ok(store, "library", "show", "g")
    assert "source" in table and table.count("expert-0") >= 2


def test_relearning_from_the_same_source_replaces_only_its_own_records(store: Path) -> None:
    before = recorded(store)
    again = json.loads(ok(store, "learn", "g", "a", "--json"))
    assert again["added_ids"] == [] and {s["status"] for s in again["strategies"]} == {"reused"}
    assert {s["source"] for s in again["strategies"]} == {"a"}
    relearned = json.loads(ok(store, "learn", "g", "a", "--relearn", "--max-iter", "3", "--json"))
    assert all(s["status"] != "reused" for s in relearned["strategies"])
    assert recorded(store) == before  # one record per (source, label): a's replaced, b's untouched


def test_an_ambiguous_strategy_name_is_refused_and_the_qualified_form_works(store: Path, tmp_path: Path) -> None:
    picture = tmp_path / "play.png"
    refused = invoke(store, "render", "g", str(picture), "--library", "default", "--strategy", "expert-1")
    assert refused.exit_code == 2 and not picture.exists()
    message = refused.stderr.strip()
    assert "\n" not in message and "Traceback" not in message
    assert "'expert-1'" in message and "demo set 'a'" in message and "demo set 'b'" in message
    assert "a/expert-1" in message and "b/expert-1" in message
    for qualified in ("a/expert-1", "b/expert-1"):
        assert f"wrote {picture}" in ok(store, "render", "g", str(picture), "--library", "default",
                                        "--strategy", qualified)
    assert "SOURCE/NAME" in runner.invoke(app, ["render", "--help"]).stdout


def test_a_mu_strategy_is_recorded_with_its_own_source(store: Path) -> None:
    learned = json.loads(ok(store, "learn", "g", "--mu", "3,4,5", "--max-iter", "3", "--json"))
    name = learned["strategies"][0]["name"]
    assert learned["strategies"][0]["source"] == MU_SOURCE
    assert (MU_SOURCE, name) in recorded(store)
    matched = json.loads(ok(store, "match", "g", "b", "--json"))
    assert {s["source"] for s in matched["strategies"]} == {"b"}


def test_a_demo_csv_is_its_own_source(store: Path, tmp_path: Path) -> None:
    rows = ["strategy,episode,t,state"] + [f"expert-0,{e},{t},{(e + t) % 36}" for e in range(3) for t in range(6)]
    csv = tmp_path / "mine.csv"
    csv.write_text("\n".join(rows) + "\n")
    ok(store, "learn", "g", str(csv), "--max-iter", "3")
    records = recorded(store)
    assert (str(csv.resolve()), "expert-0") in records and ("a", "expert-0") in records


# ---- the library's rules, without the CLI ------------------------------------------------
def learned(name: str, source: str | None, mu: list[float], error: float = 0.5) -> LearnedStrategy:
    return LearnedStrategy(StrategyKey(source, name), np.array(mu), np.array([0]), np.array([1.0]), error, 0.1, 0.0)


@pytest.fixture
def empty() -> Library:
    return Library.empty("lib", random_mdp(0))


def test_with_strategies_replaces_the_same_source_and_keeps_others(empty: Library) -> None:
    lib = empty.with_strategies((learned("e", "a", [1, 0, 0]), learned("e", "b", [0, 1, 0])))
    assert [tuple(s.key) for s in lib.strategies] == [("a", "e"), ("b", "e")]
    lib = lib.with_strategies((learned("e", "a", [0, 0, 1], error=0.1),))
    assert [(s.key.source, s.error) for s in lib.strategies] == [("b", 0.5), ("a", 0.1)]


def test_a_record_without_source_is_replaced_only_by_the_same_expert(empty: Library) -> None:
    old = empty.with_strategies((learned("e", None, [1, 0, 0]),))
    other = old.with_strategies((learned("e", "b", [0, 1, 0]),))
    assert [tuple(s.key) for s in other.strategies] == [(None, "e"), ("b", "e")]
    same = old.with_strategies((learned("e", "a", [1, 0, 0]),))
    assert [tuple(s.key) for s in same.strategies] == [("a", "e")]
    # and a record given without a source keeps the source of the one it replaces
    kept = same.with_strategies((learned("e", None, [1, 0, 0], error=0.2),))
    assert [(s.key.source, s.error) for s in kept.strategies] == [("a", 0.2)]


def test_strategy_lookup_by_name_or_source_slash_name(empty: Library) -> None:
    lib = empty.with_strategies((learned("e", "a", [1, 0, 0]), learned("e", None, [0, 1, 0]),
                                 learned("f", MU_SOURCE, [0, 0, 1])))
    assert lib.strategy("f") is lib.strategies[2] and lib.strategy("--mu/f") is lib.strategies[2]
    assert lib.strategy("a/e") is lib.strategies[0] and lib.strategy("/e") is lib.strategies[1]
    assert lib.strategy("b/e") is None and lib.strategy("g") is None
    with pytest.raises(AmbiguousNameError, match=r"2 strategies named 'e' .*demo set 'a', no recorded source.*a/e, /e"):
        lib.strategy("e")


def test_the_learner_sees_only_the_records_of_its_own_sources(empty: Library) -> None:
    lib = empty.with_strategies((learned("e", "a", [1, 0, 0]), learned("e", "b", [0, 1, 0]),
                                 learned("e", None, [0, 0, 1])))
    assert lib.learned(Expert(StrategyKey("b", "e"), np.array([0.0, 1.0, 0.0]))) is lib.strategies[1]
    # another source's expert of the same mu is not theirs; a record without source is, for the same mu alone
    assert lib.learned(Expert(StrategyKey("b", "e"), np.array([1.0, 0.0, 0.0]))) is lib.strategies[1]
    assert lib.learned(Expert(StrategyKey("c", "e"), np.array([0.0, 0.0, 1.0]))) is lib.strategies[2]
    assert lib.learned(Expert(StrategyKey("c", "e"), np.array([0.0, 1.0, 0.0]))) is None
    assert lib.learned(Expert(StrategyKey("a", "f"), np.array([1.0, 0.0, 0.0]))) is None


def test_each_policy_records_the_source_that_added_it(tmp_path: Path) -> None:
    # two demo sets share their labels; the baseline keeps every policy it computes, so each set adds
    # policies under the same strategy names, and each policy keeps the demo set it was learned from
    root = tmp_path / "store"
    ok(root, "mdp", "create", "gridworld", "g", "--size", "5", "--features", "3")
    expected = []
    for demos, seed in (("a", "0"), ("b", "1")):
        ok(root, "demo", "generate", "g", demos, "--experts", "2", "--demos", "5", "--length", "10", "--seed", seed)
        learned = json.loads(ok(root, "learn", "g", demos, "--max-iter", "3", "--no-transfer", "--json"))
        expected += [(demos, s["name"]) for s in learned["strategies"] for _ in range(s["policies_added"])]
    shown = json.loads(ok(root, "library", "show", "g", "--json"))
    pairs = [(p["source"], p["strategy"]) for p in shown["policies"]]
    assert {name for _, name in expected} == {"expert-0", "expert-1"} and len(expected) >= 4
    assert pairs == expected
    table = ok(root, "library", "show", "g")
    assert "a/expert-0" in table and "b/expert-1" in table


def test_a_library_without_policy_sources_loads_and_grows(tmp_path: Path) -> None:
    # files written before per-policy sources have no origin_source dataset: unknown, shown by name alone

    root = tmp_path / "store"
    ok(root, "mdp", "create", "gridworld", "g", "--size", "5", "--features", "3")
    ok(root, "demo", "generate", "g", "a", "--experts", "2", "--demos", "5", "--length", "10")
    ok(root, "learn", "g", "a", "--max-iter", "3")
    from irlx.store import Store

    with edit_store_file(Store.open(root).library_path("g", "default")) as f:
        del f["policies"]["origin_source"]
    before = json.loads(ok(root, "library", "show", "g", "--json"))["policies"]
    assert before and all(p["source"] is None for p in before)
    ok(root, "demo", "generate", "g", "b", "--experts", "2", "--demos", "5", "--length", "10", "--seed", "3")
    ok(root, "learn", "g", "b", "--max-iter", "3", "--no-transfer")  # the baseline keeps what it computes
    after = json.loads(ok(root, "library", "show", "g", "--json"))["policies"]
    assert [p["source"] for p in after[: len(before)]] == [None] * len(before)
    assert len(after) > len(before) and all(p["source"] == "b" for p in after[len(before):])


def test_a_stored_set_named_like_a_csv_is_the_stored_set_and_a_file_beside_it_is_refused(
        store: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Names may end in .csv: such a set was unreachable (always read as a file, which may not exist)."""
    monkeypatch.chdir(tmp_path)
    ok(store, "demo", "export", "b", str(tmp_path / "b.csv"))
    ok(store, "demo", "import", "g", "x.csv", str(tmp_path / "b.csv"))
    learned = json.loads(ok(store, "learn", "g", "x.csv", "--max-iter", "5", "--library", "l", "--json"))
    assert {s["source"] for s in learned["strategies"]} == {"x.csv"}  # the stored set, not a path
    (tmp_path / "x.csv").write_bytes((tmp_path / "b.csv").read_bytes())
    refused = invoke(store, "match", "g", "x.csv", "--library", "l")
    assert refused.exit_code == 2 and "give ./x.csv for the file" in refused.stderr, refused.output
    matched = json.loads(ok(store, "match", "g", "./x.csv", "--library", "l", "--json"))
    assert {s["source"] for s in matched["strategies"]} == {str(tmp_path / "x.csv")}
