"""The experiment runner: fast presets end to end, what a record holds, reruns, --force, --jobs, bad files.

The fast presets of ``experiments/*.toml`` run once per session through the CLI in a child
process (the ``fast_results`` fixture of ``conftest.py``); tests that rerun or force copy
the records first. ``--force`` and ``--jobs`` are checked on the grid world, whose fast
preset takes seconds; the mini-golf ``--jobs`` check is marked slow.
"""

from __future__ import annotations

import shutil
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from irlx.cli import app
from irlx.experiments import (
    NO_TRANSFER,
    learn_setting,
    load_experiment,
    read_records,
    run_experiment,
    run_id,
    run_unit,
    unit_inputs,
    units,
)
from tests.helpers_experiments import EXPERIMENTS, by_run_id, irlx, run_fast, without_timing

RECORD_KEYS = {
    "version", "experiment", "preset", "run_id", "setting", "epsilon", "repetition", "demos", "seed", "states",
    "actions", "features", "cpu_seconds", "wall_seconds", "stored_policies", "solves", "iterations",
    "skipped_distance", "skipped_lp", "discarded", "train", "test", "strategies", "train_error_exact",
    "train_error_empirical", "test_error_exact", "test_error_empirical", "environment", "model_seed",
    "train_demo_noise", "test_demo_noise", "train_rollout_noise", "test_rollout_noise", "train_error_fit",
    "test_error_fit", "test_error_held_out", "test_same_size_error_exact", "same_size", "provenance",
}
MATCH_KEYS = {"name", "error_exact", "error_empirical", "error_fit", "demo_noise", "rollout_noise", "policy_ids",
              "lambda"}


def records_of(root: Path, experiment: str) -> list[dict]:
    return read_records(root / "results" / experiment / "runs.jsonl")


def expected_run_ids(experiment: str) -> set[str]:
    settings = load_experiment(EXPERIMENTS / f"{experiment}.toml", fast=True)
    return {run_id(s, u) for u in units(settings) for s in u.settings}


# ---- the files and their fast presets ----------------------------------------------------------
def test_fast_preset_overrides_merge_into_the_full_settings() -> None:
    full = load_experiment(EXPERIMENTS / "minigolf.toml")
    fast = load_experiment(EXPERIMENTS / "minigolf.toml", fast=True)
    assert (full.preset, fast.preset) == ("full", "fast")
    assert full.settings == (NO_TRANSFER, "eps-0.1", "eps-0.2", "eps-0.5", "eps-0.1-hull", "eps-0.2-hull",
                             "eps-0.5-hull")
    assert full.repetitions == 5
    assert fast.settings == (NO_TRANSFER, "eps-0.1", "eps-0.5") and fast.repetitions == 2
    # a nested [fast] table overrides its own keys and keeps the others
    assert fast.experts.candidates == 50 and fast.experts.selection_episodes == 10
    assert (full.experts.candidates, full.experts.selection_episodes) == (100, 100)
    assert fast.model == full.model
    assert full.evaluation.test_mixtures == 50 and fast.evaluation.test_mixtures == 4
    assert full.evaluation.noise_draws == fast.evaluation.noise_draws == 20  # not overridden: the file's own


def test_units_cover_every_repetition_and_demo_count() -> None:
    grid = load_experiment(EXPERIMENTS / "gridworld.toml", fast=True)
    assert [(u.repetition, u.demos) for u in units(grid)] == [(0, 2), (0, 20), (1, 2), (1, 20)]
    full = load_experiment(EXPERIMENTS / "gridworld.toml")
    counts = full.demos.counts
    assert [(u.repetition, u.demos) for u in units(full)] == [(r, m) for r in range(5) for m in counts]
    assert len(expected_run_ids("gridworld")) == 7 * 4  # 7 settings (4 of the paper, 3 hull-step) x 4 units
    assert len(expected_run_ids("minigolf")) == 3 * 2


# ---- end to end ---------------------------------------------------------------------------------
def test_the_runner_writes_only_records_and_the_inputs_cache(fast_results: Path) -> None:
    made = {p.relative_to(fast_results).as_posix() for p in fast_results.rglob("*") if p.is_file()}
    cached = {m for m in made if m.startswith("results/.cache/")}
    assert made - cached == {f"results/{e}/runs.jsonl" for e in ("minigolf", "gridworld", "surface")}
    # the mini-golf model and each of the 2 repetitions' hole experts (irlx.envs.cache); the grid worlds' are cheap
    assert sorted(Path(m).name.split("-")[1] for m in cached) == ["experts", "experts", "model"]


