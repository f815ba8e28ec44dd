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
from irlx.experiments.report import table1
from tests.helpers_experiments import assert_picture, irlx

ROOT = Path(__file__).resolve().parents[2]
EXPERIMENTS = ("minigolf", "gridworld", "surface")
FAST_MINIGOLF_SETTINGS = [NO_TRANSFER, "eps-0.1", "eps-0.5"]  # experiments/minigolf.toml [fast]
STAT_KEYS = ("cpu_seconds", "stored_policies", "solves", "skipped_distance", "skipped_lp", "discarded",
             "train_error_exact", "train_demo_noise", "train_error_fit", "train_error_empirical", "train_rollout_noise",
             "test_error_exact", "test_demo_noise", "test_error_fit", "test_error_held_out", "test_error_empirical",
             "test_rollout_noise")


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
    assert {p.name for p in reports.iterdir()} == {"table1.md", "table1.json", "paired-minigolf.md",
                                                   "paired-minigolf.json", "fig3.png", "fig5.png", "surface.png"}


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
            # the sample std (ddof 1), as the header says
            assert mean == pytest.approx(np.mean(values)) and std == pytest.approx(np.std(values, ddof=1)), key
            assert std >= 0
        paper = PAPER_TABLE1[row["setting"]]
        assert row["paper"]["cpu_seconds"] == paper["cpu_seconds"]
        assert tuple(row["paper"]["train"]) == paper["train"] and tuple(row["paper"]["test"]) == paper["test"]


def _tables(text: str) -> list[list[list[str]]]:
    """The markdown tables of ``text``: each a list of rows (the header first), each a list of cells."""
    tables, current = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            if not line.startswith("|---"):
                current.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif current:
            tables.append(current)
            current = []
    return tables


def test_table1_markdown_has_a_row_per_setting_with_the_papers_beside(reports: Path) -> None:
    text = (reports / "table1.md").read_text()
    assert text.startswith("Table I (minigolf, 2 repetitions") and "sample std (ddof 1)" in text.splitlines()[0]
    costs, errors = _tables(text)
    assert costs[0] == ["setting", "CPU s", "stored policies", "solves", "skipped: distance", "skipped: LP",
                        "Lemma 1 discards"]
    # the exact error leads, each error beside its own reference
    assert errors[0] == ["setting", "train: error exact", "train: demo noise", "train: error fit",
                         "train: error empirical", "train: rollout noise", "test: error exact", "test: demo noise",
                         "test: error fit (in-sample)", "test: error held-out", "test: error empirical",
                         "test: rollout noise", "test: error exact, same-size baseline"]
    for table in (costs, errors):
        assert [row[0] for row in table[1:]] == FAST_MINIGOLF_SETTINGS
    for row, setting in zip(costs[1:], FAST_MINIGOLF_SETTINGS, strict=True):
        assert f"[{PAPER_TABLE1[setting]['cpu_seconds']}]" in row[1]
        assert f"[{PAPER_TABLE1[setting]['stored_policies']}]" in row[2]
        assert all("±" in c for c in row[1:])
    for row, setting in zip(errors[1:], FAST_MINIGOLF_SETTINGS, strict=True):
        train, test = PAPER_TABLE1[setting]["train"], PAPER_TABLE1[setting]["test"]
        assert f"[{train[0]} ± {train[1]}]" in row[4] and f"[{test[0]} ± {test[1]}]" in row[10]
        assert (row[-1] == "-") == (setting == NO_TRANSFER)  # the baseline has no same-size baseline of itself
    assert "eps-0.2" not in text  # not a setting of the fast preset


