"""Algorithm 1 (docs/algorithm.md, section 4) on brute-forced tiny MDPs and on a reduced grid world."""

from __future__ import annotations

import numpy as np
import pytest

from irlx.demos import generate_demos
from irlx.envs.gridworld import gridworld
from irlx.library import Library
from irlx.transfer import LearnOutcome, learn_strategies
from tests.helpers_learn import brute_force, dense_mu, experts, hull_vertices, random_inside, tiny_mdp

TINY = [  # (seed, states, actions, features)
    (0, 5, 3, 2),
    (1, 5, 3, 2),
    (2, 6, 2, 2),
    (3, 5, 3, 3),
    (4, 6, 2, 3),
    (5, 4, 3, 2),
]


def check_counters(result: LearnOutcome, *, transfer: bool) -> None:
    """The accounting of docs/algorithm.md, section 4: each iteration a solve or a skip, a solve kept or discarded."""
    for report in result.strategies:
        c = report.counters
        assert c.solves == c.policies_added + c.discarded, report.key.name
        if transfer:
            assert c.iterations == c.solves + c.skipped_distance + c.skipped_lp, report.key.name
        else:
            assert c.iterations == c.solves == c.policies_added, report.key.name
            assert c.skipped_distance == c.skipped_lp == c.discarded == 0
    assert len(result.added_ids) == sum(r.counters.policies_added for r in result.strategies)


def check_library_exact(library: Library, brute) -> None:
    """Each stored policy is optimal for its stored weight, and its stored mu and value are exact."""
    assert len(library) > 0
    for policy, w, mu, value in zip(library.policies, library.weights, library.mu, library.values, strict=True):
        assert np.abs(w).sum() == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(mu, dense_mu_of(library, policy, brute), atol=1e-10)
        assert w @ mu == pytest.approx(brute.best_value(w), abs=1e-8)
        assert value == pytest.approx(w @ mu, abs=1e-12)


def dense_mu_of(library: Library, policy: np.ndarray, brute) -> np.ndarray:
    row = np.flatnonzero((brute.policies == policy).all(axis=1))
    assert row.size == 1
    return brute.mus[row[0]]


@pytest.mark.parametrize(("seed", "states", "actions", "features"), TINY)
@pytest.mark.parametrize("epsilon", [0.05, 0.5])
def test_transfer_on_tiny_models(seed: int, states: int, actions: int, features: int, epsilon: float) -> None:
    mdp = tiny_mdp(seed, states=states, actions=actions, features=features)
    brute = brute_force(mdp)
    rng = np.random.default_rng(seed)
    targets = random_inside(hull_vertices(brute, rng), rng, 5)
    strategies = experts((f"s{i}", t) for i, t in enumerate(targets))
    tol = 1e-3
    result = learn_strategies(mdp, strategies, Library.empty("t", mdp), epsilon=epsilon, max_iter=200, tol=tol,
                              seed=seed)
    lib = result.library
    check_library_exact(lib, brute)
    check_counters(result, transfer=True)
    for policy, mu in zip(lib.policies, lib.mu, strict=True):
        np.testing.assert_allclose(mu, dense_mu(mdp, policy), atol=1e-10)
    # epsilon-better library: each policy, when added, beat every earlier one at its own weight by epsilon
    # (pi_init is the best earlier one at that weight, eq. 3, and Lemma 1 demands epsilon over it)
    for i in range(1, len(lib)):
        gain = lib.weights[i] @ lib.mu[i] - (lib.mu[:i] @ lib.weights[i]).max()
        assert gain >= epsilon - 1e-9, (i, gain)
    # each strategy inside the hull is matched to within about epsilon sqrt(k): a policy is refused only
    # when no stored one can be bettered by epsilon, so the hull misses the truth by at most that much
    bound = epsilon * np.sqrt(features) + tol
    for report in result.strategies:
        assert report.point.error <= bound, (report.key.name, report.point.error, bound)
        assert report.counters.status in {"matched", "stalled", "max_iter"}
    # the strategies were recorded with their mixtures
    assert {s.key.name for s in lib.strategies} == {key.name for key, _ in strategies}


@pytest.mark.parametrize(("seed", "states", "actions", "features"), TINY[:3])
def test_relearning_is_free_and_relearn_flag_learns_again(seed: int, states: int, actions: int, features: int) -> None:
    mdp = tiny_mdp(seed, states=states, actions=actions, features=features)
    rng = np.random.default_rng(seed)
    targets = random_inside(hull_vertices(brute_force(mdp), rng), rng, 3)
    strategies = experts((f"s{i}", t) for i, t in enumerate(targets))
    first = learn_strategies(mdp, strategies, Library.empty("t", mdp), epsilon=0.1, max_iter=100)
    again = learn_strategies(mdp, strategies, first.library, epsilon=0.1, max_iter=100)
    assert again.added_ids == [] and len(again.library) == len(first.library)
    for report, before in zip(again.strategies, first.strategies, strict=True):
        assert report.counters.status == "reused"
        assert report.counters.solves == report.counters.iterations == 0
        assert report.point.error == pytest.approx(before.point.error, abs=1e-9)
    forced = learn_strategies(mdp, strategies, first.library, epsilon=0.1, max_iter=100, relearn=True)
    assert all(r.counters.status != "reused" for r in forced.strategies)
    check_counters(forced, transfer=True)


