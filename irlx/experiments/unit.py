"""One unit of an experiment: its model, experts and demonstrations, then every setting learned and evaluated.

Every random draw comes from a stream of the experiment's seed (:mod:`irlx.streams`): the
experts from the repetition's, the demonstrations, test mixtures (weights, demonstrations
and held-out demonstrations, each its own purpose), noise draws, learner and evaluation
rollouts from the unit's, so that no two share draws and a unit's inputs are the same
whatever settings run on them. Each record names the seed sequences its inputs were drawn
from (``provenance``) and the seed its model was built with (``model_seed``).
"""

from __future__ import annotations

import dataclasses
import shlex
import time
import zlib
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from irlx import streams
from irlx.envs.registry import Built, ExpertStrategy
from irlx.experiments.records import Unit, run_id
from irlx.experiments.settings import NO_TRANSFER, RECORD_VERSION, ExperimentSettings, parse_setting, split_run
from irlx.hull import closest_point
from irlx.learners import DEFAULT_LEARNER
from irlx.learners.mce import target as mce_target
from irlx.learners.soft import FitMemo
from irlx.library import Expert, Library, StrategyKey
from irlx.noise import mixture_sampler, sampling_noise, sampling_noises
from irlx.sampling import (
    empirical_feature_expectations,
    sample_mixture,
    sample_stochastic,
    sample_stochastic_mixture,
    sample_trajectories,
)
from irlx.transfer import MCE, LearnOutcome, learn_strategies, match_strategies

#: The source of an experiment's in-memory strategies (they come from no stored demo set).
EXPERIMENT_SOURCE = "experiment"


@dataclass(frozen=True, eq=False)
class Strategy:
    """A strategy to learn (training) or match (testing): its expert side, demonstrated and exact."""

    name: str
    mixture: np.ndarray  # its weight on each expert (a training strategy: one 1)
    exact_mu: np.ndarray
    demos: np.ndarray  # (m, L) trajectories the learner sees
    empirical_mu: np.ndarray  # their mean discounted features
    demo_noise: float | None  # E||mu_hat_E - mu_E|| at m demonstrations (irlx.noise.sampling_noise)
    held_out: np.ndarray | None = None  # a test mixture's second (m, L) set, which no match sees
    held_out_mu: np.ndarray | None = None
    # E||target(mu_hat_E) - mu_E||, the noise of what MCE matches (irlx.learners.mce.target), in a file with mce
    target_noise: float | None = None

    def noise_for(self, learner: str | None) -> float | None:
        """The demo noise of what ``learner`` is fitted to: MCE's target's, else ``mu_hat_E``'s."""
        return self.target_noise if learner == MCE else self.demo_noise

    def expert(self) -> Expert:
        """The strategy as the learner and the matcher take it: its key and its demonstrated mu."""
        return Expert(StrategyKey(EXPERIMENT_SOURCE, self.name), self.empirical_mu)


@dataclass(frozen=True, eq=False)
class UnitInputs:
    built: Built
    experts: list[ExpertStrategy]
    policies: np.ndarray  # (experts, N) deterministic, or (experts, N, M) soft experts' pi(a | s)
    train: list[Strategy]
    test: list[Strategy]
    provenance: dict[str, Any]  # the seed sequences each input was drawn from (see seed_record)


def model_seed(settings: ExperimentSettings, unit: Unit) -> int:
    """The seed a unit's model is built with: :func:`irlx.streams.model_seed` of the repetition where the model
    has random parts of its own per repetition (the grid world's RBF centres); mini-golf's is ``[model].seed``."""
    if hasattr(settings.model, "seed"):
        return settings.model.seed
    return streams.model_seed(settings.seed, unit.repetition)


def model_command(settings: ExperimentSettings, seed: Any) -> str:
    """The ``irlx mdp create`` command that rebuilds a unit's model (the same fingerprint) as ``NAME``."""
    options = {f.name: getattr(settings.model, f.name) for f in dataclasses.fields(settings.model)}
    if "field" in options:  # relative to the experiment file, as the file gives it
        options["field"] = (Path(settings.base_dir) / options["field"]).as_posix()
    options["seed"] = seed
    return f"irlx mdp create {settings.environment} NAME " + " ".join(
        f"--{k.replace('_', '-')} {shlex.quote(str(v))}" for k, v in options.items() if v not in ("", None))


