"""The noise floor ``irlx match --rollouts`` prints: what a perfect learner's empirical error would be.

Checked by Monte-Carlo: a library holding each expert's own optimal policy *is* a perfect
learner, and its empirical errors over fresh demo sets and rollouts average to the floor.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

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
