"""The paper's experiments as data (``experiments/*.toml``) and one runner for them all.

An experiment file declares the environment, the settings (the no-transfer baseline and
each epsilon), the repetitions and seeds, the demonstrations and the evaluation; its
``[fast]`` table overrides any of these for the test suite. The runner expands it into
*units* (a repetition, and for the grid world a demonstration count) that share a model,
experts and demonstrations; each unit runs every setting and logs one JSON record per
(setting, demonstrations, repetition) to ``results/<experiment>/runs.jsonl``. Reports are
rendered from those records alone (:mod:`irlx.report`).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import time
import tomllib
import zlib
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from irlx import streams
from irlx.api import match_strategies
from irlx.demos import random_expert_weights
from irlx.errors import IrlxError
from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.planning import optimal_policy
from irlx.sampling import empirical_feature_expectations, sample_mixture, sample_trajectories
from irlx.transfer import learn_strategies

NO_TRANSFER = "no-transfer"
HULL_PREFIX = "hull:"
RECORD_VERSION = 1
#: The source of an experiment's in-memory strategies (they come from no stored demo set).
EXPERIMENT_SOURCE = "experiment"


@dataclass(frozen=True)
class Unit:
    """Runs that share one model, one set of experts and one demo set."""

    repetition: int
    demos: int

    @property
    def key(self) -> str:
        return f"m{self.demos}-r{self.repetition}"


def setting_name(setting: str | float) -> str:
    """``no-transfer``, ``eps-0.1`` (Algorithm 1) or ``eps-0.1-hull`` (written ``"hull:0.1"``: the hull step)."""
    if setting == NO_TRANSFER:
        return NO_TRANSFER
    if isinstance(setting, str) and setting.startswith(HULL_PREFIX):
        return f"eps-{float(setting.removeprefix(HULL_PREFIX)):g}-hull"
    return f"eps-{float(setting):g}"


def parse_setting(name: str) -> tuple[bool, float, str]:
    """``(transfer, epsilon, step)`` of a setting name made by :func:`setting_name`."""
    if name == NO_TRANSFER:
        return False, float("nan"), "segment"
    step = "hull" if name.endswith("-hull") else "segment"
    return True, float(name.removeprefix("eps-").removesuffix("-hull")), step


def run_id(setting: str, unit: Unit) -> str:
    return f"{setting}-{unit.key}"


def load_experiment(path: str | Path, *, fast: bool = False) -> dict[str, Any]:
    """Read an experiment file; ``fast`` applies its ``[fast]`` overrides (nested tables merge)."""
    path = Path(path)
    try:
        config = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise IrlxError(f"{path}: cannot read experiment file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise IrlxError(f"{path}: not valid TOML: {exc}") from None
    overrides = config.pop("fast", {})
    for key in REQUIRED_KEYS:  # the full experiment is complete on its own; [fast] only overrides
        if key not in config:
            raise IrlxError(f"{path}: missing required key {key!r}")
    if not isinstance(overrides, dict):
        raise IrlxError(f"{path}: [fast] must be a table of overrides, got {overrides!r}")
    if fast:
        config = _merge(config, overrides)
    _validate(config, path)
    config["preset"] = "fast" if fast else "full"
    config["source"] = str(path)
    config["base_dir"] = str(path.parent)
    return config


REQUIRED_KEYS = ("name", "environment", "settings", "repetitions", "seed", "model", "demos")


def _validate(config: dict[str, Any], path: Path) -> None:
    """One clear error for a value the runner could not use (before any run starts)."""

    def fail(message: str) -> IrlxError:
        return IrlxError(f"{path}: {message}")

    def is_int(value: Any) -> bool:
        return isinstance(value, int) and not isinstance(value, bool)

    if config["environment"] not in ("gridworld", "minigolf"):
        raise fail(f"environment must be gridworld or minigolf, got {config['environment']!r}")
    settings = config["settings"]
    if not isinstance(settings, list) or not settings:
        raise fail(f"settings must be a non-empty list of {NO_TRANSFER!r} and epsilons, got {settings!r}")
    for setting in settings:
        if not _valid_setting(setting):
            raise fail(f"a setting is {NO_TRANSFER!r}, a positive epsilon, or {HULL_PREFIX!r} and an epsilon"
                       f" (the hull step), got {setting!r}")
    names = [setting_name(s) for s in settings]
    if len(set(names)) != len(names):
        raise fail(f"a setting appears more than once in {settings!r}")
    if not is_int(config["seed"]):
        raise fail(f"seed must be an integer, got {config['seed']!r}")
    if not is_int(config["repetitions"]) or config["repetitions"] < 1:
        raise fail(f"repetitions must be a positive integer, got {config['repetitions']!r}")
    for table in ("model", "demos", "learning", "evaluation"):
        if not isinstance(config.get(table, {}), dict):
            raise fail(f"[{table}] must be a table, got {config[table]!r}")
    counts = config["demos"].get("counts", [config["demos"].get("count", 100)])
    if not isinstance(counts, list) or not counts or not all(is_int(m) and m > 0 for m in counts):
        raise fail(f"demos.counts must be a non-empty list of positive integers, got {counts!r}")
    if config["environment"] == "minigolf" and not isinstance(config["model"].get("field"), str):
        raise fail("a minigolf experiment needs model.field, the field file (relative to the experiment file)")
    _validate_hole_minimum(config["demos"], fail)


def _validate_hole_minimum(demos: dict[str, Any], fail: Callable[[str], IrlxError]) -> None:
    """The hole experts' minimum (docs/algorithm.md): demos.min_sinks, demos.min_share, demos.max_candidates."""

    def number(key: str) -> float | None:
        value = demos.get(key)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            raise fail(f"demos.{key} must be a number, got {value!r}")
        return float(value)

    sinks, share = number("min_sinks"), number("min_share")
    if sinks is not None and sinks < 0:
        raise fail(f"demos.min_sinks (sinks per selection episode) must be non-negative, got {sinks:g}")
    if share is not None and not 0 <= share <= 1:
        raise fail(f"demos.min_share (share of an expert's sinks in its hole) must be in [0, 1], got {share:g}")
    cap = demos.get("max_candidates")
    if cap is not None and (isinstance(cap, bool) or not isinstance(cap, int) or cap < 1):
        raise fail(f"demos.max_candidates must be a positive integer, got {cap!r}")