def seed_record(sequence: np.random.SeedSequence) -> dict[str, Any]:
    """A seed sequence as JSON: ``np.random.SeedSequence(entropy, spawn_key=tuple(spawn_key))`` rebuilds it."""
    entropy = sequence.entropy
    if not isinstance(entropy, int):  # irlx.streams draws every sequence from one integer seed
        raise TypeError(f"a seed sequence of one integer's entropy is recorded, got {entropy!r}")
    return {"entropy": entropy, "spawn_key": [int(k) for k in sequence.spawn_key]}


def unit_inputs(settings: ExperimentSettings, unit: Unit) -> UnitInputs:
    """The model, the experts, their demonstrations and test mixtures (with held-out sets), and their noise."""
    env, demos, evaluation = settings.env, settings.demos, settings.evaluation
    repetition_root = streams.root(settings.seed, unit.repetition)
    unit_root = streams.root(settings.seed, unit.repetition, unit.demos)
    cache = Path(settings.cache) if settings.cache else None
    built = env.build(settings.model, Path(settings.base_dir), model_seed(settings, unit), settings.input_text, cache)
    mdp = built.mdp
    experts = env.experts(built, settings.experts, demos.length, streams.stream(repetition_root, streams.EXPERTS),
                          cache)
    policies = np.array([e.policy for e in experts])
    mus = np.array([e.mu for e in experts])
    n, m, length = len(experts), unit.demos, demos.length

    def seeds(purpose: str, count: int) -> list[np.random.SeedSequence]:
        return [streams.seed_sequence(unit_root, purpose, i) for i in range(count)]

    # in a file with mce, also the noise of MCE's target, from the same draws as mu_hat_E's: the two nulls paired
    estimates = (None, partial(mce_target, mdp)) if MCE in settings.learners else (None,)

    def noise(index: int, mixture: np.ndarray, exact: np.ndarray) -> tuple[float | None, float | None]:
        """A strategy's ``demo_noise`` and ``target_noise`` (None without mce)."""
        sampler = mixture_sampler(mdp, policies, mixture) if policies.ndim == 2 else (
            lambda episodes, steps, rng: sample_stochastic_mixture(mdp, policies, mixture, episodes, steps, rng))
        found = sampling_noises(mdp, sampler, exact, episodes=m, length=length, draws=evaluation.noise_draws,
                                rng=streams.stream(unit_root, streams.DEMO_NOISE, index), estimates=estimates)
        return found[0], found[1] if len(found) > 1 else None

    demo_seeds = seeds(streams.DEMOS, n)
    train = []
    for j, expert in enumerate(experts):
        sample_one = sample_trajectories if policies.ndim == 2 else sample_stochastic
        trajectories = sample_one(mdp, policies[j], m, length, streams.generator(demo_seeds[j]))
        mixture = np.eye(n)[j]
        demo_noise, target_noise = noise(j, mixture, mixture @ mus)
        train.append(Strategy(expert.name, mixture, mixture @ mus, trajectories,
                              empirical_feature_expectations(mdp, trajectories), demo_noise,
                              target_noise=target_noise))
    count = evaluation.test_mixtures
    weight_seeds, test_seeds, held_seeds = (seeds(p, count) for p in
                                            (streams.TEST_MIXTURES, streams.TEST_DEMOS, streams.HELD_OUT))
    test = []
    for i in range(count):
        mixture = streams.generator(weight_seeds[i]).dirichlet(np.ones(n))
        trajectories = _sample_any_mixture(mdp, policies, mixture, m, length, streams.generator(test_seeds[i]))
        held = _sample_any_mixture(mdp, policies, mixture, m, length, streams.generator(held_seeds[i]))
        demo_noise, target_noise = noise(n + i, mixture, mixture @ mus)
        test.append(Strategy(f"mixture-{i}", mixture, mixture @ mus, trajectories,
                             empirical_feature_expectations(mdp, trajectories), demo_noise,
                             held, empirical_feature_expectations(mdp, held), target_noise=target_noise))
    provenance = {
        "model_seed": mdp.params.get("seed"),
        "model": {"fingerprint": mdp.fingerprint, "command": model_command(settings, mdp.params.get("seed"))},
        "experts": seed_record(streams.seed_sequence(repetition_root, streams.EXPERTS)),
        "demos": [seed_record(s) for s in demo_seeds],
        "test_mixtures": [seed_record(s) for s in weight_seeds],
        "test_demos": [seed_record(s) for s in test_seeds],
        "held_out": [seed_record(s) for s in held_seeds],
    }
    return UnitInputs(built, experts, policies, train, test, provenance)


def _sample_any_mixture(mdp: Any, policies: np.ndarray, mixture: np.ndarray, episodes: int, length: int,
                        rng: np.random.Generator) -> np.ndarray:
    """Episodes of a mixture of deterministic ``(p, N)`` or soft ``(p, N, M)`` experts' policies."""
    if policies.ndim == 2:
        return sample_mixture(mdp, policies, mixture, episodes, length, rng)[0]
    return sample_stochastic_mixture(mdp, policies, mixture, episodes, length, rng)


