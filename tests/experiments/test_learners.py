"""The learners experiment (``experiments/learners.toml``): every learner with and without transfer, and its report.

The fast preset is run once through the CLI; its records are checked against what they
must hold (one per learner, setting, repetition; the projection's the same as a file
without ``learners``; each regret its closed form from the stored weight and feature
expectations, bounded below by what a soft expert may leave), and the report's
rows against a recomputation from the records (numpy for the spreads, scipy's paired t
test for the intervals).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from irlx.cli import app
from irlx.experiments import NO_TRANSFER, load_experiment, read_records, units
from irlx.experiments.learners_report import COLUMNS, METRICS
from irlx.library import LEARNER_NAMES
from irlx.transfer import MCE
from tests.helpers_experiments import EXPERIMENTS, by_run_id, irlx, run_fast

LEARNERS = EXPERIMENTS / "learners.toml"
#: the grid world's learners: every one, maximum causal entropy IRL among them
ALL = (*LEARNER_NAMES, MCE)
LINE = 'learners = ["projection", "mwal", "lpal", "mce"]'
FAST_SETTINGS = ["no-transfer", "eps-0.1", "eps-0.5"]
#: T log(M) / (1 - gamma) for the file's soft experts: how much any policy may beat one per unit of ||w||_1
SOFT_SLACK = 0.2 * math.log(9) / (1 - 0.9)


@pytest.fixture(scope="module")
def learner_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The fast preset of experiments/learners.toml run through the CLI, and ``irlx report learners`` on it."""
    cwd = tmp_path_factory.mktemp("learners")
    run_fast("learners", cwd / "results", cwd)
    outcome = irlx(["report", "learners", "results", "--out", "out"], cwd)
    assert outcome.returncode == 0, outcome.stderr
    return cwd


def records(cwd: Path) -> list[dict]:
    return read_records(cwd / "results" / "learners" / "runs.jsonl")


def test_a_record_per_learner_setting_and_repetition(learner_run: Path) -> None:
    got = records(learner_run)
    settings = load_experiment(LEARNERS, fast=True)
    assert settings.learners == ALL
    expected = {(learner, setting, rep) for learner in ALL for setting in FAST_SETTINGS
                for rep in range(settings.repetitions)}
    assert {(r["learner"], r["setting"], r["repetition"]) for r in got} == expected
    assert len(got) == len(expected) == len(by_run_id(got))
    for record in got:
        assert record["run_id"] == f"{record['learner']}:{record['setting']}-m{record['demos']}-r{record['repetition']}"
        # every stored policy was solved for in this run: the library starts empty
        assert 0 < record["stored_policies"] <= record["solves"]
        assert (record["same_size"] is None) == (record["setting"] == NO_TRANSFER)


def test_the_learners_differ(learner_run: Path) -> None:
    """Three learners over the same inputs: their baselines' mixtures are not all the same."""
    got = records(learner_run)
    lambdas = {r["learner"]: [row["lambda"] for row in r["train"]] for r in got
               if r["setting"] == NO_TRANSFER and r["repetition"] == 0}
    assert len({json.dumps(v) for v in lambdas.values()}) > 1


def test_the_projections_records_are_those_of_a_file_without_learners(learner_run: Path, tmp_path: Path) -> None:
    text = LEARNERS.read_text(encoding="utf-8")
    plain = text.replace(LINE + "\n", "")
    assert plain != text
    (tmp_path / "plain.toml").write_text(plain, encoding="utf-8")
    outcome = irlx(["experiment", "run", tmp_path / "plain.toml", "--fast", "--results", "results"], tmp_path)
    assert outcome.returncode == 0, outcome.stderr
    legacy = by_run_id(read_records(tmp_path / "results" / "learners" / "runs.jsonl"))
    ours = by_run_id([r for r in records(learner_run) if r["learner"] == "projection"])
    assert len(legacy) == len(ours)
    for run, record in ours.items():
        assert "learner" not in legacy[run.removeprefix("projection:")]
        stripped = {k: v for k, v in record.items() if k not in ("learner", "regret", "train_regret", "run_id")}
        assert stripped == {k: v for k, v in legacy[run.removeprefix("projection:")].items() if k != "run_id"}


