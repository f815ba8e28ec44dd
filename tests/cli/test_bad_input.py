"""A catalogue of bad input, each refused through the CLI the way docs/cli.md's exit statuses say.

Every case runs one command against a copy of a small store and must give exit status 2,
exactly one stderr line ``irlx: error: ...`` naming the problem (and the file, where
there is one), no traceback, nothing on stdout, and the store's bytes *and* its list of
paths exactly as before (so a lock file or folder made by a refused command counts as a
change). ``CASES`` is the data; ``len(CASES)`` is the figure for the closing note.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pytest

from irlx import api
from irlx.demos import generate_demos
from irlx.store import FORMAT_VERSION, Store
from tests.conftest import dense_transitions, random_mdp
from tests.helpers_reliability import edit_store_file, run_cli, run_subprocess, store_state

MODEL = random_mdp(0)  # 5 states, 3 actions, 3 features
OTHER = random_mdp(1)
MU = "0.5,0.5,0.5"


@dataclass(frozen=True)
class Case:
    """One bad input: ``make(tmp, store)`` writes what it needs and returns the CLI arguments."""

    id: str
    make: Callable[[Path, Path], list[str]]
    expect: tuple[str, ...]  # fragments of the error line, the file name among them when there is a file
    tags: tuple[str, ...] = field(default=())


def _model_arrays(**changes: object) -> dict[str, object]:
    arrays: dict[str, object] = {"P": dense_transitions(MODEL), "phi": np.array(MODEL.features),
                                 "alpha": np.array(MODEL.alpha), "gamma": np.float64(MODEL.gamma)}
    arrays.update(changes)
    return {k: v for k, v in arrays.items() if v is not None}


def _import(file_name: str, **changes: object) -> Callable[[Path, Path], list[str]]:
    def make(tmp: Path, store: Path) -> list[str]:
        path = tmp / file_name
        np.savez(path, **_model_arrays(**changes))
        return ["mdp", "import", "new", str(path)]

    return make


def _edited(edit: Callable[[np.ndarray], None]) -> np.ndarray:
    P = dense_transitions(MODEL).copy()
    edit(P)
    return P


def _negative(P: np.ndarray) -> None:
    P[0, 0] = 0.0
    P[0, 0, 0], P[0, 0, 1] = -0.5, 1.5


def _bytes_file(file_name: str, data: bytes, args: Callable[[Path], list[str]]) -> Callable[[Path, Path], list[str]]:
    def make(tmp: Path, store: Path) -> list[str]:
        path = tmp / file_name
        path.write_bytes(data)
        return args(path)

    return make


def _csv(file_name: str, text: str) -> Callable[[Path, Path], list[str]]:
    return _bytes_file(file_name, text.encode(), lambda path: ["demo", "import", "m", "new", str(path)])


def _truncated_import(tmp: Path, store: Path) -> list[str]:
    path = tmp / "truncated.h5"
    with h5py.File(path, "w") as f:
        for key, value in _model_arrays().items():
            f.create_dataset(key, data=value)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return ["mdp", "import", "new", str(path)]


def _foreign_import(tmp: Path, store: Path) -> list[str]:
    path = tmp / "foreign.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("images", data=np.zeros((2, 2)))
    return ["mdp", "import", "new", str(path)]


def _damage_store(edit: Callable[[Path], None], args: list[str]) -> Callable[[Path, Path], list[str]]:
    """Damage a file inside the store first; the command must then leave the damaged store as it is."""

    def make(tmp: Path, store: Path) -> list[str]:
        edit(store)
        return args

    return make


def _truncate(relative: str) -> Callable[[Path], None]:
    def edit(store: Path) -> None:
        path = store / relative
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 3])

    return edit


def _foreign_in_store(store: Path) -> None:
    with h5py.File(store / "mdp" / "foreign.h5", "w") as f:
        f.create_dataset("x", data=np.arange(4))


def _newer_format(relative: str) -> Callable[[Path], None]:
    def edit(store: Path) -> None:
        with edit_store_file(store / relative) as f:
            f.attrs["irlx_format"] = FORMAT_VERSION + 1

    return edit


def _library_on_other_model(store: Path) -> None:
    target = store / "libraries" / "other"
    target.mkdir(parents=True)
    shutil.copy(store / "libraries" / "m" / "default.h5", target / "default.h5")


def _start(array: np.ndarray, file_name: str = "start.npy") -> Callable[[Path, Path], list[str]]:
    """``solve --start`` of a file holding ``array`` (an .npz when ``file_name`` says so)."""
    def make(tmp: Path, store: Path) -> list[str]:
        path = tmp / file_name
        if path.suffix == ".npz":
            np.savez(path, policy=array)
        else:
            np.save(path, array)
        return ["solve", "m", "--weights", "1,0,0", "--start", str(path)]

    return make


def _field(*edits: tuple[str, str]) -> Callable[[Path, Path], list[str]]:
    """``mdp create minigolf`` of the paper's field with each ``(old, new)`` text edit applied."""
    from irlx.envs.minigolf import PAPER_FIELD

    text = Path(PAPER_FIELD).read_text(encoding="utf-8")
    for old, new in edits:
        assert old in text
        text = text.replace(old, new)
    return _bytes_file("field.toml", text.encode(), lambda path: ["mdp", "create", "minigolf", "golf", "--field",
                                                                   str(path)])