@pytest.mark.parametrize("experiment", ["minigolf", "gridworld", "surface"])
def test_fast_preset_logs_one_record_per_run(fast_results: Path, experiment: str) -> None:
    records = records_of(fast_results, experiment)
    config = load_experiment(EXPERIMENTS / f"{experiment}.toml", fast=True)
    assert set(by_run_id(records)) == expected_run_ids(experiment)
    for record in records:
        assert set(record) >= RECORD_KEYS
        assert record["experiment"] == experiment and record["preset"] == "fast"
        assert record["seed"] == config.seed
        # the seed the model was built with: mini-golf's [model].seed, one model for every repetition; else the
        # first word of the "model" purpose's stream at the repetition (keyed by the CRC-32 of the name)
        keyed = np.random.SeedSequence(config.seed, spawn_key=(zlib.crc32(b"model"), record["repetition"]))
        model_seed = config.model.seed if experiment == "minigolf" else int(keyed.generate_state(1)[0])
        assert record["model_seed"] == record["provenance"]["model_seed"] == model_seed
        assert record["environment"] == config.environment
        assert record["epsilon"] is None if record["setting"] == NO_TRANSFER else record["epsilon"] > 0
        assert record["cpu_seconds"] > 0 and record["wall_seconds"] > 0
        assert record["stored_policies"] >= 1 and record["solves"] >= 1
        assert record["stored_policies"] <= record["solves"]
        for key in ("skipped_distance", "skipped_lp", "discarded"):
            assert isinstance(record[key], int) and record[key] >= 0
        assert len(record["train"]) == len(record["strategies"])
        for match in record["train"] + record["test"]:
            assert set(match) >= MATCH_KEYS
            assert match["error_exact"] >= 0 and len(match["policy_ids"]) == len(match["lambda"])
            assert all(0 <= i < record["stored_policies"] for i in match["policy_ids"])
            assert sum(match["lambda"]) == pytest.approx(1.0)


def test_no_transfer_keeps_every_solve(fast_results: Path) -> None:
    for experiment in ("minigolf", "gridworld"):
        for record in records_of(fast_results, experiment):
            if record["setting"] == NO_TRANSFER:
                assert record["stored_policies"] == record["solves"]
                assert record["skipped_distance"] == record["skipped_lp"] == 0


def test_minigolf_records_hold_training_testing_and_fig5_figures(fast_results: Path) -> None:
    config = load_experiment(EXPERIMENTS / "minigolf.toml", fast=True)
    evaluation = config.evaluation
    for record in records_of(fast_results, "minigolf"):
        assert (record["states"], record["actions"], record["features"]) == (4536, 24, 13)
        assert record["strategies"] == [f"hole-{h}" for h in range(1, 6)]
        assert [m["name"] for m in record["train"]] == record["strategies"]
        assert len(record["test"]) == evaluation.test_mixtures
        for test in record["test"]:
            assert len(test["lambda_expert"]) == 5 and sum(test["lambda_expert"]) == pytest.approx(1.0)
        for phase in ("train", "test"):
            assert record[f"{phase}_error_empirical"] is not None and record[f"{phase}_error_exact"] is not None
        holes = record["goals"]
        assert (holes["episodes"], holes["length"]) == (evaluation.rollouts, evaluation.rollout_length)
        assert len(holes["strategies"]) == evaluation.goal_strategies
        for row in holes["strategies"]:
            assert len(row["expert"]) == len(row["learner"]) == 5
            assert all(isinstance(c, int) and c >= 0 for c in row["expert"] + row["learner"])
        # each hole expert, played as itself, sinks mostly in its own hole
        for hole, row in enumerate(holes["strategies"][:5]):
            assert row["name"] == f"hole-{hole + 1}"
            assert row["expert"][hole] == max(row["expert"]) > 0


def test_gridworld_records_sweep_the_demo_counts(fast_results: Path) -> None:
    records = records_of(fast_results, "gridworld")
    assert sorted({r["demos"] for r in records}) == [2, 20]
    assert {(r["states"], r["actions"], r["features"]) for r in records} == {(144, 9, 5)}
    assert all(r["test"] == [] and r["test_error_exact"] is None and "goals" not in r for r in records)
    assert all(len(r["train"]) == 3 for r in records)


