"""Errors name the object and the parameter: Python by the parameter's name, the CLI by the command's flag."""

from __future__ import annotations

import ast
import pickle
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import irlx
from irlx import api
from irlx.clustering import EMSettings
from irlx.errors import ExistsError, IrlxError, ParameterError, UsageError
from irlx.learners.soft import learn_soft
from irlx.library import Expert, Library
from irlx.limits import check_count, check_seed
from irlx.model import MDP
from irlx.store import Store

runner = CliRunner()

#: A flag in a message: ``--rollouts``, not ``a--b`` or ``---``.
FLAG = re.compile(r"(?<![\w-])--[a-z]")


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4 x 4 grid world ``g`` with two features, demo set ``d`` and its strategies learned into ``default``."""
    root = tmp_path_factory.mktemp("errors") / "store"
    opened = Store.open(root)
    api.create_gridworld(opened, "g", size=4, features=2)
    api.generate_demo_set(opened, "g", "d", experts=2, demos=3, length=5)
    api.learn(opened, "g", demos="d")
    return root


def raised(call: Callable[[], Any]) -> IrlxError:
    with pytest.raises(IrlxError) as caught:
        call()
    return caught.value


def cli_error(store: Path, *args: str) -> str:
    from irlx.cli import app

    result = runner.invoke(app, [*args, "--store", str(store)])
    assert result.exit_code == 2, (args, result.output, result.exception)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


# ---- the exception ------------------------------------------------------------------------------------------
def test_a_parameter_error_is_worded_by_python_name_or_by_the_names_given() -> None:
    error = ParameterError("rollouts", "must be >= 0, got -1")
    assert isinstance(error, UsageError) and error.exit_status == 2
    assert (error.parameter, error.parameters) == ("rollouts", ("rollouts",))
    assert str(error) == "rollouts must be >= 0, got -1"
    assert error.worded({"rollouts": "--rollouts"}) == "--rollouts must be >= 0, got -1"
    assert error.worded({"length": "--length"}) == str(error)  # a parameter the names leave out keeps its own


def test_several_parameters_and_a_python_value_each_take_their_flag() -> None:
    error = ExistsError("set 'x' exists (remove it first, or {force=True}); {length} x {episodes}",
                        parameter=("force", "episodes", "length"))
    assert error.parameter == "force"
    assert str(error) == "set 'x' exists (remove it first, or force=True); length x episodes"
    assert error.worded({"force": "--force", "length": "-n", "episodes": "--episodes"}) == (
        "set 'x' exists (remove it first, or --force); -n x --episodes")


def test_an_error_about_no_parameter_reads_as_written_braces_and_all() -> None:
    error = IrlxError("no model 'g' in {store}")
    assert error.parameter is None and error.parameters == ()
    assert str(error) == error.worded({"store": "--store"}) == "no model 'g' in {store}"
    # only a parameter's own placeholder is replaced: a value holding braces is left alone
    kwargs = ParameterError("env_kwargs", "must be a JSON object, got '{\"a\": 1}' {length}")
    assert kwargs.worded({"env_kwargs": "--env-kwargs", "length": "--length"}) == (
        "--env-kwargs must be a JSON object, got '{\"a\": 1}' {length}")


@pytest.mark.parametrize("error", [
    ParameterError("mu_tol", "must be a relative error between 0 and 1, got 2.0"),
    ExistsError("demo set 'd' already exists (remove it first, or {force=True})", parameter="force"),
    IrlxError("plain"),
])
def test_an_error_keeps_its_class_message_and_parameters_through_pickle(error: IrlxError) -> None:
    """An experiment unit's error comes back from its worker process through pickle."""
    back = pickle.loads(pickle.dumps(error))
    assert type(back) is type(error)
    assert (str(back), back.parameters, back.worded({"force": "--force", "mu_tol": "--mu-tol"})) == (
        str(error), error.parameters, error.worded({"force": "--force", "mu_tol": "--mu-tol"}))


# ---- from Python: the parameter's name, never a flag --------------------------------------------------------
@dataclass(frozen=True)
class Opened:
    root: Path
    store: Store
    mdp: MDP
    library: Library
    experts: list[Expert]