def _valid_setting(setting: Any) -> bool:
    if setting == NO_TRANSFER:
        return True
    if isinstance(setting, str) and setting.startswith(HULL_PREFIX):
        try:
            return float(setting.removeprefix(HULL_PREFIX)) > 0
        except ValueError:
            return False
    return isinstance(setting, (int, float)) and not isinstance(setting, bool) and setting > 0


def _merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    merged = copy.deepcopy(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def units(config: dict[str, Any]) -> list[Unit]:
    counts = config["demos"].get("counts", [config["demos"].get("count", 100)])
    return [Unit(rep, int(m)) for rep in range(int(config["repetitions"])) for m in counts]


def results_dir(config: dict[str, Any], root: str | Path = "results") -> Path:
    return Path(root) / config["name"]


def read_records(path: Path) -> list[dict[str, Any]]:
    """The records of a ``runs.jsonl``; a torn last line (a killed runner) is ignored."""
    if not path.exists():
        return []
    records = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return records


def run_experiment(
    config: dict[str, Any],
    *,
    root: str | Path = "results",
    jobs: int = 1,
    force: bool = False,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    scheduler: str | None = None,
) -> list[dict[str, Any]]:
    """Run every (setting, unit) not yet logged (all, with ``force``); returns all records of the file.

    Units run in this process, in a pool of ``jobs`` processes, or, with ``scheduler``, on
    the Dask cluster at that address (:mod:`irlx.distributed`); this process alone writes the log.
    """
    out_dir = results_dir(config, root)
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / "runs.jsonl"
    settings = [setting_name(s) for s in config["settings"]]
    if log.exists() and not log.read_bytes().endswith(b"\n") and log.stat().st_size:
        _rewrite(log, read_records(log))  # drop a torn last line, or the next record would be glued onto it
    records = read_records(log)
    current = config_hash(config)
    # records of this preset made under other settings are stale: a rerun replaces them
    kept = [r for r in records if r.get("preset") != config["preset"]
            or (not force and r.get("config_hash") == current)]
    if len(kept) != len(records):
        _rewrite(log, kept)
    existing = {r["run_id"]: r for r in kept if r.get("preset") == config["preset"]}
    todo = [(u, [s for s in settings if run_id(s, u) not in existing]) for u in units(config)]
    todo = [(u, s) for u, s in todo if s]
    with open(log, "a", encoding="utf-8") as handle:
        for record in _execute(config, todo, jobs, scheduler):
            handle.write(json.dumps(record) + "\n")
            handle.flush()
            os.fsync(handle.fileno())
            if on_record is not None:
                on_record(record)
    return [r for r in read_records(log) if r.get("preset") == config["preset"]]


def pending(config: dict[str, Any], root: str | Path = "results", *, force: bool = False) -> int:
    """How many records a run would produce (for a progress bar)."""
    if force:
        return len(units(config)) * len(config["settings"])
    current = config_hash(config)
    done = {r["run_id"] for r in read_records(results_dir(config, root) / "runs.jsonl")
            if r.get("preset") == config["preset"] and r.get("config_hash") == current}
    return sum(run_id(setting_name(s), u) not in done for u in units(config) for s in config["settings"])


def config_hash(config: dict[str, Any]) -> str:
    """A hash of what a run's record depends on: every setting but the lists of runs, and the field file.

    Adding a setting, a repetition or a demonstration count leaves the records already
    made valid; changing anything else (a seed, a size, max_iter, the field) makes them stale.
    """
    relevant = {k: v for k, v in config.items()
                if k not in ("settings", "repetitions", "source", "base_dir", FIELD_CONTENT)}
    relevant["demos"] = {k: v for k, v in config["demos"].items() if k not in ("counts", "count")}
    field = config["model"].get("field")
    if FIELD_CONTENT in config:
        relevant["field_sha256"] = hashlib.sha256(config[FIELD_CONTENT].encode("utf-8")).hexdigest()
    elif field is not None:
        path = Path(config["base_dir"]) / field
        relevant["field_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else None
    return hashlib.sha256(json.dumps(relevant, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _rewrite(log: Path, records: list[dict[str, Any]]) -> None:
    tmp = log.with_name(log.name + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    os.replace(tmp, log)


def _execute(config: dict[str, Any], todo: list[tuple[Unit, list[str]]], jobs: int,
             scheduler: str | None = None) -> Iterator[dict[str, Any]]:
    if scheduler is not None:
        from irlx.distributed import run_on_cluster

        portable = portable_config(config)
        for records in run_on_cluster(scheduler, run_unit, [(f"{config['name']}-{unit.key}", (portable, unit, settings))
                                                            for unit, settings in todo]):
            yield from records
        return
    if jobs <= 1 or len(todo) <= 1:
        for unit, settings in todo:
            yield from run_unit(config, unit, settings)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [pool.submit(run_unit, config, unit, settings) for unit, settings in todo]
        for future in as_completed(futures):
            yield from future.result()


def portable_config(config: dict[str, Any]) -> dict[str, Any]:
    """The configuration with the files it names read in, for a worker that has none of them."""
    field = config["model"].get("field")
    if field is None:
        return config
    path = Path(config["base_dir"]) / field
    try:
        content = path.read_bytes().decode("utf-8")  # no newline translation: the hash is of the file's bytes
    except (OSError, UnicodeDecodeError) as exc:
        raise IrlxError(f"{path}: cannot read the field file: {exc}") from None
    return {**config, FIELD_CONTENT: content}


FIELD_CONTENT = "field_content"


# ---- one unit ----------------------------------------------------------------------------
def unit_seed(config: dict[str, Any], unit: Unit) -> int:
    """The model seed of a unit's repetition: ``seed + repetition`` (a grid world's RBF centres and widths)."""
    return int(config["seed"]) + unit.repetition


def unit_roots(config: dict[str, Any], unit: Unit) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """The random roots of a unit: its repetition's (the experts) and its own (demos, learner, evaluation)."""
    return streams.root(int(config["seed"]), unit.repetition), streams.root(int(config["seed"]), unit.repetition,
                                                                            unit.demos)


def build_model(config: dict[str, Any], seed: int) -> tuple[MDP, Any]:
    """The experiment's model for one repetition (and, for mini-golf, its field)."""
    params = dict(config["model"])
    if config["environment"] == "gridworld":
        from irlx.envs.gridworld import gridworld

        mdp = gridworld(int(params.get("size", 100)), n_features=int(params.get("features", 5)),
                        success=float(params.get("success", 0.7)), gamma=float(params.get("gamma", 0.9)), seed=seed)
        return mdp, None
    from irlx.envs.minigolf import build_minigolf, load_field, parse_field

    path = Path(config["base_dir"]) / params["field"]
    field = parse_field(config[FIELD_CONTENT], source=str(path)) if FIELD_CONTENT in config else load_field(path)
    return build_minigolf(field, gamma=float(params.get("gamma", 0.9)), seed=int(params.get("seed", 0))), field


def run_unit(config: dict[str, Any], unit: Unit, settings: list[str]) -> list[dict[str, Any]]:
    """Model, experts and demos of one unit, then every setting learned from empty and evaluated."""
    seed = unit_seed(config, unit)
    repetition_root, unit_root = unit_roots(config, unit)
    mdp, field = build_model(config, seed)
    demo_cfg, learn_cfg, eval_cfg = config["demos"], config.get("learning", {}), config.get("evaluation", {})
    length = int(demo_cfg.get("length", 125))
    experts = _experts(config, mdp, field, unit, streams.stream(repetition_root, streams.EXPERTS))
    names = [e["name"] for e in experts]
    expert_mu_exact = np.array([e["mu"] for e in experts])
    strategies = []
    for index, expert in enumerate(experts):
        demos = sample_trajectories(mdp, expert["policy"], unit.demos, length,
                                    streams.stream(unit_root, streams.DEMOS, index))
        strategies.append(Expert(StrategyKey(EXPERIMENT_SOURCE, expert["name"]),
                                 empirical_feature_expectations(mdp, demos)))
    tests = _test_mixtures(config, mdp, experts, unit, streams.stream(unit_root, streams.TEST_MIXTURES))
    records = []
    for setting in settings:
        transfer, epsilon, step = parse_setting(setting)
        began = time.perf_counter()
        result = learn_strategies(
            mdp, strategies, Library.empty("experiment", mdp), epsilon=epsilon if transfer else 1.0,
            transfer=transfer, max_iter=int(learn_cfg.get("max_iter", 50)), tol=float(learn_cfg.get("tol", 1e-3)),
            seed=unit_root, step=step,
        )
        wall = time.perf_counter() - began
        library = result.library
        # the same whatever else runs
        eval_rng = streams.stream(unit_root, streams.HOLE_COUNTS, zlib.crc32(setting.encode()))
        rollouts = int(eval_cfg.get("rollouts", 100))
        rollout_length = int(eval_cfg.get("rollout_length", length))
        train = match_strategies(mdp, library, strategies, rollouts=rollouts, length=rollout_length,
                                 seed=streams.root(unit_root, 0))
        test = match_strategies(mdp, library, [Expert(StrategyKey(EXPERIMENT_SOURCE, t["name"]), t["empirical_mu"])
                                               for t in tests], rollouts=rollouts,
                                length=rollout_length, seed=streams.root(unit_root, 1))
        counters = [r.counters for r in result.strategies]
        record: dict[str, Any] = {
            "version": RECORD_VERSION,
            "experiment": config["name"],
            "preset": config["preset"],
            "config_hash": config_hash(config),
            "run_id": run_id(setting, unit),
            "setting": setting,
            "epsilon": None if not transfer else epsilon,
            "step": step,
            "repetition": unit.repetition,
            "demos": unit.demos,
            "seed": int(config["seed"]),
            "model_seed": seed,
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
            "train": [_match_record(m, expert_mu_exact[i]) for i, m in enumerate(train)],
            "test": [_match_record(m, t["exact_mu"]) | {"lambda_expert": t["mixture"]} for m, t in zip(test, tests,
                                                                                                   strict=True)],
            "strategies": names,
        }
        record |= _summary(record)
        if "holes" in eval_cfg or config["environment"] == "minigolf":
            record["holes"] = _hole_counts(config, mdp, field, library, experts, train, test, tests, eval_rng)
        if eval_cfg.get("store_library", False):
            record["library"] = {"weights": library.weights.tolist(), "mu": library.mu.tolist()}
        records.append(record)
    return records


def _match_record(match: Any, exact_expert_mu: np.ndarray) -> dict[str, Any]:
    """Errors of one matched strategy, three ways.

    ``error_empirical`` is the paper's, ``||mu_hat_E - mu_hat_A||`` with both sides
    estimated from sampled episodes; ``error_exact`` is ``||mu_E - mu_A||`` with both sides
    exact (the expert's true policy or mixture, the learner's mixture); ``error_fit`` is
    what the learner minimised, ``||mu_hat_E - mu_A||``.
    """
    return {
        "name": match.key.name,
        "error_exact": float(np.linalg.norm(match.point.mu - exact_expert_mu)),
        "error_empirical": match.empirical_error,
        "error_fit": match.point.error,
        "policy_ids": match.point.policy_ids.tolist(),
        "lambda": match.point.mixture.tolist(),
    }


def _summary(record: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for phase in ("train", "test"):
        rows = record[phase]
        for kind in ("exact", "empirical"):
            values = [r[f"error_{kind}"] for r in rows if r[f"error_{kind}"] is not None]
            out[f"{phase}_error_{kind}"] = float(np.mean(values)) if values else None
    return out


def _experts(config: dict[str, Any], mdp: MDP, field: Any, unit: Unit, rng: np.random.Generator) -> list[dict]:
    """The expert strategies: random-weight experts (grid world) or the hole experts (mini-golf)."""
    demo_cfg = config["demos"]
    if config["environment"] == "minigolf":
        from irlx.envs.minigolf.experts import (
            DEFAULT_MAX_CANDIDATES,
            DEFAULT_MIN_SHARE,
            DEFAULT_MIN_SINKS,
            hole_experts,
        )

        found = hole_experts(mdp, field, candidates=int(demo_cfg.get("candidates", 100)),
                             episodes=int(demo_cfg.get("selection_episodes", 100)),
                             length=int(demo_cfg.get("length", 50)), rng=rng,
                             min_sinks=float(demo_cfg.get("min_sinks", DEFAULT_MIN_SINKS)),
                             min_share=float(demo_cfg.get("min_share", DEFAULT_MIN_SHARE)),
                             max_candidates=int(demo_cfg.get("max_candidates", DEFAULT_MAX_CANDIDATES)))
        return [{"name": f"hole-{e.hole + 1}", "policy": e.policy, "mu": e.mu, "weights": e.weight} for e in found]
    weights = random_expert_weights(mdp, int(demo_cfg.get("experts", 10)), rng)
    solutions = [optimal_policy(mdp, w / np.abs(w).sum()) for w in weights]
    return [{"name": f"expert-{j}", "policy": s.policy, "mu": s.mu, "weights": w}
            for j, (s, w) in enumerate(zip(solutions, weights, strict=True))]


def _test_mixtures(config: dict[str, Any], mdp: MDP, experts: list[dict], unit: Unit,
                   rng: np.random.Generator) -> list[dict[str, Any]]:
    """Random mixtures of the experts, each demonstrated like an expert (mu from sampled episodes)."""
    eval_cfg = config.get("evaluation", {})
    count = int(eval_cfg.get("test_mixtures", 0))
    length = int(config["demos"].get("length", 125))
    policies = np.array([e["policy"] for e in experts])
    mus = np.array([e["mu"] for e in experts])
    tests = []
    for index in range(count):
        mixture = rng.dirichlet(np.ones(len(experts)))
        trajectories, _ = sample_mixture(mdp, policies, mixture, unit.demos, length, rng)
        tests.append({"name": f"mixture-{index}", "mixture": mixture.tolist(), "exact_mu": mixture @ mus,
                      "empirical_mu": empirical_feature_expectations(mdp, trajectories)})
    return tests


def _hole_counts(config: dict[str, Any], mdp: MDP, field: Any, library: Library, experts: list[dict],
                 train: list[Any], test: list[Any], tests: list[dict], rng: np.random.Generator) -> dict[str, Any]:
    """Fig. 5's figures: per-hole sink counts of expert and learner for the first strategies."""
    from irlx.envs.minigolf.experts import hole_success_counts

    eval_cfg = config.get("evaluation", {})
    episodes = int(eval_cfg.get("rollouts", 100))
    length = int(eval_cfg.get("rollout_length", 50))
    limit = int(eval_cfg.get("fig5_strategies", 15))
    policies = np.array([e["policy"] for e in experts])
    rows = []
    expert_sides = [np.eye(len(experts))[i] for i in range(len(experts))] + [np.array(t["mixture"]) for t in tests]
    for index, (match, expert_mixture) in enumerate(zip(list(train) + list(test), expert_sides, strict=True)):
        if index >= limit:
            break
        expert_counts = hole_success_counts(mdp, field, policies, expert_mixture, episodes, length, rng)
        learner_counts = hole_success_counts(mdp, field, library.policies[match.point.policy_ids],
                                             match.point.mixture, episodes, length, rng)
        rows.append({"name": match.key.name, "expert": expert_counts.tolist(), "learner": learner_counts.tolist()})
    return {"episodes": episodes, "length": length, "strategies": rows}

