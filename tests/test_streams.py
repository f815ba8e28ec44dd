"""One random stream per purpose: no two purposes share draws, whatever seeds they are given.

The bug these guard against: ``irlx demo generate`` and ``irlx learn`` at the same seed drew
the same uniforms, so the learner's first weight *was* an expert's weight, and the learner's
rollouts replayed the demonstrations.
"""

from __future__ import annotations

import ast
import itertools
import zlib
from pathlib import Path

import numpy as np
import pytest

import irlx.transfer
from irlx import streams
from irlx.demos import generate_demos
from irlx.envs.gridworld import gridworld
from irlx.errors import IrlxError
from irlx.library import Library
from irlx.projection import normalise
from irlx.transfer import learn_strategies
from tests.helpers_experiments import library_of
from tests.helpers_learn import experts


def test_a_stream_is_the_named_child_of_the_users_seed_sequence() -> None:
    """The spawn key is the CRC-32 of the purpose's name: what ``SeedSequence.spawn`` would number that child."""
    for purpose in streams.PURPOSES:
        expected = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(zlib.crc32(purpose.encode()), 3)))
        assert np.array_equal(streams.stream(5, purpose, 3).random(4), expected.random(4))
    # under a root (a repetition of an experiment) the purpose's key follows the root's path
    nested = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(2, zlib.crc32(b"demos"), 1)))
    assert np.array_equal(streams.stream(streams.root(5, 2), streams.DEMOS, 1).random(4), nested.random(4))


def test_no_two_purposes_share_draws_at_any_pair_of_seeds() -> None:
    assert len({streams.purpose_key(p) for p in streams.PURPOSES}) == len(streams.PURPOSES)
    draws = {(seed, purpose): streams.stream(seed, purpose).random(8) for seed in (0, 1, 5)
             for purpose in streams.PURPOSES}
    for (a, x), (b, y) in itertools.combinations(draws.items(), 2):
        assert not np.any(np.isin(x, y)), (a, b)
    assert np.array_equal(streams.stream(5, streams.DEMOS).random(8), draws[5, streams.DEMOS])  # reproducible


def test_bad_seeds_and_purposes_are_refused() -> None:
    with pytest.raises(IrlxError, match="non-negative"):
        streams.stream(-1, streams.LEARNER)
    with pytest.raises(IrlxError, match="non-negative"):
        streams.stream(True, streams.LEARNER)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown random-stream purpose"):
        streams.stream(0, "lerner")


@pytest.fixture(scope="module")
def grid_and_demos() -> tuple:
    mdp = gridworld(20, seed=5)
    return mdp, generate_demos(mdp, experts=6, demos=30, length=60, seed=5)


@pytest.mark.parametrize("transfer", [True, False])
def test_no_stored_weight_equals_an_experts_at_the_same_seed(grid_and_demos: tuple, transfer: bool) -> None:
    mdp, demo_set = grid_and_demos
    strategies = experts(demo_set.feature_expectations(mdp))
    result = learn_strategies(mdp, strategies, Library.empty("lib", mdp), epsilon=0.1, transfer=transfer,
                              max_iter=8, seed=5)
    expert_weights = np.array([normalise(w) for w in demo_set.expert_weights])
    stored = result.library.weights
    assert len(stored) >= len(strategies)
    distance = np.linalg.norm(stored[:, None, :] - expert_weights[None, :, :], axis=2)
    assert distance.min() > 1e-6, np.unravel_index(distance.argmin(), distance.shape)
    # nor the raw uniforms the expert weights were drawn as
    raw = np.linalg.norm(stored[:, None, :] - demo_set.expert_weights[None, :, :], axis=2)
    assert raw.min() > 1e-6


