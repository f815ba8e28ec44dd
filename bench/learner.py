"""The whole learner: Table I's four settings x repetitions on mini-golf, learning CPU per row.

Each repetition is the experiment's own unit (``irlx.experiments.unit_inputs`` and
``learn_setting``, from ``experiments/minigolf.toml``): its hole experts and
demonstrations, then the five strategies learned from an empty library under every
setting. Only the learning is timed as learning, in process CPU seconds; the unit's inputs
(model, experts, demonstrations, noise floors) are timed apart, and the rollout evaluation
is not run. Repetitions are spread over worker processes; the order of the settings
rotates with the repetition so that no setting always meets the same load.
"""

from __future__ import annotations

import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from irlx.experiments import Unit, learn_setting, load_experiment, parse_setting, unit_inputs
from irlx.experiments.paper import PAPER_TABLE1

EXPERIMENT = Path("experiments") / "minigolf.toml"


def run_repetition(path: str, repetition: int) -> dict[str, Any]:
    """One repetition: the experiment's unit inputs, then every setting learned from empty (learning CPU timed)."""
    settings = load_experiment(path)
    # Table I's four rows: the baseline and Algorithm 1 at each epsilon (not irlx's hull-step rows)
    names = [name for name in settings.settings if parse_setting(name)[2] == "segment"]
    unit = Unit(repetition, settings.demos.counts[0], tuple(names))
    began = time.process_time()
    inputs = unit_inputs(settings, unit)
    inputs_cpu = time.process_time() - began
    shift = repetition % len(names)
    rows: dict[str, Any] = {}
    for setting in names[shift:] + names[:shift]:
        result = learn_setting(settings, unit, inputs, setting)
        counters = [r.counters for r in result.strategies]
        rows[setting] = {
            "cpu_seconds": result.cpu_seconds,
            "wall_seconds": result.seconds,
            "stored": len(result.library),
            "solves": sum(c.solves for c in counters),
            "discarded": sum(c.discarded for c in counters),
            "error_fit": float(np.mean([r.point.error for r in result.strategies])),
        }
    return {"repetition": repetition, "inputs_cpu_seconds": inputs_cpu, "settings": rows}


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
            "paper_cpu_seconds": PAPER_TABLE1.get(setting, {}).get("cpu_seconds"),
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
        "inputs_cpu_seconds": sum(r["inputs_cpu_seconds"] for r in reps),
        "wall_seconds_all": wall,
        "repetition_records": reps,
    }