def _args(*args: str) -> Callable[[Path, Path], list[str]]:
    return lambda tmp, store: list(args)


CASES = [
    # models brought by users
    Case("P-rows-not-stochastic", _import("half.npz", P=dense_transitions(MODEL) * 0.5),
         ("half.npz", "rows must sum to 1")),
    Case("P-negative-entry", _import("negative.npz", P=_edited(_negative)), ("negative.npz", "negative entry")),
    Case("P-nan", _import("nan.npz", P=_edited(lambda P: P.__setitem__((1, 2, 3), np.nan))), ("nan.npz", "NaN")),
    Case("phi-infinite", _import("inf.npz", phi=np.where(np.eye(5, 3) > 0, np.inf, 0.5)), ("inf.npz", "infinite")),
    Case("phi-outside-0-1", _import("phi.npz", phi=np.array(MODEL.features) * 3), ("phi.npz", "[0, 1]")),
    Case("alpha-not-a-distribution", _import("alpha.npz", alpha=np.full(5, 0.5)), ("alpha.npz", "distribution")),
    Case("alpha-wrong-length", _import("alpha4.npz", alpha=np.full(4, 0.25)), ("alpha4.npz", "alpha must have 5")),
    Case("gamma-one", _import("gamma1.npz", gamma=np.float64(1.0)), ("gamma1.npz", "gamma must lie in (0, 1)")),
    Case("gamma-zero", _import("gamma0.npz", gamma=np.float64(0.0)), ("gamma0.npz", "gamma must lie in (0, 1)")),
    Case("gamma-not-a-number", _import("gammas.npz", gamma=np.array([0.5, 0.6])), ("gammas.npz", "gamma")),
    Case("shapes-disagree", _import("shapes.npz", P=dense_transitions(MODEL)[:, :4, :4]),
         ("shapes.npz", "to match 5 feature rows")),
    Case("P-complex", _import("complex.npz", P=dense_transitions(MODEL) + 0j), ("complex.npz", "complex")),
    Case("model-key-missing", _import("nogamma.npz", gamma=None), ("nogamma.npz", "missing gamma")),
    Case("npz-not-a-zip", _bytes_file("junk.npz", b"PK\x03\x04 not really", lambda p: ["mdp", "import", "new", str(p)]),
         ("junk.npz", "not a readable .npz")),
    Case("model-file-absent", _args("mdp", "import", "new", "nowhere.npz"), ("nowhere.npz", "no such file")),
    Case("model-file-wrong-suffix", _bytes_file("model.txt", b"P", lambda p: ["mdp", "import", "new", str(p)]),
         ("model.txt", ".npz or .h5")),
    Case("h5-import-truncated", _truncated_import, ("truncated.h5", "damaged or not HDF5")),
    Case("h5-import-not-a-model", _foreign_import, ("foreign.h5", "missing P, phi, alpha, gamma")),
    # demonstrations
    Case("demo-state-out-of-range", _csv("range.csv", "strategy,episode,t,state\na,0,0,1\na,0,1,7\n"),
         ("range.csv", "line 3", "state 7 outside")),
    Case("demo-state-negative", _csv("neg.csv", "strategy,episode,t,state\na,0,0,-1\n"), ("neg.csv", "state -1")),
    Case("demo-file-empty", _csv("empty.csv", ""), ("empty.csv", "empty demo file")),
    Case("demo-header-only", _csv("header.csv", "strategy,episode,t,state\n"), ("header.csv", "no rows")),
    Case("csv-missing-column", _csv("three.csv", "strategy,episode,state\na,0,1\n"), ("three.csv", "missing t")),
    Case("csv-extra-column", _csv("five.csv", "strategy,episode,t,state,reward\na,0,0,1,3\n"),
         ("five.csv", "unexpected reward")),
    Case("csv-row-extra-field", _csv("row.csv", "strategy,episode,t,state\na,0,0,1,9\n"), ("row.csv", "5 fields")),
    Case("csv-state-not-integer", _csv("float.csv", "strategy,episode,t,state\na,0,0,1.5\n"),
         ("float.csv", "state must be an integer")),
    Case("csv-skipped-step", _csv("skip.csv", "strategy,episode,t,state\na,0,0,1\na,0,2,1\n"),
         ("skip.csv", "skips time steps")),
    Case("csv-not-utf8", _bytes_file("latin.csv", b"strategy,episode,t,state\n\xe9,0,0,1\n",
                                     lambda p: ["demo", "import", "m", "new", str(p)]), ("latin.csv", "not UTF-8")),
    Case("demo-csv-for-learn-out-of-range", _bytes_file("learn.csv", b"strategy,episode,t,state\na,0,0,9\n",
                                                        lambda p: ["learn", "m", str(p)]), ("learn.csv", "state 9")),
    # files of the store itself
    Case("store-model-truncated", _damage_store(_truncate("mdp/m.h5"), ["mdp", "show", "m"]),
         ("m.h5", "damaged")),
    Case("store-demos-truncated", _damage_store(_truncate("demos/d.h5"), ["learn", "m", "d"]), ("d.h5", "damaged")),
    Case("store-library-truncated", _damage_store(_truncate("libraries/m/default.h5"), ["match", "m", "--mu", MU]),
         ("default.h5", "damaged")),
    Case("store-file-not-irlx", _damage_store(_foreign_in_store, ["mdp", "show", "foreign"]),
         ("foreign.h5", "not an irlx file")),
    Case("store-model-newer-format", _damage_store(_newer_format("mdp/m.h5"), ["mdp", "show", "m"]),
         ("m.h5", f"irlx format {FORMAT_VERSION + 1}", "upgrade irlx")),
    Case("store-library-newer-format", _damage_store(_newer_format("libraries/m/default.h5"),
                                                     ["library", "show", "m"]), ("default.h5", "newer")),
    Case("store-demos-newer-format", _damage_store(_newer_format("demos/d.h5"), ["demo", "show", "d"]),
         ("d.h5", "newer")),
    # fingerprints
    Case("library-fingerprint-differs", _damage_store(_library_on_other_model, ["match", "other", "--mu", MU]),
         ("libraries/other/default.h5", "belongs to model", MODEL.fingerprint, OTHER.fingerprint)),
    Case("library-fingerprint-differs-learn", _damage_store(_library_on_other_model, ["learn", "other", "--mu", MU]),
         ("default.h5", "belongs to model")),
    Case("demos-recorded-on-other-model", _args("learn", "other", "d"), ("demo set 'd'", "recorded on model")),
    # vectors given on the command line
    Case("mu-wrong-length", _args("match", "m", "--mu", "0.1,0.2"), ("--mu must have 3",)),
    Case("mu-wrong-length-learn", _args("learn", "m", "--mu", "0.1,0.2,0.3,0.4"), ("--mu must have 3",)),
    Case("mu-not-numbers", _args("match", "m", "--mu", "a,b,c"), ("--mu must be comma-separated",)),
    Case("mu-nan", _args("learn", "m", "--mu", "nan,0,0"), ("--mu must be finite",)),
    Case("weights-wrong-length", _args("solve", "m", "--weights", "1,2"), ("weights must have 3",)),
    Case("learn-without-strategies", _args("learn", "m"), ("give a demo set",)),
    Case("epsilon-negative", _args("learn", "m", "--mu", MU, "--epsilon", "-1"), ("epsilon must be positive",)),
    # the baseline has no epsilon and no step: either given with it was ignored
    Case("epsilon-with-no-transfer", _args("learn", "m", "--mu", MU, "--no-transfer", "--epsilon", "0.5"),
         ("--epsilon belongs to Algorithm 1's transfer",)),
    Case("hull-step-with-no-transfer", _args("learn", "m", "--mu", MU, "--no-transfer", "--step", "hull"),
         ("--step hull belongs to Algorithm 1's transfer",)),
    # an infinite epsilon would be recorded as null, which docs/cli.md gives to --no-transfer
    Case("epsilon-infinite", _args("learn", "m", "--mu", MU, "--epsilon", "inf"), ("positive and finite", "inf")),
    # names
    Case("unknown-model", _args("mdp", "show", "nope"), ("no model 'nope'",)),
    Case("unknown-model-learn", _args("learn", "nope", "--mu", MU), ("no model 'nope'",)),
    Case("unknown-demo-set", _args("learn", "m", "nope"), ("no demo set 'nope'",)),
    Case("unknown-library", _args("match", "m", "--mu", MU, "--library", "nope"), ("no library 'nope'",)),
    Case("unknown-library-show", _args("library", "show", "m", "--library", "nope"), ("no library 'nope'",)),
    Case("unknown-library-remove", _args("library", "remove", "m", "nope"), ("no library 'nope'",)),
    Case("invalid-library-name", _args("learn", "m", "--mu", MU, "--library", "../up"), ("invalid library name",)),
    Case("invalid-model-name", _args("mdp", "create", "gridworld", ".hidden", "--size", "2"),
         ("invalid model name",)),
    Case("model-name-taken", _import("again.npz"), ("already exists",)),
    Case("remove-model-with-library", _args("mdp", "remove", "m"), ("still has libraries",)),
    Case("gridworld-size-zero", _args("mdp", "create", "gridworld", "g0", "--size", "0"), ("grid size",)),
    # issue 16: input refused before any work
    Case("name-trailing-newline", _args("mdp", "create", "gridworld", "g2\n", "--size", "2"),
         ("invalid model name", "contains '\\n'", "a name is 1 to 128 letters")),
    Case("name-too-long", _args("mdp", "create", "gridworld", "a" * 129, "--size", "2"), ("129 characters long",)),
    Case("name-leading-underscore", _args("demo", "generate", "m", "_d"), ("starts with '_'",)),
    Case("mu-negative", _args("learn", "m", "--mu", "-0.1,0.5,0.5"),
         ("--mu entries must lie in [0, 1/(1 - gamma)] = [0, 10]", "got -0.1 at entry 1")),
    Case("mu-above-horizon", _args("learn", "m", "--mu", "0.5,10.5,0.5"), ("got 10.5 at entry 2",)),
    Case("mu-huge", _args("match", "m", "--mu", "1e300,0,0"), ("--mu entries must lie in",)),
    Case("mu-spaces", _args("learn", "m", "--mu", "1 2 3"), ("comma-separated numbers", "'1 2 3'")),
    Case("weights-overflow", _args("solve", "m", "--weights", "1e308,1e308,1e308"), ("--weights are too large",)),
    *(Case(f"seed-negative-{args[0]}", _args(*args, "--seed", "-1"), ("--seed must be a non-negative integer",))
      for args in (["learn", "m", "--mu", MU], ["match", "m", "--mu", MU], ["demo", "generate", "m", "new"],
                   ["mdp", "create", "gridworld", "g3", "--size", "2"])),
    Case("csv-huge-t", _csv("huge.csv", "strategy,episode,t,state\na,0,0,1\na,0,300000000,1\n"),
         ("huge.csv", "skips time steps", "reaches t = 300000000")),
    Case("csv-t-1e12", _csv("tera.csv", "strategy,episode,t,state\na,0,1000000000000,1\n"),
         ("tera.csv", "skips time steps")),
    Case("gridworld-size-huge", _args("mdp", "create", "gridworld", "g4", "--size", "100000"),
         ("--size 100000", "of memory, more than")),
    Case("demos-huge", _args("demo", "generate", "m", "big", "--demos", "100000000"),
         ("demonstrations of 125 steps", "of memory")),
    Case("rollouts-huge", _args("match", "m", "--mu", MU, "--rollouts", "100000000"), ("--rollouts", "of memory")),
    # options of the other kind of experts were ignored, their values unchecked
    Case("hole-option-without-hole-experts", _args("demo", "generate", "m", "new", "--min-share", "2"),
         ("--min-share: only for mini-golf's hole experts", "give --hole-experts too")),
    Case("candidates-without-hole-experts", _args("demo", "generate", "m", "new", "--candidates", "5",
                                                  "--max-candidates", "5"), ("--candidates, --max-candidates",)),
    Case("experts-with-hole-experts", _args("demo", "generate", "m", "new", "--hole-experts", "--experts", "3"),
         ("--experts counts random experts", "--hole-experts makes one per hole")),
    # solve --start: a policy of this model, checked before it indexes anything
    Case("start-too-short", _start(np.zeros(2, dtype=np.int64)), ("start.npy", "must have 5 entries")),
    Case("start-action-too-large", _start(np.full(5, 7)), ("start.npy", "actions must lie in [0, 3)")),
    Case("start-action-negative", _start(np.full(5, -1)), ("start.npy", "got [-1, -1]")),  # indexed from the end
    Case("start-fractional", _start(np.full(5, 0.5)), ("start.npy", "integer action indices")),
    Case("start-two-dimensional", _start(np.zeros((2, 5), dtype=np.int64)), ("start.npy", "got shape (2, 5)")),
    Case("start-npz", _start(np.zeros(5, dtype=np.int64), "start.npz"), ("start.npz", "an .npy of actions")),
    # a field whose shots would not fit in memory: numpy's MemoryError traceback before
    Case("field-huge-grid", _field(("width = 81", "width = 100000"), ("height = 56", "height = 100000")),
         ("field.toml: 100000 x 100000 cells", "of memory, more than")),
    Case("field-huge-noise-samples", _field(("noise_samples = 16 ", "noise_samples = 100000000 ")),
         ("field.toml: 81 x 56 cells with 100000000 noise samples", "of memory")),
    Case("render-episodes-huge", lambda tmp, store: ["render", "m", str(tmp / "x.png"), "--library", "default",
                                                     "--episodes", "100000000", "--length", "100000000"],
         ("--episodes 100000000 is past its limit of 100",)),
    Case("npz-zero-states", _import("zero.npz", P=np.zeros((3, 0, 0)), phi=np.zeros((0, 3)), alpha=np.zeros(0)),
         ("zero.npz", "non-empty")),
    # outputs: exactly the path given, the format from its extension
    Case("render-unknown-extension", lambda tmp, store: ["render", "m", str(tmp / "out.xyz")],
         ("out.xyz", "must be .png or .pdf")),
    Case("render-into-folder", lambda tmp, store: ["render", "m", str(tmp)], ("a folder; give the file",)),
    Case("mdp-export-into-folder", lambda tmp, store: ["mdp", "export", "m", str(tmp)], ("a folder",)),
    Case("mdp-export-wrong-extension", lambda tmp, store: ["mdp", "export", "m", str(tmp / "m.txt")],
         ("m.txt", "must be .npz")),
    Case("library-export-into-folder", lambda tmp, store: ["library", "export", "m", str(tmp)], ("a folder",)),
    Case("solve-out-folder", lambda tmp, store: ["solve", "m", "--weights", "1,0,0", "--out", str(tmp)],
         ("a folder",)),
    Case("solve-out-wrong-extension", lambda tmp, store: ["solve", "m", "--weights", "1,0,0", "--out",
                                                          str(tmp / "p")], ("must be .npy",)),
    # usage errors in one line, with the --help hint
    Case("usage-unknown-option", _args("learn", "m", "--bogus"), ("No such option: --bogus", "irlx learn --help")),
    Case("usage-not-an-integer", _args("learn", "m", "--max-iter", "x"), ("'--max-iter'", "irlx learn --help")),
    Case("usage-missing-argument", _args("mdp", "export", "m"), ("Missing argument", "irlx mdp export --help")),
]