def test_the_paired_intervals_are_scipys_paired_t_intervals(bare: Path, reports: Path) -> None:
    """Every comparison of the report against ``scipy.stats.ttest_rel`` on the records' own pairs."""
    from scipy import stats

    evidence = json.loads((reports / "paired-minigolf.json").read_text())
    records = read_records(bare / "results" / "minigolf" / "runs.jsonl")
    demos = max(r["demos"] for r in records)
    base = {r["repetition"]: r for r in records if r["setting"] == NO_TRANSFER and r["demos"] == demos}
    checked = set()
    for row in evidence["comparisons"]:
        own = {r["repetition"]: r for r in records if r["setting"] == row["setting"] and r["demos"] == demos}
        reps = sorted(own)
        if row["against"] == "no transfer":
            a, b = [own[k][row["metric"]] for k in reps], [base[k][row["metric"]] for k in reps]
        else:
            a = [own[k][row["metric"]] for k in reps]
            b = [own[k][row["metric"].replace("test_", "test_same_size_")] for k in reps]
        interval = stats.ttest_rel(a, b).confidence_interval(0.95)
        assert row["n"] == len(reps) == 2
        assert row["mean"] == pytest.approx(np.mean(np.subtract(a, b)), abs=1e-12)
        assert row["sd"] == pytest.approx(np.std(np.subtract(a, b), ddof=1), abs=1e-12)
        assert (row["low"], row["high"]) == (pytest.approx(interval.low), pytest.approx(interval.high))
        checked.add((row["setting"], row["metric"], row["against"]))
    assert len(checked) == 2 * 7  # two transfer settings: five metrics against no transfer, two same-size
    text = (reports / "paired-minigolf.md").read_text()
    assert "sample std (ddof 1)" in text and "95% Student t" in text


@pytest.mark.parametrize("n", [2, 3, 5, 9])
def test_paired_matches_ttest_rel(n: int) -> None:
    from scipy import stats

    from irlx.experiments.paired import paired

    rng = np.random.default_rng(n)
    a, b = rng.normal(size=n), rng.normal(size=n)
    got = paired(a, b)
    want = stats.ttest_rel(a, b).confidence_interval(0.95)
    assert (got.low, got.high) == (pytest.approx(want.low), pytest.approx(want.high))
    assert got.sd == pytest.approx(np.std(a - b, ddof=1)) and got.n == n
    assert paired(a[:1], b[:1]).low is None  # one pair: no interval


def test_a_claims_verdict_follows_its_interval_and_the_papers_sign(reports: Path) -> None:
    from irlx.experiments.paired import paper_difference, verdict

    assert [verdict(-2, -1, -1), verdict(1, 2, -1), verdict(-1, 1, -1), verdict(1, 2, 1)] == [
        "supported", "contradicted", "undecided", "supported"]
    assert paper_difference("minigolf", "eps-0.1", "test") == pytest.approx(0.778 - 0.931)
    assert paper_difference("minigolf", "eps-0.5", "train") == pytest.approx(1.025 - 0.901)
    claims = json.loads((reports / "paired-minigolf.json").read_text())["claims"]
    assert {c["claim"] for c in claims} == {"fewer stored policies", "less CPU time", "higher training error",
                                            "lower test error"}
    for claim in claims:
        assert claim["verdict"] == verdict(claim["low"], claim["high"], claim["sign"])
        assert claim["sign"] == np.sign(claim["paper_difference"])
    text = (reports / "paired-minigolf.md").read_text()
    for claim in claims:
        assert f"| {claim['claim']} | {claim['setting']} |" in text


def test_repetitions_needed_is_the_first_n_whose_interval_is_narrower_than_the_effect() -> None:
    from scipy import stats

    from irlx.experiments.paired import repetitions_needed

    for sd, effect in ((0.05, 0.15), (0.1, 0.15), (0.02, 0.15)):
        n = repetitions_needed(sd, effect)
        width = [2 * stats.t.ppf(0.975, k - 1) * sd / np.sqrt(k) for k in (n - 1, n)]
        assert width[1] < effect and (n == 2 or width[0] >= effect)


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
    (["report", "table2", "{empty}"], "unknown report 'table2'; choose one of table1, fig3, fig5, surface, clustering,"
                                       " learners or all"),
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


