"""The runner: an experiment's units, run and logged one JSON record per (setting, unit).

A *unit* is one repetition at one demonstration count: the runs that share a model,
experts and demonstrations. :func:`run_unit` is a picklable top-level function of
``(settings, unit)`` so that any executor can ship it to a worker; :func:`run_experiment`
hands the units to an executor (a map in this process, a process pool for ``jobs > 1``,
or a caller's own) and appends each record to ``results/<experiment>/runs.jsonl`` as it
arrives, so a killed run loses only its unfinished units.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from irlx import interrupts
from irlx.experiments.settings import ExperimentSettings
from irlx.store.files import check_writable, make_folder

RECORD_VERSION = 3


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
Executor = Callable[[Callable[[ExperimentSettings, Unit], list[dict[str, Any]]],
                     Sequence[tuple[ExperimentSettings, Unit]]], Iterable[list[dict[str, Any]]]]


def run_id(setting: str, unit: Unit) -> str:
    return f"{setting}-{unit.key}"


def units(settings: ExperimentSettings) -> list[Unit]:
    return [Unit(rep, m, settings.runs()) for rep in range(settings.repetitions) for m in settings.demos.counts]


def results_dir(settings: ExperimentSettings, root: str | Path = "results") -> Path:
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


def todo(settings: ExperimentSettings, records: list[dict[str, Any]], *, force: bool = False) -> list[Unit]:
    """The units with runs not logged under the current settings (all, with ``force``), each with those runs."""
    current = settings.config_hash()
    done = set() if force else {r["run_id"] for r in records
                                if r.get("preset") == settings.preset and r.get("config_hash") == current}
    out = [replace(u, settings=tuple(s for s in u.settings if run_id(s, u) not in done)) for u in units(settings)]
    return [u for u in out if u.settings]


def pending(settings: ExperimentSettings, root: str | Path = "results", *, force: bool = False) -> int:
    """How many records a run would produce (for a progress bar)."""
    records = read_records(results_dir(settings, root) / "runs.jsonl")
    return sum(len(u.settings) for u in todo(settings, records, force=force))


def run_experiment(
    settings: ExperimentSettings,
    *,
    root: str | Path = "results",
    jobs: int = 1,
    force: bool = False,
    on_record: Callable[[dict[str, Any]], None] | None = None,
    scheduler: str | None = None,
    executor: Executor | None = None,
) -> list[dict[str, Any]]:
    """Run every (setting, unit) not yet logged (all, with ``force``); returns all records of this preset.

    Units run in this process, in a pool of ``jobs`` processes, with ``scheduler`` on the Dask
    cluster at that address (:mod:`irlx.distributed`), or on a caller's ``executor``; this
    process alone writes the log.
    """
    from irlx.experiments.unit import run_unit

    if scheduler is not None:  # refused before the results folder is made
        from irlx.distributed import check_address

        check_address(scheduler)
    out_dir = results_dir(settings, root)
    check_writable(out_dir)
    log = out_dir / "runs.jsonl"
    records = read_records(log)
    current = settings.config_hash()
    # records of this preset made under other settings are stale: a rerun replaces them
    kept = [r for r in records if r.get("preset") != settings.preset
            or (not force and r.get("config_hash") == current)]
    work = [(settings, unit) for unit in todo(settings, kept, force=force)]
    with _executor(work, jobs=jobs, scheduler=scheduler, executor=executor) as (run, units):
        # only now, with a scheduler that answered, is anything written
        make_folder(out_dir)
        if log.exists() and not log.read_bytes().endswith(b"\n") and log.stat().st_size:
            _rewrite(log, read_records(log))  # drop a torn last line, or the next record would be glued onto it
        if len(kept) != len(records):
            _rewrite(log, kept)
        with open(log, "a", encoding="utf-8") as handle:
            appended = 0
            for unit_records in run(run_unit, units):
                for record in unit_records:
                    appended += 1
                    with interrupts.atomic(f"{log} holds {appended} new records", replaces=f"{log} holds "):
                        handle.write(json.dumps(record) + "\n")
                        handle.flush()
                    os.fsync(handle.fileno())
                    if on_record is not None:
                        on_record(record)
    return [r for r in read_records(log) if r.get("preset") == settings.preset]


def _local(function: Callable[..., list[dict[str, Any]]],
           work: Sequence[tuple[ExperimentSettings, Unit]]) -> Iterator[list[dict[str, Any]]]:
    for args in work:
        yield function(*args)


def _pool(jobs: int) -> Executor:
    def run(function: Callable[..., list[dict[str, Any]]],
            work: Sequence[tuple[ExperimentSettings, Unit]]) -> Iterator[list[dict[str, Any]]]:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(function, *args) for args in work]
            for future in as_completed(futures):
                yield future.result()

    return run


@contextlib.contextmanager
def _executor(work: list[tuple[ExperimentSettings, Unit]], *, jobs: int, scheduler: str | None,
              executor: Executor | None) -> Iterator[tuple[Executor, list[tuple[ExperimentSettings, Unit]]]]:
    """What runs the units, and the units as it takes them: with a scheduler, connected before the block."""
    if scheduler is None or not work:
        yield executor or (_local if jobs <= 1 or len(work) <= 1 else _pool(jobs)), work
        return
    from irlx.distributed import connect, run_on_cluster

    with connect(scheduler) as client:
        def run(function: Callable[..., list[dict[str, Any]]],
                units: Sequence[tuple[ExperimentSettings, Unit]]) -> Iterator[list[dict[str, Any]]]:
            yield from run_on_cluster(client, function, [(f"{s.name}-{u.key}", (s, u)) for s, u in units],
                                      address=scheduler)

        # a worker has none of the experiment's files: the settings carry them in
        yield run, [(settings.portable(), unit) for settings, unit in work]


def _rewrite(log: Path, records: list[dict[str, Any]]) -> None:
    tmp = log.with_name(log.name + ".tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in records), encoding="utf-8")
    os.replace(tmp, log)
