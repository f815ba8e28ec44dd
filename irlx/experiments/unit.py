"""One unit of an experiment: its model, experts and demonstrations, then every setting learned and evaluated.

Every random draw comes from a stream of the experiment's seed (:mod:`irlx.streams`): the
experts from the repetition's, the demonstrations, test mixtures, noise floors, learner
and evaluation rollouts from the unit's, each purpose its own, so that no two share
draws and a unit's inputs are the same whatever settings run on them.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from irlx import streams
from irlx.api import match_strategies
from irlx.envs.registry import Built, ExpertStrategy
from irlx.experiments.runner import RECORD_VERSION, Unit, run_id
from irlx.experiments.settings import ExperimentSettings, parse_setting
from irlx.library import Expert, Library, StrategyKey
from irlx.noise import mixture_sampler, noise_floor
from irlx.sampling import empirical_feature_expectations, sample_mixture, sample_trajectories
from irlx.transfer import LearnOutcome, learn_strategies

#: The source of an experiment's in-memory strategies (they come from no stored demo set).
EXPERIMENT_SOURCE = "experiment"


@dataclass(frozen=True, eq=False)
class Strategy:
    """A strategy to learn (training) or match (testing): its expert side, demonstrated and exact."""

    name: str
    mixture: np.ndarray  # its weight on each expert (a training strategy: one 1)
    exact_mu: np.ndarray
    empirical_mu: np.ndarray  # from the unit's demonstrations: what the learner sees
    noise_floor: float | None

    def expert(self) -> Expert:
        """The strategy as the learner and the matcher take it: its key and its demonstrated mu."""
        return Expert(StrategyKey(EXPERIMENT_SOURCE, self.name), self.empirical_mu)


@dataclass(frozen=True, eq=False)
class UnitInputs:
    built: Built
    experts: list[ExpertStrategy]
    policies: np.ndarray  # (experts, N)
    train: list[Strategy]
    test: list[Strategy]


def model_seed(settings: ExperimentSettings, unit: Unit) -> int:
    """The model seed of a unit's repetition, ``seed + repetition`` (``irlx mdp create ... --seed`` rebuilds it)."""
    return settings.seed + unit.repetition


def unit_inputs(settings: ExperimentSettings, unit: Unit) -> UnitInputs:
    """The model, the experts, their demonstrations and test mixtures, and each strategy's noise floor."""
    env, demos, evaluation = settings.env, settings.demos, settings.evaluation
    repetition_root = streams.root(settings.seed, unit.repetition)
    unit_root = streams.root(settings.seed, unit.repetition, unit.demos)
    built = env.build(settings.model, Path(settings.base_dir), model_seed(settings, unit), settings.input_text)
    mdp = built.mdp
    experts = env.experts(built, settings.experts, demos.length, streams.stream(repetition_root, streams.EXPERTS))
    policies = np.array([e.policy for e in experts])
    mus = np.array([e.mu for e in experts])
    sides = [(e.name, np.eye(len(experts))[j]) for j, e in enumerate(experts)]
    mixtures = streams.stream(unit_root, streams.TEST_MIXTURES)
    sides += [(f"mixture-{i}", mixtures.dirichlet(np.ones(len(experts)))) for i in range(evaluation.test_mixtures)]
    strategies = []
    for index, (name, mixture) in enumerate(sides):
        if index < len(experts):
            demo = sample_trajectories(mdp, policies[index], unit.demos, demos.length,
                                       streams.stream(unit_root, streams.DEMOS, index))
        else:
            demo, _ = sample_mixture(mdp, policies, mixture, unit.demos, demos.length, mixtures)
        floor = noise_floor(mdp, mixture_sampler(mdp, policies, mixture), demos=unit.demos,
                            demo_length=demos.length, rollouts=evaluation.rollouts,
                            rollout_length=evaluation.length(demos), draws=evaluation.noise_draws,
                            rng=streams.stream(unit_root, streams.NOISE_FLOOR, index))
        strategies.append(Strategy(name, mixture, mixture @ mus,
                                   empirical_feature_expectations(mdp, demo), floor))
    return UnitInputs(built, experts, policies, strategies[:len(experts)], strategies[len(experts):])


def learn_setting(settings: ExperimentSettings, unit: Unit, inputs: UnitInputs, setting: str) -> LearnOutcome:
    """One setting learned from an empty library over the unit's training strategies (the learner's stream)."""
    transfer, epsilon, step = parse_setting(setting)
    learning = settings.learning
    return learn_strategies(
        inputs.built.mdp, [s.expert() for s in inputs.train], Library.empty("experiment", inputs.built.mdp),
        epsilon=epsilon if transfer else 1.0, transfer=transfer, max_iter=learning.max_iter, tol=learning.tol,
        seed=streams.root(settings.seed, unit.repetition, unit.demos), step=step,
    )


