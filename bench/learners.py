"""Each feature-matching learner with the paper's transfer against without it, side by side (docs/algorithm.md, 9).

The grid world's strategies (experts optimal for random unit-L1 weights, exact ``mu_E``) are
learned from an empty library by every learner, with and without transfer, the runs of one
repetition in an order that rotates with the repetition. Reported per learner and setting:
median learning CPU seconds, solves, stored policies and the mean exact error in the
learner's own norm; the ratios are the baseline's solves, stored policies and CPU over the
transfer's. A solve under transfer is often a Lemma 1 search that stops after a few sweeps
(docs/algorithm.md, section 4), so its solves can match the baseline's at a fraction of the CPU.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from irlx.envs.gridworld import gridworld
from irlx.learners import LEARNER_NAMES
from irlx.library import Expert, Library, StrategyKey
from irlx.planning import optimal_policy
from irlx.projection import normalise
from irlx.streams import EXPERTS, stream
from irlx.transfer import learn_strategies


def transfer_against_cold(*, size: int = 25, strategies: int = 10, repetitions: int = 3, seed: int = 0,
                          epsilon: float = 0.1) -> dict[str, Any]:
    """Every learner with and without transfer on one grid world; medians over ``repetitions``."""
    mdp = gridworld(size, seed=seed)
    rng = stream(seed, EXPERTS)
    experts = []
    for index in range(strategies):
        w = normalise(rng.uniform(-1.0, 1.0, size=mdp.n_features))
        assert w is not None
        experts.append(Expert(StrategyKey("bench", f"expert-{index}"), optimal_policy(mdp, w).mu))
    runs = [(learner, transfer) for learner in LEARNER_NAMES for transfer in (True, False)]
    measured: dict[tuple[str, bool], list[dict[str, float]]] = {run: [] for run in runs}
    for repetition in range(repetitions):
        shift = repetition % len(runs)
        for learner, transfer in runs[shift:] + runs[:shift]:
            began = time.process_time()
            outcome = learn_strategies(mdp, experts, Library.empty("bench", mdp), learner=learner, transfer=transfer,
                                       epsilon=epsilon, seed=repetition)
            measured[(learner, transfer)].append({
                "cpu_seconds": time.process_time() - began,
                "solves": sum(s.counters.solves for s in outcome.strategies),
                "stored": len(outcome.library),
                "error": float(np.mean([s.point.error for s in outcome.strategies])),
            })
    rows: dict[str, Any] = {}
    ratios: dict[str, float] = {}
    for learner, transfer in runs:
        rows[f"{learner}-{'transfer' if transfer else 'cold'}"] = {
            key: statistics.median(run[key] for run in measured[(learner, transfer)])
            for key in ("cpu_seconds", "solves", "stored", "error")}
    for learner in LEARNER_NAMES:
        warm, cold = rows[f"{learner}-transfer"], rows[f"{learner}-cold"]
        ratios[f"{learner}_solves"] = cold["solves"] / max(warm["solves"], 1)
        ratios[f"{learner}_stored"] = cold["stored"] / max(warm["stored"], 1)
        ratios[f"{learner}_cpu"] = cold["cpu_seconds"] / warm["cpu_seconds"]
    return {"size": size, "strategies": strategies, "repetitions": repetitions, "epsilon": epsilon, "rows": rows,
            "ratios": ratios}
