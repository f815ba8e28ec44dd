"""Lemma 1's certified discard and the optimal-policy search, against brute force.

Algorithm 1 keeps a newly solved policy only if it is epsilon-better than the warm start
``pi_init`` (Lemma 1, eq. 4): ``w^T mu* >= w^T mu_init + epsilon``. irlx decides this with
``optimal_policy_above(mdp, w, floor, start=...)``, which may return None, without finishing
the solve, once an upper bound on the optimal value falls below ``floor``. A wrong None
would drop a policy the paper keeps; a wrong Solution would store a policy that is not
optimal. Both are checked here against the brute force of ``tests/conftest.py``: every
deterministic policy of a tiny random MDP evaluated by a dense solve, sharing no code with
``irlx.planning``.

A floor closer to the optimum than ``MARGIN`` (relative to the value scale) may go either
way, as long as the answer stays sound: None only below the floor, a Solution only optimal.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irlx.hull import epsilon_better_possible
from irlx.model import MDP
from irlx.planning import evaluate, optimal_policy, optimal_policy_above
from tests.conftest import BruteForce, brute_force, dense_occupancy, dense_state_values, random_mdp, unit_l1

#: Floors this close to the optimum (times the value scale ``max|R| / (1 - gamma)``) are not asserted on.
MARGIN = 1e-6
#: Agreement of values with the brute force (times the value scale): the solver's tolerance is 1e-8.
VALUE_TOL = 1e-9

models = st.fixed_dictionaries({
    "seed": st.integers(0, 2**31 - 1),
    "n_states": st.integers(1, 5),
    "n_actions": st.integers(1, 3),
    "n_features": st.integers(1, 4),
    "gamma": st.sampled_from([0.3, 0.9, 0.99]),
    "sparsity": st.sampled_from([0.0, 0.5, 0.9]),
})


def _case(params: dict) -> tuple[MDP, np.ndarray, BruteForce, float, np.random.Generator]:
    """A tiny MDP, a unit-L1 weight, its brute force, the value scale and a generator for starts."""
    mdp = random_mdp(**params)
    rng = np.random.default_rng(params["seed"] + 1)
    w = unit_l1(rng.uniform(-1.0, 1.0, size=mdp.n_features) + 1e-12)
    scale = float(np.max(np.abs(mdp.features @ w))) / (1.0 - mdp.gamma) + 1e-300
    return mdp, w, brute_force(mdp, w), scale, rng


def _assert_optimal(mdp: MDP, w: np.ndarray, brute: BruteForce, scale: float, solution) -> None:
    """The solution's policy is optimal in every state, and its value and mu are its exact ones."""
    tol = VALUE_TOL * scale
    assert solution.value == pytest.approx(brute.best_value, abs=tol)
    np.testing.assert_allclose(dense_state_values(mdp, solution.policy, w), brute.best_state_values, atol=tol)
    np.testing.assert_allclose(solution.mu, mdp.features.T @ dense_occupancy(mdp, solution.policy),
                               atol=VALUE_TOL * np.max(mdp.features) / (1.0 - mdp.gamma))
    assert solution.value == pytest.approx(float(w @ solution.mu), abs=tol)


def _starts(mdp: MDP, brute: BruteForce, rng: np.random.Generator) -> dict[str, object]:
    """Warm starts: none, a random policy (bare and evaluated), the worst policy and an optimal one."""
    random_policy = rng.integers(mdp.n_actions, size=mdp.n_states)
    return {
        "cold": None,
        "random": random_policy,
        "random-evaluation": evaluate(mdp, random_policy),
        "worst": brute.policies[int(np.argmin(brute.values))],
        "optimal": brute.policies[int(np.argmax(brute.values))],
    }


@settings(max_examples=120, deadline=None)
@given(models)
def test_optimal_policy_is_the_brute_force_optimum_from_any_start(params: dict) -> None:
    mdp, w, brute, scale, rng = _case(params)
    for name, start in _starts(mdp, brute, rng).items():
        solution = optimal_policy(mdp, w, start=start)
        _assert_optimal(mdp, w, brute, scale, solution)
        assert solution.policy.dtype.kind == "i", name


@settings(max_examples=120, deadline=None)
@given(models, st.sampled_from([1e-5, 1e-3, 0.1, 1.0, 10.0]))
def test_a_floor_below_the_optimum_is_never_a_discard(params: dict, below: float) -> None:
    mdp, w, brute, scale, rng = _case(params)
    floor = brute.best_value - below * scale
    for name, start in _starts(mdp, brute, rng).items():
        solution = optimal_policy_above(mdp, w, floor, start=start)
        assert solution is not None, (name, floor, brute.best_value)
        _assert_optimal(mdp, w, brute, scale, solution)


@settings(max_examples=120, deadline=None)
@given(models, st.sampled_from([1e-5, 1e-3, 0.1, 1.0, 10.0]))
def test_a_floor_above_the_optimum_is_a_certified_discard(params: dict, above: float) -> None:
    mdp, w, brute, scale, rng = _case(params)
    floor = brute.best_value + above * scale
    for name, start in _starts(mdp, brute, rng).items():
        assert optimal_policy_above(mdp, w, floor, start=start) is None, (name, floor, brute.best_value)


