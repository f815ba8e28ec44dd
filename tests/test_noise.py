"""The noise floor ``irlx match --rollouts`` prints: what a perfect learner's empirical error would be.

Checked by Monte-Carlo: a library holding each expert's own optimal policy *is* a perfect
learner, and its empirical errors over fresh demo sets and rollouts average to the floor.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from irlx import api
from irlx.demos import generate_demos
from irlx.envs.gridworld import gridworld
from irlx.sampling import sample_trajectories
from irlx.store import Store
from tests.helpers_experiments import library_of


def test_a_perfect_learners_mean_empirical_error_is_its_noise_floor(tmp_path: Path) -> None:
    store = Store.open(tmp_path / "store")
    mdp = gridworld(10, n_features=3, seed=4)
    store.save_model("g", mdp)
    experts = generate_demos(mdp, experts=2, demos=50, length=30, seed=0)
    library = store.save_library("g", library_of(mdp, experts.expert_weights, "perfect"))
    assert library.exists()
    policies = library_of(mdp, experts.expert_weights).policies
    errors, floors = [], []
    for seed in range(12):
        # fresh demonstrations of the same two experts, and fresh rollouts, each round
        rng = np.random.default_rng(100 + seed)
        trajectories = np.concatenate([sample_trajectories(mdp, p, 50, 30, rng) for p in policies])
        store.save_demos(f"d{seed}", replace(experts, trajectories=trajectories), mdp_name="g")
        _, results = api.match(store, "g", demos=f"d{seed}", library="perfect", rollouts=30, length=30, seed=seed)
        errors.append([r.empirical_error for r in results])
        floors.append([r.noise_floor for r in results])
    mean_error, mean_floor = np.mean(errors, axis=0), np.mean(floors, axis=0)
    # 12 errors per expert against the floor they estimate: within a quarter of it
    assert np.all(np.abs(mean_error - mean_floor) <= 0.25 * mean_floor), (mean_error, mean_floor)


def test_match_gives_no_floor_without_rollouts_or_samples(tmp_path: Path) -> None:
    store = Store.open(tmp_path / "store")
    mdp = gridworld(6, n_features=2, seed=1)
    store.save_model("g", mdp)
    demo_set = generate_demos(mdp, experts=2, demos=5, length=10, seed=1)
    store.save_demos("d", demo_set, mdp_name="g")
    store.save_library("g", library_of(mdp, demo_set.expert_weights))
    _, without = api.match(store, "g", demos="d", library="lib")
    assert all(r.noise_floor is None and r.empirical_error is None for r in without)
    mu = demo_set.feature_expectations(mdp)["expert-0"]
    _, sampled = api.match(store, "g", demos="d", mus=[list(mu + 0.01)], library="lib", rollouts=5, length=10)
    assert [r.noise_floor is None for r in sampled] == [False, False, True]  # a --mu strategy has no samples
    assert all(r.as_json()["noise_floor"] == r.noise_floor for r in sampled)
    assert sampled[0].noise_floor > 0


# ---- the one-sided nulls of the experiments' tables (demo noise, rollout noise) ------------------
GAMMA = 0.9


def fork() -> object:
    """A tee (state 0) whose action 0 leads to the absorbing state 1, action 1 to the absorbing state 2.

    An episode of policy ``a`` has the discounted features ``phi_0 + (sum_{1<=t<L} gamma^t) phi_{1+a}``:
    a mixture's mean over ``R`` episodes depends only on how many followed each policy, a binomial count,
    so ``E||mean - mu||`` is a finite sum.
    """
    from irlx.model import MDP

    P = np.zeros((2, 3, 3))
    P[0, 0, 1] = P[1, 0, 2] = 1.0
    P[:, 1, 1] = P[:, 2, 2] = 1.0
    phi = np.array([[0.5, 0.5], [1.0, 0.0], [0.0, 1.0]])
    return MDP.from_arrays(P, phi, np.array([1.0, 0.0, 0.0]), GAMMA)


def enumerated_noise(p: float, episodes: int, length: int) -> tuple[float, float, np.ndarray]:
    """``E||mean of `episodes` episodes - mu||`` of the mixture (p, 1 - p) of the fork's two policies, the
    distance's standard deviation, and mu."""
    from scipy import stats

    phi = np.array([[0.5, 0.5], [1.0, 0.0], [0.0, 1.0]])
    tail = sum(GAMMA ** t for t in range(1, length))
    sums = np.array([phi[0] + tail * phi[1], phi[0] + tail * phi[2]])  # an episode of each policy
    exact = np.array([phi[0] + GAMMA / (1 - GAMMA) * phi[1], phi[0] + GAMMA / (1 - GAMMA) * phi[2]])
    mu = p * exact[0] + (1 - p) * exact[1]
    counts = np.arange(episodes + 1)
    means = (counts[:, None] * sums[0] + (episodes - counts)[:, None] * sums[1]) / episodes
    pmf, distances = stats.binom.pmf(counts, episodes, p), np.linalg.norm(means - mu, axis=1)
    mean = float(pmf @ distances)
    return mean, float(np.sqrt(max(pmf @ distances ** 2 - mean ** 2, 0.0))), mu


