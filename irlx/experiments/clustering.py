"""The clustering experiment (``experiments/clustering.toml``): ARI and errors against demonstrations per expert.

One expert per feature of a grid world (``w = e_i``); for each repetition and each number
of demonstrations per expert, the pooled trajectories are clustered (docs/clustering.md),
then both the clustered set and the labelled one are learned from empty libraries. Each run
logs one JSON record to ``results/clustering/runs.jsonl``; :func:`report` renders the table
and the confusion-matrix figure from those records alone. The file's settings are
:class:`~irlx.experiments.settings.ClusteringSettings` (``kind = "clustering"``); the one
runner (:mod:`irlx.experiments.runner`) runs its units by :func:`run_unit` and logs them as it
logs the paper's.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from irlx import streams
from irlx.clustering import EMSettings, choose_strategies, cluster_demonstrations
from irlx.clustering.partitions import adjusted_rand_index
from irlx.demos import feature_expert_demos
from irlx.envs.gridworld import gridworld
from irlx.errors import IrlxError
from irlx.experiments.records import Unit, read_records, run_id
from irlx.experiments.settings import CLUSTERING_KIND, ClusteringSettings
from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.planning import feature_expectations, optimal_policy
from irlx.sampling import empirical_feature_expectations
from irlx.store.files import make_folder
from irlx.transfer import learn_strategies

KIND = CLUSTERING_KIND


def run_unit(settings: ClusteringSettings, unit: Unit) -> list[dict[str, Any]]:
    """The records of one unit (a repetition at a number of demonstrations per expert): one, EM's run's."""
    return [_run(settings, unit, run) for run in unit.settings]


def _run(settings: ClusteringSettings, unit: Unit, run: str) -> dict[str, Any]:
    """One run: model, feature experts' demonstrations, clustering, and both sets learned."""
    model, cluster = settings.model, settings.clustering
    repetition, demos = unit.repetition, unit.demos
    # the purpose streams of the other experiments (docs/experiments.md, "Random streams"): the model of
    # repetition r is built with streams.model_seed(seed, r), unit (r, demos) is the root of its demos, EM and
    # learner streams
    seed = settings.seed
    unit_root = streams.root(seed, repetition, demos)
    mdp = gridworld(model.size, n_features=model.features, success=model.success, gamma=model.gamma,
                    seed=streams.model_seed(seed, repetition))
    source = feature_expert_demos(mdp, demos=demos, length=settings.demos.length, seed=unit_root)
    began = time.perf_counter()
    em = EMSettings.drawing_from(unit_root, restarts=cluster.restarts, epsilon=cluster.epsilon)
    if cluster.strategies == "auto":
        choice = choose_strategies(mdp, source.trajectories, Library.empty("em", mdp),
                                   max_strategies=cluster.max_strategies, settings=em)
        fit, criterion = choice.chosen, choice.criterion
    else:
        fit = cluster_demonstrations(mdp, source.trajectories, Library.empty("em", mdp),
                                     strategies=int(cluster.strategies), settings=em)
        criterion = None
    seconds = time.perf_counter() - began
    assignment = fit.assignment
    confusion = np.zeros((mdp.n_features, fit.n_strategies), dtype=np.int64)
    np.add.at(confusion, (source.strategy, assignment), 1)
    exact = {i: feature_expectations(mdp, optimal_policy(mdp, np.eye(mdp.n_features)[i]).policy)
             for i in range(mdp.n_features)}
    labelled = _learn(mdp, source.trajectories, source.strategy, exact, source.strategy, cluster.epsilon, unit_root)
    clustered = _learn(mdp, source.trajectories, assignment, exact, source.strategy, cluster.epsilon, unit_root)
    floor = [float(np.linalg.norm(empirical_feature_expectations(mdp, source.trajectories[source.strategy == i])
                                  - exact[i])) for i in range(mdp.n_features)]
    return {
        "experiment": settings.name, "preset": settings.preset, "config": settings.config(),
        "config_hash": settings.config_hash(), "run_id": run_id(run, unit),
        "repetition": repetition, "demos": demos, "seed": seed, "model_seed": streams.model_seed(seed, repetition),
        "trajectories": source.n_trajectories,
        "strategies": fit.n_strategies, "criterion": None if criterion is None else {str(k): v for k, v in
                                                                                    criterion.items()},
        "ari": adjusted_rand_index(source.strategy, assignment), "confusion": confusion.tolist(),
        "log_likelihood": fit.log_likelihood, "iterations": fit.iterations, "em_seconds": seconds,
        "em_solves": fit.counters.solves, "em_policies": len(fit.library),
        "labelled": labelled, "clustered": clustered, "noise_floor": float(np.mean(floor)),
    }