def test_a_strategy_already_in_the_hull_needs_no_solve() -> None:
    """Step 1: the hull QP warm start matches a strategy the library already covers, with zero solves."""
    mdp = tiny_mdp(0, states=5, actions=3, features=2)
    rng = np.random.default_rng(0)
    targets = random_inside(hull_vertices(brute_force(mdp), rng), rng, 3)
    first = learn_strategies(mdp, experts([("a", targets[0]), ("b", targets[1])]), Library.empty("t", mdp),
                             epsilon=0.1, max_iter=200, tol=1e-3)
    inside = first.library.mu[: len(first.library)].mean(axis=0)  # a point of the library's own hull
    second = learn_strategies(mdp, experts([("c", inside)]), first.library, epsilon=0.1, max_iter=200, tol=1e-3)
    c = second.strategies[0].counters
    assert (c.iterations, c.solves, c.policies_added, c.status) == (0, 0, 0, "matched")
    assert second.strategies[0].point.error <= 1e-3


# ---- the grid world, 10 experts ---------------------------------------------------------------
@pytest.fixture(scope="module")
def grid_runs() -> dict[str, LearnOutcome]:
    mdp = gridworld(30, seed=1)
    demos = generate_demos(mdp, experts=10, demos=30, length=125, seed=2)
    strategies = experts(demos.feature_expectations(mdp))
    runs = {}
    for label, transfer in (("transfer", True), ("baseline", False)):
        runs[label] = learn_strategies(mdp, strategies, Library.empty(label, mdp), epsilon=0.1, transfer=transfer,
                                       max_iter=30, tol=1e-3, seed=0)
    return runs


def test_grid_transfer_stores_fewer_policies_and_runs_fewer_solves(grid_runs: dict[str, LearnOutcome]) -> None:
    transfer, baseline = grid_runs["transfer"], grid_runs["baseline"]
    solves = {k: sum(r.counters.solves for r in run.strategies) for k, run in grid_runs.items()}
    assert len(transfer.library) < len(baseline.library)
    assert solves["transfer"] < solves["baseline"]
    assert len(baseline.library) == solves["baseline"]  # no transfer keeps every solve
    assert len(transfer.strategies) == len(baseline.strategies) == 10


def test_grid_counters_add_up(grid_runs: dict[str, LearnOutcome]) -> None:
    check_counters(grid_runs["transfer"], transfer=True)
    check_counters(grid_runs["baseline"], transfer=False)
    run = grid_runs["transfer"]
    total = {key: sum(getattr(r.counters, key) for r in run.strategies)
             for key in ("iterations", "solves", "skipped_distance", "skipped_lp", "discarded", "policies_added")}
    assert total["solves"] == total["policies_added"] + total["discarded"]
    assert total["iterations"] == total["solves"] + total["skipped_distance"] + total["skipped_lp"]
    assert total["policies_added"] == len(run.library) == len(run.added_ids)


@pytest.fixture(scope="module")
def full_grid_runs() -> dict[str, LearnOutcome]:
    """The paper's 100 x 100 grid world, 10 experts of 100 demonstrations of 125 steps (about 2 minutes)."""
    mdp = gridworld(100, seed=0)
    demos = generate_demos(mdp, experts=10, demos=100, length=125, seed=0)
    strategies = experts(demos.feature_expectations(mdp))
    return {
        "transfer": learn_strategies(mdp, strategies, Library.empty("t", mdp), epsilon=0.1, max_iter=50, seed=0),
        "baseline": learn_strategies(mdp, strategies, Library.empty("b", mdp), transfer=False, max_iter=50, seed=0),
    }


@pytest.mark.slow
def test_full_grid_world_transfer_stores_fewer_policies(full_grid_runs: dict[str, LearnOutcome]) -> None:
    check_counters(full_grid_runs["transfer"], transfer=True)
    check_counters(full_grid_runs["baseline"], transfer=False)
    assert len(full_grid_runs["transfer"].library) < len(full_grid_runs["baseline"].library)


@pytest.mark.slow
def test_full_grid_world_transfer_runs_fewer_solves(full_grid_runs: dict[str, LearnOutcome]) -> None:
    solves = {k: sum(r.counters.solves for r in run.strategies) for k, run in full_grid_runs.items()}
    assert solves["transfer"] < solves["baseline"]
