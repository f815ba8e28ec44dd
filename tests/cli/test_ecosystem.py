"""The ecosystem commands as a user runs them: `mdp create gymnasium`, `demo export`, `experiment run --scheduler`."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from typer.testing import CliRunner

from irlx.cli import app
from irlx.store import Store
from tests.helpers_reliability import run_cli, store_state

USER_ENV = '''
import gymnasium
from gymnasium import spaces


class Ring(gymnasium.Env):
    """4 states on a ring; resets uniformly to states 0 and 2; no initial_state_distrib."""

    def __init__(self, slip=0.0):
        self.observation_space, self.action_space = spaces.Discrete(4), spaces.Discrete(2)
        self.P = {s: {0: [(1 - slip, (s + 1) % 4, 0, False), (slip, s, 0, False)],
                      1: [(1.0, (s - 1) % 4, 0, False)]} for s in range(4)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 2 * int(self.np_random.integers(2)), {}


def corners(env):
    import numpy as np
    return np.eye(4)[:, [0, 2]]


gymnasium.register(id="Ring-v0", entry_point=Ring)
'''


def ok(args: list[str], store: Path):
    outcome = run_cli(args, store)
    assert outcome.exit_code == 0, outcome.stderr
    return outcome


def refused(args: list[str], store: Path, fragment: str) -> None:
    before = store_state(store)
    outcome = run_cli(args, store)
    assert outcome.exit_code == 2, (outcome.stdout, outcome.stderr)
    lines = outcome.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("irlx: error:") and fragment in lines[0], outcome.stderr
    assert "Traceback" not in outcome.stderr
    assert store_state(store) == before


def test_create_from_frozen_lake_and_show_what_it_was_made_of(tmp_path: Path) -> None:
    store = tmp_path / "store"
    ok(["mdp", "create", "gymnasium", "lake", "--env", "FrozenLake-v1", "--features", "tiles",
        "--env-kwargs", '{"is_slippery": false}', "--gamma", "0.95"], store)
    shown = json.loads(ok(["mdp", "show", "lake", "--json"], store).stdout)
    assert (shown["kind"], shown["states"], shown["actions"], shown["features"]) == ("gymnasium", 16, 4, 4)
    assert shown["gamma"] == 0.95
    assert shown["params"]["env"] == "FrozenLake-v1"
    assert shown["params"]["env_kwargs"] == {"is_slippery": False}
    assert shown["params"]["features"] == "tiles" and shown["params"]["alpha"] == "initial_state_distrib"
    mdp = Store.open(store).load_model("lake")
    np.testing.assert_array_equal(mdp.alpha, gymnasium.make("FrozenLake-v1").unwrapped.initial_state_distrib)


def test_a_users_env_module_and_feature_function_from_the_current_folder(tmp_path: Path, monkeypatch) -> None:
    (tmp_path / "ring_env.py").write_text(USER_ENV)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delitem(sys.modules, "ring_env", raising=False)  # this test's own copy of the module
    store = tmp_path / "store"
    ok(["mdp", "create", "gymnasium", "ring", "--env", "ring_env:Ring-v0", "--features", "ring_env:corners",
        "--seed", "3", "--resets", "2000"], store)
    shown = json.loads(ok(["mdp", "show", "ring", "--json"], store).stdout)
    assert shown["params"]["alpha"] == "estimated" and shown["params"]["resets"] == 2000
    assert shown["params"]["features"] == "ring_env:corners"
    table = ok(["mdp", "show", "ring"], store).stdout
    assert '"alpha": "estimated"' in table
    alpha = Store.open(store).load_model("ring").alpha
    assert alpha[1] == alpha[3] == 0 and abs(alpha[0] - 0.5) < 5 * np.sqrt(0.25 / 2000)


@pytest.mark.filterwarnings("ignore:.*Overriding environment Ring-v0")
@pytest.mark.parametrize(("args", "fragment"), [
    (["--env", "NoSuchEnv-v0"], "NoSuchEnv"),
    (["--env", "CartPole-v1"], "Discrete"),
    (["--env", "FrozenLake-v1", "--env-kwargs", "{not json"], "JSON object"),
    (["--env", "FrozenLake-v1", "--env-kwargs", "[1]"], "JSON object"),
    (["--env", "CliffWalking-v1", "--features", "tiles"], "desc"),
    (["--env", "FrozenLake-v1", "--features", "ring_env:wide"], "[0, 1]"),
    (["--env", "FrozenLake-v1", "--features", "ring_env:corners"], "(16, k)"),
    (["--env", "ring_env:Ring-v0", "--env-kwargs", '{"slip": -0.5}'], "negative"),
])
def test_bad_gymnasium_input_exits_2_with_one_line_and_the_store_unchanged(args, fragment, tmp_path: Path,
                                                                           monkeypatch) -> None:
    (tmp_path / "ring_env.py").write_text(USER_ENV + "\ndef wide(env):\n    import numpy as np\n"
                                          "    return np.full((env.observation_space.n, 1), 2.0)\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delitem(sys.modules, "ring_env", raising=False)  # this test's own copy of the module
    store = tmp_path / "store"
    ok(["mdp", "create", "gymnasium", "existing", "--env", "FrozenLake-v1"], store)
    refused(["mdp", "create", "gymnasium", "new", *args], store, fragment)


def test_demo_export_then_import_then_export_gives_the_same_bytes(tmp_path: Path) -> None:
    store = tmp_path / "store"
    ok(["mdp", "create", "gymnasium", "lake", "--env", "FrozenLake-v1", "--features", "tiles"], store)
    ok(["demo", "generate", "lake", "walks", "--experts", "2", "--demos", "5", "--length", "9"], store)
    first, second = tmp_path / "first.csv", tmp_path / "second.csv"
    ok(["demo", "export", "walks", str(first)], store)
    ok(["demo", "import", "lake", "back", str(first)], store)
    ok(["demo", "export", "back", str(second)], store)
    assert first.read_bytes() == second.read_bytes()
    assert first.read_text().splitlines()[0] == "strategy,episode,t,state"
    assert len(first.read_text().splitlines()) == 1 + 2 * 5 * 9
    assert not list(tmp_path.glob(".*.tmp"))


def test_bad_demo_exports_are_refused_and_write_nothing(tmp_path: Path) -> None:
    store = tmp_path / "store"
    ok(["mdp", "create", "gymnasium", "lake", "--env", "FrozenLake-v1"], store)
    ok(["demo", "generate", "lake", "walks", "--experts", "1", "--demos", "2", "--length", "3"], store)
    refused(["demo", "export", "nothing", str(tmp_path / "x.csv")], store, "nothing")
    refused(["demo", "export", "walks", str(tmp_path / "x.txt")], store, ".csv")
    (tmp_path / "folder").mkdir()
    refused(["demo", "export", "walks", str(tmp_path / "folder")], store, "folder")
    assert not (tmp_path / "x.csv").exists() and not (tmp_path / "x.txt").exists()


def test_import_help_says_episodes_keep_their_first_appearance_order(tmp_path: Path) -> None:
    outcome = run_cli(["demo", "import", "--help"], tmp_path)
    assert "first appear" in " ".join(outcome.stdout.split())


def test_experiment_run_with_an_unreachable_scheduler_is_one_line(tmp_path: Path, monkeypatch) -> None:
    pytest.importorskip("distributed")
    monkeypatch.setattr("irlx.distributed.CONNECT_TIMEOUT", 2.0)
    root = Path(__file__).resolve().parents[2]
    results = tmp_path / "results"
    outcome = CliRunner().invoke(app, ["experiment", "run", str(root / "experiments" / "gridworld.toml"), "--fast",
                                       "--results", str(results), "--scheduler", "tcp://127.0.0.1:9"])
    assert outcome.exit_code == 3  # the surroundings refused, as a full disk does (docs/cli.md)
    assert outcome.stderr.strip().splitlines() == [outcome.stderr.strip()]
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in outcome.stderr
    assert not results.exists()  # nothing is written before the scheduler answers
    log = results / "gridworld" / "runs.jsonl"
    log.parent.mkdir(parents=True)
    log.write_text('{"preset": "fast", "config_hash": "stale"}\n{"torn', encoding="utf-8")
    before = log.read_bytes()
    again = CliRunner().invoke(app, ["experiment", "run", str(root / "experiments" / "gridworld.toml"), "--fast",
                                     "--results", str(results), "--scheduler", "tcp://127.0.0.1:9"])
    assert again.exit_code == 3 and log.read_bytes() == before  # neither the stale record nor the torn line went
    assert sorted(p.name for p in log.parent.iterdir()) == ["runs.jsonl"]