def test_surface_record_keeps_its_library(fast_results: Path) -> None:
    (record,) = records_of(fast_results, "surface")
    library = record["library"]
    assert len(library["weights"]) == len(library["mu"]) == record["stored_policies"]
    assert all(len(w) == 2 for w in library["weights"])


# ---- reruns, --force, --jobs ---------------------------------------------------------------------
def test_a_finished_run_is_skipped_on_rerun(fast_results: Path, tmp_path: Path) -> None:
    results = tmp_path / "results"
    shutil.copytree(fast_results / "results" / "minigolf", results / "minigolf")
    log = results / "minigolf" / "runs.jsonl"
    before = log.read_bytes()
    outcome = run_fast("minigolf", results, tmp_path)
    assert log.read_bytes() == before
    assert "0 runs done" in outcome.stdout
    # and no unit is even handed to the executor (building the model would be the cost of a rerun)
    handed: list = []
    settings = load_experiment(EXPERIMENTS / "minigolf.toml", fast=True)
    records = run_experiment(settings, root=results, executor=lambda run, work: handed.extend(work) or [])
    assert handed == [] and len(records) == len(read_records(log))


def test_force_reruns_without_duplicating(fast_results: Path, tmp_path: Path) -> None:
    results = tmp_path / "results"
    shutil.copytree(fast_results / "results" / "gridworld", results / "gridworld")
    log = results / "gridworld" / "runs.jsonl"
    before = read_records(log)
    outcome = run_fast("gridworld", results, tmp_path, "--force")
    assert f"{len(before)} runs done" in outcome.stdout
    after = read_records(log)
    assert len(after) == len(before)
    assert [r["wall_seconds"] for r in after] != [r["wall_seconds"] for r in before]  # rerun, not kept
    assert by_run_id(after) == by_run_id(before)  # same seeds, same results


def test_force_keeps_the_records_of_the_other_preset(tmp_path: Path) -> None:
    log = tmp_path / "results" / "surface" / "runs.jsonl"
    log.parent.mkdir(parents=True)
    log.write_text('{"run_id": "eps-0.1-m100-r0", "preset": "full", "experiment": "surface"}\n')
    run_fast("surface", tmp_path / "results", tmp_path, "--force")
    records = read_records(log)
    assert [r["preset"] for r in records] == ["full", "fast"]


def test_a_partial_log_runs_only_the_missing_runs(fast_results: Path, tmp_path: Path) -> None:
    log = tmp_path / "results" / "gridworld" / "runs.jsonl"
    log.parent.mkdir(parents=True)
    lines = (fast_results / "results" / "gridworld" / "runs.jsonl").read_text().splitlines(keepends=True)
    log.write_text("".join(lines[:5]) + lines[5][:40])  # five records and a torn line (a killed runner)
    outcome = run_fast("gridworld", tmp_path / "results", tmp_path)
    assert f"{len(lines) - 5} runs done" in outcome.stdout
    assert by_run_id(read_records(log)) == by_run_id(records_of(fast_results, "gridworld"))


def test_jobs_2_gives_the_records_of_jobs_1(fast_results: Path, tmp_path: Path) -> None:
    run_fast("gridworld", tmp_path / "results", tmp_path, "--jobs", "2")
    parallel = read_records(tmp_path / "results" / "gridworld" / "runs.jsonl")
    assert by_run_id(parallel) == by_run_id(records_of(fast_results, "gridworld"))


@pytest.mark.slow
def test_minigolf_jobs_2_gives_the_records_of_jobs_1(fast_results: Path, tmp_path: Path) -> None:
    run_fast("minigolf", tmp_path / "results", tmp_path, "--jobs", "2")
    parallel = read_records(tmp_path / "results" / "minigolf" / "runs.jsonl")
    assert by_run_id(parallel) == by_run_id(records_of(fast_results, "minigolf"))


def test_without_timing_drops_every_seconds_field() -> None:
    record = {"cpu_seconds": 1.0, "wall_seconds": 2.0, "solves": 3, "train": [{"seconds": 4.0, "error": 5.0}]}
    assert without_timing(record) == {"solves": 3, "train": [{"error": 5.0}]}


# ---- malformed experiment files ---------------------------------------------------------------------
GRID = (EXPERIMENTS / "gridworld.toml").read_text(encoding="utf-8")
GRID_SETTINGS = 'settings = ["no-transfer", 0.1, 0.2, 0.5, "hull:0.1", "hull:0.2", "hull:0.5"]'
assert GRID_SETTINGS in GRID

