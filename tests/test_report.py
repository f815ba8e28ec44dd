"""``irlx report``: Table I, Fig. 3, Fig. 5 and the value surface, rendered from logged records alone.

The session's fast runs (``fast_results``) are copied as bare ``runs.jsonl`` files into a
fresh folder, nothing else (no store, no model, no cache), and every report is rendered
from there through the CLI in a child process.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from irlx.cli import app
from irlx.experiments import NO_TRANSFER, read_records
from irlx.experiments.paper import PAPER_TABLE1
from irlx.report import table1
from tests.helpers_experiments import assert_picture, irlx

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ("minigolf", "gridworld", "surface")
FAST_MINIGOLF_SETTINGS = [NO_TRANSFER, "eps-0.1", "eps-0.5"]  # experiments/minigolf.toml [fast]
STAT_KEYS = ("cpu_seconds", "stored_policies", "solves", "skipped_distance", "skipped_lp", "discarded",
             "train_error_empirical", "train_noise_floor", "train_error_exact", "test_error_empirical",
             "test_noise_floor", "test_error_exact")


@pytest.fixture(scope="module")
def bare(fast_results: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh folder holding only a copy of each experiment's ``runs.jsonl``."""
    root = tmp_path_factory.mktemp("bare")
    for experiment in EXPERIMENTS:
        (root / "results" / experiment).mkdir(parents=True)
        shutil.copy(fast_results / "results" / experiment / "runs.jsonl", root / "results" / experiment)
    return root


@pytest.fixture(scope="module")
def reports(bare: Path) -> Path:
    """Every report, one CLI call each, written to ``bare/out``."""
    for which in ("table1", "fig3", "fig5", "surface"):
        outcome = irlx(["report", which, "results", "--out", "out"], bare)
        assert outcome.returncode == 0, outcome.stderr
        assert "wrote out" in outcome.stdout
    return bare / "out"


def test_the_copy_holds_nothing_but_records(bare: Path, reports: Path) -> None:
    inputs = {p.relative_to(bare).as_posix() for p in (bare / "results").rglob("*") if p.is_file()}
    assert inputs == {f"results/{e}/runs.jsonl" for e in EXPERIMENTS}
    assert not (bare / "store").exists()
    assert {p.name for p in reports.iterdir()} == {"table1.md", "table1.json", "fig3.png", "fig5.png", "surface.png"}


def test_table1_json_has_every_fast_setting_with_its_statistics(bare: Path, reports: Path) -> None:
    table = json.loads((reports / "table1.json").read_text())
    assert table["experiment"] == "minigolf"
    rows = table["rows"]
    assert [row["setting"] for row in rows] == FAST_MINIGOLF_SETTINGS
    records = read_records(bare / "results" / "minigolf" / "runs.jsonl")
    for row in rows:
        group = [r for r in records if r["setting"] == row["setting"]]
        assert row["runs"] == len(group) == 2 and row["demos"] == 20
        for key in STAT_KEYS:
            mean, std = row[key]
            values = [r[key] for r in group]
            assert mean == pytest.approx(np.mean(values)) and std == pytest.approx(np.std(values)), key
            assert std >= 0
        paper = PAPER_TABLE1[row["setting"]]
        assert row["paper"]["cpu_seconds"] == paper["cpu_seconds"]
        assert tuple(row["paper"]["train"]) == paper["train"] and tuple(row["paper"]["test"]) == paper["test"]


def test_table1_markdown_has_a_row_per_setting_with_the_papers_beside(reports: Path) -> None:
    text = (reports / "table1.md").read_text()
    lines = text.splitlines()
    assert lines[0].startswith("Table I (minigolf, 2 repetitions")
    header = next(line for line in lines if line.startswith("| setting"))
    assert [c.strip() for c in header.strip("|").split("|")] == [
        "setting", "CPU s", "stored policies", "solves", "skipped: distance", "skipped: LP", "Lemma 1 discards",
        "error train (empirical)", "noise floor train", "error train (exact)", "error test (empirical)",
        "noise floor test", "error test (exact)"]
    rows = [line for line in lines if line.startswith("| ") and not line.startswith(("| setting", "|---"))]
    assert [row.split("|")[1].strip() for row in rows] == FAST_MINIGOLF_SETTINGS
    for row, setting in zip(rows, FAST_MINIGOLF_SETTINGS, strict=True):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert len(cells) == 13
        assert f"[{PAPER_TABLE1[setting]['cpu_seconds']}]" in cells[1]
        assert f"[{PAPER_TABLE1[setting]['stored_policies']}]" in cells[2]
        assert all("±" in c for c in cells[1:])
    assert "eps-0.2" not in text  # not a setting of the fast preset


def test_table1_from_the_copy_equals_table1_from_the_runs(fast_results: Path, reports: Path, tmp_path: Path) -> None:
    table1(fast_results / "results", tmp_path)
    assert (tmp_path / "table1.json").read_text() == (reports / "table1.json").read_text()
    assert (tmp_path / "table1.md").read_text() == (reports / "table1.md").read_text()


@pytest.mark.parametrize("figure", ["fig3.png", "fig5.png", "surface.png"])
def test_figures_are_pictures(reports: Path, figure: str) -> None:
    assert_picture(reports / figure)


