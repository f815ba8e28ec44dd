"""Run an experiment file, and render reports from its logged records."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from irlx.errors import UsageError

if TYPE_CHECKING:
    from irlx.experiments import Executor


@dataclass(frozen=True)
class ExperimentRun:
    """What ``experiment run`` did: the experiment's name, the runs it computed, every record and the log."""

    name: str
    computed: int
    records: list[dict[str, Any]]
    log: Path


def run_experiment(file: str | Path, *, fast: bool = False, jobs: int = 1, force: bool = False,
                   results: str | Path = "results", on_start: Callable[[str, int], None] | None = None,
                   on_record: Callable[[dict[str, Any]], None] | None = None,
                   scheduler: str | None = None, executor: Executor | None = None) -> ExperimentRun:
    """Run every (setting, repetition) of an experiment file not yet logged under ``results``.

    Runs go to ``jobs`` local processes, or with ``scheduler`` (``tcp://HOST:PORT``) to that
    Dask cluster, or to any ``executor`` (see ``irlx.experiments.Executor``).
    ``on_start(description, total)`` is called once the runs to do are counted, ``on_record``
    after each run (for a progress bar).
    """
    from irlx.experiments import load_experiment, pending, results_dir
    from irlx.experiments import run_experiment as run

    if jobs < 1 or (scheduler is not None and jobs != 1):
        raise UsageError(f"{{jobs}} must be at least 1, got {jobs}" if jobs < 1 else "give {jobs} or {scheduler}",
                         parameter=("jobs", "scheduler"))
    settings = load_experiment(file, fast=fast)
    total = pending(settings, results, force=force)
    if on_start is not None:
        on_start(f"{settings.name} ({settings.preset})", total)
    records = run(settings, root=results, jobs=jobs, force=force, on_record=on_record, scheduler=scheduler,
                  executor=executor)
    return ExperimentRun(settings.name, total, records, results_dir(settings, results) / "runs.jsonl")


def report(which: str, results: str | Path, out_dir: str | Path | None = None,
           readme: str | Path | None = None) -> list[Path]:
    """Render a report (``table1``, ``fig3``, ``fig5``, ``surface``, ``clustering`` or ``all``) from logged records;
    with ``readme``, fill that file's ``<!-- irlx report: NAME -->`` blocks from the reports."""
    from irlx.experiments.report import render

    return render(which, results, out_dir, readme)
