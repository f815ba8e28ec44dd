"""The mini-golf hole experts (Sec. IV-B) and the per-hole success counts of Fig. 5.

The paper's field model is built once and the experts chosen once (the folder's conftest), at a
modest cost (100 candidates played for 20 episodes each). Sink counts are checked against
an independent count: hole cells found from the cell centres, visits counted by hand on
trajectories sampled per component with ``sample_trajectories``.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from irlx.envs.minigolf import Field, cell_centers, field_of
from irlx.envs.minigolf.experts import (
    DEFAULT_MIN_SHARE,
    DEFAULT_MIN_SINKS,
    HoleExpert,
    _choose,
    absorbing_model,
    generate_hole_demos,
    hole_experts,
    hole_success_counts,
    sink_counts,
)
from irlx.errors import IrlxError, ModelError
from irlx.model import MDP
from irlx.planning import feature_expectations
from irlx.sampling import sample_mixture, sample_trajectories

EPISODES, SHOTS = 100, 50


def hole_states(field: Field) -> np.ndarray:
    """Each hole's cell: the cell whose centre is nearest the hole's centre (hole centres are cell centres)."""
    centres = cell_centers(field)
    return np.array([np.argmin(np.linalg.norm(centres - np.array(h.center), axis=1)) for h in field.holes])


def count_by_hand(field: Field, trajectories: np.ndarray) -> np.ndarray:
    cells = hole_states(field)
    return np.array([int(np.count_nonzero(trajectories == cell)) for cell in cells])


def test_five_distinct_experts_one_per_hole(experts: list[HoleExpert], field: Field) -> None:
    assert [e.hole for e in experts] == list(range(len(field.holes))) == list(range(5))
    policies = [e.policy for e in experts]
    for i in range(5):
        for j in range(i + 1, 5):
            assert not np.array_equal(policies[i], policies[j]), (i, j)


def test_each_expert_is_optimal_for_its_weight(experts: list[HoleExpert], mdp: MDP) -> None:
    for expert in experts:
        assert np.abs(expert.weight).sum() == pytest.approx(1.0)
        assert np.all(np.abs(expert.weight) <= 1.0)
        np.testing.assert_allclose(expert.mu, feature_expectations(mdp, expert.policy), atol=1e-8)
        assert expert.value == pytest.approx(float(expert.weight @ expert.mu), abs=1e-8)
        # its selection record meets the default minimum: a sink per episode, 90 % of them in its own hole
        assert expert.counts[expert.hole] >= DEFAULT_MIN_SINKS * 20
        assert expert.counts[expert.hole] >= DEFAULT_MIN_SHARE * expert.counts.sum()


def test_each_expert_sinks_in_its_own_hole_in_most_episodes(experts: list[HoleExpert], mdp: MDP,
                                                              field: Field) -> None:
    cells = hole_states(field)
    rng = np.random.default_rng(7)
    for expert in experts:
        trajectories = sample_trajectories(mdp, expert.policy, EPISODES, SHOTS, rng)
        sinking = int(np.count_nonzero((trajectories == cells[expert.hole]).any(axis=1)))
        assert sinking > EPISODES // 2, (expert.hole + 1, sinking)


def test_hole_cells_agree_with_an_independent_lookup(field: Field, mdp: MDP) -> None:
    cells = hole_states(field)
    assert len(set(cells.tolist())) == 5
    # a sunk ball is reset: from a hole cell every action leads onto the tee (alpha's support)
    tee = set(np.flatnonzero(mdp.alpha).tolist())
    for cell in cells:
        rows = mdp.transitions[np.arange(mdp.n_actions) * mdp.n_states + cell]
        assert set(rows.indices.tolist()) <= tee


def test_sink_counts_count_every_hole_cell_visit(field: Field, experts: list[HoleExpert], mdp: MDP) -> None:
    trajectories = sample_trajectories(mdp, experts[2].policy, 30, SHOTS, np.random.default_rng(3))
    np.testing.assert_array_equal(sink_counts(field, trajectories), count_by_hand(field, trajectories))
    made_up = np.full((2, 4), -1)
    made_up[0, :3] = hole_states(field)[[0, 0, 4]]
    np.testing.assert_array_equal(sink_counts(field, made_up), [2, 0, 0, 0, 1])


def test_success_counts_of_a_mixture_are_the_visits_of_its_episodes(field: Field, experts: list[HoleExpert],
                                                                     mdp: MDP) -> None:
    policies = np.array([e.policy for e in experts])
    mixture = np.array([0.4, 0.3, 0.0, 0.2, 0.1])
    counts = hole_success_counts(mdp, field, policies, mixture, 60, SHOTS, np.random.default_rng(11))
    trajectories, components = sample_mixture(mdp, policies, mixture, 60, SHOTS, np.random.default_rng(11))
    np.testing.assert_array_equal(counts, count_by_hand(field, trajectories))
    assert not np.any(components == 2)


def test_a_pure_mixture_plays_that_policy(field: Field, experts: list[HoleExpert], mdp: MDP) -> None:
    policies = np.array([e.policy for e in experts])
    for index in (0, 3):
        pure = np.eye(5)[index]
        mixed = hole_success_counts(mdp, field, policies, pure, 40, SHOTS, np.random.default_rng(5))
        alone = hole_success_counts(mdp, field, policies[index], np.ones(1), 40, SHOTS, np.random.default_rng(5))
        np.testing.assert_array_equal(mixed, alone)


def test_success_counts_match_per_component_rates(field: Field, experts: list[HoleExpert], mdp: MDP) -> None:
    """A mixture's sinks per episode are the mixture of its components' rates (sampled independently)."""
    policies = np.array([e.policy for e in experts])
    rng = np.random.default_rng(21)
    rates = np.array([count_by_hand(field, sample_trajectories(mdp, p, 200, SHOTS, rng)) / 200 for p in policies])
    mixture = np.array([0.1, 0.2, 0.3, 0.25, 0.15])
    episodes = 400
    counts = hole_success_counts(mdp, field, policies, mixture, episodes, SHOTS, rng)
    expected = episodes * mixture @ rates
    # per hole: a sum of `episodes` bounded counts, so a few standard errors of slack
    np.testing.assert_allclose(counts, expected, rtol=0.2, atol=15)


def test_success_counts_refuse_a_bad_mixture(field: Field, experts: list[HoleExpert], mdp: MDP) -> None:
    policies = np.array([e.policy for e in experts])
    with pytest.raises(ModelError):
        hole_success_counts(mdp, field, policies, np.array([0.5, 0.5]), 5, 5, np.random.default_rng(0))


def test_choose_breaks_ties_by_value_keeps_experts_distinct_and_skips_strays() -> None:
    counts = np.array([
        [9, 0, 0],  # plays hole 1
        [9, 0, 0],  # plays hole 1 too, higher value: the hole-1 expert
        [8, 1, 0],  # plays hole 1 and strays into hole 2 once: no hole-2 expert
        [0, 3, 0],  # plays hole 2
    ])
    values = np.array([1.0, 2.0, 3.0, 0.0])
    assert _choose(counts, values, 1, 0.9) == [1, 3, None]
    assert _choose(np.array([[5, 5]]), np.zeros(1), 1, 0.5) == [0, None]  # one candidate cannot serve two holes


def test_choose_applies_the_minimum_sinks_and_share() -> None:
    counts = np.array([[4, 0], [10, 2], [0, 6]])
    values = np.zeros(3)
    assert _choose(counts, values, 5, 0.9) == [None, 2]  # 4 is too few; 10 of 12 is below 90 %
    assert _choose(counts, values, 5, 0.8) == [1, 2]
    assert _choose(counts, values, 7, 0.8) == [1, None]
    assert _choose(np.zeros((2, 2), dtype=np.int64), np.zeros(2), 0, 0) == [None, None]  # never without a sink


def test_hole_experts_refuse_nonsense_budgets(mdp: MDP, field: Field) -> None:
    with pytest.raises(IrlxError, match="at least one"):
        hole_experts(mdp, field, candidates=0, rng=np.random.default_rng(0))
    with pytest.raises(IrlxError, match="min_share in"):
        hole_experts(mdp, field, min_share=1.5, rng=np.random.default_rng(0))


def test_an_unreachable_minimum_is_refused_naming_the_hole(mdp: MDP, field: Field) -> None:
    # No policy sinks 40 times in a 50-shot episode (a sunk ball needs a shot back from the tee).
    with pytest.raises(IrlxError) as info:
        hole_experts(mdp, field, candidates=6, episodes=2, length=SHOTS, rng=np.random.default_rng(1),
                     min_sinks=40, max_candidates=10)
    message = str(info.value)
    assert "\n" not in message and message.startswith("paper.toml: no hole expert meets the minimum")
    assert "among 10 random weights and each such hole's own" in message  # 6 then the 4 left under the cap
    for hole, spec in enumerate(field.holes, start=1):  # every hole named, with what it got
        assert re.search(rf"hole {hole} \({spec.name}\): (at best [0-9.]+ sinks per episode"
                         r" \([0-9]+% of that candidate's sinks\)|no candidate sinks there)", message), hole


def test_hole_demos_label_the_five_strategies(mdp: MDP) -> None:
    demo_set = generate_hole_demos(mdp, candidates=40, demos=6, length=30, selection_episodes=8, seed=3)
    assert demo_set.labels == ("hole-1", "hole-2", "hole-3", "hole-4", "hole-5")
    assert demo_set.trajectories.shape == (30, 30)
    np.testing.assert_array_equal(demo_set.strategy, np.repeat(np.arange(5), 6))
    assert demo_set.fingerprint == mdp.fingerprint
    assert demo_set.expert_weights.shape == (5, 13)
    # each strategy's demonstrations sink mostly in its own hole
    cells = hole_states(field_of(mdp))
    for index in range(5):
        own = demo_set.trajectories[demo_set.strategy == index] == cells[index]
        assert own.any(axis=1).sum() > 3, index


def test_the_paper_fields_features_are_plain_distances_over_their_maxima(field: Field, mdp: MDP) -> None:
    """Sec. IV-B: distances to each wall and hole, "scaled such that phi(s) <= 1"; no transform of the holes."""
    assert field.hole_scale is None and field.sunk_ball == "absorbing"
    centres = cell_centers(field)
    holes = np.linalg.norm(centres[:, None, :] - np.array([h.center for h in field.holes])[None], axis=2)
    np.testing.assert_allclose(mdp.features[:, len(field.walls):], holes / holes.max(axis=0), atol=1e-12)


def test_absorbing_experts_are_optimal_where_a_sunk_ball_stays(experts: list[HoleExpert], mdp: MDP,
                                                                field: Field) -> None:
    """Each expert is greedy for its own values in the model whose hole cells absorb, solved here by spsolve."""
    planner = absorbing_model(mdp, field)
    cells = hole_states(field)
    n = mdp.n_states
    for a in range(mdp.n_actions):  # hole rows loop, every other row is the model's
        rows = planner.action_matrix(a)
        np.testing.assert_array_equal(rows[cells].toarray(), np.eye(n)[cells])
        keep = np.setdiff1d(np.arange(n), cells)
        assert (rows[keep] != mdp.action_matrix(a)[keep]).nnz == 0
    for expert in experts:
        reward = mdp.features @ expert.weight
        p_pi = sp.vstack([planner.action_matrix(int(expert.policy[s]))[s] for s in range(n)]).tocsc()
        values = spla.spsolve(sp.identity(n, format="csc") - mdp.gamma * p_pi, reward)
        q = np.stack([reward + mdp.gamma * planner.action_matrix(a) @ values for a in range(mdp.n_actions)])
        assert np.all(q.max(axis=0) <= values + 1e-8), expert.hole


def test_absorbing_experts_mu_is_the_mean_of_demonstrations_drawn_with_resets(experts: list[HoleExpert],
                                                                             mdp: MDP) -> None:
    """The mu an expert is learned against is its own in the model the demonstrations come from (the resets)."""
    rng = np.random.default_rng(11)
    episodes = 400
    discount = mdp.gamma ** np.arange(SHOTS)
    tail = mdp.gamma**SHOTS / (1 - mdp.gamma)  # what 50 shots leave out of the discounted sum, at most
    for expert in experts:
        np.testing.assert_allclose(expert.mu, feature_expectations(mdp, expert.policy), atol=1e-8)
        trajectories = sample_trajectories(mdp, expert.policy, episodes, SHOTS, rng)
        sums = np.einsum("t,etk->ek", discount, mdp.features[trajectories])
        error = 5 * sums.std(axis=0) / np.sqrt(episodes) + tail
        assert np.all(np.abs(sums.mean(axis=0) - expert.mu) <= error), expert.hole


def test_a_hole_no_random_weight_serves_takes_its_own_weight(mdp: MDP, field: Field) -> None:
    """One random weight serves one hole at most; each other hole's "be in this hole" weight serves it."""
    found = hole_experts(mdp, field, candidates=1, episodes=10, length=SHOTS, rng=np.random.default_rng(3),
                         max_candidates=1)
    assert [e.hole for e in found] == list(range(5))
    own = [e for e in found if np.count_nonzero(e.weight) == 1]
    assert len(own) >= 4
    rng = np.random.default_rng(5)
    for expert in own:
        np.testing.assert_array_equal(expert.weight, -np.eye(13)[len(field.walls) + expert.hole])
        # it sinks in its own hole, about once per episode or more, and nowhere else, on fresh plays too
        visits = count_by_hand(field, sample_trajectories(mdp, expert.policy, 20, SHOTS, rng))
        assert visits[expert.hole] >= 20 and visits.sum() == visits[expert.hole], (expert.hole, visits)