def test_report_all_writes_a_readme_linking_everything(bare: Path, tmp_path: Path) -> None:
    outcome = irlx(["report", "all", bare / "results", "--out", tmp_path], tmp_path)
    assert outcome.returncode == 0, outcome.stderr
    readme = (tmp_path / "README.md").read_text()
    for figure in ("fig3", "fig5", "surface"):
        assert f"![{figure}]({figure}.png)" in readme
        assert_picture(tmp_path / f"{figure}.png")
    assert "| eps-0.1 |" in readme and "Table I (minigolf" in readme
    assert "gridworld (2 repetitions at 20 demonstrations" in readme
    assert "Not rendered" not in readme
    grid = json.loads((tmp_path / "table-gridworld.json").read_text())
    assert [row["setting"] for row in grid["rows"]] == [NO_TRANSFER, "eps-0.1", "eps-0.2", "eps-0.5",
                                                       "eps-0.1-hull", "eps-0.2-hull", "eps-0.5-hull"]
    assert all(row["demos"] == 20 for row in grid["rows"])  # the largest demonstration count


def test_report_all_lists_what_it_could_not_render(bare: Path, tmp_path: Path) -> None:
    only_grid = tmp_path / "results" / "gridworld"
    only_grid.mkdir(parents=True)
    shutil.copy(bare / "results" / "gridworld" / "runs.jsonl", only_grid)
    result = CliRunner().invoke(app, ["report", "all", str(tmp_path / "results")])
    assert result.exit_code == 0, result.output
    readme = (tmp_path / "results" / "README.md").read_text()
    assert "![fig3](fig3.png)" in readme and "Not rendered" in readme
    assert "- table1: no minigolf records" in readme and "- fig5:" in readme and "- surface:" in readme


@pytest.mark.parametrize(("args", "fragment"), [
    (["report", "fig3", "{empty}"], "no gridworld records"),
    (["report", "table1", "{empty}"], "no minigolf records"),
    (["report", "table2", "{empty}"], "unknown report 'table2'; choose one of table1, fig3, fig5, surface, clustering"
                                       " or all"),
])
def test_a_report_without_its_records_exits_2_with_one_line(tmp_path: Path, args: list[str], fragment: str) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    result = CliRunner().invoke(app, [a.format(empty=empty) for a in args])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("irlx: error: ") and fragment in lines[0], result.stderr
    assert list(empty.iterdir()) == []


def test_the_grid_world_table_carries_no_paper_figures(bare: Path, tmp_path: Path) -> None:
    """The paper's Table I is mini-golf's; the grid-world table must not print it beside other numbers."""
    outcome = irlx(["report", "all", bare / "results", "--out", tmp_path], tmp_path)
    assert outcome.returncode == 0, outcome.stderr
    grid = json.loads((tmp_path / "table-gridworld.json").read_text())
    assert all(row["paper"] is None for row in grid["rows"])
    assert "[" not in (tmp_path / "table-gridworld.md").read_text().split("\n", 3)[3]


def test_report_all_on_a_folder_with_no_records_says_so_in_one_line(tmp_path: Path) -> None:
    (tmp_path / "results").mkdir()
    result = CliRunner().invoke(app, ["report", "all", str(tmp_path / "results")])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "nothing to render" in lines[0], result.stderr
    assert list((tmp_path / "results").iterdir()) == []


def test_any_experiment_is_reported_by_its_environment(bare: Path, tmp_path: Path) -> None:
    """An experiment of another name (a user's own field) gets its own Table I, Fig. 3 and Fig. 5."""
    for experiment, other in (("minigolf", "my-field"), ("gridworld", "my-grid")):
        (tmp_path / "results" / other).mkdir(parents=True)
        records = read_records(bare / "results" / experiment / "runs.jsonl")
        (tmp_path / "results" / other / "runs.jsonl").write_text(
            "".join(json.dumps(r | {"experiment": other}) + "\n" for r in records))
    outcome = irlx(["report", "all", tmp_path / "results", "--out", tmp_path / "out"], tmp_path)
    assert outcome.returncode == 0, outcome.stderr
    made = {p.name for p in (tmp_path / "out").iterdir()}
    assert {"table1-my-field.md", "table1-my-field.json", "fig5-my-field.png", "table-my-grid.md",
            "fig3-my-grid.png", "README.md"} <= made
    table = json.loads((tmp_path / "out" / "table1-my-field.json").read_text())
    assert table["environment"] == "minigolf" and table["rows"][0]["paper"] is not None
    assert "Table I (my-field, 2 repetitions" in (tmp_path / "out" / "table1-my-field.md").read_text()


@pytest.mark.parametrize("command", ["report", "experiment"])
def test_an_output_folder_that_is_a_file_exits_3_with_one_line(bare: Path, tmp_path: Path, command: str) -> None:
    """--out or --results naming a file (or a path under one) was a FileExistsError traceback."""
    in_the_way = tmp_path / "taken"
    in_the_way.write_text("a file")
    if command == "report":
        args = ["report", "all", str(bare / "results"), "--out", str(in_the_way)]
    else:
        args = ["experiment", "run", str(ROOT / "experiments" / "gridworld.toml"), "--fast", "--results",
                str(in_the_way)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 3, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "a file of that name is in the way" in lines[0], result.stderr
    assert in_the_way.read_text() == "a file"
