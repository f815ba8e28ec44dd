"""Tables and figures rendered from logged run records alone (``runs.jsonl``), never recomputing.

``table1`` (markdown and JSON, the paper's rows beside ours), ``fig3`` (grid world:
error, CPU time and stored policies against the number of demonstrations), ``fig5``
(mini-golf: sink counts per hole, expert beside learner) and ``surface`` (the value
surface ``max_i w^T mu_i`` of a 2-feature library, the paper's Fig. 2).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from irlx.errors import IrlxError
from irlx.experiments import NO_TRANSFER, parse_setting, read_records

#: Table I of the paper (its 2013 hardware): CPU s, stored policies, empirical error train / test (mean, std).
PAPER_TABLE1 = {
    NO_TRANSFER: {"cpu_seconds": 333.53, "stored_policies": 250, "train": (0.901, 0.117), "test": (0.931, 0.096)},
    "eps-0.1": {"cpu_seconds": 310.49, "stored_policies": 14.2, "train": (0.972, 0.089), "test": (0.778, 0.03)},
    "eps-0.2": {"cpu_seconds": 188.66, "stored_policies": 12, "train": (0.971, 0.068), "test": (0.797, 0.032)},
    "eps-0.5": {"cpu_seconds": 78.05, "stored_policies": 8.2, "train": (1.025, 0.073), "test": (0.794, 0.038)},
}
SETTING_ORDER = [NO_TRANSFER, "eps-0.1", "eps-0.2", "eps-0.5"]
REPORTS = ("table1", "fig3", "fig5", "surface")


def find_records(results: str | Path, experiment: str) -> list[dict[str, Any]]:
    """Records of ``experiment`` under ``results`` (``results/<experiment>/runs.jsonl`` or ``results/runs.jsonl``).

    A log may hold both presets; the full experiment's records are reported when there are any.
    """
    results = Path(results)
    for candidate in (results / experiment / "runs.jsonl", results / "runs.jsonl"):
        records = [r for r in read_records(candidate) if r.get("experiment") == experiment]
        if records:
            full = [r for r in records if r.get("preset") == "full"]
            return full or records
    raise IrlxError(
        f"no {experiment} records under {results} (run `irlx experiment run experiments/{experiment}.toml`)"
    )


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


def table1(results: str | Path, out_dir: str | Path, experiment: str = "minigolf") -> Path:
    """Table I: per setting mean and std over repetitions; writes ``table1.md`` and ``table1.json``."""
    records = find_records(results, experiment)
    demos = max(r["demos"] for r in records)
    records = [r for r in records if r["demos"] == demos]
    by_setting: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        by_setting[record["setting"]].append(record)
    rows = []
    for setting in _ordered(set(by_setting)):
        group = by_setting[setting]
        row: dict[str, Any] = {"setting": setting, "runs": len(group), "demos": demos}
        for key in ("cpu_seconds", "stored_policies", "solves", "skipped_distance", "skipped_lp", "discarded",
                    "train_error_empirical", "train_error_exact", "test_error_empirical", "test_error_exact"):
            row[key] = _stats([r.get(key) for r in group])
        row["paper"] = PAPER_TABLE1.get(setting) if experiment == "minigolf" else None
        rows.append(row)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = "table1" if experiment == "minigolf" else f"table-{experiment}"
    (out_dir / f"{stem}.json").write_text(json.dumps({"experiment": experiment, "rows": rows}, indent=2) + "\n")
    path = out_dir / f"{stem}.md"
    path.write_text(table1_markdown(rows, experiment))
    return path


def table1_markdown(rows: list[dict[str, Any]], experiment: str) -> str:
    def pm(stat: tuple[float, float] | None, digits: int = 3) -> str:
        return "-" if stat is None else f"{stat[0]:.{digits}f} ± {stat[1]:.{digits}f}"

    runs = rows[0]["runs"] if rows else 0
    if experiment == "minigolf":
        title = (f"Table I (minigolf, {runs} repetitions, mean ± std; the paper's figures in brackets, from its 2013"
                 " hardware)")
    else:
        title = f"{experiment} ({runs} repetitions at {rows[0]['demos'] if rows else 0} demonstrations, mean ± std)"
    lines = [
        title,
        "",
        "| setting | CPU s | stored policies | solves | error train (empirical) | error train (exact) "
        "| error test (empirical) | error test (exact) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        paper = row["paper"]
        cpu = pm(row["cpu_seconds"], 2) + (f" [{paper['cpu_seconds']}]" if paper else "")
        stored = pm(row["stored_policies"], 1) + (f" [{paper['stored_policies']}]" if paper else "")
        train = pm(row["train_error_empirical"]) + (f" [{paper['train'][0]} ± {paper['train'][1]}]" if paper else "")
        test = pm(row["test_error_empirical"]) + (f" [{paper['test'][0]} ± {paper['test'][1]}]" if paper else "")
        lines.append(f"| {row['setting']} | {cpu} | {stored} | {pm(row['solves'], 1)} | {train} "
                     f"| {pm(row['train_error_exact'])} | {test} | {pm(row['test_error_exact'])} |")
    return "\n".join(lines) + "\n"


def fig3(results: str | Path, out_dir: str | Path, experiment: str = "gridworld") -> Path:
    """Fig. 3: training error, CPU time and stored policies against demonstrations, a curve per setting."""
    plt = _pyplot()
    records = find_records(results, experiment)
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
    axes[2].set_yscale("log")
    from matplotlib.ticker import LogLocator, ScalarFormatter

    axes[2].yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axes[2].yaxis.set_major_formatter(ScalarFormatter())  # 20, 50, not 2 x 10^1
    axes[2].yaxis.set_minor_formatter(ScalarFormatter())
    axes[2].yaxis.set_minor_locator(LogLocator(subs=()))
    axes[0].legend()
    repetitions = len({r["repetition"] for r in records})
    figure.suptitle(f"Grid world ({records[0]['states']} states): mean and std over {repetitions} repetitions")
    figure.tight_layout()
    return _save(figure, Path(out_dir) / "fig3.png")


def fig5(results: str | Path, out_dir: str | Path, experiment: str = "minigolf", setting: str = "eps-0.1") -> Path:
    """Fig. 5: per-hole sink counts of the first strategies, expert bar beside learner bar."""
    plt = _pyplot()
    records = [r for r in find_records(results, experiment) if r["setting"] == setting and "holes" in r]
    if not records:
        raise IrlxError(f"no {experiment} records of setting {setting} with hole counts under {results}")
    record = min(records, key=lambda r: r["repetition"])
    strategies = record["holes"]["strategies"]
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
    axis.set_ylabel(f"sinks in {record['holes']['episodes']} episodes of {record['holes']['length']} shots")
    handles, _ = axis.get_legend_handles_labels()
    handles += [Patch(facecolor="grey", edgecolor="white", label="expert (left)"),
                Patch(facecolor="grey", edgecolor="white", hatch="//", label="learner (right)")]
    axis.legend(handles=handles, ncol=n_holes + 2, fontsize="small", loc="upper center")
    axis.set_title(f"Mini-golf, {setting_label(setting)}, repetition {record['repetition']}")
    figure.tight_layout()
    return _save(figure, Path(out_dir) / "fig5.png")


def surface(results: str | Path, out_dir: str | Path, experiment: str = "surface") -> Path:
    """Fig. 2: ``max_i w^T mu_i`` over 2-feature weights, from a logged library."""
    plt = _pyplot()
    records = [r for r in find_records(results, experiment) if "library" in r]
    if not records or records[0]["features"] != 2:
        raise IrlxError(f"no 2-feature {experiment} record with its library under {results}")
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
    return _save(figure, Path(out_dir) / "surface.png")


def render(which: str, results: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """One report, or ``all`` of them (skipping those whose records are absent) plus ``README.md``."""
    out_dir = Path(out_dir or results)
    if which != "all":
        if which not in REPORTS:
            raise IrlxError(f"unknown report {which!r}; choose one of {', '.join(REPORTS)} or all")
        return [globals()[which](results, out_dir)]
    made, missing = [], []
    jobs = [("table1", lambda: table1(results, out_dir)),
            ("grid-world table", lambda: table1(results, out_dir, experiment="gridworld")),
            ("fig3", lambda: fig3(results, out_dir)), ("fig5", lambda: fig5(results, out_dir)),
            ("surface", lambda: surface(results, out_dir))]
    for name, job in jobs:
        try:
            made.append(job())
        except IrlxError as exc:
            missing.append(f"{name}: {exc}")
    made.append(write_readme(out_dir, made, missing))
    return made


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
    path = out_dir / "README.md"
    path.write_text("\n".join(lines))
    return path


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(figure: Any, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(figure)
    return path