def test_learner_rollouts_share_no_trajectory_with_the_demos(grid_and_demos: tuple,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Matched with expert 0's own policy, rollouts at the demo seed would replay its demos if streams were shared."""
    mdp, demo_set = grid_and_demos
    library = library_of(mdp, demo_set.expert_weights[:1])
    seen: list[np.ndarray] = []
    original = irlx.transfer.sample_mixture

    def capture(*args, **kwargs):  # type: ignore[no-untyped-def]
        trajectories, components = original(*args, **kwargs)
        seen.append(trajectories)
        return trajectories, components

    monkeypatch.setattr(irlx.transfer, "sample_mixture", capture)
    mu = demo_set.feature_expectations(mdp)["expert-0"]
    (match,) = irlx.transfer.match_strategies(mdp, library, experts({"expert-0": mu}), rollouts=30, length=60, seed=5)
    (rollouts,) = seen
    demos = demo_set.trajectories
    shared = sum(bool(np.any(np.all(demos == row, axis=1))) for row in rollouts)
    assert shared == 0
    assert match.empirical_error is not None and match.empirical_error > 0


def test_the_learners_seed_changes_nothing_about_the_demos() -> None:
    mdp = gridworld(12, seed=3)
    first = generate_demos(mdp, experts=3, demos=5, length=20, seed=3)
    strategies = experts(first.feature_expectations(mdp))
    libraries = [learn_strategies(mdp, strategies, Library.empty("lib", mdp), max_iter=4, seed=s).library
                 for s in (3, 4)]
    again = generate_demos(mdp, experts=3, demos=5, length=20, seed=3)
    assert np.array_equal(first.trajectories, again.trajectories)
    assert np.array_equal(first.expert_weights, again.expert_weights)
    assert not np.array_equal(libraries[0].weights[0], libraries[1].weights[0])  # the learner's seed does act


#: Calls that make a generator or seed sequence (or draw from numpy's global state) by their last name.
_MAKERS = {"SeedSequence", "default_rng", "Generator", "RandomState", "BitGenerator", "PCG64", "PCG64DXSM", "MT19937",
           "Philox", "SFC64", "spawn", "generate_state"}


def random_constructions(source: str) -> list[str]:
    """Each place ``source`` builds a generator or seed sequence, or draws from global random state itself.

    Found on the syntax tree, so neither a comment nor a string counts, and an alias (``from numpy.random
    import default_rng as make``) is still found: importing from ``numpy.random`` or ``random`` counts.
    """
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module in ("numpy.random", "random"):
            found.append(f"line {node.lineno}: from {node.module} import ...")
        elif isinstance(node, ast.Import) and any(alias.name in ("random", "numpy.random") for alias in node.names):
            found.append(f"line {node.lineno}: import {', '.join(alias.name for alias in node.names)}")
        elif isinstance(node, ast.Call):
            parts = []
            func = node.func
            while isinstance(func, ast.Attribute):
                parts.insert(0, func.attr)
                func = func.value
            if isinstance(func, ast.Name):
                parts.insert(0, func.id)
            # np.random.X(...): a constructor, or a draw from numpy's global state
            if parts and (parts[-1] in _MAKERS or "random" in parts[:-1]):
                found.append(f"line {node.lineno}: {'.'.join(parts)}(...)")
    return found


def test_the_checker_finds_every_way_of_making_a_generator() -> None:
    made = {
        "np.random.default_rng(3)": 1, "numpy.random.SeedSequence(3).spawn(2)": 2, "np.random.rand(3)": 1,
        "from numpy.random import default_rng as make\nmake(1)": 1, "import random\nrandom.random()": 2,
        "g = np.random.Generator(np.random.PCG64(s))": 2, "seed.generate_state(4)": 1,
    }
    for source, count in made.items():
        assert len(random_constructions(source)) == count, source
    drawn = ("rng.random(4)", "rng.uniform(-1, 1)", "def f(rng: np.random.Generator) -> None: ...",
             "isinstance(seed, np.random.SeedSequence)", "'np.random.default_rng(1)'  # np.random.seed(0)")
    for source in drawn:
        assert random_constructions(source) == [], source


def test_no_module_outside_streams_makes_a_generator_or_seed_sequence() -> None:
    """Every draw goes through ``irlx.streams.stream`` (docs/experiments.md), keyed by names, never by spawn order."""
    package = Path(streams.__file__).parent
    found = {str(path.relative_to(package.parent)): places
             for path in sorted(package.rglob("*.py")) if path != Path(streams.__file__)
             if (places := random_constructions(path.read_text(encoding="utf-8")))}
    assert found == {}