MALFORMED = [
    pytest.param(GRID.replace('name = "gridworld"\n', ""), "missing required key 'name'", id="missing-name"),
    pytest.param(GRID.replace("[model]", "[mdp]"), "missing required key 'model'", id="missing-table"),
    pytest.param(GRID.replace("[demos]", "[demonstrations]"), "unknown key 'demonstrations'", id="unknown-table"),
    pytest.param(GRID.replace("length = 125", "lenght = 125"), "unknown key demos.lenght", id="unknown-key"),
    pytest.param(GRID.replace("rollouts = 20,", "rolouts = 20,"), "[fast]: unknown key evaluation.rolouts",
                 id="unknown-fast-key"),
    pytest.param(GRID.replace("count = 10 ", "count = 10.5 "), "experts.count must be an integer", id="wrong-type"),
    pytest.param(GRID.replace("tol = 1e-3", 'tol = "small"'), "learning.tol must be a number", id="wrong-float"),
    pytest.param(GRID.replace(GRID_SETTINGS, 'settings = ["no-transfer", -0.1]'),
                 "-0.1", id="negative-epsilon"),
    pytest.param(GRID.replace(GRID_SETTINGS, 'settings = ["none", 0.1]'),
                 "'none'", id="unknown-setting"),
    pytest.param(GRID.replace(GRID_SETTINGS, "settings = 0.1"),
                 "settings", id="settings-not-a-list"),
    pytest.param(GRID.replace(GRID_SETTINGS, "settings = [true]"),
                 "True", id="boolean-setting"),
    pytest.param(GRID.replace(GRID_SETTINGS, 'settings = ["hull:x"]'), "hull step", id="bad-hull-setting"),
    # JSON has no infinity: the record would carry "epsilon": Infinity, which strict readers refuse
    pytest.param(GRID.replace(GRID_SETTINGS, "settings = [inf]"), "inf", id="infinite-epsilon"),
    pytest.param(GRID.replace(GRID_SETTINGS, 'settings = ["hull:inf"]'), "'hull:inf'", id="infinite-hull-epsilon"),
    pytest.param(GRID.replace("tol = 1e-3", "tol = nan"), "learning.tol must be a finite number", id="nan-tol"),
    pytest.param(GRID.replace("tol = 1e-3", "tol = -1e-3"), "learning.tol must be non-negative", id="negative-tol"),
    pytest.param(GRID.replace("gamma = 0.9", "gamma = nan"), "model.gamma must be a finite number", id="nan-gamma"),
    pytest.param(GRID.replace(GRID_SETTINGS, "settings = [0.1, 0.1]"),
                 "more than once", id="repeated-setting"),
    pytest.param(GRID.replace("seed = 2013", 'seed = "x"'), "seed", id="seed-not-an-integer"),
    pytest.param(GRID.replace("repetitions = 2", "repetitions = 0"), "repetitions", id="no-repetitions"),
    pytest.param(GRID.replace("counts = [2, 20]", 'counts = ["a"]'), "counts", id="demo-count-not-an-integer"),
    pytest.param(GRID.replace("counts = [2, 20]", "counts = [2, 2]"), "distinct", id="repeated-demo-count"),
    pytest.param(GRID.replace('environment = "gridworld"', 'environment = "chess"'), "'chess'",
                 id="unknown-environment"),
    pytest.param(GRID.replace("[model]", "[model"), "not valid TOML", id="toml-error"),
    pytest.param(GRID.replace('environment = "gridworld"', 'environment = "minigolf"'),
                 "field", id="minigolf-without-field"),
]


GOLF = (EXPERIMENTS / "minigolf.toml").read_text(encoding="utf-8").replace(
    'field = "fields/paper.toml"', f'field = "{(EXPERIMENTS / "fields" / "paper.toml").as_posix()}"')
MALFORMED += [
    pytest.param(GOLF.replace("min_share = 0.9 ", "min_share = 1.5 "), "experts.min_share", id="golf-share"),
    pytest.param(GOLF.replace("min_sinks = 1.0 ", "min_sinks = -1.0 "), "experts.min_sinks", id="golf-sinks"),
    pytest.param(GOLF.replace("max_candidates = 1000 ", "max_candidates = 0 "), "max_candidates",
                 id="golf-cap"),
    pytest.param(GOLF.replace("[experts]", "[experts]\nhole_experts = true"), "unknown key experts.hole_experts",
                 id="golf-old-key"),
]


