"""The clustering targets of docs/clustering.md, on the full-size models (slow: `make test-all`)."""

from __future__ import annotations

import numpy as np
import pytest

from irlx.clustering import EMSettings, choose_strategies, cluster_demonstrations
from irlx.clustering.partitions import adjusted_rand_index
from irlx.demos import feature_expert_demos
from irlx.envs.gridworld import gridworld
from irlx.envs.minigolf import field_of
from irlx.envs.minigolf.experts import absorbing_model, generate_hole_demos
from irlx.library import Expert, Library, StrategyKey
from irlx.model import MDP
from irlx.planning import feature_expectations, optimal_policy
from irlx.sampling import empirical_feature_expectations
from irlx.streams import root
from irlx.transfer import learn_strategies

pytestmark = pytest.mark.slow


# every grid seed docs/clustering.md reports (model seed = demo seed = EM seed)
@pytest.mark.parametrize("seed", range(10))
def test_grid_world_four_feature_experts(seed: int) -> None:
    mdp = gridworld(25, n_features=4, seed=seed)
    source = feature_expert_demos(mdp, demos=25, length=60, seed=seed)
    trajectories, truth = source.trajectories, source.strategy
    fit = cluster_demonstrations(mdp, trajectories, Library.empty("x", mdp), strategies=4,
                                 settings=EMSettings(seed=root(seed)))
    assert adjusted_rand_index(truth, fit.assignment) >= 0.9
    choice = choose_strategies(mdp, trajectories, Library.empty("x", mdp), settings=EMSettings(seed=root(seed)))
    assert choice.chosen.n_strategies == 4
    assert adjusted_rand_index(truth, choice.chosen.assignment) >= 0.9


def _learned_errors(mdp: MDP, trajectories: np.ndarray, labels: np.ndarray) -> dict[int, float]:
    experts = [Expert(StrategyKey("t", str(c)), empirical_feature_expectations(mdp, trajectories[labels == c]))
               for c in np.unique(labels)]
    outcome = learn_strategies(mdp, experts, Library.empty("x", mdp), seed=0)
    return {int(r.key.name): r.point.error for r in outcome.strategies}


def test_minigolf_hole_experts_pooled(paper_golf: MDP) -> None:
    demos = generate_hole_demos(paper_golf, seed=0)
    fit = cluster_demonstrations(paper_golf, demos.trajectories, Library.empty("x", paper_golf), strategies=5,
                                 settings=EMSettings(seed=root(1)))
    assert adjusted_rand_index(demos.strategy, fit.assignment) >= 0.9
    # each cluster against the hole expert most of its trajectories came from
    hole_of = {c: int(np.bincount(demos.strategy[fit.assignment == c]).argmax()) for c in np.unique(fit.assignment)}
    clustered = _learned_errors(paper_golf, demos.trajectories, fit.assignment)
    labelled = _learned_errors(paper_golf, demos.trajectories, demos.strategy)
    assert demos.expert_weights is not None
    for c, hole in hole_of.items():
        # the noise floor: how far the hole expert's own demonstrations are from its exact mu
        policy_mu = feature_expectations(paper_golf, _expert_policy(paper_golf, demos.expert_weights[hole]))
        floor = float(np.linalg.norm(empirical_feature_expectations(
            paper_golf, demos.trajectories[demos.strategy == hole]) - policy_mu))
        assert abs(clustered[c] - labelled[hole]) <= floor


def _expert_policy(mdp: MDP, weight: np.ndarray) -> np.ndarray:
    """The hole expert's policy: optimal where its field says its experts plan (a sunk ball absorbing or not)."""
    field = field_of(mdp)
    planner = absorbing_model(mdp, field) if field.sunk_ball == "absorbing" else mdp
    return optimal_policy(planner, weight / np.abs(weight).sum()).policy
