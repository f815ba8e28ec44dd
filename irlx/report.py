"""Tables and figures rendered from logged run records alone (``runs.jsonl``), never recomputing.

Experiments are found by the environment their records name, whatever their names:
``table1`` (every mini-golf experiment: markdown and JSON, the paper's rows beside ours),
the grid-world table, ``fig3`` (grid world: error with its noise floor, CPU time and
stored policies against the number of demonstrations), ``fig5`` (mini-golf: sink counts
per hole, expert beside learner) and ``surface`` (the value surface ``max_i w^T mu_i`` of
a 2-feature library, the paper's Fig. 2). The experiment the paper's figure belongs to
keeps the plain file name (``table1.md``); another gets its name appended (``table1-NAME.md``).
Every table shows, per setting, the transfer's counters and each error's noise floor
(docs/experiments.md).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from irlx.errors import IrlxError, NotFoundError
from irlx.experiments import NO_TRANSFER, parse_setting, read_records
from irlx.experiments.paper import PAPER_TABLE1, PAPER_TABLE1_ENVIRONMENT
from irlx.store.files import check_writable, make_folder

SETTING_ORDER = [NO_TRANSFER, "eps-0.1", "eps-0.2", "eps-0.5"]
#: environments of the records of experiments logged before records named theirs
LEGACY_ENVIRONMENTS = {"minigolf": "minigolf", "gridworld": "gridworld", "surface": "gridworld"}
#: the experiment whose report keeps the paper's file name (``table1.md``); others get ``-NAME``
CANONICAL = {"table1": "minigolf", "table": None, "fig3": "gridworld", "fig5": "minigolf", "surface": "surface"}


def experiments_under(results: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every experiment's records under ``results`` (``<experiment>/runs.jsonl``, or ``runs.jsonl`` itself).

    A log may hold both presets; the full experiment's records are reported when there are any.
    """
    results = Path(results)
    found: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for log in [results / "runs.jsonl", *sorted(results.glob("*/runs.jsonl"))]:
        for record in read_records(log):
            if "experiment" in record and "setting" in record:
                found[record["experiment"]].append(record)
    out = {}
    for name, records in sorted(found.items()):
        full = [r for r in records if r.get("preset") == "full"]
        out[name] = full or records
    return out


def environment_of(records: list[dict[str, Any]]) -> str | None:
    first = records[0]
    return first.get("environment") or LEGACY_ENVIRONMENTS.get(first["experiment"])


def select(results: str | Path, environment: str, what: str, *, keep: Any = None) -> dict[str, list[dict[str, Any]]]:
    """The experiments of ``environment`` under ``results`` (those ``keep`` accepts); one clear error if none."""
    chosen = {name: records for name, records in experiments_under(results).items()
              if environment_of(records) == environment and (keep is None or keep(records))}
    if not chosen:
        raise NotFoundError(f"no {environment} records{what} under {results} (run `irlx experiment run` on a"
                            f" {environment} experiment file, e.g. experiments/{environment}.toml)")
    return chosen


def stem(report: str, experiment: str) -> str:
    """``table1`` for the paper's experiment, ``table1-NAME`` for another (the grid table: ``table-NAME``)."""
    if report == "table":
        return f"table-{experiment}"
    return report if CANONICAL.get(report) == experiment else f"{report}-{experiment}"


def _ordered(settings: set[str]) -> list[str]:
    """The paper's rows first, then the others (hull-step rows) by epsilon."""
    known = [s for s in SETTING_ORDER if s in settings]
    return known + sorted(settings - set(known), key=lambda s: parse_setting(s)[1] if s != NO_TRANSFER else 0)


def setting_label(setting: str) -> str:
    """``ε = 0.1``, ``ε = 0.1, hull step`` or ``no transfer``, for legends."""
    if setting == NO_TRANSFER:
        return "no transfer"
    _, epsilon, step = parse_setting(setting)
    return f"ε = {epsilon:g}" + (", hull step" if step == "hull" else "")


def _stats(values: list[float | None]) -> tuple[float, float] | None:
    clean = [v for v in values if v is not None and not math.isnan(v)]
    if not clean:
        return None
    return float(np.mean(clean)), float(np.std(clean))


#: the statistics of a table row, each mean and std over the repetitions
ROW_KEYS = ("cpu_seconds", "stored_policies", "solves", "skipped_distance", "skipped_lp", "discarded",
            "train_error_empirical", "train_noise_floor", "train_error_exact", "test_error_empirical",
            "test_noise_floor", "test_error_exact")


