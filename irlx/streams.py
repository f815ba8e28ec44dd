"""One random stream per purpose: every random draw in irlx comes from here.

A user's seed is the entropy of a ``np.random.SeedSequence``; each purpose (the model's
random parts, the experts, the demonstrations, the learner, ...) takes its own child of
it, whose spawn key is derived from the purpose's name. Two purposes therefore never
share draws whatever seeds they are given: ``irlx demo generate --seed 5`` and ``irlx
learn --seed 5`` draw from unrelated streams, and so do an experiment's demonstrations
and its learner. The key comes from the name, not from an order of spawning, so adding
a purpose changes no other purpose's stream. See docs/experiments.md.

``path`` indexes further children of a purpose (a repetition, an expert, a demonstration
count): ``stream(seed, DEMOS, 2, 7)`` is the 7th child of the 2nd child of the DEMOS
stream, as ``SeedSequence.spawn`` would number them.
"""

from __future__ import annotations

import zlib

import numpy as np

from irlx.errors import IrlxError

#: the model's random parts (grid-world RBF centres and widths, mini-golf shot-noise draws)
MODEL = "model"
#: the expert strategies (random expert weights; mini-golf's candidate weights and their selection plays)
EXPERTS = "experts"
#: the demonstrations of each expert
DEMOS = "demos"
#: the learner's own choices (the first random weight, the baseline's first policy)
LEARNER = "learner"
#: episodes of a learned mixture, executed for its empirical error
EVALUATION = "evaluation"
#: the weights of the random mixtures of experts an experiment tests on
TEST_MIXTURES = "test-mixtures"
#: the demonstrations of each test mixture, the ones its match is fitted to
TEST_DEMOS = "test-demos"
#: a second demonstration set of each test mixture that its match never sees (the held-out error)
HELD_OUT = "held-out"
#: independent plays of each expert's own strategy, for the noise floor
NOISE_FLOOR = "noise-floor"
#: independent demonstration sets of each strategy, for its demonstrations' own noise E||mu_hat_E - mu_E||
DEMO_NOISE = "demo-noise"
#: independent rollouts of each learned mixture, for its rollouts' own noise E||mu_hat_A - mu_A||
ROLLOUT_NOISE = "rollout-noise"
#: the random subset of the no-transfer library a same-size baseline matches over
SAME_SIZE = "same-size"
#: mini-golf's per-hole sink counts of expert and learner (Fig. 5)
HOLE_COUNTS = "hole-counts"
#: episodes drawn by ``irlx render``
RENDER = "render"
#: EM clustering's draws, the root its sub-purposes below take their streams from (one child per ``K``)
EM = "em"
#: EM's k-means runs that make the restarts' starting partitions (run ``j`` of a fit: path ``(j,)``)
EM_STARTS = "em-starts"
#: an EM restart's own draws, the learner's first weights of its first M-step (restart ``r``, cluster ``c``:
#: path ``(r, c)``)
EM_RESTARTS = "em-restarts"
#: EM's split-and-merge moves: the 2-means that splits a cluster (round, split tried, points split by, run)
EM_MOVES = "em-moves"
#: the reset seeds ``irlx.as_gymnasium.run_episodes`` gives an env
GYM_RESETS = "gym-resets"
#: the deterministic policy each episode of ``irlx.as_gymnasium.run_episodes`` follows
GYM_EPISODES = "gym-episodes"

PURPOSES = (MODEL, EXPERTS, DEMOS, LEARNER, EVALUATION, TEST_MIXTURES, NOISE_FLOOR, HOLE_COUNTS, RENDER, EM,
            TEST_DEMOS, HELD_OUT, DEMO_NOISE, ROLLOUT_NOISE, SAME_SIZE, EM_STARTS, EM_RESTARTS, EM_MOVES, GYM_RESETS,
            GYM_EPISODES)


Seed = int | np.random.SeedSequence


def purpose_key(purpose: str) -> int:
    """The spawn-key entry of ``purpose``: a CRC-32 of its name, stable across versions and runs."""
    if purpose not in PURPOSES:
        raise ValueError(f"unknown random-stream purpose {purpose!r}; add it to irlx.streams.PURPOSES")
    return zlib.crc32(purpose.encode("utf-8"))


def root(seed: Seed, *path: int) -> np.random.SeedSequence:
    """``seed`` as a ``SeedSequence``, ``path`` appended to its spawn key (a repetition, a unit...).

    A root draws nothing itself: the purposes take their streams below it with :func:`stream`.
    """
    if any(isinstance(p, bool) or not isinstance(p, (int, np.integer)) or p < 0 for p in path):
        raise ValueError(f"a stream path is of non-negative integers, got {path!r}")
    if isinstance(seed, np.random.SeedSequence):
        return np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, *map(int, path)))
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise IrlxError(f"a seed is a non-negative integer, got {seed!r}")
    return np.random.SeedSequence(int(seed), spawn_key=tuple(map(int, path)))


def seed_sequence(seed: Seed, purpose: str, *path: int) -> np.random.SeedSequence:
    """The ``SeedSequence`` of ``purpose`` (and ``path`` below it) under ``seed``."""
    return root(root(seed), purpose_key(purpose), *path)


def stream(seed: Seed, purpose: str, *path: int) -> np.random.Generator:
    """A generator drawing only for ``purpose`` (see the module's docstring)."""
    return generator(seed_sequence(seed, purpose, *path))


def generator(sequence: np.random.SeedSequence) -> np.random.Generator:
    """The generator of a purpose's ``SeedSequence`` (one :func:`seed_sequence` gave, kept for provenance)."""
    return np.random.Generator(np.random.PCG64(sequence))


def model_seed(seed: Seed, repetition: int) -> int:
    """The integer seed of repetition ``repetition``'s model: the first word of the ``model`` stream at
    ``(repetition,)``, so that ``irlx mdp create ... --seed`` rebuilds it. Keyed by name and place: seeds
    2013 and 2014 share no repetition's model, as ``seed + repetition`` would (2013's second is 2014's first).
    """
    return int(words(seed, MODEL, 1, repetition)[0])


def words(seed: Seed, purpose: str, count: int, *path: int) -> np.ndarray:
    """``count`` 32-bit seed words of ``purpose``, for a library that takes integer seeds (a Gymnasium env's reset).

    Word ``i`` is the same whatever ``count`` is: they are the first words of the purpose's ``SeedSequence``.
    """
    return seed_sequence(seed, purpose, *path).generate_state(count)
