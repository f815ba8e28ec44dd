"""Two learners writing one library at once lose nothing (the locked read-modify-write of the store)."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from irlx import api
from irlx.envs.gridworld import gridworld
from irlx.planning import optimal_policy
from irlx.store import Store
from tests.helpers_learn import cli_command, cli_env, mu_arg

SIZE = 20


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


def test_two_cli_learners_at_once(tmp_path: Path) -> None:
    store = tmp_path / "store"
    mdp = gridworld(SIZE, seed=5)
    Store.open(store).save_model("g", mdp)
    batches = [expert_mus(mdp, 1, 2), expert_mus(mdp, 2, 2)]
    procs = []
    for seed, batch in enumerate(batches):
        args = ["learn", "g", "--max-iter", "40", "--seed", str(seed), "--json"]
        for mu in batch:
            args += ["--mu", mu_arg(mu)]
        procs.append(subprocess.Popen(cli_command(args, store), env=cli_env(), stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True))
    outputs = [proc.communicate(timeout=180) for proc in procs]
    for proc, (_, stderr) in zip(procs, outputs, strict=True):
        assert proc.returncode == 0, stderr
    reports = [json.loads(stdout) for stdout, _ in outputs]
    library = Store.open(store).load_library("g", mdp=mdp)
    check_library_holds(library, mdp, reports)
    assert len({s["name"] for r in reports for s in r["strategies"]}) == 4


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