CLUSTERING = (EXPERIMENTS / "clustering.toml").read_text(encoding="utf-8")
MALFORMED_CLUSTERING = [  # each was a traceback, ran anyway, or refused without the file's name
    pytest.param(CLUSTERING.replace("size = 25 ", 'size = "big" '), "model.size must be an integer",
                 id="clustering-wrong-type"),
    pytest.param(CLUSTERING.replace("seed = 2011", "seed = -5"), "seed must be a non-negative",
                 id="clustering-negative-seed"),
    pytest.param(CLUSTERING.replace("[model]", "[modle]"), "missing required key 'model'",
                 id="clustering-missing-table"),
    pytest.param(CLUSTERING.replace("model = { size = 10, features = 3 }", "bogus = { a = 1 }"),
                 "[fast]: unknown key 'bogus'", id="clustering-unknown-fast-key"),
    pytest.param(CLUSTERING.replace("restarts = 4", "restarts = 4\nrestart = 2"), "unknown key clustering.restart",
                 id="clustering-unknown-key"),
    pytest.param(CLUSTERING.replace("gamma = 0.9", "gamma = 2.0"), "model.gamma in (0, 1)", id="clustering-gamma"),
    pytest.param(CLUSTERING.replace("epsilon = 0.1", "epsilon = inf"), "clustering.epsilon must be a finite number",
                 id="clustering-infinite-epsilon"),
    pytest.param(CLUSTERING.replace("repetitions = 1", 'repetitions = "x"'), "[fast]: repetitions must be an integer",
                 id="clustering-fast-wrong-type"),
    pytest.param(CLUSTERING.replace("counts = [2, 5, 10, 25]", "counts = [2, 2]"), "distinct",
                 id="clustering-repeated-count"),
    pytest.param(CLUSTERING.replace("[model]", "[model"), "not valid TOML", id="clustering-toml-error"),
    pytest.param(CLUSTERING[:CLUSTERING.index("[fast]")], "no [fast] table", id="clustering-no-fast-table"),
    # unknown keys, as the paper's files refuse them: a top key of the paper's, one in a [fast] table
    pytest.param(CLUSTERING.replace("seed = 2011", 'seed = 2011\nenvironment = "gridworld"'),
                 "unknown key 'environment'", id="clustering-unknown-top-key"),
    pytest.param(CLUSTERING.replace("clustering = { restarts = 2,", "clustering = { restart = 2,"),
                 "[fast]: unknown key clustering.restart", id="clustering-unknown-fast-table-key"),
    pytest.param(CLUSTERING.replace("[demos]", "[demos]\nepisodes = 3"), "unknown key demos.episodes",
                 id="clustering-unknown-demos-key"),
    pytest.param(CLUSTERING.replace('kind = "clustering"', 'kind = "clusters"'), "kind must be 'clustering'",
                 id="clustering-unknown-kind"),
    pytest.param(CLUSTERING.replace("strategies = 4 ", "strategies = true "),
                 "clustering.strategies must be a positive integer or 'auto'", id="clustering-boolean-strategies"),
    pytest.param(CLUSTERING.replace("strategies = 4 ", "strategies = 0 "),
                 "clustering.strategies must be a positive integer or 'auto'", id="clustering-no-strategies"),
    pytest.param(GRID[:GRID.index("# --fast")], "no [fast] table", id="grid-no-fast-table"),
]