def learn_setting(settings: ExperimentSettings, unit: Unit, inputs: UnitInputs, setting: str,
                  learner: str = DEFAULT_LEARNER, fit_memo: FitMemo | None = None) -> LearnOutcome:
    """One setting learned by ``learner`` from an empty library over the unit's training strategies (the learner's
    stream: the same for every learner). ``fit_memo``: MCE's fits already made in the unit (:class:`FitMemo`)."""
    transfer, epsilon, step = parse_setting(setting)
    learning = settings.learning
    return learn_strategies(
        inputs.built.mdp, [s.expert() for s in inputs.train], Library.empty("experiment", inputs.built.mdp),
        epsilon=epsilon if transfer else 1.0, transfer=transfer, max_iter=learning.max_iter, tol=learning.tol,
        seed=streams.root(settings.seed, unit.repetition, unit.demos), step=step, learner=learner,
        fit_memo=fit_memo if learner == MCE else None,
    )


def run_unit(settings: ExperimentSettings, unit: Unit) -> list[dict[str, Any]]:
    """Every run of ``unit`` (a setting, or a learner's setting) learned from empty and evaluated: one record each.

    A transfer record's same-size baseline needs its learner's no-transfer library of the same
    unit: learned here (and not logged) when the unit's runs do not include it.
    """
    inputs = unit_inputs(settings, unit)
    records, pooled = {}, {}
    memo = FitMemo()  # MCE's transfer runs repeat the baseline's fits that start from 0: each is made once
    # each learner's baseline first: its other settings use its library
    order = sorted(unit.settings, key=lambda run: (split_run(run)[1] != NO_TRANSFER, unit.settings.index(run)))
    for run in order:
        learner, setting = split_run(run)
        chosen = learner or DEFAULT_LEARNER
        began = time.perf_counter()
        result = learn_setting(settings, unit, inputs, setting, chosen, memo)
        wall = time.perf_counter() - began
        if setting == NO_TRANSFER:
            pooled[chosen] = result.library
        elif chosen not in pooled and inputs.test:
            pooled[chosen] = learn_setting(settings, unit, inputs, NO_TRANSFER, chosen, memo).library
        records[run] = _record(settings, unit, inputs, run, result, wall, pooled.get(chosen))
    return [records[run] for run in unit.settings]