def _learn(mdp: MDP, trajectories: np.ndarray, labels: np.ndarray, exact: dict[int, np.ndarray],
           truth: np.ndarray, epsilon: float, seed: streams.Seed) -> dict[str, float]:
    """Learn one strategy per label from an empty library; mean errors against its demos and its expert."""
    experts = [Expert(StrategyKey(KIND, str(c)), empirical_feature_expectations(mdp, trajectories[labels == c]))
               for c in np.unique(labels)]
    outcome = learn_strategies(mdp, experts, Library.empty("learn", mdp), epsilon=epsilon, seed=seed)
    demos_errors, expert_errors = [], []
    for result in outcome.strategies:
        members = labels == int(result.key.name)
        expert = int(np.bincount(truth[members]).argmax())  # the expert most of the cluster's demos came from
        demos_errors.append(result.point.error)
        expert_errors.append(float(np.linalg.norm(result.point.mu - exact[expert])))
    return {"error_demos": float(np.mean(demos_errors)), "error_expert": float(np.mean(expert_errors)),
            "policies": len(outcome.library)}


def report(results: str | Path, out_dir: str | Path) -> list[Path]:
    """``clustering.md`` (ARI, K and errors per demonstrations) and ``clustering_confusion.png``, from the log."""
    results, out_dir = Path(results), Path(out_dir)
    records = read_records(results / KIND / "runs.jsonl") or read_records(results / "runs.jsonl")
    records = [r for r in records if r.get("experiment") == KIND]
    if not records:
        raise IrlxError(f"no clustering records under {results} "
                        "(run `irlx experiment run experiments/clustering.toml`)")
    make_folder(out_dir)
    counts = sorted({r["demos"] for r in records})
    lines = ["## Clustering unlabelled demonstrations (docs/clustering.md)", "",
             "Feature experts pooled without labels; mean ± sample std (ddof 1) over repetitions. Errors are exact"
             " distances of the",
             "learned mixture's mu to the demonstrations' empirical mu and to the expert's exact mu; the noise floor",
             "is the demonstrations' own distance to the expert's exact mu.", "",
             "| demos per expert | ARI | K | clustered: error vs demos | vs expert | labelled: vs demos | vs expert "
             "| noise floor | EM s |", "|---|---|---|---|---|---|---|---|---|"]
    for m in counts:
        rows = [r for r in records if r["demos"] == m]

        def cell(values: list[float]) -> str:
            return f"{np.mean(values):.3f} ± {np.std(values, ddof=1) if len(values) > 1 else 0.0:.3f}"

        lines.append(f"| {m} | {cell([r['ari'] for r in rows])} | {cell([r['strategies'] for r in rows])} | "
                     f"{cell([r['clustered']['error_demos'] for r in rows])} | "
                     f"{cell([r['clustered']['error_expert'] for r in rows])} | "
                     f"{cell([r['labelled']['error_demos'] for r in rows])} | "
                     f"{cell([r['labelled']['error_expert'] for r in rows])} | "
                     f"{cell([r['noise_floor'] for r in rows])} | {cell([r['em_seconds'] for r in rows])} |")
    figure = _confusion_figure(records, counts, out_dir / "clustering_confusion.png")
    lines += ["", f"![confusion matrices, summed over repetitions]({figure.name})"]
    table = out_dir / "clustering.md"
    table.write_text("\n".join(lines) + "\n")
    return [table, figure]


def _confusion_figure(records: list[dict[str, Any]], counts: list[int], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(1, len(counts), figsize=(3.2 * len(counts), 3.2), squeeze=False)
    for ax, m in zip(axes[0], counts, strict=True):
        rows = [np.asarray(r["confusion"]) for r in records if r["demos"] == m]
        width = max(c.shape[1] for c in rows)
        total = sum(np.pad(c, ((0, 0), (0, width - c.shape[1]))) for c in rows)
        ax.imshow(total, cmap="Blues")
        for (i, j), value in np.ndenumerate(total):
            ax.text(j, i, str(value), ha="center", va="center", fontsize=8)
        ax.set_title(f"{m} demos per expert")
        ax.set_xlabel("cluster")
        ax.set_ylabel("true expert")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path