@pytest.mark.parametrize(("p", "episodes", "length"), [(0.3, 10, 20), (0.5, 4, 8), (0.8, 25, 40)])
def test_sampling_noise_is_the_enumerated_mean_distance_to_the_exact_mu(p: float, episodes: int, length: int) -> None:
    """One-sided: ``E||mu_hat - mu||`` against exact ``mu`` (irlx's own evaluation), not against a second sample."""
    from irlx.noise import mixture_sampler, sampling_noise
    from irlx.planning import feature_expectations

    mdp = fork()
    policies = np.array([[0, 0, 0], [1, 0, 0]])
    mixture = np.array([p, 1 - p])
    expected, sd, mu = enumerated_noise(p, episodes, length)
    mu_irlx = mixture @ np.array([feature_expectations(mdp, policy) for policy in policies])
    np.testing.assert_allclose(mu_irlx, mu, atol=1e-8)  # the exact mu the experiments measure against
    draws = 4000
    sample = mixture_sampler(mdp, policies, mixture)
    got = sampling_noise(mdp, sample, mu_irlx, episodes=episodes, length=length, draws=draws,
                         rng=np.random.default_rng(3))
    # the Monte-Carlo mean of `draws` independent distances: within 4 of its standard errors
    assert abs(got - expected) <= 4 * sd / np.sqrt(draws), (got, expected, sd)


def test_sampling_noise_of_one_policy_is_its_truncation() -> None:
    """A deterministic episode: its noise is exactly what the L-step truncation leaves out, gamma^L/(1-gamma) phi."""
    from irlx.noise import mixture_sampler, sampling_noise

    mdp = fork()
    _, _, mu = enumerated_noise(1.0, 1, 12)
    got = sampling_noise(mdp, mixture_sampler(mdp, np.array([0, 0, 0]), np.ones(1)), mu, episodes=7, length=12,
                         draws=3, rng=np.random.default_rng(0))
    assert got == pytest.approx(GAMMA ** 12 / (1 - GAMMA), rel=1e-9)
    assert sampling_noise(mdp, mixture_sampler(mdp, np.array([0, 0, 0]), np.ones(1)), mu, episodes=7, length=12,
                          draws=0, rng=np.random.default_rng(0)) is None


def test_the_noise_of_mces_target_of_one_policy_is_its_rescaled_truncation() -> None:
    """The fork's feature rows sum to 1, so MCE's target rescales an L-step episode's features by 1 / (1 - gamma^L):
    its noise is the distance of that rescaled sum to the exact mu, in closed form."""
    from functools import partial

    from irlx.learners.mce import target
    from irlx.noise import mixture_sampler, sampling_noise

    mdp, length = fork(), 12
    _, _, mu = enumerated_noise(1.0, 1, length)
    phi = np.array([[0.5, 0.5], [1.0, 0.0]])
    episode = phi[0] + sum(GAMMA ** t for t in range(1, length)) * phi[1]
    expected = float(np.linalg.norm(mu - episode / (1.0 - GAMMA ** length)))
    got = sampling_noise(mdp, mixture_sampler(mdp, np.array([0, 0, 0]), np.ones(1)), mu, episodes=7, length=length,
                         draws=3, rng=np.random.default_rng(0), estimate=partial(target, mdp))
    assert got == pytest.approx(expected, rel=1e-9)
    assert expected < GAMMA ** length / (1 - GAMMA)  # less than the raw truncation's noise: the mass is restored
