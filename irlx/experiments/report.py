"""Tables and figures rendered from logged run records alone (``runs.jsonl``), never recomputing.

Experiments are found by the environment their records name, whatever their names:
``table1`` (every mini-golf experiment: markdown and JSON, the paper's rows beside ours),
the grid-world table, each with its paired comparisons and the paper's claims decided
(``paired-NAME``, :mod:`irlx.experiments.paired`), ``fig3`` (grid world: exact and
empirical error with their references, CPU time and stored policies against the number of
demonstrations), ``fig5`` (mini-golf: sink counts per hole, expert beside learner) and
``surface`` (the value surface ``max_i w^T mu_i`` of a 2-feature library, the paper's
Fig. 2). The experiment the paper's figure belongs to keeps the plain file name
(``table1.md``); another gets its name appended (``table1-NAME.md``). ``update_readme``
fills a README's marked blocks with the markdown reports, so the README quotes them
unretyped (docs/experiments.md).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from irlx.errors import IrlxError, NotFoundError, UsageError
from irlx.experiments import paired
from irlx.experiments.paper import PAPER_TABLE1, PAPER_TABLE1_ENVIRONMENT
from irlx.experiments.records import experiments_under
from irlx.experiments.settings import NO_TRANSFER, parse_setting
from irlx.store.files import check_writable, make_folder

SETTING_ORDER = [NO_TRANSFER, "eps-0.1", "eps-0.2", "eps-0.5"]
#: environments of the records of experiments logged before records named theirs
LEGACY_ENVIRONMENTS = {"minigolf": "minigolf", "gridworld": "gridworld", "surface": "gridworld"}
#: the experiment whose report keeps the paper's file name (``table1.md``); others get ``-NAME``
CANONICAL = {"table1": "minigolf", "table": None, "fig3": "gridworld", "fig5": "minigolf", "surface": "surface"}


def environment_of(records: list[dict[str, Any]]) -> str | None:
    first = records[0]
    return first.get("environment") or LEGACY_ENVIRONMENTS.get(first["experiment"])


def select(results: str | Path, environment: str, what: str, *, keep: Any = None) -> dict[str, list[dict[str, Any]]]:
    """The experiments of ``environment`` under ``results`` (those ``keep`` accepts); one clear error if none.

    An experiment of several learners (records naming theirs) has its own report, ``learners``.
    """
    chosen = {name: records for name, records in experiments_under(results).items()
              if environment_of(records) == environment and (keep is None or keep(records))
              and not all("learner" in r for r in records)}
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
    """Mean and sample std (ddof 1; 0 for a single value) of the values present."""
    clean = [v for v in values if v is not None and not math.isnan(v)]
    if not clean:
        return None
    return float(np.mean(clean)), float(np.std(clean, ddof=1)) if len(clean) > 1 else 0.0


#: the statistics of a table row, each mean and sample std over the repetitions
COST_KEYS = ("cpu_seconds", "stored_policies", "solves", "skipped_distance", "skipped_lp", "discarded")
ERROR_KEYS = ("train_error_exact", "train_demo_noise", "train_error_fit", "train_error_empirical",
              "train_rollout_noise", "test_error_exact", "test_demo_noise", "test_error_fit", "test_error_held_out",
              "test_error_empirical", "test_rollout_noise", "test_same_size_error_exact")
ROW_KEYS = COST_KEYS + ERROR_KEYS


def table1(results: str | Path, out_dir: str | Path) -> list[Path]:
    """Table I of every mini-golf experiment (the paper's figures beside), with its paired comparisons and claims."""
    return [path for records in select(results, PAPER_TABLE1_ENVIRONMENT, "").values()
            for path in _table(records, out_dir, "table1")]


def grid_tables(results: str | Path, out_dir: str | Path) -> list[Path]:
    """The same tables for every grid-world experiment, at its largest demonstration count (``table-NAME``)."""
    return [path for records in select(results, "gridworld", "").values() for path in _table(records, out_dir, "table")]


def _table(records: list[dict[str, Any]], out_dir: str | Path, report: str) -> list[Path]:
    """At the largest demonstration count: per setting mean and sample std over repetitions (``.md`` and
    ``.json``), and the paired comparisons with no transfer and the paper's claims (``paired-NAME``)."""
    experiment = records[0]["experiment"]
    environment = environment_of(records)
    demos = max(r["demos"] for r in records)
    records = [r for r in records if r["demos"] == demos]
    by_setting: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for record in records:
        by_setting[record["setting"]].append(record)
    rows = []
    settings = _ordered(set(by_setting))
    for setting in settings:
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
    compared = paired.comparisons(records, settings)
    if not compared:  # no baseline to compare with (the value surface's single setting)
        return [path]
    claims = paired.claims(compared, environment)
    evidence = out_dir / f"{stem('paired', experiment)}.md"
    evidence.with_suffix(".json").write_text(json.dumps({"experiment": experiment, "environment": environment,
                                                         "demos": demos, "comparisons": compared,
                                                         "claims": claims}, indent=2) + "\n")
    evidence.write_text(paired_markdown(compared, experiment, demos) + "\n" + claims_markdown(claims, experiment))
    return [path, evidence]


COST_COLUMNS = ("setting", "CPU s", "stored policies", "solves", "skipped: distance", "skipped: LP",
                "Lemma 1 discards")
#: (column, row key, decimals) of the error table: each error beside its own reference
ERROR_COLUMNS = (("train: error exact", "train_error_exact"), ("train: demo noise", "train_demo_noise"),
                 ("train: error fit", "train_error_fit"), ("train: error empirical", "train_error_empirical"),
                 ("train: rollout noise", "train_rollout_noise"), ("test: error exact", "test_error_exact"),
                 ("test: demo noise", "test_demo_noise"), ("test: error fit (in-sample)", "test_error_fit"),
                 ("test: error held-out", "test_error_held_out"), ("test: error empirical", "test_error_empirical"),
                 ("test: rollout noise", "test_rollout_noise"),
                 ("test: error exact, same-size baseline", "test_same_size_error_exact"))
TABLE_COLUMNS = COST_COLUMNS + tuple(c for c, _ in ERROR_COLUMNS)


def _pm(stat: tuple[float, float] | None, digits: int = 3) -> str:
    return "-" if stat is None else f"{stat[0]:.{digits}f} ± {stat[1]:.{digits}f}"


def table1_markdown(rows: list[dict[str, Any]], experiment: str, environment: str | None = None) -> str:
    """Two tables: the costs, then the errors, each error beside its reference (``-``: not measured)."""
    runs = rows[0]["runs"] if rows else 0
    demos = rows[0]["demos"] if rows else 0
    spread = "mean ± sample std (ddof 1) over repetitions"
    if environment == PAPER_TABLE1_ENVIRONMENT:
        title = (f"Table I ({experiment}, {runs} repetitions at {demos} demonstrations, {spread}; the paper's figures"
                 " in brackets, from its 2013 hardware)")
    else:
        title = f"{experiment} ({runs} repetitions at {demos} demonstrations, {spread})"
    lines = [title, "", "| " + " | ".join(COST_COLUMNS) + " |", "|" + "---|" * len(COST_COLUMNS)]
    for row in rows:
        paper = row["paper"]
        cpu = _pm(row["cpu_seconds"], 2) + (f" [{paper['cpu_seconds']}]" if paper else "")
        stored = _pm(row["stored_policies"], 1) + (f" [{paper['stored_policies']}]" if paper else "")
        cells = [row["setting"], cpu, stored, _pm(row["solves"], 1), _pm(row["skipped_distance"], 1),
                 _pm(row["skipped_lp"], 1), _pm(row["discarded"], 1)]
        lines.append("| " + " | ".join(cells) + " |")
    # a column nothing measured (a grid world without test mixtures) is left out
    columns = [(c, k) for c, k in ERROR_COLUMNS if any(row[k] is not None for row in rows)]
    lines += ["", "Errors (each strategy's, averaged over the strategies of a repetition): `exact` ||mu_E - mu_A||"
              " beside `demo noise` E||mu_hat_E - mu_E||, `empirical` (the paper's) ||mu_hat_E - mu_hat_A|| beside"
              " `rollout noise` E||mu_hat_A - mu_A||; `fit` ||mu_hat_E - mu_A|| is what the match minimised,"
              " `held-out` ||mu_hat_E' - mu_A|| is against demonstrations the match never saw.", "",
              "| " + " | ".join(["setting", *(c for c, _ in columns)]) + " |", "|" + "---|" * (len(columns) + 1)]
    for row in rows:
        paper = row["paper"]
        cells = [row["setting"]]
        for _, key in columns:
            cell = _pm(row[key])
            if paper and key in ("train_error_empirical", "test_error_empirical"):
                mean, std = paper[key.split("_")[0]]
                cell += f" [{mean} ± {std}]"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _interval(row: dict[str, Any], digits: int = 3) -> str:
    if row["low"] is None:
        return "- (one repetition)"
    return f"[{row['low']:+.{digits}f}, {row['high']:+.{digits}f}]"


def paired_markdown(rows: list[dict[str, Any]], experiment: str, demos: int) -> str:
    """Every setting minus its baseline, per repetition: mean, sample std and 95% t interval."""
    lines = [f"Paired differences ({experiment}, at {demos} demonstrations): setting minus baseline per repetition"
             " (the settings of a repetition share its inputs); mean, sample std (ddof 1) and 95% Student t"
             " interval of the differences. The same-size baseline matches over a random subset of the"
             " repetition's no-transfer library of the setting's library size.", "",
             "| setting | metric | against | n | setting | baseline | difference | sd | 95% interval |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        digits = 2 if row["metric"] in ("cpu_seconds", "stored_policies") else 3
        sd = "-" if row["sd"] is None else f"{row['sd']:.{digits}f}"
        lines.append(f"| {row['setting']} | {row['label']} | {row['against']} | {row['n']} |"
                     f" {row['setting_mean']:.{digits}f} | {row['baseline_mean']:.{digits}f} |"
                     f" {row['mean']:+.{digits}f} | {sd} | {_interval(row, digits)} |")
    return "\n".join(lines) + "\n"


def claims_markdown(rows: list[dict[str, Any]], experiment: str) -> str:
    """The paper's claims, each decided by our interval: supported, contradicted or undecided."""
    lines = [f"The paper's claims ({experiment}): the sign of the paper's difference (Table I; the grid world's"
             " Fig. 3 where it gives no table) against our 95% interval of the same difference, exact errors."
             " *supported*: the interval lies wholly on the paper's side of 0; *contradicted*: wholly on the other;"
             " *undecided*: it holds 0. An interval narrower than the paper's difference cannot hold both it and 0;"
             " the last column is the fewest repetitions whose interval would be that narrow at our spread.", "",
             "| claim | setting | paper's difference | our difference | 95% interval | verdict | paper's difference"
             " in our interval | repetitions to decide it |", "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        digits = 2 if row["metric"] in ("cpu_seconds", "stored_policies") else 3
        difference = row["paper_difference"]
        paper = ("lower" if row["sign"] < 0 else "higher") if difference is None else f"{difference:+.{digits}f}"
        inside = "-" if row["paper_inside"] is None else ("yes" if row["paper_inside"] else "no")
        needed = row.get("repetitions_needed")
        lines.append(f"| {row['claim']} | {row['setting']} | {paper} | {row['mean']:+.{digits}f} |"
                     f" {_interval(row, digits)} | {row['verdict']} | {inside} | {needed or '-'} |")
    return "\n".join(lines) + "\n"


def fig3(results: str | Path, out_dir: str | Path) -> list[Path]:
    """Fig. 3 of every grid-world experiment that sweeps the number of demonstrations."""
    chosen = select(results, "gridworld", " over several demonstration counts",
                    keep=lambda records: len({r["demos"] for r in records}) > 1)
    return [_fig3(records, out_dir) for records in chosen.values()]


#: Fig. 3's panels: (record key, axis label, the reference drawn dotted beside the error and its label)
FIG3_PANELS = (("train_error_exact", "exact error (training)", "train_demo_noise",
                "demo noise E||mu_hat_E - mu_E|| (what the demonstrations leave)"),
               ("train_error_empirical", "empirical error (training, the paper's)", "train_rollout_noise",
                "rollout noise E||mu_hat_A - mu_A|| (what the rollouts add)"),
               ("cpu_seconds", "CPU time (s)", None, None), ("stored_policies", "stored policies", None, None))


def _fig3(records: list[dict[str, Any]], out_dir: str | Path) -> Path:
    """Exact and empirical training error (each with its reference dotted), CPU time and stored policies
    against demonstrations: mean and sample std over repetitions."""
    plt = _pyplot()
    settings = _ordered({r["setting"] for r in records})
    counts = sorted({r["demos"] for r in records})
    figure, axes = plt.subplots(1, len(FIG3_PANELS), figsize=(20, 4.6))
    for axis, (key, label, reference, reference_label) in zip(axes, FIG3_PANELS, strict=True):
        for setting in settings:
            stats = [_stats([r.get(key) for r in records if r["setting"] == setting and r["demos"] == m])
                     for m in counts]
            means = np.array([np.nan if s is None else s[0] for s in stats])
            stds = np.array([np.nan if s is None else s[1] for s in stats])
            line = axis.plot(counts, means, marker="o", label=setting_label(setting),
                             linestyle="--" if setting.endswith("-hull") else "-")[0]
            axis.fill_between(counts, means - stds, means + stds, color=line.get_color(), alpha=0.15)
        if reference is not None:
            # the reference of a setting-independent input (demo noise) is one line; the rollout noise is
            # each setting's own, drawn as their mean
            levels = [_stats([r.get(reference) for r in records if r["demos"] == m]) for m in counts]
            if any(level is not None for level in levels):
                drawn = axis.plot(counts, [np.nan if v is None else v[0] for v in levels], color="black",
                                  linestyle=":", marker="x", label=reference_label)
                axis.legend(handles=drawn, fontsize="small", loc="upper right")
        axis.set_xscale("log")
        axis.set_xticks(counts, [str(m) for m in counts])
        axis.minorticks_off()
        axis.set_xlabel("demonstrations per expert")
        axis.set_ylabel(label)
    axes[-1].set_yscale("log")
    from matplotlib.ticker import LogLocator, ScalarFormatter

    axes[-1].yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
    axes[-1].yaxis.set_major_formatter(ScalarFormatter())  # 20, 50, not 2 x 10^1
    axes[-1].yaxis.set_minor_formatter(ScalarFormatter())
    axes[-1].yaxis.set_minor_locator(LogLocator(subs=()))
    repetitions = len({r["repetition"] for r in records})
    experiment = records[0]["experiment"]
    figure.suptitle(f"Grid world {experiment} ({records[0]['states']} states): mean and sample std over"
                    f" {repetitions} repetitions")
    handles = [line for line in axes[-2].get_lines()]  # one line per setting, no reference
    figure.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize="small")
    figure.tight_layout(rect=(0, 0.08, 1, 1))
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


def render(which: str, results: str | Path, out_dir: str | Path | None = None,
           readme: str | Path | None = None) -> list[Path]:
    """One report, or ``all`` of them (skipping those whose records are absent) plus ``README.md``.

    With ``readme``, that file's marked blocks are then filled from the reports (:func:`update_readme`).
    """
    out_dir = Path(out_dir or results)
    check_writable(out_dir)  # a file in the way, or a folder irlx may not write in: one line before any work
    if readme is not None:
        readme_blocks(Path(readme))  # a README without blocks, or unreadable: refused before any work
    made = _render(which, results, out_dir)
    if readme is not None:
        made.append(update_readme(Path(readme), out_dir))
    return made


def _render(which: str, results: str | Path, out_dir: Path) -> list[Path]:
    from irlx.experiments.learners_report import learner_experiments, learners

    makers = {"table1": table1, "fig3": fig3, "fig5": fig5, "surface": surface, "clustering": _clustering,
              "learners": learners}
    if which != "all":
        if which not in makers:
            raise IrlxError(f"unknown report {which!r}; choose one of {', '.join(makers)} or all")
        return makers[which](results, out_dir)
    clustered = (Path(results) / "clustering" / "runs.jsonl").exists()  # not one of the paper's: rendered when run
    if not clustered and not experiments_under(results):
        raise NotFoundError(f"nothing to render under {results}: no experiment records (<experiment>/runs.jsonl);"
                            " run `irlx experiment run FILE` first")
    made, missing = [], []
    jobs: list[tuple[str, Callable[[str | Path, Path], list[Path]]]] = [
        ("table1", table1), ("grid-world table", grid_tables), ("fig3", fig3), ("fig5", fig5), ("surface", surface)]
    if learner_experiments(results):  # not one of the paper's either: rendered when run
        jobs.append(("learners", learners))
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
    from irlx.experiments.clustering import report as clustering_report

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


#: a block of a README that ``update_readme`` fills with ``OUT/NAME.md``
BLOCK = re.compile(r"(?P<open><!-- irlx report: (?P<name>[A-Za-z0-9_.-]+) -->\n)(?P<body>.*?)"
                   r"(?P<close><!-- /irlx report -->)", re.S)


#: a markdown link or image whose target is a plain relative path (no scheme, no anchor, not absolute)
LINK = re.compile(r"(?P<text>\]\s?)\((?P<target>(?![a-z][a-z0-9+.-]*:|/|#)[^)\s]+)\)")


def readme_blocks(readme: Path) -> list[str]:
    """The report names of ``readme``'s marked blocks; one clear error for a file unreadable or without any."""
    try:
        text = readme.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise IrlxError(f"{readme}: cannot read the README to update: {exc}") from None
    names = [m["name"] for m in BLOCK.finditer(text)]
    if not names:
        raise UsageError(f"{readme}: no block to fill; mark one with <!-- irlx report: NAME --> and"
                         " <!-- /irlx report --> (NAME: a report's file name without .md, e.g. table1)")
    return names


def unfilled_blocks(readme: Path, out_dir: Path) -> list[str]:
    """The blocks of ``readme`` with no ``out_dir/NAME.md``: :func:`update_readme` keeps their text as it was."""
    return _unrendered(readme_blocks(readme), out_dir)


def _unrendered(names: list[str], out_dir: Path) -> list[str]:
    return [n for n in names if not (out_dir / f"{n}.md").is_file()]


def update_readme(readme: Path, out_dir: Path) -> Path:
    """Replace the body of every ``<!-- irlx report: NAME -->`` ... ``<!-- /irlx report -->`` block of
    ``readme`` with ``out_dir/NAME.md``; the text outside the blocks is kept byte for byte.

    A block whose report was not rendered keeps its text when it has some (a table an earlier
    render wrote, such as that of an experiment ``make reproduce`` does not run:
    :func:`unfilled_blocks` names them); an empty one (a new block, or a misspelt name) is refused,
    naming it, as is a README none of whose blocks has its report. The file is then left as it
    was; else the new text replaces the old in one rename.
    """
    names = readme_blocks(readme)
    text = readme.read_text(encoding="utf-8")
    bodies = {m["name"]: m["body"] for m in BLOCK.finditer(text)}
    missing = _unrendered(names, out_dir)
    refused = [n for n in missing if not bodies[n].strip()] or (missing if len(missing) == len(names) else [])
    if refused:
        raise NotFoundError(f"{readme}: the block {refused[0]!r} names no report under {out_dir} (no {refused[0]}.md;"
                            " were its records rendered?)")

    where = Path(os.path.relpath(out_dir.resolve(), readme.resolve().parent)).as_posix()

    def fill(match: re.Match[str]) -> str:
        if match["name"] in missing:
            return match[0]
        body = (out_dir / f"{match['name']}.md").read_text(encoding="utf-8").strip()
        # a report's links (its figures) are relative to the report's folder; the README's to its own
        body = LINK.sub(lambda link: f"{link['text']}({where}/{link['target']})", body)
        return f"{match['open']}\n{body}\n\n{match['close']}"

    tmp = readme.with_name(readme.name + ".tmp")
    tmp.write_text(BLOCK.sub(fill, text), encoding="utf-8")
    os.replace(tmp, readme)
    return readme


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