def _fix_taken_name(case: Case, args: list[str]) -> list[str]:
    return ["mdp", "import", "m", args[-1]] if case.id == "model-name-taken" else args


@pytest.fixture(scope="module")
def template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A store with model ``m`` (and its demo set ``d`` and default library) and a model ``other``."""
    root = tmp_path_factory.mktemp("template") / "store"
    store = Store.open(root)
    store.save_model("m", MODEL)
    store.save_model("other", OTHER)
    store.save_demos("d", generate_demos(MODEL, experts=2, demos=5, length=10, seed=1), mdp_name="m")
    api.learn(store, "m", demos="d")
    return root


def test_catalogue_is_large_and_ids_unique() -> None:
    assert len(CASES) >= 15
    assert len({c.id for c in CASES}) == len(CASES)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_refused_cleanly(case: Case, template: Path, tmp_path: Path) -> None:
    store = tmp_path / "store"
    shutil.copytree(template, store)
    args = _fix_taken_name(case, case.make(tmp_path, store))
    before = store_state(store)
    outcome = run_cli(args, store)
    assert outcome.exit_code == 2, (outcome.stdout, outcome.stderr)
    assert "Traceback" not in outcome.stderr
    lines = outcome.stderr.splitlines()
    assert len(lines) == 1, outcome.stderr
    assert lines[0].startswith("irlx: error: ")
    for fragment in case.expect:
        assert fragment in lines[0], f"{fragment!r} not in {lines[0]!r}"
    assert outcome.stdout == ""
    assert store_state(store) == before


@pytest.mark.parametrize("case_id", ["P-rows-not-stochastic", "store-model-truncated", "unknown-library"])
def test_bad_input_in_a_real_process(case_id: str, template: Path, tmp_path: Path) -> None:
    """The same answer from ``python -m irlx``: no traceback reaches a real terminal either."""
    case = next(c for c in CASES if c.id == case_id)
    store = tmp_path / "store"
    shutil.copytree(template, store)
    args = case.make(tmp_path, store)
    before = store_state(store)
    outcome = run_subprocess(args, store)
    assert outcome.exit_code == 2
    assert len(outcome.stderr.splitlines()) == 1 and outcome.stderr.startswith("irlx: error: ")
    assert "Traceback" not in outcome.stderr
    assert store_state(store) == before
