"""A number on the command line never starts unbounded work (issue 25, item 5).

``render --length 100000000`` or ``--episodes 10000000`` ran on for a quarter of an hour; each
count that sets work is now refused past its limit (docs/cli.md, "Limits") in one line, exit 2,
before any work: run in a child process with a timeout, so that a regression fails instead of
hanging the suite.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from irlx.envs.gridworld import gridworld
from irlx.limits import MAX_FEATURES, MAX_LENGTH
from irlx.model import MDP
from irlx.render import MAX_DRAWN_STEPS, MAX_EPISODES
from irlx.render import MAX_LENGTH as MAX_RENDER_LENGTH
from irlx.store import Store
from tests.helpers_reliability import run_cli, run_subprocess, store_state


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("bounded") / "store"
    Store.open(root).save_model("g", gridworld(5, n_features=5, seed=0))
    assert run_cli(["learn", "g", "--mu", "1,1,1,1,1"], root).exit_code == 0
    return root


def _refused(args: list[str], store: Path, *fragments: str) -> None:
    before = store_state(store)
    outcome = run_subprocess(args, store, timeout=90)
    lines = outcome.stderr.splitlines()
    assert outcome.exit_code == 2 and len(lines) == 1, outcome.stderr[-2000:]
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert store_state(store) == before


@pytest.mark.parametrize(("option", "value", "limit"), [
    ("--length", 100_000_000, MAX_RENDER_LENGTH), ("--episodes", 10_000_000, MAX_EPISODES)])
def test_render_refuses_a_size_past_its_limit(store: Path, tmp_path: Path, option: str, value: int,
                                              limit: int) -> None:
    _refused(["render", "g", str(tmp_path / "out.png"), "--library", "default", option, str(value)], store,
             f"{option} {value} is past its limit of {limit:,}")
    assert not (tmp_path / "out.png").exists()


def test_render_of_mini_golf_bounds_the_shots_drawn(tmp_path: Path, paper_golf: MDP) -> None:
    root = tmp_path / "store"
    Store.open(root).save_model("golf", paper_golf)
    most = MAX_DRAWN_STEPS["minigolf"]
    outcome = run_cli(["render", "golf", tmp_path / "out.png", "--episodes", "100", "--length", "100"], root)
    assert outcome.exit_code == 2 and len(outcome.stderr.splitlines()) == 1, outcome.stderr
    assert f"--episodes x --length 10000 is past its limit of {most:,}" in outcome.stderr


def test_render_at_its_limits_draws(store: Path, tmp_path: Path) -> None:
    outcome = run_cli(["render", "g", tmp_path / "out.png", "--library", "default", "--episodes", str(MAX_EPISODES),
                       "--length", str(MAX_RENDER_LENGTH)], store)
    assert outcome.exit_code == 0, outcome.stderr
    assert (tmp_path / "out.png").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("args", [
    ["match", "g", "--mu", "1,1,1,1,1", "--rollouts", "1", "--length", str(10 * MAX_LENGTH)],
    ["demo", "generate", "g", "d", "--experts", "1", "--demos", "1", "--length", str(10 * MAX_LENGTH)],
], ids=["match", "demo-generate"])
def test_a_rollout_or_demonstration_length_past_its_limit_is_refused(store: Path, args: list[str]) -> None:
    _refused(args, store, f"--length {10 * MAX_LENGTH} is past its limit of {MAX_LENGTH:,}")


def test_a_grid_world_of_a_billion_features_is_refused(store: Path) -> None:
    _refused(["mdp", "create", "gridworld", "h", "--size", "3", "--features", "1000000000"], store,
             f"--features 1000000000 is past its limit of {MAX_FEATURES:,}")