def _record(settings: ExperimentSettings, unit: Unit, inputs: UnitInputs, run: str, result: LearnOutcome,
            wall: float, pooled: Library | None) -> dict[str, Any]:
    learner, setting = split_run(run)
    transfer, epsilon, step = parse_setting(setting)
    mdp, library, evaluation = inputs.built.mdp, result.library, settings.evaluation
    unit_root = streams.root(settings.seed, unit.repetition, unit.demos)
    rollouts, length = evaluation.rollouts, evaluation.length(settings.demos)
    # the baseline's error is over each strategy's own policies, as `irlx learn --no-transfer` reports it;
    # with transfer, over the whole library, as `irlx match` finds it (eq. 2)
    own = [r.point for r in result.strategies] if not transfer else None
    # test mixtures matched in the learner's norm (the projection's L2 without learners; MCE's over the stored
    # soft policies, L2, where the file has no rollouts: settings refuse them)
    train = match_strategies(mdp, library, [s.expert() for s in inputs.train], rollouts=rollouts, length=length,
                             seed=streams.root(unit_root, 0), points=own, learner=learner)
    test = match_strategies(mdp, library, [s.expert() for s in inputs.test], rollouts=rollouts, length=length,
                            seed=streams.root(unit_root, 1), learner=learner)
    key = zlib.crc32(setting.encode())  # a setting's own streams, the same whatever else runs (and every learner)

    def noise(phase: int, index: int, point: Any) -> float | None:
        if learner == MCE:
            return None
        sample = mixture_sampler(mdp, library.policies[point.policy_ids], point.mixture)
        return sampling_noise(mdp, sample, point.mu, episodes=rollouts, length=length,
                              draws=evaluation.rollout_noise_draws,
                              rng=streams.stream(unit_root, streams.ROLLOUT_NOISE, key, phase, index))

    counters = [c for r in result.strategies if (c := r.counters) is not None]  # every learned strategy has them
    record: dict[str, Any] = {
        "version": RECORD_VERSION,
        "experiment": settings.name,
        "environment": settings.environment,
        "preset": settings.preset,
        "config_hash": settings.config_hash(),
        "run_id": run_id(run, unit),
        "setting": setting,
        "epsilon": epsilon if transfer else None,
        "step": step,
        "repetition": unit.repetition,
        "demos": unit.demos,
        "seed": settings.seed,
        "model_seed": inputs.provenance["model_seed"],
        "provenance": inputs.provenance,
        "states": mdp.n_states,
        "actions": mdp.n_actions,
        "features": mdp.n_features,
        "cpu_seconds": result.cpu_seconds,
        "wall_seconds": wall,
        "stored_policies": len(stored_mus(library, learner)),
        "solves": sum(c.solves for c in counters),
        "iterations": sum(c.iterations for c in counters),
        "skipped_distance": sum(c.skipped_distance for c in counters),
        "skipped_lp": sum(c.skipped_lp for c in counters),
        "discarded": sum(c.discarded for c in counters),
        # each training strategy's match, and how its learning ended (matched, max_iter, capped, ruled-out, ...)
        "train": [_match_record(m, s, noise(0, i, m.point), learner, mdp) | {"status": _status(r)}
                  for i, (m, s, r) in enumerate(zip(train, inputs.train, result.strategies, strict=True))],
        "test": [_match_record(m, s, noise(1, i, m.point), learner, mdp) | {"lambda_expert": s.mixture.tolist()}
                 for i, (m, s) in enumerate(zip(test, inputs.test, strict=True))],
        "strategies": [s.name for s in inputs.train],
        "same_size": _same_size(inputs, stored_mus(library, learner), pooled, unit_root, learner) if transfer else None,
    }
    record |= _summary(record)
    if learner is not None:
        record |= _learner_record(learner, inputs, train)
    goals = _goal_counts(settings, unit, inputs, library, list(train) + list(test), setting, unit_root)
    if goals is not None:
        record["goals"] = goals
    if evaluation.store_library:
        if learner == MCE:
            record["library"] = {"theta": [s.theta.tolist() for s in library.soft],
                                 "mu": stored_mus(library, learner).tolist()}
        else:
            record["library"] = {"weights": library.weights.tolist(), "mu": library.mu.tolist()}
    return record


def _status(report: Any) -> str | None:
    """How a strategy's learning ended (its counters' status), None for a strategy learned without counters."""
    return None if report.counters is None else str(report.counters.status)


def _learner_record(learner: str, inputs: UnitInputs, train: list[Any]) -> dict[str, Any]:
    """A file with ``learners``: the record's learner and each training strategy's regret under its true reward.

    The regret of expert ``E`` is ``w_E^T (mu_E - mu_A)``, exact: ``w_E`` the weight the expert's
    policy is optimal for, ``mu_E`` its exact feature expectations and ``mu_A`` the learner's
    mixture's. The record keeps all three, so the regret can be recomputed from it.
    """
    rows = []
    for match, expert in zip(train, inputs.experts, strict=True):
        regret = float(expert.weight @ (expert.mu - match.point.mu))
        rows.append({"name": match.key.name, "weight": expert.weight.tolist(), "mu_expert": expert.mu.tolist(),
                     "mu": match.point.mu.tolist(), "regret": regret})
    return {"learner": learner, "regret": rows, "train_regret": float(np.mean([r["regret"] for r in rows]))}


def seen_mu(mdp: Any, learner: str | None, mu: np.ndarray) -> np.ndarray:
    """What ``learner`` is fitted to for demonstrations of mean ``mu``: MCE's target (``mu`` at the model's mass),
    else ``mu``. Held-out errors compare the same estimate of a second demonstration set."""
    return mce_target(mdp, mu) if learner == MCE else mu


def _match_record(match: Any, strategy: Strategy, rollout_noise: float | None,
                  learner: str | None, mdp: Any) -> dict[str, Any]:
    """Errors of one matched strategy, each beside its own reference (docs/experiments.md).

    ``error_exact`` is ``||mu_E - mu_A||``, both sides exact (the expert's true policy or
    mixture, the learner's mixture), beside ``demo_noise`` ``E||mu_hat_E - mu_E||``, the
    noise the learner inherits from the demonstrations it is fitted to; ``error_fit`` is
    what the learner minimised, ``||mu_hat_E - mu_A||``; ``error_empirical`` is the paper's,
    ``||mu_hat_E - mu_hat_A||`` over ``R`` rollouts, beside ``rollout_noise``
    ``E||mu_hat_A - mu_A||``, what those rollouts add. A test mixture's ``error_held_out``
    is ``||mu_hat_E' - mu_A||`` against its second demonstration set, which the match never
    saw (its reference is the same ``demo_noise``). For MCE, ``mu_hat_E`` is its target
    (:func:`seen_mu`) in each figure, and ``demo_noise`` that target's noise.
    """
    out = {
        "name": match.key.name,
        "error_exact": float(np.linalg.norm(match.point.mu - strategy.exact_mu)),
        "demo_noise": strategy.noise_for(learner),
        "error_fit": match.point.error,
        "error_empirical": match.empirical_error,
        "rollout_noise": rollout_noise,
        "policy_ids": match.point.policy_ids.tolist(),
        "lambda": match.point.mixture.tolist(),
    }
    if strategy.held_out_mu is not None:
        out["error_held_out"] = float(np.linalg.norm(match.point.mu - seen_mu(mdp, learner, strategy.held_out_mu)))
    return out