@pytest.mark.parametrize(("text", "fragment"), MALFORMED + MALFORMED_CLUSTERING)
def test_a_malformed_experiment_file_exits_2_with_one_line(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "broken.toml"
    path.write_text(text, encoding="utf-8")
    result = CliRunner().invoke(app, ["experiment", "run", str(path), "--fast", "--results", str(tmp_path / "r")])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("irlx: error: ") and "broken.toml" in lines[0] and fragment in lines[0], lines[0]
    assert result.stdout == ""
    assert not (tmp_path / "r").exists()


def test_a_missing_experiment_file_exits_2(tmp_path: Path) -> None:
    outcome = irlx(["experiment", "run", tmp_path / "nowhere.toml"], tmp_path)
    assert outcome.returncode == 2
    assert outcome.stderr.strip().splitlines() == [outcome.stderr.strip()]
    assert "nowhere.toml" in outcome.stderr and "Traceback" not in outcome.stderr


def test_records_of_an_edited_experiment_are_rerun_not_reused(fast_results: Path, tmp_path: Path) -> None:
    """Changing a setting that records depend on makes them stale; adding a setting keeps the others."""
    experiment = tmp_path / "gridworld.toml"
    text = (EXPERIMENTS / "gridworld.toml").read_text(encoding="utf-8")
    experiment.write_text(text)
    results = tmp_path / "results"
    shutil.copytree(fast_results / "results" / "gridworld", results / "gridworld")
    log = results / "gridworld" / "runs.jsonl"
    before = by_run_id(read_records(log))

    def run(path: Path) -> str:
        outcome = irlx(["experiment", "run", path, "--fast", "--results", results], tmp_path)
        assert outcome.returncode == 0, outcome.stderr
        return outcome.stdout

    assert "0 runs done" in run(experiment)
    # a different max_iter: every record is stale and rerun, none kept beside the new ones
    experiment.write_text(text.replace("learning = { max_iter = 10 }", "learning = { max_iter = 4 }"))
    assert f"{len(before)} runs done" in run(experiment)
    after = read_records(log)
    assert len(after) == len(before)
    assert {r["config_hash"] for r in after} != {r["config_hash"] for r in before.values()}
    assert all(r["iterations"] <= 4 * len(r["strategies"]) for r in after)
    # one more setting: only its runs are made, the others stay as they are
    experiment.write_text(text.replace("learning = { max_iter = 10 }", "learning = { max_iter = 4 }")
                          .replace('"hull:0.5"]', '"hull:0.5", 0.3]'))
    assert "4 runs done" in run(experiment)
    assert by_run_id(read_records(log)[: len(after)]) == by_run_id(after)


# ---- statistical facts of the fast presets ----------------------------------------------------------------
def _baselines(records: list[dict]) -> dict:
    return {(r["repetition"], r["demos"]): r for r in records if r["setting"] == NO_TRANSFER}


@pytest.mark.parametrize("experiment", ["minigolf", "gridworld"])
def test_transfer_errors_stay_within_the_epsilon_better_bound(fast_results: Path, experiment: str) -> None:
    """With no policy epsilon-better for the last direction w_hat (unit L1) from the closest hull point p,
    ``||mu_E - p||_2 <= d + epsilon sqrt(k)``, d the distance of mu_E to every policy's mu (docs/experiments.md);
    the baseline's own error is at least d, so no transfer error exceeds it by more than epsilon sqrt(k)."""
    records = records_of(fast_results, experiment)
    baseline = _baselines(records)
    checked = 0
    for record in records:
        if record["setting"] == NO_TRANSFER:
            continue
        bound = record["epsilon"] * record["features"] ** 0.5
        own = baseline[record["repetition"], record["demos"]]["train"]
        for match, base in zip(record["train"], own, strict=True):
            assert match["error_fit"] <= base["error_fit"] + bound + 1e-9, (record["run_id"], match["name"])
            checked += 1
    assert checked >= 6


def test_the_baselines_error_is_learns_own() -> None:
    """The no-transfer record's mixture and error are those ``learn --no-transfer`` reports, over the
    strategy's own policies, not a re-match over the pooled library of every strategy's."""
    settings = load_experiment(EXPERIMENTS / "gridworld.toml", fast=True)
    unit = units(settings)[1]
    inputs = unit_inputs(settings, unit)
    result = learn_setting(settings, unit, inputs, NO_TRANSFER)
    (record,) = run_unit(settings, type(unit)(unit.repetition, unit.demos, (NO_TRANSFER,)))
    first = 0
    for match, report in zip(record["train"], result.strategies, strict=True):
        assert match["error_fit"] == pytest.approx(report.point.error, abs=1e-12)
        assert match["policy_ids"] == report.point.policy_ids.tolist()
        assert all(first <= i < first + report.counters.policies_added for i in match["policy_ids"])
        first += report.counters.policies_added


NOISE_MULTIPLE = 2.0  # a record's mean error exceeds its mean fit error by at most this many noise figures


@pytest.mark.parametrize("experiment", ["minigolf", "gridworld"])
def test_errors_differ_from_the_fit_by_at_most_their_own_noise(fast_results: Path, experiment: str) -> None:
    """``||mu_hat_E - mu_hat_A|| <= ||mu_hat_E - mu_A|| + ||mu_A - mu_hat_A||`` (the rollouts' noise) and
    ``||mu_E - mu_A|| <= ||mu_hat_E - mu_A|| + ||mu_E - mu_hat_E||`` (the demonstrations'): far above, the
    evaluation is not sampling what was learned, or the exact side is not what was demonstrated."""
    config = load_experiment(EXPERIMENTS / f"{experiment}.toml", fast=True)
    for record in records_of(fast_results, experiment):
        for phase in ("train", "test"):
            if not record[phase]:
                continue
            fit = record[f"{phase}_error_fit"]
            rollout, demo = record[f"{phase}_rollout_noise"], record[f"{phase}_demo_noise"]
            assert rollout > 0 and demo > 0
            assert record[f"{phase}_error_empirical"] <= fit + NOISE_MULTIPLE * rollout, (record["run_id"], phase)
            assert record[f"{phase}_error_exact"] <= fit + NOISE_MULTIPLE * demo, (record["run_id"], phase)
    # more demonstrations, less demo noise; the rollout noise is the rollouts' and stays
    if len(config.demos.counts) > 1:
        records = records_of(fast_results, experiment)
        low, high = min(config.demos.counts), max(config.demos.counts)
        for rep in range(config.repetitions):
            noise = {r["demos"]: r["train_demo_noise"] for r in records
                     if r["repetition"] == rep and r["setting"] == NO_TRANSFER}
            assert noise[high] < noise[low]


def test_a_noise_floor_is_the_mean_gap_between_two_samples_of_one_strategy() -> None:
    """Against a closed form: for i.i.d. episodes, E||mean_m - mean_R||^2 = tr(Sigma) (1/m + 1/R)."""
    import numpy as np

    from irlx.envs.gridworld import gridworld
    from irlx.noise import mixture_sampler, noise_floor
    from irlx.planning import optimal_policy
    from irlx.sampling import episode_features, sample_trajectories

    mdp = gridworld(8, n_features=3, seed=1)
    policy = optimal_policy(mdp, np.array([0.5, -0.3, 0.2])).policy
    episodes = episode_features(mdp, sample_trajectories(mdp, policy, 20000, 25, np.random.default_rng(1)))
    trace = float(np.trace(np.cov(episodes.T)))
    m, r = 10, 40
    floor = noise_floor(mdp, mixture_sampler(mdp, policy, np.ones(1)), demos=m, demo_length=25, rollouts=r,
                        rollout_length=25, draws=4000, rng=np.random.default_rng(2))
    rms = (trace * (1 / m + 1 / r)) ** 0.5
    # the mean of a norm lies below its root mean square (Jensen), and for a Gaussian gap above sqrt(2/pi) of it
    assert 0.75 * rms <= floor <= rms


# ---- test mixtures: held-out demonstrations, the same-size baseline ---------------------------------------
def _grid_with_mixtures(mixtures: int = 3) -> tuple[Any, Any]:
    """The grid world's fast settings with ``mixtures`` test mixtures, and its second unit."""
    from dataclasses import replace

    settings = load_experiment(EXPERIMENTS / "gridworld.toml", fast=True)
    settings = replace(settings, evaluation=replace(settings.evaluation, test_mixtures=mixtures))
    return settings, units(settings)[1]


def _generator(seed: dict) -> Any:
    """The generator of a record's seed sequence (``{"entropy": ..., "spawn_key": [...]}``)."""
    import numpy as np

    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed["entropy"],
                                                                      spawn_key=tuple(seed["spawn_key"]))))