def table1(results: str | Path, out_dir: str | Path) -> list[Path]:
    """Table I of every mini-golf experiment (the paper's figures beside): ``table1.md`` and ``table1.json``."""
    return [_table(records, out_dir, "table1")
            for records in select(results, PAPER_TABLE1_ENVIRONMENT, "").values()]


def grid_tables(results: str | Path, out_dir: str | Path) -> list[Path]:
    """The same table for every grid-world experiment, at its largest demonstration count (``table-NAME``)."""
    return [_table(records, out_dir, "table") for records in select(results, "gridworld", "").values()]


def _table(records: list[dict[str, Any]], out_dir: str | Path, report: str) -> Path:
    """Per setting mean and std over repetitions at the largest demonstration count; writes ``.md`` and ``.json``."""
    experiment = records[0]["experiment"]
    environment = environment_of(records)
    demos = max(r["demos"] for r in records)
    records = [r for r in records if r["demos"] == demos]
    by_setting: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        by_setting[record["setting"]].append(record)
    rows = []
    for setting in _ordered(set(by_setting)):
        group = by_setting[setting]
        row: dict[str, Any] = {"setting": setting, "runs": len(group), "demos": demos}
        for key in ROW_KEYS:
            row[key] = _stats([r.get(key) for r in group])
        row["paper"] = PAPER_TABLE1.get(setting) if environment == PAPER_TABLE1_ENVIRONMENT else None
        rows.append(row)
    out_dir = Path(out_dir)
    make_folder(out_dir)
    name = stem(report, experiment)
    (out_dir / f"{name}.json").write_text(json.dumps({"experiment": experiment, "environment": environment,
                                                      "rows": rows}, indent=2) + "\n")
    path = out_dir / f"{name}.md"
    path.write_text(table1_markdown(rows, experiment, environment))
    return path


TABLE_COLUMNS = ("setting", "CPU s", "stored policies", "solves", "skipped: distance", "skipped: LP",
                 "Lemma 1 discards", "error train (empirical)", "noise floor train", "error train (exact)",
                 "error test (empirical)", "noise floor test", "error test (exact)")


