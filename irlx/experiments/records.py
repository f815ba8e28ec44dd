"""An experiment's records: its units, the ``runs.jsonl`` log that holds one record per (setting, unit), and
which runs are still to do.

A *unit* is one repetition at one demonstration count: the runs that share a model,
experts and demonstrations.
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from irlx.experiments.settings import Experiment


@dataclass(frozen=True)
class Unit:
    """Runs that share one model, one set of experts and one demo set; ``settings``: the runs to do (a setting,
    or ``LEARNER:SETTING`` in a file with ``learners``)."""

    repetition: int
    demos: int
    settings: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        return f"m{self.demos}-r{self.repetition}"


#: ``executor(run_unit, [(settings, unit), ...])`` yields each unit's records, in any order
Executor = Callable[[Callable[[Experiment, Unit], list[dict[str, Any]]],
                     Sequence[tuple[Experiment, Unit]]], Iterable[list[dict[str, Any]]]]


def run_id(setting: str, unit: Unit) -> str:
    return f"{setting}-{unit.key}"


def units(settings: Experiment) -> list[Unit]:
    return [Unit(rep, m, settings.runs()) for rep in range(settings.repetitions) for m in settings.demos.counts]


def results_dir(settings: Experiment, root: str | Path = "results") -> Path:
    return Path(root) / settings.name


def read_records(path: Path) -> list[dict[str, Any]]:
    """The records of a ``runs.jsonl``; a torn last line (a killed runner) is ignored."""
    if not path.exists():
        return []
    records = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return records


def todo(settings: Experiment, records: list[dict[str, Any]], *, force: bool = False) -> list[Unit]:
    """The units with runs not logged under the current settings (all, with ``force``), each with those runs."""
    current = settings.config_hash()
    done = set() if force else {r["run_id"] for r in records
                                if r.get("preset") == settings.preset and r.get("config_hash") == current}
    out = [replace(u, settings=tuple(s for s in u.settings if run_id(s, u) not in done)) for u in units(settings)]
    return [u for u in out if u.settings]


def pending(settings: Experiment, root: str | Path = "results", *, force: bool = False) -> int:
    """How many records a run would produce (for a progress bar)."""
    records = read_records(results_dir(settings, root) / "runs.jsonl")
    return sum(len(u.settings) for u in todo(settings, records, force=force))


def rewrite(log: Path, records: list[dict[str, Any]]) -> None:
    tmp = log.with_name(log.name + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    os.replace(tmp, log)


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
