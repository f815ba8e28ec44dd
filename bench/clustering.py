"""EM clustering with the library's transfer against EM with cold solves, side by side (docs/clustering.md).

The grid world of the clustering targets: 25 x 25, 4 RBF features, four experts each
optimal for one feature (``w = e_i``), ``demos`` trajectories of 60 steps each from
uniform starts, pooled without labels. Each repetition clusters them into 4 strategies
from an empty library twice, with transfer (the epsilon-better search) and with cold
solves (every policy solved from scratch and stored), alternating which goes first; the
figure is the ratio of the median wall times, cold / transfer.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from irlx.clustering import EMSettings, cluster_demonstrations
from irlx.clustering.partitions import adjusted_rand_index
from irlx.demos import feature_expert_demos
from irlx.envs.gridworld import gridworld
from irlx.library import Library
from irlx.streams import root


def transfer_against_cold(*, size: int = 25, demos: int = 25, length: int = 60, repeats: int = 3,
                          seed: int = 0) -> dict[str, Any]:
    """Median EM seconds with transfer and with cold solves, their ratio, and what each found and stored."""
    mdp = gridworld(size, n_features=4, seed=seed)
    source = feature_expert_demos(mdp, demos=demos, length=length, seed=seed)
    trajectories, truth = source.trajectories, source.strategy
    runs: dict[str, list[dict[str, float]]] = {"transfer": [], "cold": []}
    for repeat in range(repeats):
        order = ("transfer", "cold") if repeat % 2 == 0 else ("cold", "transfer")
        for setting in order:
            began = time.perf_counter()
            settings = EMSettings(transfer=setting == "transfer", seed=root(seed + repeat))
            fit = cluster_demonstrations(mdp, trajectories, Library.empty("bench", mdp), strategies=4,
                                         settings=settings)
            runs[setting].append({"seconds": time.perf_counter() - began,
                                  "ari": adjusted_rand_index(truth, fit.assignment),
                                  "log_likelihood": fit.log_likelihood, "solves": fit.counters.solves,
                                  "policies": len(fit.library), "iterations": fit.iterations})
    summary: dict[str, Any] = {"size": size, "demos_per_expert": demos, "length": length, "repeats": repeats}
    for setting, rows in runs.items():
        summary[setting] = {key: statistics.median(row[key] for row in rows) for key in rows[0]}
    summary["ratio"] = summary["cold"]["seconds"] / summary["transfer"]["seconds"]
    return summary
