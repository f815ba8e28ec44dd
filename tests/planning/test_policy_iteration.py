"""The exact solvers against a dense brute force over every deterministic policy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import irlx.planning.operator as operator_module
from irlx.envs.gridworld import gridworld
from irlx.model import MDP
from irlx.planning import (
    bellman_operator,
    build_operator,
    evaluate,
    feature_expectations,
    mixture_feature_expectations,
    occupancy,
    optimal_policy,
    optimal_policy_above,
    planning_cache,
    policy_iteration,
    policy_value,
)
from tests.conftest import (
    brute_force,
    dense_occupancy,
    dense_state_values,
    dense_transitions,
    random_mdp,
    unit_l1,
)

SEEDS = range(25)


def _weights(seed: int, k: int) -> np.ndarray:
    return unit_l1(np.random.default_rng(1000 + seed).uniform(-1.0, 1.0, size=k))


@pytest.mark.parametrize("seed", SEEDS)
def test_optimal_policy_attains_brute_force_optimum(seed: int) -> None:
    mdp = random_mdp(seed, gamma=[0.5, 0.9, 0.95][seed % 3])
    w = _weights(seed, mdp.n_features)
    brute = brute_force(mdp, w)
    sol = optimal_policy(mdp, w)
    assert sol.value == pytest.approx(brute.best_value, abs=1e-9)
    # optimal in every state, not only on average under alpha
    np.testing.assert_allclose(sol.state_mu @ w, brute.best_state_values, atol=1e-9)
    np.testing.assert_allclose(sol.mu, mdp.features.T @ dense_occupancy(mdp, sol.policy), atol=1e-12)
    assert sol.value == pytest.approx(float(sol.mu @ w), abs=1e-14)


@pytest.mark.parametrize("seed", SEEDS)
def test_optimal_policy_is_greedy_for_its_own_value(seed: int) -> None:
    mdp = random_mdp(seed, n_states=6, n_actions=4)
    w = _weights(seed, mdp.n_features)
    sol = optimal_policy(mdp, w)
    values = dense_state_values(mdp, sol.policy, w)
    q = mdp.features @ w + mdp.gamma * dense_transitions(mdp) @ values  # (M, N)
    chosen = q[sol.policy, np.arange(mdp.n_states)]
    assert np.all(chosen >= q.max(axis=0) - 1e-10)


@pytest.mark.parametrize("seed", range(10))
def test_exact_evaluation_matches_dense_solve(seed: int) -> None:
    mdp = random_mdp(seed, n_states=7, n_actions=3, n_features=2)
    policy = np.random.default_rng(seed).integers(mdp.n_actions, size=mdp.n_states)
    d = dense_occupancy(mdp, policy)
    np.testing.assert_allclose(occupancy(mdp, policy), d, atol=1e-12)
    np.testing.assert_allclose(feature_expectations(mdp, policy), mdp.features.T @ d, atol=1e-12)
    ev = evaluate(mdp, policy)
    for j in range(mdp.n_features):
        e = np.eye(mdp.n_features)[j]
        np.testing.assert_allclose(ev.state_mu[:, j], dense_state_values(mdp, policy, e), atol=1e-12)
    w = _weights(seed, mdp.n_features)
    assert policy_value(mdp, policy, w) == pytest.approx(float(mdp.alpha @ dense_state_values(mdp, policy, w)),
                                                          abs=1e-12)
    # occupancy mass is 1 / (1 - gamma) and mu lies in [0, 1 / (1 - gamma)]^k
    assert occupancy(mdp, policy).sum() == pytest.approx(1.0 / (1.0 - mdp.gamma))
    assert np.all(ev.mu >= 0) and np.all(ev.mu <= 1.0 / (1.0 - mdp.gamma) + 1e-12)


def test_mixture_feature_expectations_is_the_weighted_sum(tiny_mdp: MDP) -> None:
    mus = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0]])
    np.testing.assert_allclose(mixture_feature_expectations(mus, [0.25, 0.75]), [2.5, 2.0, 1.5])


@pytest.mark.parametrize("seed", SEEDS)
def test_warm_and_cold_starts_agree(seed: int) -> None:
    mdp = random_mdp(seed, n_states=8, n_actions=4)
    rng = np.random.default_rng(seed)
    w = _weights(seed, mdp.n_features)
    cold = optimal_policy(mdp, w)
    near = optimal_policy(mdp, unit_l1(w + rng.normal(0.0, 0.1, size=w.shape))).policy
    arbitrary = rng.integers(mdp.n_actions, size=mdp.n_states)
    for start in (near, arbitrary, evaluate(mdp, near), evaluate(mdp, arbitrary), cold.policy):
        warm = optimal_policy(mdp, w, start=start)
        assert warm.value == pytest.approx(cold.value, abs=1e-10)
        # random continuous weights make the optimum unique: the same policy
        np.testing.assert_array_equal(warm.policy, cold.policy)
        np.testing.assert_allclose(warm.mu, cold.mu, atol=1e-10)


def test_warm_start_from_the_optimum_takes_one_improvement(tiny_mdp: MDP) -> None:
    w = _weights(0, tiny_mdp.n_features)
    cold = optimal_policy(tiny_mdp, w)
    warm = optimal_policy(tiny_mdp, w, start=evaluate(tiny_mdp, cold.policy))
    assert warm.iterations == 1 and warm.sweeps == 0 and warm.started_from == "start"
    np.testing.assert_array_equal(warm.policy, cold.policy)


@pytest.mark.parametrize("seed", SEEDS)
def test_a_far_start_is_judged_by_the_dense_improvement_test(seed: int) -> None:
    """The search starts cold exactly when policy iteration would change more than FAR_START of the states.

    The fraction is computed here from dense arrays: ``V_pi`` by a dense solve, ``Q = R + gamma P V_pi``.
    """
    mdp = random_mdp(seed, n_states=8, n_actions=4)
    rng = np.random.default_rng(seed)
    w = _weights(seed, mdp.n_features)
    cold = optimal_policy(mdp, w)
    start = cold.policy.copy()  # the optimum with 0 to 4 states acting at random: near and far starts
    moved = rng.choice(mdp.n_states, size=seed % 5, replace=False)
    start[moved] = rng.integers(mdp.n_actions, size=moved.size)
    reward = mdp.features @ w
    q = reward[None, :] + mdp.gamma * dense_transitions(mdp) @ dense_state_values(mdp, start, w)
    noise = policy_iteration.NOISE_TOL * np.abs(reward).max() / (1.0 - mdp.gamma)
    changed = np.mean(q.max(axis=0) > q[start, np.arange(mdp.n_states)] + noise)
    warm = optimal_policy(mdp, w, start=evaluate(mdp, start))
    assert warm.started_from == ("far-start" if changed > policy_iteration.FAR_START else "start")
    np.testing.assert_array_equal(warm.policy, cold.policy)
    np.testing.assert_allclose(warm.mu, cold.mu, atol=1e-10)
    # Lemma 1's decision keeps the start whatever its distance: its bounds need iterates rising from below
    above = optimal_policy_above(mdp, w, cold.value - 1.0, start=evaluate(mdp, start))
    assert above is not None and above.started_from == "start"


def test_far_and_near_starts_both_occur_on_a_grid() -> None:
    """A nearby weight's optimum is near (kept), a random policy is far (dropped): the rule is not one-sided."""
    mdp = gridworld(20, seed=4)
    rng = np.random.default_rng(4)
    w = _weights(4, mdp.n_features)
    near = optimal_policy(mdp, unit_l1(w + rng.normal(0.0, 0.02, size=w.shape)))
    assert optimal_policy(mdp, w, start=near).started_from == "start"
    far = optimal_policy(mdp, w, start=rng.integers(mdp.n_actions, size=mdp.n_states))
    assert far.started_from == "far-start"
    assert optimal_policy(mdp, w).started_from == "cold"