PYTHON_CASES: list[tuple[str, Callable[[Opened], Any], str, str]] = [
    ("rollouts", lambda o: api.match(o.store, "g", demos="d", rollouts=-1), "rollouts",
     "rollouts must be >= 0 and length >= 1, got -1 and 50"),
    ("soft-rollouts", lambda o: api.match(o.store, "g", demos="d", rollouts=-1, learner="mce"), "rollouts",
     "rollouts must be >= 0 and length >= 1"),
    ("theta-cap", lambda o: api.learn(o.store, "g", demos="d", theta_cap=5.0), "theta_cap",
     "theta_cap belongs to the mce learner; learner 'projection' has no theta"),
    ("mce-relearn", lambda o: api.learn(o.store, "g", demos="d", learner="mce", relearn=True), "relearn",
     "relearn: not for learner 'mce'"),
    ("length-limit", lambda o: api.match(o.store, "g", demos="d", rollouts=1, length=10**7), "length",
     "length 10000000 is past its limit of 1,000,000"),
    ("seed", lambda o: api.match(o.store, "g", demos="d", seed=-1), "seed",
     "seed must be a non-negative integer, got -1"),
    ("mu", lambda o: api.learn(o.store, "g", mus=[[1.0, 2.0, 3.0]]), "mu", "mu must have 2 finite numbers"),
    ("mu-range", lambda o: api.learn(o.store, "g", mus=[[-1.0, 0.0]]), "mu",
     "mu entries must lie in [0, 1/(1 - gamma)]"),
    ("no-strategy", lambda o: api.learn(o.store, "g"), "mu", "give a demo set (name or .csv path) or at least one mu"),
    ("tol", lambda o: api.solve(o.store, "g", [1.0, 1.0], tol=0.0), "tol", "tol must be positive, got 0.0"),
    ("learn-max-iter", lambda o: api.learn(o.store, "g", demos="d", max_iter=0), "max_iter",
     "max_iter must be at least 1, got 0"),
    ("learn-step", lambda o: api.learn(o.store, "g", demos="d", learner="mwal", step="hull"), "step",
     "step 'hull' belongs to the projection learner; learner 'mwal' has no step"),
    ("learn-epsilon", lambda o: api.learn(o.store, "g", demos="d", epsilon=-1.0), "epsilon",
     "epsilon must be positive and finite, got -1.0"),
    ("mu-tol", lambda o: api.solve(o.store, "g", [1.0, 1.0], mu_tol=2.0), "mu_tol",
     "mu_tol must be a relative error between 0 and 1"),
    ("wait", lambda o: Store.open(o.root, wait=-1.0), "wait", "wait must be a number of seconds >= 0, got -1.0"),
    ("strategies-text", lambda o: api.cluster(o.store, "g", "d", "c", strategies="two"), "strategies",
     "strategies takes a whole number or 'auto', got 'two'"),
    ("strategies-fraction", lambda o: api.cluster(o.store, "g", "d", "c", strategies=2.5), "strategies",  # type: ignore[arg-type]
     "strategies takes a whole number or 'auto', got 2.5"),
    ("strategies-bool", lambda o: api.cluster(o.store, "g", "d", "c", strategies=True), "strategies",
     "strategies takes a whole number or 'auto', got True"),
    ("strategies-range", lambda o: api.cluster(o.store, "g", "d", "c", strategies=7), "strategies",
     "strategies must lie in 1..6 (one per trajectory at most), got 7"),
    ("max-strategies", lambda o: api.cluster(o.store, "g", "d", "c", strategies="auto", max_strategies=0),
     "max_strategies", "max_strategies must be at least 1, got 0"),
    ("restarts", lambda o: api.cluster(o.store, "g", "d", "c", strategies=2,
                                       settings=EMSettings.drawing_from(0, restarts=0)), "restarts",
     "restarts and max_iter must be at least 1, got 0 and 100"),
    ("cluster-force", lambda o: api.cluster(o.store, "g", "d", "d", strategies=2), "force",
     "demo set 'd' already exists in {root} (remove it first, or force=True)"),
    ("model-force", lambda o: api.create_gridworld(o.store, "g", size=4, features=2), "force",
     "model 'g' already exists in {root} (remove it first, or force=True)"),
    ("temperature", lambda o: api.generate_demo_set(o.store, "g", "t", temperature=-1.0), "temperature",
     "temperature must be a positive number, got -1.0"),
    ("hole-only", lambda o: api.generate_demo_set(o.store, "g", "t", candidates=3, min_share=0.1), "candidates",
     "candidates, min_share: only for mini-golf's hole experts; give hole_experts=True too"),
    ("render-both", lambda o: api.render_play(o.store, "g", o.root.parent / "x.png", library="default", demos="d"),
     "library", "give library or demos, not both"),
    ("render-size", lambda o: api.render_play(o.store, "g", o.root.parent / "x.png", episodes=0), "episodes",
     "episodes and length must be at least 1, got 0 and 8"),
    ("cap", lambda o: learn_soft(o.mdp, o.experts, o.library, cap=-1.0), "cap",
     "cap must be a positive number, got -1.0"),
    ("features", lambda o: api.create_gridworld(o.store, "h", size=4, features=10**6), "features",
     "features 1000000 is past its limit of 1,000"),
    ("jobs", lambda o: api.run_experiment(o.root.parent / "none.toml", jobs=0), "jobs",
     "jobs must be at least 1, got 0"),
]


