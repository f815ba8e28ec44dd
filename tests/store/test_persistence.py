"""The library on disk across processes: it grows, keeps what it had, is reused, and relearning is free."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from irlx.envs.gridworld import gridworld
from irlx.planning import optimal_policy
from irlx.store import Store
from tests.helpers_learn import mu_arg, run_cli

SIZE = 15


@pytest.fixture(scope="module")
def expert_mus() -> list[np.ndarray]:
    """Six expert strategies inside the achievable hull: mixtures of optimal policies of random weights."""
    mdp = gridworld(SIZE, seed=3)
    rng = np.random.default_rng(4)
    vertices = np.array([optimal_policy(mdp, w / np.abs(w).sum()).mu for w in rng.uniform(-1, 1, size=(8, 5))])
    return list(rng.dirichlet(np.ones(len(vertices)), size=6) @ vertices)


def learn(store: Path, mus: list[np.ndarray], library: str = "default") -> dict:
    args = ["learn", "g", "--library", library, "--max-iter", "30", "--json"]
    for mu in mus:
        args += ["--mu", mu_arg(mu)]
    return json.loads(run_cli(args, store).stdout)


def total(report: dict, key: str) -> int:
    return sum(s[key] for s in report["strategies"])


def test_library_persists_grows_and_is_reused(tmp_path: Path, expert_mus: list[np.ndarray]) -> None:
    store = tmp_path / "store"
    Store.open(store).save_model("g", gridworld(SIZE, seed=3))
    first_batch, second_batch = expert_mus[:3], expert_mus[3:]

    first = learn(store, first_batch)
    assert first["policies"] == total(first, "policies_added") == len(first["added_ids"]) > 0
    before = Store.open(store).load_library("g")

    second = learn(store, second_batch)  # a new process: it reads what the first one left
    after = Store.open(store).load_library("g")
    assert len(after) == len(before) + total(second, "policies_added")
    assert second["added_ids"] == list(range(len(before), len(after)))
    # earlier policies are untouched, byte for byte
    for field in ("policies", "weights", "mu", "values", "epsilon", "added_at"):
        assert getattr(after, field)[: len(before)].tobytes() == getattr(before, field).tobytes(), field
    assert after.added_by[: len(before)] == before.added_by
    assert {s.key.name for s in after.strategies} == {s["name"] for s in first["strategies"] + second["strategies"]}

    # reuse: the same second batch learned into an empty library needs more solves
    fresh = learn(store, second_batch, library="fresh")
    assert total(second, "solves") < total(fresh, "solves")

    # relearning everything already learned: nothing added, no solve, the file unchanged
    stored_bytes = Store.open(store).library_path("g", "default").read_bytes()
    again = learn(store, first_batch + second_batch)
    assert again["added_ids"] == [] and again["policies"] == len(after)
    assert total(again, "solves") == total(again, "policies_added") == total(again, "iterations") == 0
    assert Store.open(store).library_path("g", "default").read_bytes() == stored_bytes
    # and the errors reported are those of the stored mixtures
    by_name = {s["name"]: s["error"] for s in first["strategies"] + second["strategies"]}
    for s in again["strategies"]:
        assert s["error"] <= by_name[s["name"]] + 1e-9
