"""The projection step, the weight normalisation and the no-transfer baseline (docs/algorithm.md, sections 2 and 3)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irlx.hull import closest_point
from irlx.library import Library
from irlx.projection import Step, StrategyCounters, learn_from_scratch, normalise, project, projection_loop
from irlx.transfer import learn_strategies
from tests.helpers_learn import brute_force, dense_mu, experts, hull_vertices, random_inside, tiny_mdp

vectors = st.lists(st.floats(-10, 10, allow_nan=False), min_size=2, max_size=6)


@given(vectors)
def test_normalise_is_unit_l1_and_keeps_direction(w: list[float]) -> None:
    arr = np.array(w)
    w_hat = normalise(arr)
    if not np.any(arr):
        assert w_hat is None
        return
    assert w_hat is not None
    assert np.abs(w_hat).sum() == pytest.approx(1.0)
    np.testing.assert_allclose(w_hat * np.abs(arr).sum(), arr, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 6), st.integers(0, 2**32 - 1))
def test_project_is_the_closest_point_of_the_segment(k: int, seed: int) -> None:
    """Step 4 equals the hull QP (eq. 2) over the two end points, an independent solver."""
    rng = np.random.default_rng(seed)
    mu_bar, mu_new, mu_expert = rng.uniform(0, 10, size=(3, k))
    moved = project(mu_bar, mu_new, mu_expert)
    assert moved is not None
    expected = closest_point(np.vstack([mu_bar, mu_new]), mu_expert).mu
    np.testing.assert_allclose(moved, expected, atol=1e-6)


def test_project_stalls_on_a_zero_direction() -> None:
    mu = np.array([1.0, 2.0])
    assert project(mu, mu.copy(), np.array([3.0, 3.0])) is None


@pytest.mark.parametrize("seed", range(4))
def test_baseline_policies_are_optimal_exact_and_all_kept(seed: int) -> None:
    mdp = tiny_mdp(seed, states=5, actions=3, features=2)
    brute = brute_force(mdp)
    target = random_inside(hull_vertices(brute, np.random.default_rng(seed)), np.random.default_rng(seed + 1), 1)[0]
    kept, counters = learn_from_scratch(mdp, "s", target, tol=1e-3, max_iter=200, rng=np.random.default_rng(seed))
    assert counters.solves == counters.iterations == counters.policies_added == len(kept)
    assert counters.skipped_distance == counters.skipped_lp == counters.discarded == 0
    for new in kept:
        assert np.abs(new.weight).sum() == pytest.approx(1.0)
        assert new.weight @ new.mu == pytest.approx(brute.best_value(new.weight), abs=1e-8)
        np.testing.assert_allclose(new.mu, dense_mu(mdp, new.policy), atol=1e-10)
    assert counters.status == "matched"
    # the kept policies alone reach the expert: the baseline's mixture is over them only
    assert closest_point(np.array([p.mu for p in kept]), target).error <= 1e-3


def test_baseline_adds_exactly_max_iter_policies_when_it_never_matches() -> None:
    """The paper's Table I count: a strategy that does not converge adds ``max_iter`` policies."""
    mdp = tiny_mdp(3, states=5, actions=3, features=2)
    rng = np.random.default_rng(3)
    target = random_inside(hull_vertices(brute_force(mdp), rng), rng, 1)[0]
    # tol 0 inside the hull: projection approaches but never lands exactly, so it runs to the cap
    kept, counters = learn_from_scratch(mdp, "s", target, tol=0.0, max_iter=7, rng=np.random.default_rng(0))
    assert counters.status == "max_iter"
    assert len(kept) == counters.solves == counters.iterations == 7
    assert [p.iteration for p in kept] == list(range(7))


@pytest.mark.parametrize("seed", range(6))
def test_baseline_matches_points_inside_the_hull_to_tol(seed: int) -> None:
    """Without transfer, with enough iterations, every strategy inside the achievable hull is matched to tol.

    ``tol`` is 1e-3 with 500 iterations: projection's error shrinks roughly like 1/sqrt(i)
    in the worst case, and on these 5-state models it gets there in well under 500.
    """
    mdp = tiny_mdp(seed, states=5, actions=3, features=2)
    rng = np.random.default_rng(seed)
    targets = random_inside(hull_vertices(brute_force(mdp), rng), rng, 4)
    result = learn_strategies(mdp, experts([(f"s{i}", t) for i, t in enumerate(targets)]), Library.empty("b", mdp),
                              transfer=False, max_iter=500, tol=1e-3, seed=seed)
    for report in result.strategies:
        assert report.counters.status == "matched"
        assert report.point.error <= 1e-3
        # the baseline's mixture uses only the policies this strategy computed
        origins = {result.library.added_by[i] for i in report.point.policy_ids}
        assert origins == {report.key}
    assert len(result.library) == sum(r.counters.policies_added for r in result.strategies)


def _loop(step: Step, *, mu_bar: tuple[float, float] = (0.0, 0.0), done: int = 0, tol: float = 1e-3,
          max_iter: int = 5) -> tuple[StrategyCounters, list[tuple[int, float]]]:
    """``projection_loop`` towards ``mu_E = (1, 2)`` from ``mu_bar``, ``done`` iterations already counted."""
    counters = StrategyCounters(iterations=done)
    seen: list[tuple[int, float]] = []
    projection_loop(np.array(mu_bar), np.array([1.0, 2.0]), step, counters, key="s", tol=tol, max_iter=max_iter,
                    progress=lambda key, iteration, error: seen.append((iteration, error)))
    return counters, seen


def test_projection_loop_ends_matched_stalled_or_at_max_iter_counting_the_start() -> None:
    """Steps 2 to 5 around any step: the baseline's and the transfer's loop (docs/algorithm.md, sections 3-4)."""
    target = np.array([1.0, 2.0])
    asked: list[np.ndarray] = []

    def to_expert(w_hat: np.ndarray, iteration: int, mu_bar: np.ndarray) -> np.ndarray:
        asked.append(w_hat)
        return target.copy()

    counters, seen = _loop(to_expert)
    assert counters.status == "matched" and counters.iterations == 1
    np.testing.assert_allclose(asked[0], target / 3.0)  # the step sees w_hat = (mu_E - mu_bar) / ||.||_1
    assert seen == [(1, 0.0)]
    # no direction left, or a weight that does not change: stalled, after the iteration that found it
    assert _loop(lambda w_hat, i, mu_bar: None)[0].status == "stalled"
    counters, _ = _loop(lambda w_hat, i, mu_bar: mu_bar)
    assert counters.status == "stalled" and counters.iterations == 1
    # a step that halves the distance never matches at tol 0: max_iter iterations in all, the start's included
    halve = lambda w_hat, i, mu_bar: (mu_bar + target) / 2  # noqa: E731
    counters, seen = _loop(halve, tol=0.0, max_iter=5, done=1)
    assert counters.status == "max_iter" and counters.iterations == 5
    assert [i for i, _ in seen] == [1, 2, 3, 4]
    np.testing.assert_allclose([e for _, e in seen], np.linalg.norm(target) / 2.0 ** np.arange(1, 5))
    # already within tol: matched without calling the step
    counters, seen = _loop(lambda *args: pytest.fail("no step is needed"), mu_bar=(1.0, 2.0005))
    assert counters.status == "matched" and counters.iterations == 0 and seen == []
    # the last iteration's move reaching tol counts as matched
    counters, _ = _loop(halve, tol=np.linalg.norm(target) / 4 + 1e-12, max_iter=2)
    assert counters.status == "matched" and counters.iterations == 2
