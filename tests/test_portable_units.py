"""A unit's configuration carries its files: a worker with no checkout builds the same model and hash."""

from __future__ import annotations

import shutil
from pathlib import Path

from irlx.envs.minigolf import PAPER_FIELD
from irlx.experiments import build_model, config_hash, load_experiment, portable_config
from irlx.model import MDP

ROOT = Path(__file__).resolve().parents[1]


def test_a_minigolf_unit_needs_no_field_file_on_the_worker(tmp_path: Path, paper_golf: MDP) -> None:
    (tmp_path / "fields").mkdir()
    shutil.copy(PAPER_FIELD, tmp_path / "fields" / "field.toml")
    text = (ROOT / "experiments" / "minigolf.toml").read_text()
    lines = [('field = "fields/field.toml"' if line.startswith("field =") else line) for line in text.splitlines()]
    (tmp_path / "golf.toml").write_text("\n".join(lines) + "\n")
    config = load_experiment(tmp_path / "golf.toml", fast=True)
    portable = portable_config(config)
    local_hash = config_hash(config)
    shutil.rmtree(tmp_path / "fields")  # what a worker without the checkout sees
    assert config_hash(portable) == local_hash
    remote_mdp, field = build_model(portable, 0)
    assert field is not None and remote_mdp.fingerprint == paper_golf.fingerprint