@pytest.mark.parametrize("call, parameter, start", [case[1:] for case in PYTHON_CASES],
                         ids=[case[0] for case in PYTHON_CASES])
def test_the_library_names_the_python_parameter_and_no_flag(store: Path, call: Callable[[Opened], Any],
                                                            parameter: str, start: str) -> None:
    opened = Store.open(store)
    mdp = opened.load_model("g")
    error = raised(lambda: call(Opened(store, opened, mdp, opened.load_library("g", "default", mdp=mdp),
                                       api.strategies_from(opened, "g", mdp, demos="d"))))
    assert error.parameter == parameter
    assert str(error).startswith(start.replace("{root}", str(store))), str(error)
    assert not FLAG.search(str(error)), str(error)


def test_check_seed_and_check_count_name_the_parameter_they_are_given() -> None:
    assert str(raised(lambda: check_seed(-3, "repetition_seed"))) == (
        "repetition_seed must be a non-negative integer, got -3")
    product = raised(lambda: check_count(12, ("episodes", "length"), 10, "the drawing time"))
    assert product.parameters == ("episodes", "length")
    assert product.worded({"episodes": "--episodes", "length": "--length"}).startswith(
        "--episodes x --length 12 is past its limit of 10 (the drawing time)")


# ---- from the command line: the flag the user typed ---------------------------------------------------------
@pytest.mark.parametrize("args, line", [
    (["match", "g", "d", "--rollouts", "-1"], "--rollouts must be >= 0 and --length >= 1, got -1 and 50"),
    (["match", "g", "d", "--rollouts", "-1", "--learner", "mce"],
     "--rollouts must be >= 0 and --length >= 1, got -1 and 50"),
    (["match", "g", "d", "--seed", "-1"], "--seed must be a non-negative integer, got -1"),
    (["learn", "g", "--mu", "1,2,3"], "--mu must have 2 finite numbers (one per feature), got 3"),
    (["learn", "g"], "give a demo set (name or .csv path) or at least one --mu"),
    (["learn", "g", "--mu", "0.5,0.5", "--learner", "mce", "--theta-cap", "-1"],
     "--theta-cap must be a positive number, got -1.0"),
    (["learn", "g", "d", "--theta-cap", "5"], "--theta-cap belongs to the mce learner; --learner 'projection' has no"),
    (["learn", "g", "d", "--learner", "mce", "--epsilon", "0"], "--epsilon must be positive and finite, got 0.0"),
    (["learn", "g", "d", "--mu-tol", "2"], "--mu-tol must be a relative error between 0 and 1, got 2.0"),
    (["learn", "g", "d", "--wait", "-1"], "--wait must be a number of seconds >= 0, got -1.0"),
    (["solve", "g", "--weights", "1,1", "--tol", "0"], "--tol must be positive, got 0.0"),
    (["learn", "g", "d", "--max-iter", "0"], "--max-iter must be at least 1, got 0"),
    (["learn", "g", "d", "--step", "bogus"], "--step must be 'segment' or 'hull', got 'bogus'"),
    (["learn", "g", "d", "--learner", "mwal", "--step", "hull"],
     "--step 'hull' belongs to the projection learner; --learner 'mwal' has no step"),
    (["learn", "g", "d", "--epsilon", "-1"], "--epsilon must be positive and finite, got -1.0"),
    (["demo", "cluster", "g", "d", "c", "-k", "2.5"], "--strategies takes a whole number or 'auto', got '2.5'"),
    (["demo", "cluster", "g", "d", "c", "-k", "two", "--max-strategies", "3"],
     "--strategies takes a whole number or 'auto', got 'two'"),
    (["demo", "cluster", "g", "d", "c", "-k", "auto", "--max-strategies", "0"],
     "--max-strategies must be at least 1, got 0"),
    (["demo", "cluster", "g", "d", "c", "-k", "2", "--max-iter", "0"],
     "--restarts and --max-iter must be at least 1, got 4 and 0"),
    (["demo", "generate", "g", "d"], "(remove it first, or --force)"),
    (["demo", "generate", "g", "t", "--min-share", "0.1"],
     "--min-share: only for mini-golf's hole experts; give --hole-experts too"),
    (["render", "g", "x.png", "--episodes", "0"], "--episodes and --length must be at least 1, got 0 and 8"),
    (["render", "g", "x.png", "--policy", "0"], "--policy is a policy id of a library: give --library too"),
])
def test_the_cli_words_the_same_errors_with_its_flags(store: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      args: list[str], line: str) -> None:
    monkeypatch.chdir(tmp_path)
    said = cli_error(store, *args)
    assert said.startswith("irlx: error: ") and line in said, said