def test_regret_is_its_closed_form_from_the_stored_weight_and_mus(learner_run: Path) -> None:
    for record in records(learner_run):
        rows = record["regret"]
        assert [row["name"] for row in rows] == [row["name"] for row in record["train"]] == record["strategies"]
        for row, train in zip(rows, record["train"], strict=True):
            w, mu_e, mu = (np.array(row[k]) for k in ("weight", "mu_expert", "mu"))
            assert row["regret"] == pytest.approx(float(w @ mu_e - w @ mu), abs=1e-12)
            # the stored mus are the ones whose distance the record's exact error is
            assert train["error_exact"] == pytest.approx(float(np.linalg.norm(mu - mu_e)), abs=1e-12)
            # a soft expert (temperature T) maximises theta^T mu + H for theta = (w / ||w||_1) / T, and
            # 0 <= H <= log(M) / (1 - gamma): no policy earns more than T log(M) / (1 - gamma) per unit of ||w||_1
            assert row["regret"] >= -float(np.abs(w).sum()) * SOFT_SLACK - 1e-8
        assert record["train_regret"] == pytest.approx(np.mean([row["regret"] for row in rows]), abs=1e-12)


def test_the_report_rows_are_recomputed_from_the_records(learner_run: Path) -> None:
    report = json.loads((learner_run / "out" / "learners.json").read_text())
    got = records(learner_run)
    assert [(row["learner"], row["setting"]) for row in report["rows"]] == [
        (learner, setting) for learner in ALL for setting in FAST_SETTINGS]
    for row in report["rows"]:
        group = [r for r in got if r["learner"] == row["learner"] and r["setting"] == row["setting"]]
        assert row["runs"] == len(group) == 2
        for _, key, _ in COLUMNS:
            values = [r[key] for r in group if r.get(key) is not None]
            if not values:
                assert row[key] is None
                continue
            assert row[key] == pytest.approx([np.mean(values), np.std(values, ddof=1)], abs=1e-12)


def test_the_paired_intervals_are_against_the_learners_own_no_transfer(learner_run: Path) -> None:
    report = json.loads((learner_run / "out" / "learners.json").read_text())
    got = records(learner_run)
    compared = [c for c in report["comparisons"] if c["against"] == "no transfer"]
    assert {(c["learner"], c["setting"], c["metric"]) for c in compared} == {
        (learner, setting, key) for learner in ALL for setting in FAST_SETTINGS[1:] for key, _ in METRICS}
    for row in compared:
        def by_rep(setting: str, row: dict = row) -> dict[int, float]:
            return {r["repetition"]: r[row["metric"]] for r in got
                    if r["learner"] == row["learner"] and r["setting"] == setting}

        own, base = by_rep(row["setting"]), by_rep(NO_TRANSFER)
        a, b = np.array([own[k] for k in sorted(own)]), np.array([base[k] for k in sorted(own)])
        assert row["setting_mean"] == pytest.approx(a.mean(), abs=1e-12)
        assert row["baseline_mean"] == pytest.approx(b.mean(), abs=1e-12)
        assert row["mean"] == pytest.approx((a - b).mean(), abs=1e-12)
        if np.std(a - b) > 0:
            interval = stats.ttest_rel(a, b).confidence_interval(0.95)
            assert [row["low"], row["high"]] == pytest.approx([interval.low, interval.high], rel=1e-9, abs=1e-12)


def test_the_statuses_are_counted_from_the_records(learner_run: Path) -> None:
    """Each row's statuses: how every training strategy of its records ended, counted; the markdown prints them."""
    report = json.loads((learner_run / "out" / "learners.json").read_text())
    text = (learner_run / "out" / "learners.md").read_text()
    got = records(learner_run)
    for row in report["rows"]:
        ended = [t["status"] for r in got if r["learner"] == row["learner"] and r["setting"] == row["setting"]
                 for t in r["train"]]
        assert all(isinstance(status, str) for status in ended) and sum(row["statuses"].values()) == len(ended)
        assert row["statuses"] == {status: ended.count(status) for status in set(ended)}
        assert (f"| {row['learner']} | {row['setting']} | "
                + ", ".join(f"{s} {c}" for s, c in sorted(row["statuses"].items())) + " |") in text
    assert any(status in ("matched", "capped", "stopped") for r in got if r["learner"] == "mce"
               for status in (t["status"] for t in r["train"]))


