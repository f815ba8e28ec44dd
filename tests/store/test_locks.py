"""Locks that stay locks: removals and replacements never slip past a learner, creates never collide.

Each race is made deterministic: a learner is stopped inside its run by a barrier in its
progress callback (or a library writer inside its change), and the other side is started
while it is stopped. ``flock`` locks belong to open files, so threads of one process
contend for them exactly as processes do.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from irlx import api
from irlx.envs.gridworld import gridworld
from irlx.errors import ExistsError, IrlxError, LockTimeoutError
from irlx.library import Library
from irlx.store import Store, write_model_npz

MU = np.array([1.0, 1.0, 1.0, 1.0, 1.0])


@pytest.fixture
def store(tmp_path: Path) -> Store:
    root = Store.open(tmp_path / "store")
    root.save_model("g", gridworld(5, n_features=5, seed=0))
    return root


class PausingStore(Store):
    """A store whose library update (inside ``learn``, after all its computing) waits for ``resume``."""

    paused = threading.Event()
    resume = threading.Event()

    def update_library(self, *args: Any, **kwargs: Any) -> Library:
        self.paused.set()
        assert self.resume.wait(30)
        return super().update_library(*args, **kwargs)


class PausedLearner(threading.Thread):
    """``api.learn`` on model ``g`` that stops before writing its library until ``resume`` is set."""

    def __init__(self, store: Store) -> None:
        super().__init__(daemon=True)
        self.store = PausingStore(store.root)
        self.paused, self.resume = threading.Event(), threading.Event()
        PausingStore.paused, PausingStore.resume = self.paused, self.resume
        self.outcome: api.LearnOutcome | None = None
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self.outcome = api.learn(self.store, "g", mus=[MU], max_iter=3)
        except BaseException as exc:
            self.error = exc


def _start_paused(store: Store) -> PausedLearner:
    learner = PausedLearner(store)
    learner.start()
    assert learner.paused.wait(30), "the learner never reported progress"
    return learner


def _finish(learner: PausedLearner) -> api.LearnOutcome:
    learner.resume.set()
    learner.join(30)
    assert learner.error is None, learner.error
    assert learner.outcome is not None
    return learner.outcome


def test_mdp_remove_waits_for_the_learner_then_refuses(store: Store) -> None:
    learner = _start_paused(store)
    told: list[str] = []
    impatient = Store.open(store.root, wait=1.5, on_wait=told.append)
    started = time.monotonic()
    with pytest.raises(LockTimeoutError, match=r"gave up after 1\.5 s waiting for model 'g'"):
        impatient.remove_model("g")
    assert time.monotonic() - started >= 1.5
    assert told == ["waiting for model 'g': another irlx process is using it (giving up after 1.5 s)"]
    errors: list[BaseException] = []
    remover = threading.Thread(target=lambda: _catch(errors, lambda: store.remove_model("g")))
    remover.start()
    time.sleep(0.3)
    assert remover.is_alive()  # waiting for the learner
    outcome = _finish(learner)
    remover.join(30)
    assert len(errors) == 1 and "still has libraries" in str(errors[0])
    assert store.model_names() == ["g"]
    assert len(store.load_library("g", mdp=store.load_model("g"))) == len(outcome.library) > 0


def test_mdp_import_force_waits_for_the_learner_then_refuses_another_model(store: Store, tmp_path: Path) -> None:
    other = tmp_path / "other.npz"
    write_model_npz(other, gridworld(5, n_features=5, seed=1))
    learner = _start_paused(store)
    errors: list[BaseException] = []
    importer = threading.Thread(target=lambda: _catch(errors, lambda: store.save_model(
        "g", gridworld(5, n_features=5, seed=1), overwrite=True)))
    importer.start()
    time.sleep(0.3)
    assert importer.is_alive()
    outcome = _finish(learner)
    importer.join(30)
    assert len(errors) == 1 and "would orphan them" in str(errors[0])
    mdp = store.load_model("g")
    assert mdp.fingerprint == outcome.library.fingerprint  # the library is stored under its own model


def test_a_removed_library_lock_is_never_held_twice(store: Store) -> None:
    """A waiter on a lock file that a remover unlinked retries on the new file instead of locking a ghost."""
    mdp = store.load_model("g")
    store.save_library("g", Library.empty("default", mdp))
    inside: list[str] = []
    overlaps: list[str] = []

    def writer(tag: str, hold: float) -> threading.Thread:
        def change(library: Library) -> Library:
            if inside:
                overlaps.append(f"{tag} inside {inside}")
            inside.append(tag)
            time.sleep(hold)
            inside.remove(tag)
            return replace(library, name="default")

        thread = threading.Thread(target=lambda: store.update_library("g", mdp, "default", change), daemon=True)
        thread.start()
        return thread

    lock = store.library_path("g", "default").with_name("default.h5.lock")
    with store.locked_library("g", "default") as path:
        waiting = writer("waiter", 0.2)  # blocks on the lock file we hold
        time.sleep(0.3)
        path.unlink()  # what `library remove` does, under the lock
        lock.unlink()
        newcomer = writer("newcomer", 0.6)  # creates a fresh lock file and takes it
        time.sleep(0.2)
    waiting.join(10)
    newcomer.join(10)
    assert overlaps == []


def _catch(errors: list[BaseException], call: object) -> None:
    try:
        call()  # type: ignore[operator]
    except IrlxError as exc:
        errors.append(exc)


@pytest.mark.parametrize("what", ["model", "demos"])
def test_simultaneous_creates_of_one_name_exactly_one_wins(store: Store, what: str) -> None:
    mdp = store.load_model("g")
    from irlx.demos import generate_demos

    demos = generate_demos(mdp, experts=1, demos=2, length=4, seed=0)
    for round_ in range(10):
        barrier = threading.Barrier(6)
        results: list[str] = []

        def create(i: int, name: str = f"n{round_}", barrier: threading.Barrier = barrier,
                   results: list[str] = results) -> None:
            barrier.wait()
            try:
                if what == "model":
                    store.save_model(name, gridworld(5, n_features=5, seed=i))
                else:
                    store.save_demos(name, replace(demos, params={"i": i}), mdp_name="g")
                results.append(f"ok {i}")
            except ExistsError:
                results.append("exists")

        threads = [threading.Thread(target=create, args=(i,)) for i in range(6)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(30)
        winners = [r for r in results if r.startswith("ok")]
        assert len(winners) == 1 and results.count("exists") == 5, results
        stored = store.model_info(f"n{round_}")["fingerprint"] if what == "model" else None
        if what == "model":
            assert stored == gridworld(5, n_features=5, seed=int(winners[0].split()[1])).fingerprint


def _simultaneous_cli_imports(tmp_path: Path, rounds: int) -> None:
    import subprocess

    from tests.helpers_reliability import cli_command, cli_env

    root = tmp_path / "store"
    source = tmp_path / "m.npz"
    write_model_npz(source, gridworld(4, n_features=3, seed=0))
    for round_ in range(rounds):
        children = [subprocess.Popen(cli_command(["mdp", "import", f"n{round_}", source], root), env=cli_env(),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(3)]
        codes = [child.wait(120) for child in children]
        errors = [child.stderr.read() for child in children]  # type: ignore[union-attr]
        assert sorted(codes) == [0, 2, 2], errors
        assert sum("already exists" in e for e in errors) == 2


def test_simultaneous_cli_imports(tmp_path: Path) -> None:
    _simultaneous_cli_imports(tmp_path, 1)


@pytest.mark.stress
def test_simultaneous_cli_imports_stress(tmp_path: Path) -> None:
    _simultaneous_cli_imports(tmp_path, 50)
