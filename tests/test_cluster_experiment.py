"""The clustering experiment's fast preset through the CLI, and its report from the logged records alone."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from irlx.cli import app
from irlx.cluster_experiment import load
from irlx.partitions import adjusted_rand_index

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