def test_the_markdown_names_every_learner_and_setting(learner_run: Path) -> None:
    text = (learner_run / "out" / "learners.md").read_text()
    for learner in ALL:
        for setting in FAST_SETTINGS:
            assert f"| {learner} | {setting} |" in text
    assert "regret" in text and "95% interval" in text


def test_the_paper_tables_leave_a_learners_experiment_to_its_own_report(learner_run: Path, tmp_path: Path) -> None:
    outcome = irlx(["report", "all", learner_run / "results", "--out", tmp_path / "all"], tmp_path)
    assert outcome.returncode == 0, outcome.stderr
    made = {p.name for p in (tmp_path / "all").iterdir()}
    assert {"learners.md", "learners.json", "README.md"} <= made
    assert not any(name.startswith(("table", "fig3", "paired")) for name in made), made


def test_a_file_without_learners_runs_the_projection_as_before() -> None:
    settings = load_experiment(EXPERIMENTS / "gridworld.toml", fast=True)
    assert settings.learners == ()
    assert all(run == setting for unit in units(settings) for run, setting in zip(unit.settings, settings.settings,
                                                                                    strict=True))


BAD_LEARNERS = [
    pytest.param('learners = ["projection", "maxent"]', "unknown learner 'maxent'", id="unknown"),
    pytest.param('learners = ["mwal", "mwal"]', "more than once", id="repeated"),
    pytest.param("learners = []", "learners must be a non-empty list", id="empty"),
    pytest.param('learners = "mwal"', "learners must be a non-empty list", id="not-a-list"),
    pytest.param('learners = ["projection", "lpal"]\nsettings = ["no-transfer", "hull:0.1"]',
                 "'eps-0.1-hull' is the projection's hull step, which learner 'lpal' has not", id="hull-for-lpal"),
    pytest.param('learners = ["mce"]\nsettings = ["no-transfer", "hull:0.1"]',
                 "'eps-0.1-hull' is the projection's hull step, which learner 'mce' has not", id="hull-for-mce"),
]
BAD_FAST = [
    pytest.param("evaluation = { test_mixtures = 3, noise_draws = 5, rollouts = 5 }",
                 "learner 'mce' is evaluated exactly, without rollouts", id="mce-rollouts"),
    pytest.param("experts = { count = 3, temperature = -1.0 }", "experts.temperature must be >= 0",
                 id="negative-temperature"),
]


@pytest.mark.parametrize(("line", "fragment"), BAD_FAST)
def test_a_bad_fast_override_for_mce_exits_2_with_one_line(tmp_path: Path, line: str, fragment: str) -> None:
    text = LEARNERS.read_text(encoding="utf-8")
    key = line.split(" =")[0]
    old = next(row for row in text.splitlines() if row.startswith(f"{key} = {{"))
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, line), encoding="utf-8")
    result = CliRunner().invoke(app, ["experiment", "run", str(path), "--fast", "--results", str(tmp_path / "r")])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and fragment in lines[0], result.stderr
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(("line", "fragment"), BAD_LEARNERS)
def test_a_bad_learners_entry_exits_2_with_one_line(tmp_path: Path, line: str, fragment: str) -> None:
    text = LEARNERS.read_text(encoding="utf-8").replace(LINE, line)
    if "settings = " in line:
        text = text.replace('settings = ["no-transfer", 0.1, 0.5]\n', "", 1)
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    result = CliRunner().invoke(app, ["experiment", "run", str(path), "--fast", "--results", str(tmp_path / "r")])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and fragment in lines[0], result.stderr
    assert not (tmp_path / "r").exists()


