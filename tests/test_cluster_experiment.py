"""The clustering experiment's fast preset through the CLI, and its report from the logged records alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from irlx.cli import app
from irlx.clustering.partitions import adjusted_rand_index
from irlx.experiments.clustering import load

EXPERIMENT = Path(__file__).resolve().parents[1] / "experiments" / "clustering.toml"


def test_fast_preset_logs_records_and_reports_them(tmp_path: Path) -> None:
    runner = CliRunner()
    results = tmp_path / "results"
    ran = runner.invoke(app, ["experiment", "run", str(EXPERIMENT), "--fast", "--results", str(results)])
    assert ran.exit_code == 0, ran.output
    records = [json.loads(line) for line in (results / "clustering" / "runs.jsonl").read_text().splitlines()]
    config = load(EXPERIMENT, fast=True)
    assert sorted(r["demos"] for r in records) == sorted(config["demos"]["counts"]) * config["repetitions"]
    for record in records:
        confusion = np.asarray(record["confusion"])
        assert confusion.sum() == record["trajectories"] == record["demos"] * config["model"]["features"]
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
    config = load(EXPERIMENT, fast=True)
    model, seed = config["model"], config["seed"]
    record = cluster_experiment.run_one(config, 1, 3)
    keyed = int(np.random.SeedSequence(seed, spawn_key=(streams.purpose_key(streams.MODEL), 1)).generate_state(1)[0])
    rebuilt = gridworld(model["size"], n_features=model["features"], seed=keyed)  # `mdp create --seed` rebuilds it
    assert seen["mdp"].fingerprint == rebuilt.fingerprint and record["model_seed"] == keyed
    unit = streams.root(seed, 1, 3)
    demos = feature_expert_demos(rebuilt, demos=3, length=config["demos"]["length"], seed=unit)
    np.testing.assert_array_equal(seen["trajectories"], demos.trajectories)
    em = streams.seed_sequence(unit, streams.EM)
    assert (seen["seed"].entropy, seen["seed"].spawn_key) == (em.entropy, em.spawn_key)


def test_records_of_the_earlier_random_draws_are_rerun(tmp_path: Path) -> None:
    """A record logged before the purpose streams (its config without ``streams``) is not taken as done."""
    from irlx.experiments.clustering import _settings_of, pending

    config = load(EXPERIMENT, fast=True)
    earlier = json.loads(_settings_of(config))
    del earlier["streams"]
    log = tmp_path / config["name"] / "runs.jsonl"
    log.parent.mkdir()
    spawned = {**earlier, "streams": 2}  # EM's draws from spawned children, before they were keyed by name
    log.write_text("".join(json.dumps({"config": json.dumps(c, sort_keys=True), "demos": m}) + "\n"
                           for c in (earlier, spawned) for m in config["demos"]["counts"]))
    assert pending(config, tmp_path) == len(config["demos"]["counts"])  # the earlier records: all to run again
    log.write_text(json.dumps({"config": _settings_of(config), "demos": 3}) + "\n")
    assert pending(config, tmp_path) == len(config["demos"]["counts"]) - 1