def test_a_held_out_set_shares_no_draw_with_the_in_sample_one() -> None:
    import numpy as np

    from irlx.sampling import sample_mixture

    settings, unit = _grid_with_mixtures()
    inputs = unit_inputs(settings, unit)
    provenance = inputs.provenance
    streams_used = [tuple(s["spawn_key"]) for key in ("demos", "test_mixtures", "test_demos", "held_out")
                    for s in provenance[key]] + [tuple(provenance["experts"]["spawn_key"])]
    assert len(set(streams_used)) == len(streams_used)  # every input its own stream
    m, length = unit.demos, settings.demos.length
    for i, strategy in enumerate(inputs.test):
        assert strategy.held_out is not None and strategy.held_out.shape == strategy.demos.shape == (m, length)
        # each set is exactly the draws of the stream its record names
        assert np.allclose(_generator(provenance["test_mixtures"][i]).dirichlet(np.ones(len(inputs.experts))),
                           strategy.mixture)
        for key, trajectories in (("test_demos", strategy.demos), ("held_out", strategy.held_out)):
            again, _ = sample_mixture(inputs.built.mdp, inputs.policies, strategy.mixture, m, length,
                                      _generator(provenance[key][i]))
            assert np.array_equal(again, trajectories), key
        in_sample = {tuple(t) for t in strategy.demos}
        assert not any(tuple(t) in in_sample for t in strategy.held_out)  # no trajectory shared
    (record,) = run_unit(settings, type(unit)(unit.repetition, unit.demos, ("eps-0.1",)))
    # the match is fitted to the in-sample set; the held-out error is against the other one
    from irlx.sampling import empirical_feature_expectations

    library = learn_setting(settings, unit, inputs, "eps-0.1").library
    for match, strategy in zip(record["test"], inputs.test, strict=True):
        assert strategy.held_out is not None
        mu_a = np.asarray(match["lambda"]) @ library.mu[match["policy_ids"]]
        in_mu, out_mu = (empirical_feature_expectations(inputs.built.mdp, t) for t in (strategy.demos,
                                                                                         strategy.held_out))
        assert match["error_fit"] == pytest.approx(np.linalg.norm(mu_a - in_mu), abs=1e-9)
        assert match["error_held_out"] == pytest.approx(np.linalg.norm(mu_a - out_mu), abs=1e-9)
        assert match["error_exact"] == pytest.approx(np.linalg.norm(mu_a - strategy.exact_mu), abs=1e-9)


