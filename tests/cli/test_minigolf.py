"""Mini-golf through the CLI: ``mdp create minigolf``, ``demo generate --hole-experts``, ``learn``, ``render``.

One store per module holds the paper's field model, a small hole-expert demo set and a
library learned from it (``CliRunner``, in process); every bad option is refused with
exit status 2, one line on stderr and no picture written.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from irlx.cli import app
from irlx.envs.minigolf import PAPER_FIELD
from irlx.envs.minigolf.field import FIELDS_DIR
from tests.helpers_experiments import EXPERIMENTS, assert_picture

PAPER = PAPER_FIELD
LABELS = [f"hole-{h}" for h in range(1, 6)]
runner = CliRunner()


def invoke(store: Path, *args: str | Path):
    return runner.invoke(app, [*map(str, args), "--store", str(store)])


def ok(store: Path, *args: str | Path) -> str:
    result = invoke(store, *args)
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result.stdout


def refused(store: Path, *args: str | Path) -> str:
    """The one error line of a refused command."""
    result = invoke(store, *args)
    assert result.exit_code == 2, (args, result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("irlx: error: "), result.stderr
    assert "Traceback" not in result.output
    return lines[0]


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("golf") / "store"
    created = ok(root, "mdp", "create", "minigolf", "golf", "--field", PAPER)
    assert "4536 states, 24 actions, 13 features" in created
    ok(root, "demo", "generate", "golf", "holes", "--hole-experts", "--candidates", "50", "--demos", "10",
       "--length", "30", "--seed", "3")
    ok(root, "learn", "golf", "holes", "--max-iter", "5")
    return root


def test_create_records_the_field(store: Path) -> None:
    info = json.loads(ok(store, "mdp", "show", "golf", "--json"))
    assert (info["kind"], info["states"], info["actions"], info["features"]) == ("minigolf", 4536, 24, 13)
    assert info["params"]["field"] == "paper.toml"
    assert info["params"]["field_toml"] == PAPER.read_text(encoding="utf-8")


@pytest.mark.parametrize(("old", "new", "fragment"), [
    ("center = [58.5, 28.5]", "center = [25.3, 28.5]", "wall"),  # hole 1 moved into the west barrier
    ("[tee]", "[tee", "TOML"),
])
def test_a_malformed_field_exits_2_with_one_line(store: Path, tmp_path: Path, old: str, new: str,
                                                 fragment: str) -> None:
    text = PAPER.read_text(encoding="utf-8")
    assert old in text
    bad = tmp_path / "bad-field.toml"
    bad.write_text(text.replace(old, new, 1), encoding="utf-8")
    line = refused(store, "mdp", "create", "minigolf", "bad", "--field", bad)
    assert "bad-field.toml" in line and fragment in line, line
    assert "bad" not in [m["name"] for m in json.loads(ok(store, "mdp", "list", "--json"))]


def test_a_missing_field_file_exits_2(store: Path, tmp_path: Path) -> None:
    assert "nowhere.toml" in refused(store, "mdp", "create", "minigolf", "bad", "--field", tmp_path / "nowhere.toml")


def test_hole_expert_demos_have_the_five_labels(store: Path) -> None:
    shown = json.loads(ok(store, "demo", "show", "holes", "--json"))
    assert shown["mdp"] == "golf"
    assert [s["name"] for s in shown["strategies"]] == LABELS
    assert all(s["trajectories"] == 10 and len(s["mu"]) == 13 and len(s["weights"]) == 13
               for s in shown["strategies"])
    assert shown["params"]["source"] == "hole-experts" and shown["params"]["candidates"] == 50


def test_learn_on_hole_demos_learns_the_five_strategies(store: Path) -> None:
    shown = json.loads(ok(store, "library", "show", "golf", "--json"))
    assert [s["name"] for s in shown["strategies"]] == LABELS
    assert len(shown["policies"]) >= 1
    again = json.loads(ok(store, "learn", "golf", "holes", "--max-iter", "5", "--json"))
    assert again["policies"] == len(shown["policies"])  # nothing new the second time


@pytest.mark.parametrize("options", [
    [],
    ["--library", "default"],
    ["--library", "default", "--strategy", "hole-3", "--episodes", "2", "--length", "5"],
    ["--library", "default", "--policy", "0"],
    ["--demos", "holes", "--strategy", "hole-2"],
], ids=["field", "library", "library-strategy", "library-policy", "demos"])
def test_render_writes_a_png(store: Path, tmp_path: Path, options: list[str]) -> None:
    out = tmp_path / "golf.png"
    assert f"wrote {out}" in ok(store, "render", "golf", out, *options)
    assert_picture(out, min_bytes=15_000)


@pytest.mark.parametrize(("options", "fragment"), [
    (["--library", "default", "--demos", "holes"], "not both"),
    (["--library", "default", "--strategy", "hole-9"], "'hole-9'"),
    (["--demos", "holes", "--strategy", "hole-9"], "'hole-9'"),
    (["--library", "default", "--policy", "999"], "999"),
    (["--library", "default", "--policy", "-1"], "-1"),
    (["--library", "nope"], "'nope'"),
    (["--demos", "nope"], "nope"),
    (["--policy", "0"], "--library"),
    (["--strategy", "hole-1"], "--library"),
    (["--library", "default", "--episodes", "0"], "--episodes"),
], ids=["library-and-demos", "unknown-strategy", "unknown-label", "policy-too-big", "policy-negative",
        "unknown-library", "unknown-demos", "policy-without-library", "strategy-without-source", "no-episodes"])
def test_render_refuses_bad_options(store: Path, tmp_path: Path, options: list[str], fragment: str) -> None:
    out = tmp_path / "golf.png"
    line = refused(store, "render", "golf", out, *options)
    assert fragment in line, line
    assert not out.exists()


def test_a_field_of_other_walls_and_holes_runs_end_to_end(tmp_path: Path) -> None:
    # terraces at 61 x 40: 7 walls and 4 holes, so 11 features and 4 hole strategies
    root = tmp_path / "store"
    field = FIELDS_DIR / "terraces-61x40.toml"
    assert "2440 states, 24 actions, 11 features" in ok(root, "mdp", "create", "minigolf", "terraces", "--field", field)
    ok(root, "demo", "generate", "terraces", "holes", "--hole-experts", "--candidates", "50", "--demos", "10",
       "--length", "30", "--seed", "3")
    shown = json.loads(ok(root, "demo", "show", "holes", "--json"))
    assert [s["name"] for s in shown["strategies"]] == [f"hole-{h}" for h in range(1, 5)]
    assert all(len(s["mu"]) == 11 for s in shown["strategies"])
    params = shown["params"]
    for hole, counts in enumerate(params["selection_counts"]):  # each expert meets the stated minimum
        assert counts[hole] >= params["min_sinks"] * params["selection_episodes"] > 0
        assert counts[hole] >= params["min_share"] * sum(counts)
    learned = json.loads(ok(root, "learn", "terraces", "holes", "--max-iter", "5", "--json"))
    assert [s["name"] for s in learned["strategies"]] == [f"hole-{h}" for h in range(1, 5)]


BOXED = """
[grid]
width = 12
height = 10

