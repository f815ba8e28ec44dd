"""Learners writing one library at once lose nothing: the store's locked read-modify-write.

A learner that finishes inside another (a deterministic interleaving through the Python
API), and four ``irlx learn`` processes at once.

Each writer learns its own strategies (a demo CSV with its own labels). Afterwards the
library holds every policy each writer reported adding (``added_ids`` of ``--json``,
checked by the stored origin and by each policy's exact ``mu``) and every strategy of
every writer. Readers (``irlx library show --json`` and ``irlx match``) run in a loop
during the writes and must always see a consistent library, or before the first write a
clean "no library" refusal.
"""

from __future__ import annotations

import json
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

from irlx import api
from irlx.demos import generate_demos
from irlx.envs.gridworld import gridworld
from irlx.planning import optimal_policy
from irlx.store import Store
from tests.helpers_reliability import check_library, cli_command, cli_env

WRITERS = 4


def expert_mus(mdp, seed: int, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    vertices = np.array([optimal_policy(mdp, w / np.abs(w).sum()).mu for w in rng.uniform(-1, 1, size=(6, 5))])
    return list(rng.dirichlet(np.ones(len(vertices)), size=n) @ vertices)


def check_library_holds(library, mdp, reports: list[dict]) -> None:
    """Every policy each learner reported adding is stored, from its strategies, optimal for its weight."""
    claimed = [i for report in reports for i in report["added_ids"]]
    assert sorted(claimed) == list(range(len(library)))  # disjoint, and nothing else in the library
    for report in reports:
        names = {s["name"] for s in report["strategies"]}
        for i in report["added_ids"]:
            assert library.added_by[i].name in names
            w = library.weights[i]
            assert w @ library.mu[i] >= optimal_policy(mdp, w).value - 1e-8
    assert {s.key.name for s in library.strategies} == {s["name"] for r in reports for s in r["strategies"]}


def _write_csv(path: Path, writer: int, mdp_seed_model: object) -> list[str]:
    """A demo CSV of two experts labelled ``w<writer>-e<j>``; returns the labels."""
    demos = generate_demos(mdp_seed_model, experts=2, demos=8, length=30, seed=100 + writer)  # type: ignore[arg-type]
    labels = [f"w{writer}-e{j}" for j in range(len(demos.labels))]
    lines = ["strategy,episode,t,state"]
    for episode, (trajectory, strategy) in enumerate(zip(demos.trajectories, demos.strategy, strict=True)):
        for t, state in enumerate(trajectory[trajectory >= 0]):
            lines.append(f"{labels[strategy]},{episode},{t},{state}")
    path.write_text("\n".join(lines) + "\n")
    return labels


def _consistent_show(document: dict[str, object]) -> int:
    policies = document["policies"]
    assert isinstance(policies, list)
    assert [p["id"] for p in policies] == list(range(len(policies)))
    for p in policies:
        assert len(p["mu"]) == 5 and all(np.isfinite(p["mu"]))
    for s in document["strategies"]:  # type: ignore[union-attr]
        assert all(0 <= i < len(policies) for i in s["policy_ids"])
        assert len(s["policy_ids"]) == len(s["lambda"])
    return len(policies)


def _reader(root: Path, stop: threading.Event, seen: list[tuple[str, int]], problems: list[str]) -> None:
    """Read in a loop until ``stop``: each read is consistent, or a clean 'no library' before the first write."""
    while not stop.is_set():
        for args in (["library", "show", "g", "--json"], ["match", "g", "--mu", "2,2,2,2,2", "--json"]):
            done = subprocess.run(cli_command(args, root), env=cli_env(), capture_output=True, text=True,
                                  timeout=120, check=False)
            if done.returncode == 2 and done.stderr.startswith("irlx: error: no library 'default'"):
                if any(size for _, size in seen):
                    problems.append(f"library vanished after it existed: {done.stderr!r}")
                seen.append((args[0], 0))
                continue
            if done.returncode != 0 or "Traceback" in done.stderr:
                problems.append(f"{args}: status {done.returncode}: {done.stderr!r}")
                continue
            try:
                document = json.loads(done.stdout)
                if args[0] == "library":
                    seen.append(("show", _consistent_show(document)))
                else:
                    strategy = document["strategies"][0]
                    assert abs(sum(strategy["lambda"]) - 1) < 1e-6
                    seen.append(("match", len(strategy["policy_ids"])))
            except (AssertionError, ValueError, KeyError, IndexError, TypeError) as exc:
                problems.append(f"{args}: inconsistent output ({exc!r}): {done.stdout[:200]!r}")


def _run_writers(tmp_path: Path, size: int) -> None:
    root = tmp_path / "store"
    store = Store.open(root)
    mdp = gridworld(size, n_features=5, seed=4)
    store.save_model("g", mdp)
    files, labels = [], []
    for writer in range(WRITERS):
        path = tmp_path / f"writer{writer}.csv"
        labels.append(_write_csv(path, writer, mdp))
        files.append(path)
    stop, seen, problems = threading.Event(), [], []
    reader = threading.Thread(target=_reader, args=(root, stop, seen, problems))
    reader.start()
    try:
        children = [subprocess.Popen(cli_command(["learn", "g", str(path), "--json", "--seed", str(i)], root),
                                     env=cli_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                    for i, path in enumerate(files)]
        outputs = [child.communicate(timeout=300) for child in children]
    finally:
        stop.set()
        reader.join(timeout=300)
    for child, (_, stderr) in zip(children, outputs, strict=True):
        assert child.returncode == 0, stderr
    reports = [json.loads(stdout) for stdout, _ in outputs]
    assert not problems, problems
    assert seen, "the reader never ran"

    library = store.load_library("g", mdp=mdp)
    check_library(library, mdp, sample=len(library))  # every policy's mu is its exact feature expectation
    for i in range(len(library)):  # and every policy is optimal for its own weight
        weight = library.weights[i]
        assert weight @ library.mu[i] >= optimal_policy(mdp, weight).value - 1e-8
    claimed: list[int] = []
    for writer, report in enumerate(reports):
        ids = report["added_ids"]
        claimed += ids
        assert all(library.added_by[i].name in labels[writer] for i in ids), f"writer {writer}'s policies are missing"
        # the ids are those of the merge; the policies there are the ones this writer learned
        assert sum(s["policies_added"] for s in report["strategies"]) == len(ids)
    assert sorted(claimed) == list(range(len(library))), "a reported policy is missing or was stored twice"
    recorded = {s.key.name for s in library.strategies}
    assert recorded == {label for group in labels for label in group}
    # each merge saw the library as the merges before it left it: sizes grow by exactly what each added
    merges = sorted((min(r["added_ids"], default=r["policies"]), r["policies"], len(r["added_ids"])) for r in reports)
    assert all(first + added == total for first, total, added in merges)
    assert max(total for _, total, _ in merges) == len(library)


def test_four_writers_lose_nothing_and_readers_see_consistent_libraries(tmp_path: Path) -> None:
    _run_writers(tmp_path, size=30)


@pytest.mark.stress
def test_four_writers_on_a_larger_model(tmp_path: Path) -> None:
    _run_writers(tmp_path, size=60)


@pytest.mark.parametrize("transfer", [True, False])
def test_a_learner_that_finishes_inside_another_loses_nothing(tmp_path: Path, transfer: bool) -> None:
    """Deterministic interleaving: learner B runs and saves while learner A is mid-way through learning."""
    store = Store.open(tmp_path / "store")
    mdp = gridworld(12, seed=6)
    store.save_model("g", mdp)
    mu_a, mu_b = expert_mus(mdp, 3, 1)[0], expert_mus(mdp, 4, 1)[0]
    inner: list[api.LearnOutcome] = []

    def during_a(name: str, iteration: int, error: float) -> None:
        if not inner:
            inner.append(api.learn(store, "g", mus=[mu_b], max_iter=20, seed=1, transfer=transfer))

    outer = api.learn(store, "g", mus=[mu_a], max_iter=20, seed=0, transfer=transfer, progress=during_a)
    assert inner, "learner B never ran"
    b = inner[0]
    library = store.load_library("g", mdp=mdp)
    reports = [outcome.as_json() for outcome in (b, outer)]
    check_library_holds(library, mdp, reports)
    assert b.added_ids == list(range(len(b.added_ids)))  # B saved first
    assert outer.added_ids[0] == len(b.added_ids)  # A's policies were renumbered after B's
    # A's reported mixture is over the library as stored, and reproduces its reported point
    report = outer.strategies[0]
    np.testing.assert_allclose(report.point.mixture @ library.mu[report.point.policy_ids], report.point.mu,
                               atol=1e-12)
    recorded = library.strategy(report.key.qualified_name)
    assert recorded is not None
    np.testing.assert_array_equal(recorded.policy_ids, report.point.policy_ids)
    if not transfer:  # the baseline's mixture stays over A's own policies, wherever they landed
        assert set(report.point.policy_ids.tolist()) <= set(outer.added_ids)
