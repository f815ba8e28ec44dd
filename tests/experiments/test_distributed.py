"""Experiment sweeps on a real Dask cluster: a `dask scheduler` and `dask worker` processes on 127.0.0.1."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="the Dask extra (pip install 'irlx[dask]'; make test installs it)")

from irlx.errors import IrlxError
from irlx.experiments import load_experiment, read_records, run_experiment

ROOT = Path(__file__).resolve().parents[2]
DASK = Path(sys.executable).with_name("dask")
TIMINGS = {"wall_seconds", "cpu_seconds"}


class Cluster:
    """A scheduler and workers as separate processes, each stopped by :meth:`stop`."""

    def __init__(self, folder: Path, workers: int) -> None:
        self.folder = folder
        self.processes: list[subprocess.Popen] = []
        info = folder / "scheduler.json"
        self._spawn([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(info)], "scheduler")
        deadline = time.monotonic() + 60
        while not info.exists() or not info.read_text().strip():
            if time.monotonic() > deadline or self.processes[0].poll() is not None:
                raise RuntimeError(f"the scheduler did not start: {(folder / 'scheduler.log').read_text()}")
            time.sleep(0.1)
        self.address = json.loads(info.read_text())["address"]
        self.workers = [self.add_worker(i) for i in range(workers)]
        self.wait_for_workers(workers)

    def _spawn(self, argv: list[str], name: str) -> subprocess.Popen:
        log = open(self.folder / f"{name}.log", "wb")  # noqa: SIM115 - closed with the process
        process = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, cwd=self.folder,
                                   env={**os.environ, "PYTHONWARNINGS": "ignore"})
        self.processes.append(process)
        return process

    def add_worker(self, index: int) -> subprocess.Popen:
        # no nanny: killing the process kills the worker, as a lost node would
        return self._spawn([str(DASK), "worker", self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                            "--host", "127.0.0.1", "--name", f"w{index}"], f"worker{index}")

    def wait_for_workers(self, count: int) -> None:
        from distributed import Client

        with Client(self.address, timeout=30, set_as_default=False) as client:
            client.wait_for_workers(count, timeout=60)

    def stop(self) -> None:
        for process in reversed(self.processes):
            if process.poll() is None:
                process.terminate()
        for process in self.processes:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    started = Cluster(tmp_path, workers=2)
    try:
        yield started
    finally:
        started.stop()


def _without_timings(records: list[dict]) -> dict[str, dict]:
    by_id = {r["run_id"]: {k: v for k, v in r.items() if k not in TIMINGS} for r in records}
    assert len(by_id) == len(records), "a run logged twice"
    return by_id


def test_dask_sweep_records_equal_the_local_pools(cluster: Cluster, tmp_path: Path) -> None:
    config = load_experiment(ROOT / "experiments" / "gridworld.toml", fast=True)
    local = run_experiment(config, root=tmp_path / "local", jobs=2)
    finished: list[str] = []
    remote = run_experiment(config, root=tmp_path / "dask", scheduler=cluster.address,
                            on_record=lambda r: finished.append(r["run_id"]))
    assert len(finished) == len(local) == len(remote) == 28
    assert _without_timings(remote) == _without_timings(local)
    log = tmp_path / "dask" / "gridworld" / "runs.jsonl"
    before = log.read_bytes()
    again: list[str] = []
    run_experiment(config, root=tmp_path / "dask", scheduler=cluster.address, on_record=lambda r: again.append(r))
    assert again == [] and log.read_bytes() == before  # units already logged are skipped


def test_the_clustering_experiments_units_run_on_dask_as_in_this_process(cluster: Cluster, tmp_path: Path) -> None:
    """One runner for both kinds: the clustering units go to the cluster too, and log the same records."""
    config = load_experiment(ROOT / "experiments" / "clustering.toml", fast=True)
    here = run_experiment(config, root=tmp_path / "here")
    remote = run_experiment(config, root=tmp_path / "dask", scheduler=cluster.address)

    def by_run(records: list[dict]) -> dict[str, dict]:
        return {r["run_id"]: {k: v for k, v in r.items() if k != "em_seconds"} for r in records}

    assert len(here) == len(remote) == config.repetitions * len(config.demos.counts)
    assert by_run(remote) == by_run(here)


def test_a_worker_killed_mid_unit_has_its_unit_rerun(cluster: Cluster, tmp_path: Path) -> None:
    """SIGKILL the worker running a unit; every run is logged exactly once, as a quiet sweep logs it."""
    from distributed import Client

    experiment = tmp_path / "slow.toml"
    experiment.write_text((ROOT / "experiments" / "gridworld.toml").read_text().replace(
        "model = { size = 12 }", "model = { size = 30 }"))
    config = load_experiment(experiment, fast=True)
    killed: list[str] = []

    def kill_a_busy_worker() -> None:
        with Client(cluster.address, timeout=30, set_as_default=False) as client:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed:
                busy = {w: set(keys) for w, keys in client.processing().items() if keys}
                if busy:
                    time.sleep(0.3)  # well inside the unit
                    still = {w: busy[w] & set(keys) for w, keys in client.processing().items() if w in busy}
                    running = [w for w, keys in still.items() if keys]
                    if running:  # the same unit, still running: kill its worker now
                        name = client.scheduler_info()["workers"][running[0]]["name"]
                        os.kill(cluster.workers[int(name.removeprefix("w"))].pid, signal.SIGKILL)
                        killed.append(running[0])
                time.sleep(0.05)

    killer = threading.Thread(target=kill_a_busy_worker)
    killer.start()
    try:
        records = run_experiment(config, root=tmp_path / "dask", scheduler=cluster.address)
    finally:
        killer.join()
    assert killed, "no worker was killed during the sweep"
    assert sum(p.poll() is not None for p in cluster.workers) == 1
    lines = (tmp_path / "dask" / "gridworld" / "runs.jsonl").read_text().splitlines()
    assert len(lines) == len(records) == 28
    reference = run_experiment(config, root=tmp_path / "local")
    assert _without_timings(read_records(tmp_path / "dask" / "gridworld" / "runs.jsonl")) == \
        _without_timings(reference)


def test_an_unreachable_scheduler_is_one_clear_error(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr("irlx.distributed.CONNECT_TIMEOUT", 2.0)
    config = load_experiment(ROOT / "experiments" / "gridworld.toml", fast=True)
    with pytest.raises(IrlxError, match="cannot reach the Dask scheduler"):
        run_experiment(config, root=tmp_path, scheduler="tcp://127.0.0.1:9", jobs=1)


def test_the_local_pool_needs_no_dask(tmp_path: Path) -> None:
    script = (
        "import sys\n"
        "import dataclasses\n"
        "from irlx.experiments import load_experiment, run_experiment\n"
        f"config = load_experiment({str(ROOT / 'experiments' / 'gridworld.toml')!r}, fast=True)\n"
        "config = dataclasses.replace(config, repetitions=1)\n"
        f"run_experiment(config, root={str(tmp_path)!r}, jobs=2)\n"
        "assert 'distributed' not in sys.modules and 'dask' not in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize("address", ["bogus", "tcp://host-without-port"])
def test_a_malformed_scheduler_address_is_one_line_in_a_real_process(tmp_path: Path, address: str) -> None:
    """Refused before Dask's Client is made: a failed Client prints a traceback from its __del__ at exit."""
    experiment = str(ROOT / "experiments" / "gridworld.toml")
    done = subprocess.run([sys.executable, "-m", "irlx", "experiment", "run", experiment,
                           "--fast", "--scheduler", address, "--results", str(tmp_path / "r")],
                          capture_output=True, text=True, timeout=300, check=False, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [done.stderr.strip()], done.stderr
    assert "is not a scheduler address such as tcp://HOST:8786" in done.stderr
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(("experiment", "options", "fragment"), [
    ("gridworld", ["--jobs", "2", "--scheduler", "tcp://127.0.0.1:9"], "give --jobs or --scheduler"),
    ("clustering", ["--jobs", "2", "--scheduler", "tcp://127.0.0.1:9"], "give --jobs or --scheduler"),
])
def test_options_an_experiment_would_ignore_are_refused(tmp_path: Path, experiment: str, options: list[str],
                                                        fragment: str) -> None:
    from typer.testing import CliRunner

    from irlx.cli import app

    result = CliRunner().invoke(app, ["experiment", "run", str(ROOT / "experiments" / f"{experiment}.toml"), "--fast",
                                      *options, "--results", str(tmp_path / "r")])
    assert result.exit_code == 2, (result.output, result.exception)
    assert fragment in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / "r").exists()
