"""The clustering experiment's fast preset through the CLI, and its report from the logged records alone."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from irlx.cli import app
from irlx.clustering.partitions import adjusted_rand_index
from irlx.experiments import ClusteringSettings, Unit, load_experiment

EXPERIMENT = Path(__file__).resolve().parents[2] / "experiments" / "clustering.toml"


def test_fast_preset_logs_records_and_reports_them(tmp_path: Path) -> None:
    runner = CliRunner()
    results = tmp_path / "results"
    ran = runner.invoke(app, ["experiment", "run", str(EXPERIMENT), "--fast", "--results", str(results)])
    assert ran.exit_code == 0, ran.output
    records = [json.loads(line) for line in (results / "clustering" / "runs.jsonl").read_text().splitlines()]
    config = load_experiment(EXPERIMENT, fast=True)
    assert isinstance(config, ClusteringSettings)
    assert sorted(r["demos"] for r in records) == sorted(config.demos.counts) * config.repetitions
    for record in records:
        confusion = np.asarray(record["confusion"])
        assert confusion.sum() == record["trajectories"] == record["demos"] * config.model.features
        truth = np.repeat(np.arange(confusion.shape[0]), confusion.sum(axis=1))
        labels = np.concatenate([np.repeat(np.arange(confusion.shape[1]), row) for row in confusion])
        assert record["ari"] == adjusted_rand_index(truth, labels)  # the logged ARI is that of its matrix
    again = runner.invoke(app, ["experiment", "run", str(EXPERIMENT), "--fast", "--results", str(results)])
    assert again.exit_code == 0 and "0 runs done" in again.output  # nothing recomputed
    reported = runner.invoke(app, ["report", "clustering", str(results)])
    assert reported.exit_code == 0, reported.output
    table = (results / "clustering.md").read_text()
    assert "| 3 |" in table and "| 6 |" in table and (results / "clustering_confusion.png").stat().st_size > 0
    everything = runner.invoke(app, ["report", "all", str(results), "--out", str(tmp_path / "all")])
    assert everything.exit_code == 0, everything.output  # the clustering records alone are something to render
    assert (tmp_path / "all" / "clustering.md").read_text() == table
    assert "clustering.md" in (tmp_path / "all" / "README.md").read_text()



def test_a_run_draws_its_model_demos_and_em_from_the_units_purpose_streams(monkeypatch) -> None:
    """As the other experiments: the keyed model seed of r, demos and EM from unit (r, m)'s own streams."""
    from irlx import streams
    from irlx.demos import feature_expert_demos
    from irlx.envs.gridworld import gridworld
    from irlx.experiments import clustering as cluster_experiment

    seen = {}
    real = cluster_experiment.cluster_demonstrations

    def spy(mdp, trajectories, library, **arguments):
        seen.update(mdp=mdp, trajectories=trajectories, seed=arguments["settings"].seed)
        return real(mdp, trajectories, library, **arguments)

    monkeypatch.setattr(cluster_experiment, "cluster_demonstrations", spy)
    config = load_experiment(EXPERIMENT, fast=True)
    model, seed = config.model, config.seed
    [record] = cluster_experiment.run_unit(config, Unit(1, 3, config.runs()))
    keyed = int(np.random.SeedSequence(seed, spawn_key=(streams.purpose_key(streams.MODEL), 1)).generate_state(1)[0])
    rebuilt = gridworld(model.size, n_features=model.features, seed=keyed)  # `mdp create --seed` rebuilds it
    assert seen["mdp"].fingerprint == rebuilt.fingerprint and record["model_seed"] == keyed
    unit = streams.root(seed, 1, 3)
    demos = feature_expert_demos(rebuilt, demos=3, length=config.demos.length, seed=unit)
    np.testing.assert_array_equal(seen["trajectories"], demos.trajectories)
    em = streams.seed_sequence(unit, streams.EM)
    assert (seen["seed"].entropy, seen["seed"].spawn_key) == (em.entropy, em.spawn_key)


def test_records_of_other_settings_or_earlier_draws_are_rerun(tmp_path: Path, monkeypatch) -> None:
    """The runner's pending logic: a record counts as done only under this preset's settings and draws."""
    from irlx.experiments import pending, run_id, settings

    config = load_experiment(EXPERIMENT, fast=True)
    total = config.repetitions * len(config.demos.counts)
    log = tmp_path / config.name / "runs.jsonl"
    log.parent.mkdir()

    def record(hash_: str, preset: str = "fast", demos: int = 3) -> str:
        return json.dumps({"experiment": config.name, "preset": preset, "config_hash": hash_,
                           "run_id": run_id("em", Unit(0, demos))}) + "\n"

    # as logged before the one runner: a settings string, no config hash or run id
    log.write_text("".join(json.dumps({"config": "{}", "preset": "fast", "repetition": 0, "demos": m}) + "\n"
                           for m in config.demos.counts))
    assert pending(config, tmp_path) == total
    log.write_text(record(config.config_hash()) + record(config.config_hash(), preset="full", demos=6))
    assert pending(config, tmp_path) == total - 1  # the other preset's record is not this one's
    monkeypatch.setattr(settings, "CLUSTERING_STREAMS", settings.CLUSTERING_STREAMS - 1)
    earlier = config.config_hash()  # of the earlier draws
    monkeypatch.undo()
    assert earlier != config.config_hash()
    log.write_text(record(earlier))
    assert pending(config, tmp_path) == total
    edited = dataclasses.replace(config, seed=config.seed + 1)
    log.write_text(record(edited.config_hash()))
    assert pending(config, tmp_path) == total