def test_the_same_size_baseline_matches_a_subset_of_no_transfers_library() -> None:
    settings, unit = _grid_with_mixtures()
    records = {r["setting"]: r for r in run_unit(settings, type(unit)(unit.repetition, unit.demos,
                                                                      (NO_TRANSFER, "eps-0.2")))}
    baseline, transfer = records[NO_TRANSFER], records["eps-0.2"]
    assert baseline["same_size"] is None
    same = transfer["same_size"]
    assert same["size"] == transfer["stored_policies"] < same["of"] == baseline["stored_policies"]
    assert len(set(same["policy_ids"])) == same["size"] and all(0 <= i < same["of"] for i in same["policy_ids"])
    for sub, pooled in zip(same["test"], baseline["test"], strict=True):
        assert set(sub["policy_ids"]) <= set(same["policy_ids"])
        # a subset's hull lies inside the pool's: its closest point is no closer
        assert sub["error_fit"] >= pooled["error_fit"] - 1e-7
    # learned without its baseline in the unit, the transfer record's same-size baseline is the same
    (alone,) = run_unit(settings, type(unit)(unit.repetition, unit.demos, ("eps-0.2",)))
    assert alone["same_size"] == same


# ---- provenance: every record names the seeds its inputs were drawn from ------------------------------------
def test_a_records_seeds_rebuild_its_experts_and_demonstrations(fast_results: Path) -> None:
    import numpy as np

    from irlx.sampling import sample_trajectories

    settings = load_experiment(EXPERIMENTS / "gridworld.toml", fast=True)
    record = next(r for r in records_of(fast_results, "gridworld") if r["repetition"] == 1)
    unit = next(u for u in units(settings) if (u.repetition, u.demos) == (1, record["demos"]))
    inputs = unit_inputs(settings, unit)
    provenance = record["provenance"]
    experts = settings.env.experts(inputs.built, settings.experts, settings.demos.length,
                                   _generator(provenance["experts"]))
    assert all(np.array_equal(a.policy, b.policy) for a, b in zip(experts, inputs.experts, strict=True))
    for j, strategy in enumerate(inputs.train):
        again = sample_trajectories(inputs.built.mdp, experts[j].policy, unit.demos, settings.demos.length,
                                    _generator(provenance["demos"][j]))
        assert np.array_equal(again, strategy.demos)


@pytest.mark.parametrize("experiment", ["gridworld", "minigolf"])
def test_a_records_model_command_rebuilds_its_model(fast_results: Path, tmp_path: Path, experiment: str) -> None:
    """``irlx mdp create ... --seed`` as the record gives it: the same fingerprint (mini-golf's seed is
    ``[model].seed``, which records once logged as ``seed + repetition``)."""
    import shlex

    record = next(r for r in records_of(fast_results, experiment) if r["repetition"] == 1)
    model = record["provenance"]["model"]
    args = shlex.split(model["command"].replace(" NAME ", " rebuilt "))
    assert args[:3] == ["irlx", "mdp", "create"] and f"--seed {record['model_seed']}" in model["command"]
    created = irlx([*args[1:], "--store", tmp_path / "store"], EXPERIMENTS.parent)
    assert created.returncode == 0, created.stderr
    assert f"fingerprint {model['fingerprint']}" in created.stdout
