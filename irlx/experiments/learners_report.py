"""The learners report: every learner's settings side by side, rendered from the records alone.

For each experiment whose records name a learner (a file with ``learners``, such as
``experiments/learners.toml``), at its largest demonstration count: per learner and setting
the CPU seconds, solves and stored policies, the exact training and test errors each beside
its null (the demonstrations' noise; a test mixture's held-out error and its same-size
baseline), and the regret under the true reward, each as mean and sample std over the
repetitions; then each transfer setting minus *that learner's own* no transfer, per
repetition, with its 95% t interval (:mod:`irlx.experiments.paired`). See docs/experiments.md.
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from irlx.errors import NotFoundError
from irlx.experiments import paired
from irlx.experiments.records import experiments_under
from irlx.experiments.settings import NO_TRANSFER, parse_setting
from irlx.store.files import make_folder

#: (column, record key, decimals) of the learners table
COLUMNS = (("CPU s", "cpu_seconds", 2), ("solves", "solves", 1), ("stored policies", "stored_policies", 1),
           ("train: error exact", "train_error_exact", 3), ("train: demo noise", "train_demo_noise", 3),
           ("test: error exact", "test_error_exact", 3), ("test: demo noise", "test_demo_noise", 3),
           ("test: error held-out", "test_error_held_out", 3),
           ("test: error exact, same-size baseline", "test_same_size_error_exact", 3),
           ("regret", "train_regret", 4))
#: the metrics each transfer setting is compared on with its learner's no transfer
METRICS = (*paired.METRICS, ("train_regret", "regret (exact)"), ("solves", "solves"))


def learner_experiments(results: str | Path) -> dict[str, list[dict[str, Any]]]:
    """The experiments under ``results`` whose records name their learner."""
    return {name: records for name, records in experiments_under(results).items()
            if all("learner" in r for r in records)}


def learners(results: str | Path, out_dir: str | Path) -> list[Path]:
    """``learners-NAME.md`` and ``.json`` for every learner experiment (``NAME.md`` for a NAME ``learners...``)."""
    chosen = learner_experiments(results)
    if not chosen:
        raise NotFoundError(f"no records naming a learner under {results} (run `irlx experiment run"
                            " experiments/learners.toml` first)")
    return [path for records in chosen.values() for path in _report(records, Path(out_dir))]


def stem(experiment: str) -> str:
    return experiment if experiment.startswith("learners") else f"learners-{experiment}"


def _stats(values: list[float | None]) -> tuple[float, float] | None:
    clean = [v for v in values if v is not None and not math.isnan(v)]
    if not clean:
        return None
    return float(np.mean(clean)), float(np.std(clean, ddof=1)) if len(clean) > 1 else 0.0


def _ordered_settings(settings: set[str]) -> list[str]:
    return sorted(settings, key=lambda s: (s != NO_TRANSFER, parse_setting(s)[1] if s != NO_TRANSFER else 0,
                                           s.endswith("-hull")))


def rows(records: list[dict[str, Any]]) -> tuple[int, list[dict[str, Any]], list[dict[str, Any]]]:
    """``(demos, table rows, paired rows)`` at the largest demonstration count, learners in the file's order."""
    demos = max(r["demos"] for r in records)
    records = [r for r in records if r["demos"] == demos]
    order = list(dict.fromkeys(r["learner"] for r in records))
    table, compared = [], []
    for learner in order:
        own = [r for r in records if r["learner"] == learner]
        by_setting: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for record in own:
            by_setting[record["setting"]].append(record)
        settings = _ordered_settings(set(by_setting))
        for setting in settings:
            group = by_setting[setting]
            table.append({"learner": learner, "setting": setting, "runs": len(group), "demos": demos,
                          **{key: _stats([r.get(key) for r in group]) for _, key, _ in COLUMNS},
                          "statuses": _statuses(group)})
        compared += [{"learner": learner, **row} for row in paired.comparisons(own, settings, METRICS)]
    return demos, table, compared