def run_unit(settings: ExperimentSettings, unit: Unit) -> list[dict[str, Any]]:
    """Every setting of ``unit`` learned from empty and evaluated: one record each."""
    inputs = unit_inputs(settings, unit)
    records = []
    for setting in unit.settings:
        began = time.perf_counter()
        result = learn_setting(settings, unit, inputs, setting)
        records.append(_record(settings, unit, inputs, setting, result, time.perf_counter() - began))
    return records


def _record(settings: ExperimentSettings, unit: Unit, inputs: UnitInputs, setting: str, result: LearnOutcome,
            wall: float) -> dict[str, Any]:
    transfer, epsilon, step = parse_setting(setting)
    mdp, library, evaluation = inputs.built.mdp, result.library, settings.evaluation
    unit_root = streams.root(settings.seed, unit.repetition, unit.demos)
    rollouts, length = evaluation.rollouts, evaluation.length(settings.demos)
    # the baseline's error is over each strategy's own policies, as `irlx learn --no-transfer` reports it;
    # with transfer, over the whole library, as `irlx match` finds it (eq. 2)
    own = [r.point for r in result.strategies] if not transfer else None
    train = match_strategies(mdp, library, [s.expert() for s in inputs.train], rollouts=rollouts, length=length,
                             seed=streams.root(unit_root, 0), points=own)
    test = match_strategies(mdp, library, [s.expert() for s in inputs.test], rollouts=rollouts, length=length,
                            seed=streams.root(unit_root, 1))
    counters = [r.counters for r in result.strategies]
    record: dict[str, Any] = {
        "version": RECORD_VERSION,
        "experiment": settings.name,
        "environment": settings.environment,
        "preset": settings.preset,
        "config_hash": settings.config_hash(),
        "run_id": run_id(setting, unit),
        "setting": setting,
        "epsilon": epsilon if transfer else None,
        "step": step,
        "repetition": unit.repetition,
        "demos": unit.demos,
        "seed": settings.seed,
        "model_seed": model_seed(settings, unit),
        "states": mdp.n_states,
        "actions": mdp.n_actions,
        "features": mdp.n_features,
        "cpu_seconds": result.cpu_seconds,
        "wall_seconds": wall,
        "stored_policies": len(library),
        "solves": sum(c.solves for c in counters),
        "iterations": sum(c.iterations for c in counters),
        "skipped_distance": sum(c.skipped_distance for c in counters),
        "skipped_lp": sum(c.skipped_lp for c in counters),
        "discarded": sum(c.discarded for c in counters),
        "train": [_match_record(m, s) for m, s in zip(train, inputs.train, strict=True)],
        "test": [_match_record(m, s) | {"lambda_expert": s.mixture.tolist()}
                 for m, s in zip(test, inputs.test, strict=True)],
        "strategies": [s.name for s in inputs.train],
    }
    record |= _summary(record)
    goals = _goal_counts(settings, unit, inputs, library, list(train) + list(test), setting, unit_root)
    if goals is not None:
        record["goals"] = goals
    if evaluation.store_library:
        record["library"] = {"weights": library.weights.tolist(), "mu": library.mu.tolist()}
    return record


def _match_record(match: Any, strategy: Strategy) -> dict[str, Any]:
    """Errors of one matched strategy, three ways, and the noise floor beside the empirical one.

    ``error_empirical`` is the paper's, ``||mu_hat_E - mu_hat_A||`` with both sides
    estimated from sampled episodes; ``noise_floor`` is its mean for a perfect learner
    (:mod:`irlx.noise`); ``error_exact`` is ``||mu_E - mu_A||`` with both sides exact (the
    expert's true policy or mixture, the learner's mixture); ``error_fit`` is what the
    learner minimised, ``||mu_hat_E - mu_A||``.
    """
    return {
        "name": match.key.name,
        "error_exact": float(np.linalg.norm(match.point.mu - strategy.exact_mu)),
        "error_empirical": match.empirical_error,
        "noise_floor": strategy.noise_floor,
        "error_fit": match.point.error,
        "policy_ids": match.point.policy_ids.tolist(),
        "lambda": match.point.mixture.tolist(),
    }


def _summary(record: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for phase in ("train", "test"):
        rows = record[phase]
        for key, field in (("error_exact", "error_exact"), ("error_empirical", "error_empirical"),
                           ("error_fit", "error_fit"), ("noise_floor", "noise_floor")):
            values = [r[field] for r in rows if r[field] is not None]
            out[f"{phase}_{key}"] = float(np.mean(values)) if values else None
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