def table1_markdown(rows: list[dict[str, Any]], experiment: str, environment: str | None = None) -> str:
    def pm(stat: tuple[float, float] | None, digits: int = 3) -> str:
        return "-" if stat is None else f"{stat[0]:.{digits}f} ± {stat[1]:.{digits}f}"

    runs = rows[0]["runs"] if rows else 0
    demos = rows[0]["demos"] if rows else 0
    if environment == PAPER_TABLE1_ENVIRONMENT:
        title = (f"Table I ({experiment}, {runs} repetitions, mean ± std; the paper's figures in brackets, from its"
                 " 2013 hardware)")
    else:
        title = f"{experiment} ({runs} repetitions at {demos} demonstrations, mean ± std)"
    lines = [title, "", "| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
    for row in rows:
        paper = row["paper"]
        cpu = pm(row["cpu_seconds"], 2) + (f" [{paper['cpu_seconds']}]" if paper else "")
        stored = pm(row["stored_policies"], 1) + (f" [{paper['stored_policies']}]" if paper else "")
        train = pm(row["train_error_empirical"]) + (f" [{paper['train'][0]} ± {paper['train'][1]}]" if paper else "")
        test = pm(row["test_error_empirical"]) + (f" [{paper['test'][0]} ± {paper['test'][1]}]" if paper else "")
        cells = [row["setting"], cpu, stored, pm(row["solves"], 1), pm(row["skipped_distance"], 1),
                 pm(row["skipped_lp"], 1), pm(row["discarded"], 1), train, pm(row["train_noise_floor"]),
                 pm(row["train_error_exact"]), test, pm(row["test_noise_floor"]), pm(row["test_error_exact"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def fig3(results: str | Path, out_dir: str | Path) -> list[Path]:
    """Fig. 3 of every grid-world experiment that sweeps the number of demonstrations."""
    chosen = select(results, "gridworld", " over several demonstration counts",
                    keep=lambda records: len({r["demos"] for r in records}) > 1)
    return [_fig3(records, out_dir) for records in chosen.values()]


def _fig3(records: list[dict[str, Any]], out_dir: str | Path) -> Path:
    """Training error (its noise floor dotted), CPU time and stored policies against demonstrations."""
    plt = _pyplot()
    settings = _ordered({r["setting"] for r in records})
    counts = sorted({r["demos"] for r in records})
    panels = [("train_error_empirical", "empirical error (training)"), ("cpu_seconds", "CPU time (s)"),
              ("stored_policies", "stored policies")]
    figure, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for setting in settings:
        for axis, (key, label) in zip(axes, panels, strict=True):
            means, stds = [], []
            for m in counts:
                stat = _stats([r.get(key) for r in records if r["setting"] == setting and r["demos"] == m])
                means.append(np.nan if stat is None else stat[0])
                stds.append(np.nan if stat is None else stat[1])
            means_arr, stds_arr = np.array(means), np.array(stds)
            line = axis.plot(counts, means_arr, marker="o", label=setting_label(setting),
                             linestyle="--" if setting.endswith("-hull") else "-")[0]
            axis.fill_between(counts, means_arr - stds_arr, means_arr + stds_arr, color=line.get_color(), alpha=0.15)
            axis.set_xscale("log")
            axis.set_xticks(counts, [str(m) for m in counts])
            axis.minorticks_off()
            axis.set_xlabel("demonstrations per expert")
            axis.set_ylabel(label)
    floors = [_stats([r.get("train_noise_floor") for r in records if r["demos"] == m]) for m in counts]
    if any(f is not None for f in floors):
        axes[0].plot(counts, [np.nan if f is None else f[0] for f in floors], color="black", linestyle=":",
                     marker="x", label="noise floor (a perfect learner)")
    axes[2].set_yscale("log")
    from matplotlib.ticker import LogLocator, ScalarFormatter

    axes[2].yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axes[2].yaxis.set_major_formatter(ScalarFormatter())  # 20, 50, not 2 x 10^1
    axes[2].yaxis.set_minor_formatter(ScalarFormatter())
    axes[2].yaxis.set_minor_locator(LogLocator(subs=()))
    axes[0].legend()
    repetitions = len({r["repetition"] for r in records})
    experiment = records[0]["experiment"]
    figure.suptitle(f"Grid world {experiment} ({records[0]['states']} states): mean and std over {repetitions}"
                    " repetitions")
    figure.tight_layout()
    return _save(figure, Path(out_dir) / f"{stem('fig3', experiment)}.png")


def _goals(record: dict[str, Any]) -> dict[str, Any] | None:
    return record.get("goals") or record.get("holes")  # "holes": records of version 1


def fig5(results: str | Path, out_dir: str | Path, setting: str = "eps-0.1") -> list[Path]:
    """Fig. 5 of every mini-golf experiment with sink counts at ``setting``."""
    chosen = select(results, "minigolf", f" of setting {setting} with hole counts",
                    keep=lambda records: any(r["setting"] == setting and _goals(r) for r in records))
    return [_fig5(records, out_dir, setting) for records in chosen.values()]


def _fig5(records: list[dict[str, Any]], out_dir: str | Path, setting: str) -> Path:
    """Per-hole sink counts of the first strategies, expert bar beside learner bar."""
    plt = _pyplot()
    experiment = records[0]["experiment"]
    record = min((r for r in records if r["setting"] == setting and _goals(r)), key=lambda r: r["repetition"])
    goals = _goals(record)
    assert goals is not None
    strategies = goals["strategies"]
    n_holes = len(strategies[0]["expert"])
    figure, axis = plt.subplots(figsize=(max(8, 0.75 * len(strategies) + 2), 4.5))
    colours = plt.get_cmap("tab10").colors
    width = 0.38
    for index, strategy in enumerate(strategies):
        for side, offset, hatch in (("expert", -width / 2, ""), ("learner", width / 2, "//")):
            bottom = 0.0
            for hole in range(n_holes):
                count = strategy[side][hole]
                axis.bar(index + offset, count, width, bottom=bottom, color=colours[hole % 10], hatch=hatch,
                         edgecolor="white", label=f"hole {hole + 1}" if index == 0 and side == "expert" else None)
                bottom += count
    from matplotlib.patches import Patch

    tallest = max(sum(s[side]) for s in strategies for side in ("expert", "learner"))
    axis.set_ylim(0, 1.22 * max(tallest, 1))  # room for the legend above the bars
    axis.set_xticks(range(len(strategies)), [str(i + 1) for i in range(len(strategies))])
    axis.set_xlabel("strategy (1-5: training, the rest: test mixtures)")
    axis.set_ylabel(f"sinks in {goals['episodes']} episodes of {goals['length']} shots")
    handles, _ = axis.get_legend_handles_labels()
    handles += [Patch(facecolor="grey", edgecolor="white", label="expert (left)"),
                Patch(facecolor="grey", edgecolor="white", hatch="//", label="learner (right)")]
    axis.legend(handles=handles, ncol=n_holes + 2, fontsize="small", loc="upper center")
    axis.set_title(f"Mini-golf {experiment}, {setting_label(setting)}, repetition {record['repetition']}")
    figure.tight_layout()
    return _save(figure, Path(out_dir) / f"{stem('fig5', experiment)}.png")


def surface(results: str | Path, out_dir: str | Path) -> list[Path]:
    """Fig. 2 of every experiment that logged a 2-feature library."""
    def keep(records: list[dict[str, Any]]) -> bool:
        return any("library" in r and r["features"] == 2 for r in records)

    chosen = {name: records for name, records in experiments_under(results).items() if keep(records)}
    if not chosen:
        raise NotFoundError(f"no 2-feature record with its library under {results} (run `irlx experiment run"
                            " experiments/surface.toml`)")
    return [_surface(records, out_dir) for records in chosen.values()]


def _surface(records: list[dict[str, Any]], out_dir: str | Path) -> Path:
    """``max_i w^T mu_i`` over 2-feature weights, from a logged library."""
    plt = _pyplot()
    experiment = records[0]["experiment"]
    records = [r for r in records if "library" in r and r["features"] == 2]
    record = min(records, key=lambda r: (r["setting"], r["repetition"]))
    mu = np.array(record["library"]["mu"])
    weights = np.array(record["library"]["weights"])
    grid = np.linspace(-1.0, 1.0, 121)
    w1, w2 = np.meshgrid(grid, grid)
    values = (np.stack([w1.ravel(), w2.ravel()], axis=1) @ mu.T).max(axis=1).reshape(w1.shape)
    figure = plt.figure(figsize=(8, 6))
    axis = figure.add_subplot(projection="3d")
    axis.computed_zorder = False  # draw the stored weights over the surface they lie on
    axis.plot_surface(w1, w2, values, cmap="viridis", linewidth=0, antialiased=True, alpha=0.9, zorder=1)
    axis.scatter(weights[:, 0], weights[:, 1], np.einsum("ij,ij->i", weights, mu), color="red", s=30,
                 edgecolor="black", depthshade=False, zorder=2, label="stored weights w_i")
    axis.set_xlabel("w1")
    axis.set_ylabel("w2")
    axis.set_zlabel("max_i w^T mu_i")
    axis.set_title(f"Value surface of a {len(mu)}-policy library ({record['setting']})")
    axis.legend()
    return _save(figure, Path(out_dir) / f"{stem('surface', experiment)}.png")


def render(which: str, results: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """One report, or ``all`` of them (skipping those whose records are absent) plus ``README.md``."""
    out_dir = Path(out_dir or results)
    check_writable(out_dir)  # a file in the way, or a folder irlx may not write in: one line before any work
    makers = {"table1": table1, "fig3": fig3, "fig5": fig5, "surface": surface, "clustering": _clustering}
    if which != "all":
        if which not in makers:
            raise IrlxError(f"unknown report {which!r}; choose one of {', '.join(makers)} or all")
        return makers[which](results, out_dir)
    clustered = (Path(results) / "clustering" / "runs.jsonl").exists()  # not one of the paper's: rendered when run
    if not clustered and not experiments_under(results):
        raise NotFoundError(f"nothing to render under {results}: no experiment records (<experiment>/runs.jsonl);"
                            " run `irlx experiment run FILE` first")
    made, missing = [], []
    jobs = [("table1", table1), ("grid-world table", grid_tables), ("fig3", fig3), ("fig5", fig5),
            ("surface", surface)]
    if clustered:
        jobs.append(("clustering", _clustering))
    for name, job in jobs:
        try:
            made += job(results, out_dir)
        except IrlxError as exc:
            missing.append(f"{name}: {exc}")
    made.append(write_readme(out_dir, made, missing))
    return made


def _clustering(results: str | Path, out_dir: Path) -> list[Path]:
    """The clustering experiment's table and confusion-matrix figure (docs/clustering.md)."""
    from irlx.cluster_experiment import report as clustering_report

    return clustering_report(results, out_dir)


def write_readme(out_dir: Path, made: list[Path], missing: list[str]) -> Path:
    lines = ["# Reproduced results", "", "Regenerate with `make reproduce`; every file here is rendered from the",
             "logged records (`*/runs.jsonl`) by `irlx report all results`.", ""]
    for path in made:
        if path.suffix == ".md":
            lines += [path.read_text(), ""]
        elif path.suffix == ".png":
            lines += [f"![{path.stem}]({path.name})", ""]
    if missing:
        lines += ["Not rendered:", ""] + [f"- {m}" for m in missing] + [""]
    make_folder(out_dir)
    path = out_dir / "README.md"
    path.write_text("\n".join(lines))
    return path


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(figure: Any, path: Path) -> Path:
    make_folder(path.parent)
    figure.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(figure)
    return path