def test_a_library_parameter_set_by_an_option_of_another_name_takes_that_flag(store: Path, tmp_path: Path) -> None:
    """``api.solve(start=, out=)`` are ``solve --start`` and ``--out``; the option's own parameter is ``out_file``."""
    archive = tmp_path / "policy.npy"
    archive.write_bytes(b"PK\x03\x04" + bytes(60))  # an npz (a zip) where an .npy belongs
    python = raised(lambda: api.solve(Store.open(store), "g", [1.0, 1.0], start=archive))
    assert str(python) == f"{archive}: not a policy: start reads an .npy of actions, as out writes"
    assert cli_error(store, "solve", "g", "--weights", "1,1", "--start", str(archive)) == (
        f"irlx: error: {archive}: not a policy: --start reads an .npy of actions, as --out writes")


def test_a_parameter_a_command_has_no_flag_for_keeps_its_python_name() -> None:
    """``experiment run`` has no ``--seed``: a file's bad seed is named as its key, not as a flag it lacks."""
    from irlx.cli.common import flags
    from irlx.cli.experiment import experiment_run
    from irlx.cli.learning import learn, solve

    assert "seed" not in flags(experiment_run.__wrapped__)  # type: ignore[attr-defined]
    assert flags(learn.__wrapped__)["cap"] == "--theta-cap"  # type: ignore[attr-defined]
    assert flags(learn.__wrapped__)["mu_tol"] == "--mu-tol"  # type: ignore[attr-defined]
    assert flags(solve.__wrapped__)["out"] == "--out"  # type: ignore[attr-defined]
    error = ParameterError("seed", "must be a non-negative integer, got -5")
    assert error.worded(flags(experiment_run.__wrapped__)) == "seed must be a non-negative integer, got -5"  # type: ignore[attr-defined]


# ---- no library message names a flag ------------------------------------------------------------------------
COMMAND = re.compile(r"`irlx [^`]*`")  # a command line quoted as advice (`irlx learn --learner mce`) is not a flag


def literal_text(node: ast.AST) -> list[str]:
    return [n.value for n in ast.walk(node) if isinstance(n, ast.Constant) and isinstance(n.value, str)]


def test_no_raise_outside_the_cli_names_a_flag() -> None:
    """The library's errors are for a Python user; only irlx/cli/ knows the flags."""
    package = Path(irlx.__file__).parent
    speaking = []
    for path in sorted(package.rglob("*.py")):
        if "cli" in path.relative_to(package).parts:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            texts = []
            if isinstance(node, ast.Raise) and node.exc is not None:
                texts = literal_text(node.exc)
            elif isinstance(node, ast.Call) and getattr(node.func, "id", None) in (
                    "check_count", "require_memory", "require_samples", "check_seed", "check_mu"):
                texts = [t for arg in node.args[1:] for t in literal_text(arg)]
            speaking += [f"{path.relative_to(package)}:{node.lineno}: {text!r}" for text in texts
                         if FLAG.search(COMMAND.sub("", text))]
    assert speaking == []
