"""MWAL (Syed & Schapire 2007) with and without transfer, against brute force over every deterministic policy.

Three things are checked independently of irlx's solvers: each round's stored best response
is optimal for the folded multiplicative weight that Syed's recursion gives (the recursion is
recomputed here from the stored iterates); the run's game bounds bracket the LP optimum
``e* = min ||mu - mu_E||_inf`` of the direct occupancy LP, within the regret bound (plus
epsilon under transfer); and a best response through the library is epsilon-optimal.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from irlx.learners import Settings, WorkingLibrary, epsilon_better_policy
from irlx.learners.mwal import game, regret
from irlx.library import Library, StrategyKey
from irlx.planning import evaluate
from irlx.projection import StrategyCounters
from irlx.transfer import learn_strategies
from tests.conftest import random_mdp
from tests.helpers_learn import experts
from tests.learners_reference import all_mus, direct_lp, seeded_library

KEY = StrategyKey("test", "expert")


def _expert(mdp, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 1.0 / (1.0 - mdp.gamma), size=mdp.n_features)


@pytest.mark.parametrize("seed", range(4))
def test_each_round_is_syeds_recursion_and_an_exact_best_response(seed: int) -> None:
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=3, gamma=0.8)
    mus = all_mus(mdp)
    mu_expert = _expert(mdp, seed)
    T = 30
    outcome = learn_strategies(mdp, experts({"e": mu_expert}), Library.empty("l", mdp), learner="mwal",
                               transfer=False, max_iter=T, seed=seed)
    library = outcome.library
    assert len(library) == T  # the baseline stores every best response
    k, gamma = mdp.n_features, mdp.gamma
    beta = 1.0 / (1.0 + math.sqrt(2.0 * math.log(2 * k) / T))
    W = np.ones(2 * k)
    for t in range(T):
        shares = W / W.sum()
        folded = shares[:k] - shares[k:]
        if t > 0:  # round 1's folded weight is 0: any policy is a best response
            np.testing.assert_allclose(library.weights[t], folded / np.abs(folded).sum(), atol=1e-12)
            assert folded @ library.mu[t] >= (mus @ folded).max() - 1e-9
        x = np.concatenate([library.mu[t] - mu_expert, mu_expert - library.mu[t]])
        W = W * beta ** (((1.0 - gamma) * x + 2.0) / 4.0)
    result = outcome.strategies[0]
    np.testing.assert_allclose(result.uniform.mu, library.mu.mean(axis=0), atol=1e-12)
    assert result.uniform.error == pytest.approx(np.abs(library.mu.mean(axis=0) - mu_expert).max())
    # the re-match of the same iterates (LPAL's master LP over them) is never worse than Syed's mixture
    assert result.point.error <= result.uniform.error + 1e-12


def _run(mdp, work: WorkingLibrary, mu_expert: np.ndarray, *, T: int, epsilon: float, transfer: bool, seed: int):
    settings = Settings(epsilon, T, 0.0, np.random.default_rng(seed))
    return game(mdp, work, KEY, mu_expert, settings, transfer=transfer)


@pytest.mark.parametrize("T", [20, 200])
@pytest.mark.parametrize("seed", range(4))
def test_the_game_value_approaches_the_lp_within_the_regret_bound(seed: int, T: int) -> None:
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=2, gamma=0.5)
    mu_expert = _expert(mdp, seed)
    optimum = direct_lp(mdp, mu_expert)
    run, bounds = _run(mdp, WorkingLibrary(Library.empty("l", mdp)), mu_expert, T=T, epsilon=0.1, transfer=False,
                       seed=seed)
    assert bounds.lower - 1e-9 <= optimum <= bounds.uniform_error + 1e-9
    assert bounds.uniform_error - bounds.lower <= bounds.regret_bound + 1e-12
    assert bounds.regret_bound == pytest.approx(4.0 * regret(T, mdp.n_features) / (1.0 - mdp.gamma))
    assert run.uniform.error == bounds.uniform_error


@pytest.mark.parametrize("epsilon", [0.02, 0.3])
@pytest.mark.parametrize("seed", range(4))
def test_with_transfer_the_bound_loosens_by_epsilon_only(seed: int, epsilon: float) -> None:
    """Best responses through the library are epsilon-optimal: the bracket holds with epsilon added."""
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=2, gamma=0.5)
    rng = np.random.default_rng(50 + seed)
    library = seeded_library(mdp, rng.uniform(-1.0, 1.0, size=(4, mdp.n_features)))
    mu_expert = _expert(mdp, seed)
    optimum = direct_lp(mdp, mu_expert)
    work = WorkingLibrary(library)
    run, bounds = _run(mdp, work, mu_expert, T=100, epsilon=epsilon, transfer=True, seed=seed)
    assert bounds.lower - 1e-9 <= optimum <= bounds.uniform_error + 1e-9
    assert bounds.uniform_error - bounds.lower <= bounds.regret_bound + 1e-12
    assert bounds.regret_bound == pytest.approx(4.0 * regret(100, 2) / (1.0 - mdp.gamma) + epsilon)
    assert run.counters.policies_added == len(work) - len(library)
    assert run.counters.policies_added < 100  # best responses repeat: the library answers most rounds


@pytest.mark.parametrize("epsilon", [0.01, 0.2, 1.0])
@pytest.mark.parametrize("seed", range(6))
def test_a_best_response_through_the_library_is_epsilon_optimal(seed: int, epsilon: float) -> None:
    """Whichever test ends the search, the policy returned is within epsilon of the brute-force optimum."""
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=3, gamma=0.9)
    mus = all_mus(mdp)
    rng = np.random.default_rng(seed)
    library = seeded_library(mdp, rng.uniform(-1.0, 1.0, size=(3, mdp.n_features)))
    radius = epsilon * (1.0 - mdp.gamma) / np.sqrt(mdp.n_features)  # eq. (10)'s
    near = [w + rng.normal(scale=scale * radius, size=w.shape) for w in library.weights for scale in (0.5, 2.0, 8.0)]
    for w_hat in [*rng.uniform(-1.0, 1.0, size=(10, mdp.n_features)), *near]:
        w_hat = w_hat / np.abs(w_hat).sum()
        init, found = epsilon_better_policy(mdp, library.mu, library.weights, w_hat, epsilon=epsilon,
                                            start=lambda i: evaluate(mdp, library.policies[i]),
                                            counters=StrategyCounters())
        mu = library.mu[init] if found is None else found.mu
        assert w_hat @ mu >= (mus @ w_hat).max() - epsilon


def test_mwal_with_transfer_reuses_the_library_and_stores_less() -> None:
    mdp = random_mdp(3, n_states=5, n_actions=3, n_features=3, gamma=0.9)
    targets = {f"e{i}": _expert(mdp, 10 + i) for i in range(3)}
    cold = learn_strategies(mdp, experts(targets), Library.empty("l", mdp), learner="mwal", transfer=False,
                            max_iter=40)
    warm = learn_strategies(mdp, experts(targets), Library.empty("l", mdp), learner="mwal", max_iter=40)
    assert len(cold.library) == 3 * 40
    assert len(warm.library) < len(cold.library)
    assert sum(s.counters.solves for s in warm.strategies) < sum(s.counters.solves for s in cold.strategies)
    for result in warm.strategies:
        assert result.point.error <= result.uniform.error + 1e-12  # the re-match is over the whole library
