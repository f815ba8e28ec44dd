"""Soft experts: the stochastic-policy sampler against exact transition laws (scipy.stats) and exact
soft feature expectations (Monte-Carlo), and ``irlx demo generate --temperature`` through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats
from typer.testing import CliRunner

from irlx.cli import app
from irlx.demos import generate_demos
from irlx.errors import ModelError
from irlx.planning.soft import soft_solve
from irlx.sampling import discounts, sample_stochastic
from irlx.store import Store
from tests.conftest import dense_transitions, random_mdp, unit_l1

runner = CliRunner()


def _soft_mu_dense(mdp, theta: np.ndarray) -> np.ndarray:
    """mu of the soft policy by a dense solve of its occupancy (the policy from irlx's soft solve)."""
    pi = soft_solve(mdp, theta).policy
    P_pi = np.einsum("sa,ast->st", pi, dense_transitions(mdp))
    return mdp.features.T @ np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.alpha)


@pytest.mark.parametrize("seed", [0, 1])
def test_each_step_follows_the_policys_transition_law(seed: int) -> None:
    """Successor counts from every state against sum_a pi(a|s) P(s'|s,a), by a chi-square test per state."""
    mdp = random_mdp(seed, n_states=4, n_actions=3, n_features=2)
    pi = np.random.default_rng(seed).dirichlet(np.ones(3), size=4)
    pi[0] = [0.0, 1.0, 0.0]  # a zero-probability action is never taken
    traj = sample_stochastic(mdp, pi, 3000, 20, np.random.default_rng(seed))
    law = np.einsum("sa,ast->st", pi, dense_transitions(mdp))
    for s in range(4):
        before = traj[:, :-1] == s
        counts = np.bincount(traj[:, 1:][before], minlength=4)
        expected = law[s] * counts.sum()
        support = expected > 0
        assert counts[~support].sum() == 0
        if support.sum() > 1:
            assert stats.chisquare(counts[support], expected[support]).pvalue > 1e-4


@pytest.mark.parametrize("seed", [0, 1])
def test_discounted_feature_sums_estimate_the_soft_experts_mu(seed: int) -> None:
    mdp = random_mdp(seed, n_states=6, n_actions=3, n_features=3, gamma=0.8)
    theta = np.random.default_rng(seed).uniform(-2.0, 2.0, size=3)
    traj = sample_stochastic(mdp, soft_solve(mdp, theta).policy, 6000, 150, np.random.default_rng(seed))
    returns = np.einsum("t,itk->ik", discounts(mdp.gamma, 150), mdp.features[traj])
    se = returns.std(axis=0, ddof=1) / np.sqrt(returns.shape[0])
    assert np.all(np.abs(returns.mean(axis=0) - _soft_mu_dense(mdp, theta)) <= 4.0 * se + 1e-12)


def test_a_policy_that_is_not_a_distribution_is_refused() -> None:
    mdp = random_mdp(0, n_states=4, n_actions=3, n_features=2)
    with pytest.raises(ModelError, match="sum to 1"):
        sample_stochastic(mdp, np.full((4, 3), 0.5), 5, 5, np.random.default_rng(0))
    with pytest.raises(ModelError, match="non-negative"):
        sample_stochastic(mdp, np.ones((4, 2)), 5, 5, np.random.default_rng(0))


def test_soft_experts_sample_the_soft_policy_of_unit_weight_over_temperature() -> None:
    mdp = random_mdp(3, n_states=6, n_actions=3, n_features=3, gamma=0.8)
    demo_set = generate_demos(mdp, experts=2, demos=4000, length=120, seed=5, temperature=0.5)
    assert demo_set.params["temperature"] == 0.5
    for j, label in enumerate(demo_set.labels):
        theta = unit_l1(demo_set.expert_weights[j]) / 0.5
        returns = np.einsum("t,itk->ik", discounts(mdp.gamma, 120), mdp.features[demo_set.strategy_trajectories(label)])
        se = returns.std(axis=0, ddof=1) / np.sqrt(returns.shape[0])
        assert np.all(np.abs(returns.mean(axis=0) - _soft_mu_dense(mdp, theta)) <= 4.0 * se + 1e-12)
    # the same seed without a temperature: the same weights, deterministic experts, other trajectories
    hard = generate_demos(mdp, experts=2, demos=4000, length=120, seed=5)
    np.testing.assert_array_equal(hard.expert_weights, demo_set.expert_weights)
    assert "temperature" not in hard.params


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    store = tmp_path / "store"
    result = runner.invoke(app, ["mdp", "create", "gridworld", "g", "--size", "5", "--seed", "2",
                                 "--store", str(store)])
    assert result.exit_code == 0, result.output
    return store


def test_demo_generate_temperature_through_the_cli(grid: Path) -> None:
    result = runner.invoke(app, ["demo", "generate", "g", "soft", "--experts", "2", "--demos", "10", "--length", "20",
                                 "--temperature", "0.25", "--store", str(grid)])
    assert result.exit_code == 0, result.output
    shown = runner.invoke(app, ["demo", "show", "soft", "--json", "--store", str(grid)])
    assert shown.exit_code == 0 and len(json.loads(shown.stdout)["strategies"]) == 2
    demo_set, _ = Store(grid).load_demos("soft")
    assert demo_set.params["temperature"] == 0.25


@pytest.mark.parametrize(("value", "extra"), [("0", []), ("-1", []), ("nan", []), ("0", ["--hole-experts"]),
                                               ("inf", ["--hole-experts"])])
def test_a_bad_temperature_is_one_line_exit_2_and_writes_nothing(grid: Path, value: str, extra: list[str]) -> None:
    before = {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()}
    result = runner.invoke(app, ["demo", "generate", "g", "soft", "--temperature", value, *extra, "--store", str(grid)])
    assert result.exit_code == 2, (result.output, result.exception)
    assert len(result.stderr.strip().splitlines()) == 1 and "--temperature" in result.stderr
    assert {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()} == before