[physics]
friction = 1.0
speeds = [2.0, 4.0, 6.0, 8.0, 11.0, 15.0]
sink_speed = 2.5
ball_radius = 0.05
max_bounces = 32

[features]
hole_scale = 0.7

[tee]
start = [8.5, 1.0]
end = [8.5, 4.0]
""" + "".join(f"\n[[walls]]\nname = \"{name}\"\nstart = {a}\nend = {b}\n" for name, a, b in [
    ("south", [0.0, 0.0], [12.0, 0.0]), ("east", [12.0, 0.0], [12.0, 10.0]), ("north", [12.0, 10.0], [0.0, 10.0]),
    ("west", [0.0, 10.0], [0.0, 0.0]), ("box south", [2.0, 2.0], [5.0, 2.0]), ("box east", [5.0, 2.0], [5.0, 5.0]),
    ("box north", [5.0, 5.0], [2.0, 5.0]), ("box west", [2.0, 5.0], [2.0, 2.0]),
]) + """
[[holes]]
name = "open"
center = [9.5, 7.5]
radius = 0.9

[[holes]]
name = "boxed"
center = [3.5, 3.5]
radius = 0.9
"""


@pytest.fixture(scope="module")
def boxed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store holding the boxed field's model: its second hole sits in a closed box of walls."""
    folder = tmp_path_factory.mktemp("boxed")
    field = folder / "boxed.toml"
    field.write_text(BOXED, encoding="utf-8")
    ok(folder / "store", "mdp", "create", "minigolf", "boxed", "--field", field)
    return folder / "store"