def stored_mus(library: Library, learner: str | None) -> np.ndarray:
    """The ``mu`` of what ``learner`` stores: MCE's soft policies, else the deterministic policies."""
    if learner == MCE:
        return np.array([s.mu for s in library.soft]).reshape(-1, library.n_features)
    return library.mu


def _same_size(inputs: UnitInputs, mus: np.ndarray, pooled: Library | None,
               unit_root: np.random.SeedSequence, learner: str | None) -> dict[str, Any] | None:
    """The test mixtures matched over a random subset of the unit's no-transfer library of this library's size.

    The baseline of the same hull size: a transfer library of 15 policies set beside 15 of
    the baseline's solves drawn at random (the ``same-size`` stream, child ``size``), not
    beside all of them, whose bigger hull fits better whatever the transfer does.
    """
    if pooled is None or not inputs.test:
        return None
    pooled_mus = stored_mus(pooled, learner)
    size = min(len(mus), len(pooled_mus))
    ids = np.sort(streams.stream(unit_root, streams.SAME_SIZE, size).choice(len(pooled_mus), size=size,
                                                                             replace=False))
    rows = []
    mdp = inputs.built.mdp
    for strategy in inputs.test:
        point = closest_point(pooled_mus[ids], seen_mu(mdp, learner, strategy.empirical_mu))
        assert strategy.held_out_mu is not None
        rows.append({"name": strategy.name, "error_exact": float(np.linalg.norm(point.mu - strategy.exact_mu)),
                     "error_fit": point.error,
                     "error_held_out": float(np.linalg.norm(point.mu - seen_mu(mdp, learner, strategy.held_out_mu))),
                     "policy_ids": ids[point.policy_ids].tolist(), "lambda": point.mixture.tolist()})
    return {"size": size, "of": len(pooled_mus), "policy_ids": ids.tolist(), "test": rows}


#: the per-strategy figures a record also holds as means (``train_error_exact``, ...)
SUMMARY_KEYS = ("error_exact", "demo_noise", "error_fit", "error_held_out", "error_empirical", "rollout_noise")


def _mean(rows: list[dict[str, Any]], key: str) -> float | None:
    values = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(values)) if values else None


def _summary(record: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {f"{phase}_{key}": _mean(record[phase], key)
                           for phase in ("train", "test") for key in SUMMARY_KEYS}
    same = record["same_size"]
    for key in ("error_exact", "error_fit", "error_held_out"):
        out[f"test_same_size_{key}"] = _mean(same["test"], key) if same else None
    return out


def _goal_counts(settings: ExperimentSettings, unit: Unit, inputs: UnitInputs, library: Library, matches: list[Any],
                 setting: str, unit_root: np.random.SeedSequence) -> dict[str, Any] | None:
    """Fig. 5's figures: goals reached per goal (mini-golf: sinks per hole), expert beside learner."""
    evaluation, env = settings.evaluation, settings.env
    episodes, length = evaluation.rollouts, evaluation.length(settings.demos)
    if not episodes or not evaluation.goal_strategies:
        return None
    rng = streams.stream(unit_root, streams.HOLE_COUNTS, zlib.crc32(setting.encode()))  # the same whatever else runs
    rows = []
    for match, strategy in list(zip(matches, inputs.train + inputs.test, strict=True))[:evaluation.goal_strategies]:
        expert = env.goal_counts(inputs.built, inputs.policies, strategy.mixture, episodes, length, rng)
        if expert is None:
            return None
        learner = env.goal_counts(inputs.built, library.policies[match.point.policy_ids], match.point.mixture,
                                  episodes, length, rng)
        rows.append({"name": match.key.name, "expert": np.asarray(expert).tolist(),
                     "learner": np.asarray(learner).tolist()})
    return {"episodes": episodes, "length": length, "strategies": rows}
