"""``make reproduce``: every experiment file runs and every learners report reaches the README.

The fast presets of the mini-golf and FrozenLake learners files run through the CLI, the
mini-golf one on a copy of the cache the session's fast ``minigolf.toml`` left (the same
field, seed and ``[experts]``: its model and hole experts are read, not recomputed); its
experts are checked against a selection run here from the repetition's own stream, and
``irlx report all --readme`` fills each file's README block with its report.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from irlx import streams
from irlx.envs.minigolf import Field
from irlx.envs.minigolf.experts import hole_experts
from irlx.experiments import load_experiment, read_records
from irlx.model import MDP
from tests.helpers_experiments import EXPERIMENTS, REPO_ROOT, irlx, run_fast

LEARNER_FILES = ("learners-minigolf", "learners-frozenlake", "learners-minigolf-mce")


def lanes() -> list[list[str]]:
    """The experiment files of each lane of ``make reproduce``, in their order."""
    text = (REPO_ROOT / "Makefile").read_text(encoding="utf-8")
    return [found.split() for found in re.findall(r"^REPRODUCE_[AB] := (.*)$", text, re.M)]


def test_make_reproduce_runs_every_experiment_file_minigolf_before_its_learners() -> None:
    found = lanes()
    assert len(found) == 2
    names = [name for lane in found for name in lane]
    assert sorted(names) == sorted(p.stem for p in EXPERIMENTS.glob("*.toml"))
    (golf,) = [lane for lane in found if "minigolf" in lane]
    # their experts come from the cache minigolf left
    assert golf.index("minigolf") < golf.index("learners-minigolf") < golf.index("learners-minigolf-mce")


@pytest.mark.parametrize("name", ["learners-minigolf", "learners-minigolf-mce"])
def test_the_minigolf_files_select_the_same_experts(name: str) -> None:
    """The learners' mini-golf files read minigolf.toml's hole experts: the same seed, field, length and [experts]."""
    for fast in (False, True):
        paper, learners = (load_experiment(EXPERIMENTS / f"{n}.toml", fast=fast) for n in ("minigolf", name))
        assert (paper.seed, paper.model, paper.experts, paper.demos.length) == \
            (learners.seed, learners.model, learners.experts, learners.demos.length)


@pytest.fixture(scope="module")
def learner_files_run(fast_results: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    cwd = tmp_path_factory.mktemp("learner-files")
    shutil.copytree(fast_results / "results" / ".cache", cwd / "results" / ".cache")
    for name in LEARNER_FILES:
        run_fast(name, cwd / "results", cwd)
    return cwd


@pytest.mark.parametrize("name", LEARNER_FILES)
def test_a_record_per_learner_setting_and_repetition(learner_files_run: Path, name: str) -> None:
    settings = load_experiment(EXPERIMENTS / f"{name}.toml", fast=True)
    got = read_records(learner_files_run / "results" / name / "runs.jsonl")
    expected = {(learner, setting, rep) for learner in settings.learners for setting in settings.settings
                for rep in range(settings.repetitions)}
    assert sorted((r["learner"], r["setting"], r["repetition"]) for r in got) == sorted(expected)


def test_the_cached_experts_are_those_a_selection_finds(learner_files_run: Path, paper_golf: MDP,
                                                        paper_field: Field) -> None:
    settings = load_experiment(EXPERIMENTS / "learners-minigolf.toml", fast=True)
    got = read_records(learner_files_run / "results" / "learners-minigolf" / "runs.jsonl")
    record = next(r for r in got if r["repetition"] == 1)
    assert record["provenance"]["model"]["fingerprint"] == paper_golf.fingerprint
    experts = settings.experts
    chosen = hole_experts(paper_golf, paper_field, candidates=experts.candidates, episodes=experts.selection_episodes,
                          length=settings.demos.length, min_sinks=experts.min_sinks, min_share=experts.min_share,
                          max_candidates=experts.max_candidates,
                          rng=streams.stream(streams.root(settings.seed, 1), streams.EXPERTS))
    for row, expert in zip(record["regret"], chosen, strict=True):
        np.testing.assert_array_equal(row["weight"], expert.weight)
        np.testing.assert_array_equal(row["mu_expert"], expert.mu)


def test_report_all_fills_each_learner_files_readme_block(learner_files_run: Path, tmp_path: Path) -> None:
    readme = tmp_path / "README.md"
    readme.write_text("".join(f"# {name}\n<!-- irlx report: {name} -->\nold\n<!-- /irlx report -->\n"
                              for name in LEARNER_FILES), encoding="utf-8")
    outcome = irlx(["report", "all", learner_files_run / "results", "--out", tmp_path / "out", "--readme", readme],
                   tmp_path)
    assert outcome.returncode == 0, outcome.stderr
    text = readme.read_text(encoding="utf-8")
    for name in LEARNER_FILES:
        report = (tmp_path / "out" / f"{name}.md").read_text(encoding="utf-8").strip()
        assert f"Learners ({name}," in report
        assert f"<!-- irlx report: {name} -->\n\n{report}\n\n<!-- /irlx report -->" in text
    assert "old" not in text
    real = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    for name in LEARNER_FILES:
        assert f"<!-- irlx report: {name} -->" in real


def test_every_learners_block_of_the_readme_was_made_under_its_experiment_files_current_config() -> None:
    """A README block is as fresh as the run that rendered it (``report --readme`` keeps a block whose report
    it did not render): each learners block names its records' config hash (settings, input files, record
    version), which must be its experiment file's full preset's hash now."""
    text = (REPO_ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"<!-- irlx report: (\S+) -->\n(.*?)<!-- /irlx report -->", text, re.S)
    hashes = {s.name: s.config_hash() for s in map(load_experiment, EXPERIMENTS.glob("*.toml"))
              if getattr(s, "learners", ())}
    seen = {}
    for name, body in blocks:
        title = re.match(r"\s*Learners \(([^,]+),", body)
        if title is None:
            continue
        experiment = title[1]
        seen[experiment] = re.findall(rf"Records of {re.escape(experiment)} at config hash `([0-9a-f]+)`", body)
        assert seen[experiment] == [hashes[experiment]], \
            f"README block {name!r} is stale: rerun its experiment and `irlx report all results --readme README.md`"
    assert set(seen) == set(hashes)  # every learners file has its block