# ---- README blocks filled from the reports ------------------------------------------------------------
README = """# A project

Prose before, kept byte for byte.

<!-- irlx report: table1 -->
stale table
<!-- /irlx report -->

Between the blocks.

<!-- irlx report: paired-minigolf -->
<!-- /irlx report -->
Prose after.
"""


def test_report_readme_fills_each_marked_block_with_its_report(bare: Path, tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(README)
    outcome = irlx(["report", "all", bare / "results", "--out", tmp_path / "out", "--readme", readme], tmp_path)
    assert outcome.returncode == 0, outcome.stderr
    text = readme.read_text()
    for name in ("table1", "paired-minigolf"):
        report = (tmp_path / "out" / f"{name}.md").read_text().strip()
        assert f"<!-- irlx report: {name} -->\n\n{report}\n\n<!-- /irlx report -->" in text
    assert "stale table" not in text
    # outside the blocks, nothing changed
    outside = [part.split("<!-- /irlx report -->")[-1] for part in text.split("<!-- irlx report:")]
    assert outside == [part.split("<!-- /irlx report -->")[-1] for part in README.split("<!-- irlx report:")]
    # rendering again gives the same bytes
    again = irlx(["report", "all", bare / "results", "--out", tmp_path / "out", "--readme", readme], tmp_path)
    assert again.returncode == 0 and readme.read_text() == text


@pytest.mark.parametrize(("text", "fragment"), [
    (README.replace("paired-minigolf", "table9"), "the block 'table9' names no report"),
    ("# No blocks here\n", "no block to fill"),
])
def test_a_readme_block_without_its_report_exits_2_and_changes_nothing(bare: Path, tmp_path: Path, text: str,
                                                                        fragment: str) -> None:
    readme = tmp_path / "README.md"
    readme.write_text(text)
    result = CliRunner().invoke(app, ["report", "all", str(bare / "results"), "--out", str(tmp_path / "out"),
                                      "--readme", str(readme)])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], result.stderr
    assert readme.read_text() == text
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".tmp"] == []


def test_a_readme_block_with_text_and_no_report_is_kept_byte_for_byte_and_named(bare: Path, tmp_path: Path) -> None:
    """The table of an experiment this render has no records of (one make reproduce does not run) stays as it was."""
    readme = tmp_path / "README.md"
    kept = "<!-- irlx report: learners-elsewhere -->\nan earlier run's table\n<!-- /irlx report -->\n"
    readme.write_text(README + kept)
    result = CliRunner().invoke(app, ["report", "all", str(bare / "results"), "--out", str(tmp_path / "out"),
                                      "--readme", str(readme)])
    assert result.exit_code == 0, (result.output, result.exception)
    text = readme.read_text()
    assert text.endswith(kept) and "stale table" not in text
    report = (tmp_path / "out" / "table1.md").read_text().strip()
    assert f"<!-- irlx report: table1 -->\n\n{report}\n\n<!-- /irlx report -->" in text
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "kept the text of learners-elsewhere" in lines[0], result.stderr
    # no block of the README has its report: refused, the file unchanged
    lone = tmp_path / "LONE.md"
    lone.write_text(kept)
    result = CliRunner().invoke(app, ["report", "all", str(bare / "results"), "--out", str(tmp_path / "out"),
                                      "--readme", str(lone)])
    assert result.exit_code == 2 and "'learners-elsewhere' names no report" in result.stderr
    assert lone.read_text() == kept


def test_a_reports_figure_links_are_made_relative_to_the_readme(tmp_path: Path) -> None:
    from irlx.experiments.report import update_readme

    out = tmp_path / "results"
    out.mkdir()
    (out / "figs.md").write_text("Text [docs](https://example.org/x) and [top](#top).\n\n![the figure](fig.png)\n")
    readme = tmp_path / "README.md"
    readme.write_text("# R\n<!-- irlx report: figs -->\n<!-- /irlx report -->\n")
    update_readme(readme, out)
    text = readme.read_text()
    assert "![the figure](results/fig.png)" in text
    assert "[docs](https://example.org/x)" in text and "[top](#top)" in text
