"""Paired comparisons of an experiment's settings, and what they decide about the paper's claims.

The settings of a unit share its inputs (model, experts, demonstrations, test mixtures),
so each setting is compared with no transfer *per repetition*: the differences
``d_r = setting_r - baseline_r`` over the repetitions both ran, their mean, sample std
(ddof 1) and the 95% Student t interval ``mean +- t_{0.975, n-1} sd / sqrt(n)``. A claim
of the paper is the sign of its own difference (Table I: transfer stores fewer policies,
costs less CPU, has a higher training error and a lower test error); our interval
*supports* it when it lies wholly on the paper's side of 0, *contradicts* it when wholly
on the other side, and leaves it *undecided* otherwise. See docs/experiments.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from irlx.experiments.paper import PAPER_TABLE1, PAPER_TABLE1_ENVIRONMENT
from irlx.experiments.settings import NO_TRANSFER

CONFIDENCE = 0.95
#: the paper's test-error effect (Table I: 0.931 without transfer, 0.778 at epsilon 0.1) the design must decide
PAPER_TEST_EFFECT = 0.15


@dataclass(frozen=True)
class Paired:
    """The paired differences of one metric: ``n`` pairs, mean, sample std and the t interval (None below 2)."""

    n: int
    mean: float
    sd: float | None
    low: float | None
    high: float | None

    @property
    def half_width(self) -> float | None:
        return None if self.low is None or self.high is None else (self.high - self.low) / 2

    def as_json(self) -> dict[str, Any]:
        return {"n": self.n, "mean": self.mean, "sd": self.sd, "low": self.low, "high": self.high}


def paired(values: Sequence[float], baseline: Sequence[float], confidence: float = CONFIDENCE) -> Paired:
    """The mean of ``values - baseline`` (pair by pair) with its two-sided Student t interval."""
    differences = np.asarray(values, dtype=np.float64) - np.asarray(baseline, dtype=np.float64)
    n = differences.size
    if n == 0:
        raise ValueError("no pairs to compare")
    mean = float(differences.mean())
    if n < 2:
        return Paired(n, mean, None, None, None)
    sd = float(differences.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n)
    return Paired(n, mean, sd, mean - half, mean + half)


def repetitions_needed(sd: float, effect: float, confidence: float = CONFIDENCE) -> int | None:
    """The fewest repetitions whose expected interval, at paired spread ``sd``, is narrower than ``effect``.

    An interval narrower than the effect cannot hold both 0 and the effect: it decides
    between "no difference" and "the paper's difference" whichever is true.
    """
    for n in range(2, 1000):
        if 2 * float(stats.t.ppf(0.5 + confidence / 2, n - 1)) * sd / math.sqrt(n) < effect:
            return n
    return None  # no design below 1000 repetitions decides it


#: (record key, label) of the metrics compared with no transfer
METRICS = (("test_error_exact", "test error (exact)"), ("test_error_held_out", "test error (held-out)"),
           ("train_error_exact", "training error (exact)"), ("cpu_seconds", "CPU s"),
           ("stored_policies", "stored policies"))
#: (record key, the same record's baseline key, label): the same-size comparison, inside each transfer record
SAME_SIZE_METRICS = (("test_error_exact", "test_same_size_error_exact", "test error (exact) vs same-size"),
                     ("test_error_held_out", "test_same_size_error_held_out", "test error (held-out) vs same-size"))
#: (claim, metric key, the Table I field it is read from) of the paper's claims
CLAIMS = (("fewer stored policies", "stored_policies", "stored_policies"),
          ("less CPU time", "cpu_seconds", "cpu_seconds"),
          ("higher training error", "train_error_exact", "train"),
          ("lower test error", "test_error_exact", "test"))
#: the signs of the paper's differences where it gives no table (the grid world's Fig. 3: fewer policies,
#: less time, a training error that "increases slightly with higher values of epsilon")
PAPER_SIGNS = {"stored_policies": -1, "cpu_seconds": -1, "train": 1, "test": -1}


def comparisons(records: list[dict[str, Any]], settings: list[str],
                metrics: Sequence[tuple[str, str]] = METRICS) -> list[dict[str, Any]]:
    """Every transfer setting against no transfer (and against its same-size baseline), metric by metric."""
    baseline = {r["repetition"]: r for r in records if r["setting"] == NO_TRANSFER}
    rows = []
    for setting in settings:
        if setting == NO_TRANSFER:
            continue
        own = {r["repetition"]: r for r in records if r["setting"] == setting}
        for key, label in metrics:
            pairs = [(own[k][key], baseline[k][key]) for k in sorted(own) if k in baseline
                     and own[k].get(key) is not None and baseline[k].get(key) is not None]
            if pairs:
                rows.append(_row(setting, key, label, "no transfer", pairs))
        for key, base_key, label in SAME_SIZE_METRICS:
            pairs = [(r[key], r[base_key]) for _, r in sorted(own.items())
                     if r.get(key) is not None and r.get(base_key) is not None]
            if pairs:
                rows.append(_row(setting, key, label, "same-size random subset of no transfer", pairs))
    return rows


def _row(setting: str, key: str, label: str, against: str, pairs: list[tuple[float, float]]) -> dict[str, Any]:
    values, base = zip(*pairs, strict=True)
    return {"setting": setting, "metric": key, "label": label, "against": against,
            "setting_mean": float(np.mean(values)), "baseline_mean": float(np.mean(base)),
            **paired(values, base).as_json()}


def paper_difference(environment: str | None, setting: str, field: str) -> float | None:
    """Table I's ``setting - no transfer`` for ``field`` (its mean), where the paper has that setting."""
    if environment != PAPER_TABLE1_ENVIRONMENT or setting not in PAPER_TABLE1:
        return None
    def value(row: dict[str, Any]) -> float:
        entry = row[field]
        return float(entry[0] if isinstance(entry, tuple) else entry)
    return value(PAPER_TABLE1[setting]) - value(PAPER_TABLE1[NO_TRANSFER])


def verdict(low: float | None, high: float | None, sign: int) -> str:
    """``supported`` when the interval lies wholly on the paper's side of 0, ``contradicted`` wholly on the other."""
    if low is None or high is None:
        return "undecided"
    if sign * low > 0 and sign * high > 0:
        return "supported"
    if sign * low < 0 and sign * high < 0:
        return "contradicted"
    return "undecided"


def claims(rows: list[dict[str, Any]], environment: str | None) -> list[dict[str, Any]]:
    """Each of the paper's claims for each transfer setting: our interval, the paper's difference, the verdict."""
    against_baseline = {(r["setting"], r["metric"]): r for r in rows if r["against"] == "no transfer"}
    out = []
    for setting in dict.fromkeys(r["setting"] for r in rows):
        for claim, key, field in CLAIMS:
            row = against_baseline.get((setting, key))
            if row is None:
                continue
            difference = paper_difference(environment, setting, field)
            sign = PAPER_SIGNS[field] if difference is None else int(np.sign(difference))
            inside = needed = None
            if difference is not None and row["low"] is not None and key != "cpu_seconds":  # 2013 hardware
                inside = bool(row["low"] <= difference <= row["high"])
                if row["sd"] and difference:
                    needed = repetitions_needed(row["sd"], abs(difference))
            out.append({"claim": claim, "setting": setting, "metric": key, "sign": sign,
                        "paper_difference": difference, "n": row["n"], "mean": row["mean"], "low": row["low"],
                        "high": row["high"], "verdict": verdict(row["low"], row["high"], sign),
                        "paper_inside": inside, "repetitions_needed": needed})
    return out