def test_a_hole_no_expert_can_sink_is_refused_naming_it(boxed: Path) -> None:
    line = refused(boxed, "demo", "generate", "boxed", "boxed-holes", "--hole-experts", "--candidates", "25",
                   "--max-candidates", "60")
    assert "boxed.toml: no hole expert meets the minimum" in line and "among 60 random weights" in line, line
    assert "hole 2 (boxed): no candidate sinks there" in line and "hole 1" not in line, line
    assert "boxed-holes" not in [d["name"] for d in json.loads(ok(boxed, "demo", "list", "--json"))]


def test_the_minimum_is_an_option_and_recorded(boxed: Path, tmp_path: Path) -> None:
    # the boxed field without its boxed hole: the open hole's expert meets the minimum asked for
    field = tmp_path / "open.toml"
    field.write_text(BOXED[:BOXED.index('[[holes]]\nname = "boxed"')], encoding="utf-8")
    ok(boxed, "mdp", "create", "minigolf", "open", "--field", field)
    ok(boxed, "demo", "generate", "open", "holes", "--hole-experts", "--candidates", "20", "--demos", "4",
       "--min-sinks", "2.5", "--min-share", "0.95", "--max-candidates", "200")
    params = json.loads(ok(boxed, "demo", "show", "holes", "--json"))["params"]
    assert (params["min_sinks"], params["min_share"], params["max_candidates"]) == (2.5, 0.95, 200)
    assert params["selection_counts"][0][0] >= 2.5 * params["selection_episodes"]


@pytest.mark.parametrize(("option", "value", "fragment"), [
    ("--min-share", "1.5", "min_share in [0, 1]"),
    ("--min-sinks", "-1", "min_sinks >= 0"),
    ("--max-candidates", "0", "max_candidates >= 1"),
])
def test_a_bad_minimum_option_exits_2(boxed: Path, option: str, value: str, fragment: str) -> None:
    line = refused(boxed, "demo", "generate", "boxed", "bad", "--hole-experts", option, value)
    assert fragment in line, line
    assert "bad" not in [d["name"] for d in json.loads(ok(boxed, "demo", "list", "--json"))]


@pytest.mark.parametrize(("line", "fragment"), [
    ("min_sinks = 1.0", "min_sinks"),
    ("min_share = 0.9", "min_share"),
    ("max_candidates = 1000", "max_candidates"),
])
def test_an_experiment_with_a_bad_hole_expert_minimum_exits_2(tmp_path: Path, line: str, fragment: str) -> None:
    text = (EXPERIMENTS / "minigolf.toml").read_text(encoding="utf-8")
    assert line in text, line
    key = line.split(" = ")[0]
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(line, f"{key} = -1.5", 1), encoding="utf-8")  # refused before the field is read
    result = runner.invoke(app, ["experiment", "run", str(bad), "--results", str(tmp_path / "results")])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and fragment in lines[0], result.stderr
    assert not (tmp_path / "results" / "minigolf" / "runs.jsonl").exists()