def _statuses(group: list[dict[str, Any]]) -> dict[str, int] | None:
    """How the training strategies' learning ended, counted over the records (None: records without statuses)."""
    found = [row.get("status") for r in group for row in r["train"]]
    return dict(sorted(Counter(map(str, found)).items())) if any(found) else None


def _pm(stat: tuple[float, float] | None, digits: int) -> str:
    return "-" if stat is None else f"{stat[0]:.{digits}f} ± {stat[1]:.{digits}f}"


def markdown(experiment: str, demos: int, table: list[dict[str, Any]], compared: list[dict[str, Any]],
             hashes: tuple[str, ...] = ()) -> str:
    """The report; ``hashes`` are the records' config hashes, named in its last line (what a README block
    kept from an earlier run is checked against: tests/experiments/test_reproduce.py)."""
    runs = max((row["runs"] for row in table), default=0)
    columns = [c for c in COLUMNS if any(row[c[1]] is not None for row in table)]
    lines = [f"Learners ({experiment}, {runs} repetitions at {demos} demonstrations, mean ± sample std (ddof 1)"
             " over repetitions). Errors are exact, ||mu_E - mu_A||, each beside its null `demo noise`"
             " E||mu_hat_E - mu_E|| (MCE's: of its target, mu_hat_E at the model's discounted mass);"
             " `held-out` is against demonstrations no match saw, `same-size baseline`"
             " the match over a random subset of the learner's own no-transfer library of the same size;"
             " `regret` is w_E^T (mu_E - mu_A) under each expert's true weight, averaged over the experts.", "",
             "| learner | setting | " + " | ".join(c for c, _, _ in columns) + " |",
             "|" + "---|" * (len(columns) + 2)]
    for row in table:
        lines.append(f"| {row['learner']} | {row['setting']} | "
                     + " | ".join(_pm(row[key], digits) for _, key, digits in columns) + " |")
    if any(row["statuses"] for row in table):
        lines += ["", f"Learning statuses ({experiment}): how each training strategy's learning ended, counted"
                  " over strategies and repetitions (docs/experiments.md, \"Learners\").", "",
                  "| learner | setting | statuses |", "|---|---|---|"]
        for row in table:
            counts = row["statuses"] or {}
            lines.append(f"| {row['learner']} | {row['setting']} | "
                         + ", ".join(f"{status} {count}" for status, count in counts.items()) + " |")
    lines += ["", f"Paired differences ({experiment}): each setting minus the same learner's no transfer (or its"
              " same-size baseline), per repetition; mean, sample std and 95% Student t interval.", "",
              "| learner | setting | metric | against | n | setting | baseline | difference | 95% interval |",
              "|---|---|---|---|---|---|---|---|---|"]
    for row in compared:
        digits = {"cpu_seconds": 2, "stored_policies": 1, "solves": 1, "train_regret": 4}.get(row["metric"], 3)
        interval = ("- (one repetition)" if row["low"] is None
                    else f"[{row['low']:+.{digits}f}, {row['high']:+.{digits}f}]")
        lines.append(f"| {row['learner']} | {row['setting']} | {row['label']} | {row['against']} | {row['n']} |"
                     f" {row['setting_mean']:.{digits}f} | {row['baseline_mean']:.{digits}f} |"
                     f" {row['mean']:+.{digits}f} | {interval} |")
    if hashes:
        lines += ["", f"Records of {experiment} at config hash " + ", ".join(f"`{h}`" for h in hashes)
                  + " (its settings, input files and record version)."]
    return "\n".join(lines) + "\n"


def _report(records: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    experiment = records[0]["experiment"]
    demos, table, compared = rows(records)
    make_folder(out_dir)
    path = out_dir / f"{stem(experiment)}.md"
    path.with_suffix(".json").write_text(json.dumps({"experiment": experiment, "demos": demos, "rows": table,
                                                     "comparisons": compared}, indent=2) + "\n")
    hashes = tuple(sorted({str(r["config_hash"]) for r in records if r.get("config_hash")}))
    path.write_text(markdown(experiment, demos, table, compared, hashes))
    return [path]