def test_mwal_is_not_given_a_hull_step_in_the_shipped_files() -> None:
    for name in ("learners.toml", "learners-minigolf.toml"):
        for fast in (False, True):
            settings = load_experiment(EXPERIMENTS / name, fast=fast)
            assert settings.learners == (ALL if name == "learners.toml" else LEARNER_NAMES)
            assert settings.repetitions >= (2 if fast else 5)
            assert not any(s.endswith("-hull") for s in settings.settings)
            assert math.prod((len(settings.learners), len(settings.settings))) == len(units(settings)[0].settings)


FROZENLAKE = EXPERIMENTS / "learners-frozenlake.toml"


def test_a_gymnasium_experiments_model_is_the_one_mdp_create_gymnasium_stores(tmp_path: Path) -> None:
    """learners-frozenlake.toml: the unit's model has the fingerprint of the stored model its provenance command
    builds, and each soft expert's exact mu is its policy's, by a dense solve of the occupancy."""
    from irlx.experiments.unit import model_command, unit_inputs
    from irlx.store import Store

    settings = load_experiment(FROZENLAKE, fast=True)
    assert settings.environment == "gymnasium" and settings.learners == ALL and settings.experts.temperature > 0
    inputs = unit_inputs(settings, units(settings)[0])
    mdp = inputs.built.mdp
    command = model_command(settings, mdp.params.get("seed")).split()
    assert command[:4] == ["irlx", "mdp", "create", "gymnasium"]
    store = tmp_path / "store"
    result = CliRunner().invoke(app, ["mdp", "create", "gymnasium", "lake", *command[5:], "--store", str(store)])
    assert result.exit_code == 0, result.output
    assert Store(store).load_model("lake").fingerprint == mdp.fingerprint
    P = mdp.transitions.toarray().reshape(mdp.n_actions, mdp.n_states, mdp.n_states)
    for expert in inputs.experts:
        policy = expert.policy  # (N, M) soft
        np.testing.assert_allclose(policy.sum(axis=1), 1.0, atol=1e-12)
        P_pi = np.einsum("sa,ast->st", policy, P)
        d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.alpha)
        np.testing.assert_allclose(expert.mu, mdp.features.T @ d, atol=1e-9)


@pytest.mark.parametrize(("old", "new", "fragment"), [
    ('env = "FrozenLake8x8-v1"', 'env = "NoSuchLake-v0"', "cannot make Gymnasium env 'NoSuchLake-v0'"),
    ('env = "FrozenLake8x8-v1"', 'env = "FrozenLake8x8-v1"\nenv_kwargs = "[1]"', "must be a JSON object"),
])
def test_a_bad_gymnasium_model_exits_2_with_one_line(tmp_path: Path, old: str, new: str, fragment: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(FROZENLAKE.read_text(encoding="utf-8").replace(old, new), encoding="utf-8")
    result = CliRunner().invoke(app, ["experiment", "run", str(path), "--fast", "--results", str(tmp_path / "r")])
    assert result.exit_code == 2, (result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.toml" in lines[0] and fragment in lines[0], result.stderr
    assert not (tmp_path / "r").exists()


def test_deterministic_experts_hash_as_before_the_temperature_key(tmp_path: Path) -> None:
    """``[experts] temperature = 0`` is the experts every grid file had before the key: its records stay valid
    (the same config hash as the file without the key), and a soft temperature makes them stale."""
    text = (EXPERIMENTS / "gridworld.toml").read_text(encoding="utf-8")
    assert "[experts]\n" in text and "temperature" not in text
    hashes = {}
    for name, extra in (("none", ""), ("zero", "temperature = 0.0\n"), ("soft", "temperature = 0.2\n")):
        path = tmp_path / f"{name}.toml"
        path.write_text(text.replace("[experts]\n", "[experts]\n" + extra), encoding="utf-8")
        settings = load_experiment(path)
        assert settings.experts.temperature == (0.2 if name == "soft" else 0.0)
        hashes[name] = settings.config_hash()
    assert hashes["none"] == hashes["zero"] != hashes["soft"]

    @dataclasses.dataclass(frozen=True)
    class ExpertsBeforeTheKey:  # the grid world's [experts] table as it was: its count alone
        count: int

    plain = load_experiment(tmp_path / "none.toml")
    before = dataclasses.replace(plain, experts=ExpertsBeforeTheKey(plain.experts.count))
    assert before.config_hash() == hashes["none"]