def _identical_actions_mdp(n_states: int = 5, n_actions: int = 4) -> MDP:
    base = random_mdp(3, n_states=n_states, n_actions=1)
    P = np.repeat(dense_transitions(base), n_actions, axis=0)
    return MDP.from_arrays(P, base.features, base.alpha, base.gamma)


@pytest.mark.parametrize("start", [None, "last", "mixed"])
def test_ties_break_to_the_lowest_action(start: str | None) -> None:
    mdp = _identical_actions_mdp()
    w = _weights(7, mdp.n_features)
    if start == "last":
        initial = np.full(mdp.n_states, mdp.n_actions - 1)
    elif start == "mixed":
        initial = np.arange(mdp.n_states) % mdp.n_actions
    else:
        initial = None
    sol = optimal_policy(mdp, w, start=initial)
    np.testing.assert_array_equal(sol.policy, np.zeros(mdp.n_states, dtype=np.int64))


def test_zero_reward_gives_the_all_zero_policy(tiny_mdp: MDP) -> None:
    sol = optimal_policy(tiny_mdp, np.zeros(tiny_mdp.n_features))
    np.testing.assert_array_equal(sol.policy, 0)
    assert sol.value == 0.0


def test_bad_arguments_are_refused(tiny_mdp: MDP) -> None:
    from irlx.errors import ModelError

    with pytest.raises(ModelError, match="entries"):
        optimal_policy(tiny_mdp, np.ones(tiny_mdp.n_features + 1))
    with pytest.raises(ModelError, match="finite"):
        optimal_policy(tiny_mdp, np.full(tiny_mdp.n_features, np.nan))
    with pytest.raises(ModelError, match="actions must lie"):
        evaluate(tiny_mdp, np.full(tiny_mdp.n_states, tiny_mdp.n_actions))
    with pytest.raises(ModelError, match="one action per state"):
        evaluate(tiny_mdp, np.zeros(tiny_mdp.n_states + 1, dtype=int))
    with pytest.raises(ValueError, match="tol"):
        optimal_policy(tiny_mdp, np.ones(tiny_mdp.n_features), tol=0.0)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_states=st.integers(1, 5),
    n_actions=st.integers(1, 3),
    n_features=st.integers(1, 3),
    gamma=st.floats(0.05, 0.97),
    sparsity=st.floats(0.0, 0.9),
    warm=st.booleans(),
)
def test_value_optimality_hypothesis(
    seed: int, n_states: int, n_actions: int, n_features: int, gamma: float, sparsity: float, warm: bool
) -> None:
    mdp = random_mdp(seed, n_states=n_states, n_actions=n_actions, n_features=n_features, gamma=gamma,
                     sparsity=sparsity)
    w = np.random.default_rng(seed).uniform(-1.0, 1.0, size=n_features)
    if np.abs(w).sum() > 0:
        w = unit_l1(w)
    start = np.random.default_rng(seed + 1).integers(n_actions, size=n_states) if warm else None
    sol = optimal_policy(mdp, w, start=start)
    brute = brute_force(mdp, w)
    assert sol.value >= brute.best_value - 1e-9
    np.testing.assert_allclose(sol.state_mu @ w, brute.best_state_values, atol=1e-9)


