"""The clustering experiment (``experiments/clustering.toml``): ARI and errors against demonstrations per expert.

One expert per feature of a grid world (``w = e_i``); for each repetition and each number
of demonstrations per expert, the pooled trajectories are clustered (docs/clustering.md),
then both the clustered set and the labelled one are learned from empty libraries. Each run
logs one JSON record to ``results/clustering/runs.jsonl``; :func:`report` renders the table
and the confusion-matrix figure from those records alone.
"""

from __future__ import annotations

import json
import math
import os
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from irlx import streams
from irlx.clustering import EMSettings, choose_strategies, cluster_demonstrations
from irlx.clustering.partitions import adjusted_rand_index
from irlx.demos import feature_expert_demos
from irlx.envs.gridworld import gridworld
from irlx.errors import IrlxError, UsageError
from irlx.experiments.settings import read_experiment_file
from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.planning import feature_expectations, optimal_policy
from irlx.sampling import empirical_feature_expectations
from irlx.store.files import check_writable, make_folder
from irlx.transfer import learn_strategies

KIND = "clustering"
#: Which random draws a record was made with: 4, the purpose streams of :mod:`irlx.streams` with EM's starts,
#: restarts and moves keyed by name and place and each repetition's model seed keyed too (3: the model of seed + r;
#: 2: the purpose streams with EM's spawned children; docs/clustering.md).
RANDOM_STREAMS = 4


def is_clustering(path: str | Path) -> bool:
    """Whether an experiment file declares ``kind = "clustering"`` (unreadable files are left to the runner)."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8")).get("kind") == KIND
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False


#: Every key the file may hold, with its type; the tables' keys have the defaults :func:`_run_one` uses.
SCHEMA: dict[str, Any] = {
    "name": str, "kind": str, "repetitions": int, "seed": int,
    "model": {"size": int, "features": int, "success": float, "gamma": float},
    "demos": {"counts": list, "length": int},
    "clustering": {"strategies": (int, str), "restarts": int, "epsilon": float, "max_strategies": int},
}
REQUIRED = ("name", "repetitions", "seed", "model", "demos")


def load(path: str | Path, *, fast: bool = False) -> dict[str, Any]:
    """The experiment's settings, ``[fast]`` merged in when asked; one clear error for a value it cannot use.

    Both presets are checked either way, as for the other experiments: an unknown key, a
    value of the wrong type or out of range is refused naming the key and the file.
    """
    path = Path(path)
    config = read_experiment_file(path, fast=fast)
    overrides = config.pop("fast", {})
    if not isinstance(overrides, dict):
        raise UsageError(f"{path}: [fast] must be a table of overrides, got {overrides!r}")
    quick = dict(config)
    for key, value in overrides.items():
        quick[key] = {**quick.get(key, {}), **value} if isinstance(value, dict) else value
    _check(config, f"{path}")
    _check(quick, f"{path} [fast]")
    chosen = quick if fast else config
    chosen["preset"] = "fast" if fast else "full"
    return chosen


def _check(config: dict[str, Any], where: str) -> None:
    missing = [key for key in REQUIRED if key not in config]
    if missing:
        raise UsageError(f"{where}: missing required key {missing[0]!r}")
    for key, value in config.items():
        hint = SCHEMA.get(key)
        if hint is None:
            raise UsageError(f"{where}: unknown key {key!r} (known: {', '.join(SCHEMA)}, fast)")
        if isinstance(hint, dict):
            if not isinstance(value, dict):
                raise UsageError(f"{where}: [{key}] must be a table, got {value!r}")
            for inner, item in value.items():
                if inner not in hint:
                    raise UsageError(f"{where}: unknown key {key}.{inner} (known: {', '.join(hint)})")
                _typed(item, hint[inner], f"{key}.{inner}", where)
        else:
            _typed(value, hint, key, where)
    model, demos, cluster = config["model"], config["demos"], config.get("clustering", {})
    counts, strategies = demos.get("counts"), cluster.get("strategies", "auto")
    problems = [
        (config["repetitions"] >= 1, "repetitions must be a positive integer"),
        (config["seed"] >= 0, "seed must be a non-negative integer"),
        (str(config["name"]) and "/" not in config["name"] and not config["name"].startswith("."),
         "name must be a plain folder name"),
        (min(model.get("size", 1), model.get("features", 1)) >= 1, "model.size and model.features must be positive"),
        (0 <= model.get("success", 0.7) <= 1 and 0 < model.get("gamma", 0.9) < 1,
         "model.success must lie in [0, 1] and model.gamma in (0, 1)"),
        (isinstance(counts, list) and counts and all(isinstance(m, int) and not isinstance(m, bool) and m >= 1
                                                     for m in counts) and len(set(counts)) == len(counts),
         f"demos.counts must be a non-empty list of distinct positive integers, got {counts!r}"),
        (demos.get("length", 1) >= 1, "demos.length must be positive"),
        (strategies == "auto" or (isinstance(strategies, int) and strategies >= 1),
         f"clustering.strategies must be a positive integer or 'auto', got {strategies!r}"),
        (min(cluster.get("restarts", 1), cluster.get("max_strategies", 1)) >= 1,
         "clustering.restarts and clustering.max_strategies must be positive"),
        (0 < cluster.get("epsilon", 0.1) < math.inf, "clustering.epsilon must be positive and finite"),
    ]
    for holds, message in problems:
        if not holds:
            raise UsageError(f"{where}: {message}")


_KINDS = {int: "an integer", float: "a number", str: "a string", list: "a list"}


def _typed(value: Any, hint: Any, key: str, where: str) -> None:
    kinds = hint if isinstance(hint, tuple) else (hint,)
    accepted = set(kinds) | ({int} if float in kinds else set())  # an integer is a number too
    if isinstance(value, bool) or not isinstance(value, tuple(accepted)):
        names = " or ".join(_KINDS[k] for k in kinds)
        raise UsageError(f"{where}: {key} must be {names}, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise UsageError(f"{where}: {key} must be a finite number, got {value!r}")


def run(config: dict[str, Any], *, root: str | Path = "results", force: bool = False,
        on_record: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Every (repetition, demonstrations) run not yet logged for this preset; all of the preset's records."""
    log = Path(root) / str(config["name"]) / "runs.jsonl"
    check_writable(log.parent)
    make_folder(log.parent)
    records = [] if force else [r for r in _read(log) if r.get("config") == _settings_of(config)]
    done = {(r["repetition"], r["demos"]) for r in records}
    for repetition in range(int(config["repetitions"])):
        for demos in config["demos"]["counts"]:
            if (repetition, demos) in done:
                continue
            records.append(run_one(config, repetition, int(demos)))
            if on_record is not None:
                on_record(records[-1])
    others = [r for r in _read(log) if r.get("preset") != config["preset"]]
    tmp = log.with_name(log.name + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in others + records), encoding="utf-8")
    os.replace(tmp, log)
    return records


