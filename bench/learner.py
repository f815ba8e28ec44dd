"""The whole learner: Table I's four settings x repetitions on mini-golf, learning CPU per row.

Each repetition draws its hole experts and demonstrations (as ``irlx experiment run``
does, from ``experiments/minigolf.toml``), then learns the five strategies from an empty
library under every setting. Only ``learn_strategies`` is timed as learning, in process
CPU seconds; model building, expert generation and demonstrations are timed apart, and
the experiment's rollout evaluation is not run. Repetitions are spread over worker
processes; the order of the settings rotates with the repetition so that no setting
always meets the same load.
"""

from __future__ import annotations

import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from irlx.experiments import (
    EXPERIMENT_SOURCE,
    Unit,
    build_model,
    load_experiment,
    parse_setting,
    setting_name,
    unit_seed,
)
from irlx.library import Expert, Library, StrategyKey
from irlx.sampling import empirical_feature_expectations, sample_trajectories
from irlx.transfer import learn_strategies

#: Table I of the paper: CPU seconds per repetition (2013 hardware).
PAPER_CPU_SECONDS = {"no-transfer": 333.53, "eps-0.1": 310.49, "eps-0.2": 188.66, "eps-0.5": 78.05}
EXPERIMENT = Path("experiments") / "minigolf.toml"


@cache
def _model(path: str) -> tuple[Any, Any, dict[str, Any]]:
    config = load_experiment(path)
    began = time.process_time()
    mdp, field = build_model(config, unit_seed(config, Unit(0, 0)))
    config["_build_cpu_seconds"] = time.process_time() - began
    return mdp, field, config


def run_repetition(path: str, repetition: int) -> dict[str, Any]:
    """One repetition: experts and demos, then every setting learned from empty (learning CPU timed)."""
    from irlx.envs.minigolf.experts import hole_experts

    mdp, field, config = _model(path)
    demo_cfg, learn_cfg = config["demos"], config.get("learning", {})
    count = int(demo_cfg.get("counts", [100])[0])
    unit = Unit(repetition, count)
    seed = unit_seed(config, unit)
    rng = np.random.default_rng(seed)
    length = int(demo_cfg.get("length", 50))
    began = time.process_time()
    experts = hole_experts(mdp, field, candidates=int(demo_cfg.get("candidates", 100)),
                           episodes=int(demo_cfg.get("selection_episodes", 100)), length=length, rng=rng)
    experts_cpu = time.process_time() - began
    began = time.process_time()
    strategies = [Expert(StrategyKey(EXPERIMENT_SOURCE, f"hole-{e.hole}"), empirical_feature_expectations(
        mdp, sample_trajectories(mdp, e.policy, count, length, rng))) for e in experts]
    demos_cpu = time.process_time() - began
    # Table I's four rows: the baseline and Algorithm 1 at each epsilon (not irlx's hull-step rows)
    settings = [name for name in map(setting_name, config["settings"]) if parse_setting(name)[2] == "segment"]
    shift = repetition % len(settings)
    rows: dict[str, Any] = {}
    for setting in settings[shift:] + settings[:shift]:
        transfer, epsilon, _ = parse_setting(setting)
        result = learn_strategies(
            mdp, strategies, Library.empty("bench", mdp),
            epsilon=epsilon if transfer else 1.0, transfer=transfer,
            max_iter=int(learn_cfg.get("max_iter", 50)), tol=float(learn_cfg.get("tol", 1e-3)), seed=seed,
        )
        counters = [r.counters for r in result.strategies]
        rows[setting] = {
            "cpu_seconds": result.cpu_seconds,
            "wall_seconds": result.seconds,
            "stored": len(result.library),
            "solves": sum(c.solves for c in counters),
            "discarded": sum(c.discarded for c in counters),
            "error_fit": float(np.mean([r.point.error for r in result.strategies])),
        }
    return {"repetition": repetition, "build_cpu_seconds": config["_build_cpu_seconds"],
            "experts_cpu_seconds": experts_cpu, "demos_cpu_seconds": demos_cpu, "settings": rows}


def table_one(*, repetitions: int = 5, jobs: int = 2, path: Path = EXPERIMENT) -> dict[str, Any]:
    """All repetitions over ``jobs`` processes; per-row medians and means against the paper's CPU seconds."""
    began = time.perf_counter()
    if jobs <= 1:
        reps = [run_repetition(str(path), r) for r in range(repetitions)]
    else:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            reps = list(pool.map(run_repetition, [str(path)] * repetitions, range(repetitions)))
    wall = time.perf_counter() - began
    settings = list(reps[0]["settings"])
    rows = {}
    for setting in settings:
        cpu = [r["settings"][setting]["cpu_seconds"] for r in reps]
        rows[setting] = {
            "cpu_median_seconds": statistics.median(cpu),
            "cpu_mean_seconds": statistics.fmean(cpu),
            "cpu_seconds": cpu,
            "paper_cpu_seconds": PAPER_CPU_SECONDS.get(setting),
            "stored_mean": statistics.fmean(r["settings"][setting]["stored"] for r in reps),
            "solves_mean": statistics.fmean(r["settings"][setting]["solves"] for r in reps),
            "error_fit_mean": statistics.fmean(r["settings"][setting]["error_fit"] for r in reps),
        }
    learning = sum(sum(s["cpu_seconds"] for s in r["settings"].values()) for r in reps)
    return {
        "repetitions": repetitions,
        "jobs": jobs,
        "rows": rows,
        "learning_cpu_seconds": learning,
        "learning_seconds_on_jobs": learning / jobs,
        "experts_cpu_seconds": sum(r["experts_cpu_seconds"] for r in reps),
        "demos_cpu_seconds": sum(r["demos_cpu_seconds"] for r in reps),
        "build_cpu_seconds": reps[0]["build_cpu_seconds"],
        "wall_seconds_all": wall,
        "repetition_records": reps,
    }
