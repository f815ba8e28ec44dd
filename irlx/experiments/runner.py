"""The runner: an experiment's units (:mod:`irlx.experiments.records`), run and logged one JSON record per
(setting, unit), for an experiment of either kind: the paper's (:mod:`irlx.experiments.unit`) or the clustering
one (:mod:`irlx.experiments.clustering`).

:func:`run_unit` is a picklable top-level function of
``(settings, unit)`` so that any executor can ship it to a worker; :func:`run_experiment`
hands the units to an executor (a map in this process, a process pool for ``jobs > 1``,
or a caller's own) and appends each record to ``results/<experiment>/runs.jsonl`` as it
arrives, so a killed run loses only its unfinished units.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path
from typing import Any

from irlx import interrupts
from irlx.envs.cache import FOLDER as CACHE_FOLDER
from irlx.experiments.clustering import run_unit as run_clustering_unit
from irlx.experiments.records import Executor, Unit, read_records, results_dir, rewrite, todo
from irlx.experiments.settings import ClusteringSettings, Experiment, ExperimentSettings
from irlx.experiments.unit import run_unit as run_paper_unit
from irlx.store.files import check_writable, make_folder


def run_unit(settings: Experiment, work: Unit) -> list[dict[str, Any]]:
    """The records of one unit, each run of ``work.settings``, by the experiment's kind."""
    if isinstance(settings, ClusteringSettings):
        return run_clustering_unit(settings, work)
    return run_paper_unit(settings, work)


def run_experiment(
    settings: Experiment,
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
    # the costly inputs (a mini-golf model, its hole experts) kept under the results root for every process
    # and experiment that needs them again (irlx.envs.cache); records do not depend on it
    cached = replace(settings, cache=str(Path(root).resolve() / CACHE_FOLDER)) \
        if isinstance(settings, ExperimentSettings) and not settings.cache else settings
    work = [(cached, unit) for unit in todo(settings, kept, force=force)]
    with _executor(work, jobs=jobs, scheduler=scheduler, executor=executor) as (run, units):
        # only now, with a scheduler that answered, is anything written
        make_folder(out_dir)
        if log.exists() and not log.read_bytes().endswith(b"\n") and log.stat().st_size:
            rewrite(log, read_records(log))  # drop a torn last line, or the next record would be glued onto it
        if len(kept) != len(records):
            rewrite(log, kept)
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
           work: Sequence[tuple[Experiment, Unit]]) -> Iterator[list[dict[str, Any]]]:
    for args in work:
        yield function(*args)


def _pool(jobs: int) -> Executor:
    def run(function: Callable[..., list[dict[str, Any]]],
            work: Sequence[tuple[Experiment, Unit]]) -> Iterator[list[dict[str, Any]]]:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(function, *args) for args in work]
            for future in as_completed(futures):
                yield future.result()

    return run


@contextlib.contextmanager
def _executor(work: list[tuple[Experiment, Unit]], *, jobs: int, scheduler: str | None,
              executor: Executor | None) -> Iterator[tuple[Executor, list[tuple[Experiment, Unit]]]]:
    """What runs the units, and the units as it takes them: with a scheduler, connected before the block."""
    if scheduler is None or not work:
        yield executor or (_local if jobs <= 1 or len(work) <= 1 else _pool(jobs)), work
        return
    from irlx.distributed import connect, run_on_cluster

    with connect(scheduler) as client:
        def run(function: Callable[..., list[dict[str, Any]]],
                units: Sequence[tuple[Experiment, Unit]]) -> Iterator[list[dict[str, Any]]]:
            yield from run_on_cluster(client, function, [(f"{s.name}-{u.key}", (s, u)) for s, u in units],
                                      address=scheduler)

        # a worker has none of the experiment's files: the settings carry them in
        yield run, [(settings.portable(), unit) for settings, unit in work]