@settings(max_examples=150, deadline=None)
@given(models, st.floats(-2.0, 2.0))
def test_lemma_1_as_algorithm_1_asks_it(params: dict, gap: float) -> None:
    """``floor = V(pi_init) + epsilon`` from a random ``pi_init``: None exactly when no policy is epsilon-better."""
    mdp, w, brute, scale, rng = _case(params)
    init = rng.integers(mdp.n_actions, size=mdp.n_states)
    init_value = float(dense_state_values(mdp, init, w) @ mdp.alpha)
    # epsilon spans both sides of the true gain V* - V(init), up to twice the value scale either way
    epsilon = (brute.best_value - init_value) + gap * scale
    solution = optimal_policy_above(mdp, w, init_value + epsilon, start=evaluate(mdp, init))
    epsilon_better_exists = bool(np.any(brute.values >= init_value + epsilon))
    if solution is None:
        assert brute.best_value < init_value + epsilon + MARGIN * scale * 1e-3  # sound: never a false discard
    else:
        _assert_optimal(mdp, w, brute, scale, solution)
    if abs(gap) > MARGIN:
        assert (solution is not None and solution.value >= init_value + epsilon) == epsilon_better_exists


@pytest.mark.parametrize("seed", range(40))
def test_duplicated_actions_tie_to_the_lowest_index_even_under_a_floor(seed: int) -> None:
    # Action 2 is action 0 again, bit for bit: wherever 0 is optimal, so is 2, and 0 must win.
    base = random_mdp(seed, n_states=5, n_actions=2, n_features=3)
    P = base.transitions.toarray().reshape(2, 5, 5)
    mdp = MDP.from_arrays(np.concatenate([P, P[:1]]), base.features, base.alpha, base.gamma)
    w = unit_l1(np.random.default_rng(seed).uniform(-1, 1, size=3))
    brute = brute_force(mdp, w)
    scale = float(np.max(np.abs(mdp.features @ w))) / (1.0 - mdp.gamma)
    for start in (None, np.full(5, 2), evaluate(mdp, np.full(5, 2))):
        cold = optimal_policy(mdp, w, start=start)
        kept = optimal_policy_above(mdp, w, brute.best_value - 0.5 * scale, start=start)
        assert kept is not None
        for solution in (cold, kept):
            _assert_optimal(mdp, w, brute, scale, solution)
            assert not np.any(solution.policy == 2)


@settings(max_examples=120, deadline=None)
@given(models, st.floats(-2.0, 2.0))
def test_the_searchs_upper_bound_is_never_below_the_optimum(params: dict, gap: float) -> None:
    """``optimal_policy_above(..., upper=)`` reports a bound on ``max_pi w^T mu_pi`` whatever the floor."""
    mdp, w, brute, scale, rng = _case(params)
    for name, start in _starts(mdp, brute, rng).items():
        proved: list[float] = []
        optimal_policy_above(mdp, w, brute.best_value + gap * scale, start=start, upper=proved)
        assert len(proved) == 1 and proved[0] >= brute.best_value - VALUE_TOL * scale, name


def test_bounds_carried_to_other_weights_never_rule_out_an_epsilon_better_policy() -> None:
    """Every search's bound is kept (UpperBounds) and used at later weights by epsilon_better_policy: each
    carried bound is at least the brute-force optimum there, and no question it rules out has an epsilon-better
    policy; the bounds rule some out (the test would pass vacuously otherwise)."""
    from irlx.learners.working import UpperBounds, epsilon_better_policy
    from irlx.projection import StrategyCounters
    from tests.learners_reference import all_mus

    ruled = 0
    for seed in range(12):
        mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=3, gamma=0.9)
        every = all_mus(mdp)
        upper = 1.0 / (1.0 - mdp.gamma)
        rng = np.random.default_rng(seed)
        stored = [unit_l1(rng.uniform(-1.0, 1.0, size=3)) for _ in range(2)]
        solutions = [optimal_policy(mdp, w) for w in stored]
        mus, weights = np.array([s.mu for s in solutions]), np.array(stored)
        bounds = UpperBounds()
        w = unit_l1(rng.uniform(-1.0, 1.0, size=3))
        for _ in range(40):  # a slowly moving weight, as MWAL's
            w = unit_l1(w + rng.normal(scale=0.05, size=3))
            if bounds.values:
                assert bounds.best(w, upper) >= (every @ w).max() - 1e-9
            epsilon = float(rng.choice([0.01, 0.1, 0.5]))
            counters = StrategyCounters()
            init, found = epsilon_better_policy(mdp, mus, weights, w, epsilon=epsilon,
                                                start=lambda i, m=mdp, s=solutions: evaluate(m, s[i].policy),
                                                counters=counters, bounds=bounds)
            better = (every @ w).max() >= mus[init] @ w + epsilon
            if counters.skipped_lp or counters.skipped_distance or counters.discarded:
                assert found is None and not better
            if counters.skipped_lp and epsilon_better_possible(w, mus[init], weights, mus, epsilon, upper):
                ruled += 1  # ruled out by a carried bound where the stored rows alone could not
            if found is not None:
                assert better
    assert ruled > 0