def run_file(file: str | Path, *, fast: bool, force: bool, results: str | Path,
             on_start: Callable[[str, int], None] | None,
             on_record: Callable[[dict[str, Any]], None] | None) -> tuple[str, int, list[dict[str, Any]], Path]:
    """``irlx experiment run`` of a clustering file: its name, the runs to do, the records and the log."""
    config = load(file, fast=fast)
    total = pending(config, results, force=force)
    if on_start is not None:
        on_start(f"{config['name']} ({config['preset']})", total)
    records = run(config, root=results, force=force, on_record=on_record)
    return config["name"], total, records, Path(results) / config["name"] / "runs.jsonl"


def pending(config: dict[str, Any], root: str | Path = "results", *, force: bool = False) -> int:
    total = int(config["repetitions"]) * len(config["demos"]["counts"])
    if force:
        return total
    log = Path(root) / str(config["name"]) / "runs.jsonl"
    return total - sum(r.get("config") == _settings_of(config) for r in _read(log))


def run_one(config: dict[str, Any], repetition: int, demos: int) -> dict[str, Any]:
    """One run: model, feature experts' demonstrations, clustering, and both sets learned."""
    model, cluster_cfg = config["model"], config.get("clustering", {})
    # the purpose streams of the other experiments (docs/experiments.md, "Random streams"): the model of
    # repetition r is built with streams.model_seed(seed, r), unit (r, demos) is the root of its demos, EM and
    # learner streams
    seed = int(config["seed"])
    unit_root = streams.root(seed, repetition, demos)
    mdp = gridworld(int(model["size"]), n_features=int(model["features"]), success=float(model.get("success", 0.7)),
                    gamma=float(model.get("gamma", 0.9)), seed=streams.model_seed(seed, repetition))
    source = feature_expert_demos(mdp, demos=demos, length=int(config["demos"]["length"]), seed=unit_root)
    epsilon = float(cluster_cfg.get("epsilon", 0.1))
    began = time.perf_counter()
    settings = EMSettings.drawing_from(unit_root, restarts=int(cluster_cfg.get("restarts", 4)), epsilon=epsilon)
    strategies = cluster_cfg.get("strategies", "auto")
    if strategies == "auto":
        choice = choose_strategies(mdp, source.trajectories, Library.empty("em", mdp),
                                   max_strategies=int(cluster_cfg.get("max_strategies", 8)), settings=settings)
        fit, criterion = choice.chosen, choice.criterion
    else:
        fit = cluster_demonstrations(mdp, source.trajectories, Library.empty("em", mdp), strategies=int(strategies),
                                     settings=settings)
        criterion = None
    seconds = time.perf_counter() - began
    assignment = fit.assignment
    confusion = np.zeros((mdp.n_features, fit.n_strategies), dtype=np.int64)
    np.add.at(confusion, (source.strategy, assignment), 1)
    exact = {i: feature_expectations(mdp, optimal_policy(mdp, np.eye(mdp.n_features)[i]).policy)
             for i in range(mdp.n_features)}
    labelled = _learn(mdp, source.trajectories, source.strategy, exact, source.strategy, epsilon, unit_root)
    clustered = _learn(mdp, source.trajectories, assignment, exact, source.strategy, epsilon, unit_root)
    floor = [float(np.linalg.norm(empirical_feature_expectations(mdp, source.trajectories[source.strategy == i])
                                  - exact[i])) for i in range(mdp.n_features)]
    return {
        "experiment": config["name"], "preset": config["preset"], "config": _settings_of(config),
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


def _settings_of(config: dict[str, Any]) -> str:
    """What a record depends on, as a string (records of other settings are stale)."""
    relevant = {k: v for k, v in config.items() if k not in ("repetitions", "demos", "source")}
    relevant["length"] = config["demos"]["length"]
    relevant["streams"] = RANDOM_STREAMS  # records of the earlier draws are stale too
    return json.dumps(relevant, sort_keys=True)


def _read(log: Path) -> list[dict[str, Any]]:
    if not log.exists():
        return []
    out = []
    for line in log.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def report(results: str | Path, out_dir: str | Path) -> list[Path]:
    """``clustering.md`` (ARI, K and errors per demonstrations) and ``clustering_confusion.png``, from the log."""
    results, out_dir = Path(results), Path(out_dir)
    records = _read(results / KIND / "runs.jsonl") or _read(results / "runs.jsonl")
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
