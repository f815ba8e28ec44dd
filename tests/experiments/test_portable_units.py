"""A unit's configuration carries its files: a worker with no checkout builds the same model and hash."""

from __future__ import annotations

import shutil
from pathlib import Path

from irlx.envs.minigolf import PAPER_FIELD
from irlx.experiments import Unit, load_experiment, model_seed
from irlx.model import MDP

ROOT = Path(__file__).resolve().parents[2]


def test_a_minigolf_unit_needs_no_field_file_on_the_worker(tmp_path: Path, paper_golf: MDP) -> None:
    (tmp_path / "fields").mkdir()
    shutil.copy(PAPER_FIELD, tmp_path / "fields" / "field.toml")
    text = (ROOT / "experiments" / "minigolf.toml").read_text()
    lines = [('field = "fields/field.toml"' if line.startswith("field =") else line) for line in text.splitlines()]
    (tmp_path / "golf.toml").write_text("\n".join(lines) + "\n")
    settings = load_experiment(tmp_path / "golf.toml", fast=True)
    portable = settings.portable()
    local_hash = settings.config_hash()
    shutil.rmtree(tmp_path / "fields")  # what a worker without the checkout sees
    assert portable.config_hash() == local_hash
    unit = Unit(0, settings.demos.counts[0])
    built = portable.env.build(portable.model, Path(portable.base_dir), model_seed(portable, unit), portable.input_text)
    assert built.context is not None and built.mdp.fingerprint == paper_golf.fingerprint