def _slippery_mdp(seed: int, *, n_states: int = 6, n_actions: int = 3, slip: float = 0.4) -> MDP:
    """Each action reaches its own target with ``1 - slip``; the slip goes to the same states whatever the action."""
    rng = np.random.default_rng(seed)
    noise = rng.random((n_states, n_states)) * (rng.random((n_states, n_states)) < 0.6)
    noise[np.arange(n_states), rng.integers(n_states, size=n_states)] += 0.1
    noise /= noise.sum(axis=1, keepdims=True)
    P = np.repeat(slip * noise[None], n_actions, axis=0)
    targets = rng.integers(n_states, size=(n_actions, n_states))
    a_idx, s_idx = np.meshgrid(np.arange(n_actions), np.arange(n_states), indexing="ij")
    P[a_idx, s_idx, targets] += 1.0 - slip
    alpha = rng.random(n_states) + 0.05
    return MDP.from_arrays(P, rng.random((n_states, 3)), alpha / alpha.sum(), [0.5, 0.9, 0.95][seed % 3])


def _dense_q(mdp: MDP, reward: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``Q = R + gamma P V`` (M x N) densely, then self-loop-eliminated: ``(Q - gamma p_ss V) / (1 - gamma p_ss)``."""
    P = dense_transitions(mdp)
    self_loop = P[:, np.arange(mdp.n_states), np.arange(mdp.n_states)]
    q = reward + mdp.gamma * P @ values
    return (q - mdp.gamma * self_loop * values) / (1.0 - mdp.gamma * self_loop)


@pytest.mark.parametrize("seed", range(12))
def test_factored_backup_is_the_dense_backup(seed: int) -> None:
    # the common-successor factoring (forced on, and chosen by itself where slips are shared) and the plain
    # stacked backup give the same Q as a dense computation, on models with and without common successors
    for mdp in (_slippery_mdp(seed), random_mdp(seed, n_states=6, n_actions=4, sparsity=0.2)):
        rng = np.random.default_rng(seed)
        reward, values = mdp.features @ _weights(seed, mdp.n_features), rng.uniform(-3.0, 3.0, mdp.n_states)
        expected = _dense_q(mdp, reward, values)
        for op in (build_operator(mdp, factor=True), build_operator(mdp, factor=False), bellman_operator(mdp)):
            for passed in (None, reward):  # the factored form's one-pass route when R itself is given
                q = op.backup(op.reward_base(reward), values, reward=passed).reshape(mdp.n_actions, mdp.n_states)
                np.testing.assert_allclose(q, expected, rtol=1e-13, atol=1e-13)
        assert build_operator(mdp, factor=True).common is not None
    # where slips are shared by many actions the factoring pays, and is chosen by itself
    assert bellman_operator(_slippery_mdp(seed, n_states=40, n_actions=8)).common is not None


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("pad", [True, False])
def test_policy_backup_is_the_dense_policy_backup(seed: int, pad: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    # a policy's own backup, as the sweeps apply it (factored: R + common part, scaled, plus its specific rows,
    # padded to one width or not), is the dense self-loop-eliminated Q at the policy's actions; repeated, it is
    # the same map applied repeatedly
    monkeypatch.setattr(operator_module, "PAD_MAX_FRACTION", 1e9 if pad else -1.0)
    for mdp in (_slippery_mdp(seed), random_mdp(seed, n_states=6, n_actions=4, sparsity=0.2)):
        rng = np.random.default_rng(seed)
        reward, values = mdp.features @ _weights(seed, mdp.n_features), rng.uniform(-3.0, 3.0, mdp.n_states)
        policy = rng.integers(mdp.n_actions, size=mdp.n_states)
        states = np.arange(mdp.n_states)
        once = _dense_q(mdp, reward, values)[policy, states]
        thrice = values
        for _ in range(3):
            thrice = _dense_q(mdp, reward, thrice)[policy, states]
        for op in (build_operator(mdp, factor=True), build_operator(mdp, factor=False)):
            backup = op.policy_backup(policy, reward, op.reward_base(reward))
            np.testing.assert_allclose(backup.apply(values, np.empty_like(values)), once, rtol=1e-13, atol=1e-13)
            swept = op.evaluate_partially(policy, reward, op.reward_base(reward), values, 3)
            np.testing.assert_allclose(swept, thrice, rtol=1e-12, atol=1e-12)
        factored = build_operator(mdp, factor=True)
        assert factored.policy_backup(policy, reward, factored.reward_base(reward)).common is not None
        assert (factored.specific_width is not None) == pad
        # the padded part's full backup is the dense one too
        q = factored.backup(factored.reward_base(reward), values).reshape(mdp.n_actions, mdp.n_states)
        np.testing.assert_allclose(q, _dense_q(mdp, reward, values), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", range(12))
def test_slippery_models_attain_the_brute_force_optimum(seed: int) -> None:
    mdp = _slippery_mdp(seed)
    planning_cache(mdp).put("operator", build_operator(mdp, factor=True))  # the factored backup
    w = _weights(seed, mdp.n_features)
    brute = brute_force(mdp, w)
    sol = optimal_policy(mdp, w)
    np.testing.assert_allclose(sol.state_mu @ w, brute.best_state_values, atol=1e-9)
    np.testing.assert_allclose(sol.mu, mdp.features.T @ dense_occupancy(mdp, sol.policy), atol=1e-12)


def test_state_mu_is_solved_on_demand_and_exact(tiny_mdp: MDP) -> None:
    sol = optimal_policy(tiny_mdp, _weights(1, tiny_mdp.n_features))
    for j in range(tiny_mdp.n_features):
        np.testing.assert_allclose(sol.state_mu[:, j], dense_state_values(tiny_mdp, sol.policy, np.eye(3)[j]),
                                   atol=1e-12)
    assert sol.state_mu is sol.state_mu  # solved once
    ev = sol.evaluation()
    np.testing.assert_array_equal(ev.mu, sol.mu)
    np.testing.assert_allclose(tiny_mdp.alpha @ ev.state_mu, sol.mu, atol=1e-12)
