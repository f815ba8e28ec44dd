"""A unit's configuration carries its files: a worker with no checkout builds the same model and hash."""

from __future__ import annotations

import shutil
from pathlib import Path

from irlx.experiments import build_model, config_hash, load_experiment, portable_config
from irlx.model import MDP

ROOT = Path(__file__).resolve().parents[1]


def test_a_minigolf_unit_needs_no_field_file_on_the_worker(tmp_path: Path, paper_golf: MDP) -> None:
    shutil.copytree(ROOT / "experiments", tmp_path / "experiments")
    config = load_experiment(tmp_path / "experiments" / "minigolf.toml", fast=True)
    portable = portable_config(config)
    local_hash = config_hash(config)
    shutil.rmtree(tmp_path / "experiments")  # what a worker without the checkout sees
    assert config_hash(portable) == local_hash
    remote_mdp, field = build_model(portable, 0)
    assert field is not None and remote_mdp.fingerprint == paper_golf.fingerprint
