"""Action elimination in the optimal-policy search (MacQueen's test), against brute force.

The search leaves out of its later full backups every action that a backup proves
suboptimal (docs/planning.md, "Action elimination"). A wrong proof would drop an optimal
action and could end the search on a policy that is not optimal, or decide Lemma 1 wrongly.
Here every restriction the search makes is checked against the optimal actions of the
brute force of ``tests/conftest.py`` (every deterministic policy of a tiny random MDP,
dense solves sharing no code with ``irlx.planning``), with the restriction forced at every
chance (``PRUNE_KEEP = 1``), and the answers are checked to be the brute force's.
"""

from __future__ import annotations

import numpy as np
import pytest

from irlx.planning import evaluate, optimal_policy, optimal_policy_above
from irlx.planning import policy_iteration as search
from irlx.planning.operator import BellmanOperator, build_operator
from tests.conftest import brute_force, dense_state_values, dense_transitions, random_mdp, unit_l1

#: Agreement of values with the brute force (times the value scale): the solver's tolerance is 1e-8.
VALUE_TOL = 1e-9


@pytest.fixture
def restrictions(monkeypatch: pytest.MonkeyPatch) -> list[np.ndarray]:
    """Every restriction the searches make, as the mask of stacked rows kept; forced whenever any action goes."""
    kept: list[np.ndarray] = []
    pruned = BellmanOperator.pruned

    def recording(self, base, mask, previous=None):
        kept.append(mask.copy())
        return pruned(self, base, mask, previous)

    monkeypatch.setattr(BellmanOperator, "pruned", recording)
    monkeypatch.setattr(search, "PRUNE_KEEP", 1.0 - 1e-12)
    return kept


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_no_restriction_drops_an_optimal_action_and_every_answer_is_the_brute_forces(
        gamma: float, restrictions: list[np.ndarray]) -> None:
    restricted = 0
    for seed in range(12):
        mdp = random_mdp(seed, n_states=5, n_actions=5, n_features=3, gamma=gamma, sparsity=0.5)
        rng = np.random.default_rng(seed)
        w = unit_l1(rng.uniform(-1.0, 1.0, size=3) + 1e-12)
        brute = brute_force(mdp, w)
        scale = float(np.max(np.abs(mdp.features @ w))) / (1.0 - gamma)
        q_star = mdp.features @ w + gamma * dense_transitions(mdp) @ brute.best_state_values  # (M, N)
        optimal = q_star >= brute.best_state_values[None, :] - 1e-12 * scale
        random_policy = rng.integers(mdp.n_actions, size=mdp.n_states)
        starts = [None, random_policy, evaluate(mdp, random_policy),
                  evaluate(mdp, brute.policies[int(np.argmin(brute.values))])]
        restrictions.clear()
        for start in starts:
            solution = optimal_policy(mdp, w, start=start)
            np.testing.assert_allclose(dense_state_values(mdp, solution.policy, w), brute.best_state_values,
                                       atol=VALUE_TOL * scale)
            for offset in (-0.05, -1e-4, 1e-4, 0.05):  # floors on both sides of the optimum: Lemma 1's decision
                floor = brute.best_value + offset * scale
                kept = optimal_policy_above(mdp, w, floor, start=start)
                assert (kept is not None) == (offset < 0), (seed, start, offset)
                if kept is not None:
                    assert kept.value == pytest.approx(brute.best_value, abs=VALUE_TOL * scale)
        for mask in restrictions:
            assert mask.reshape(mdp.n_actions, mdp.n_states)[optimal].all(), seed
            restricted += int(np.count_nonzero(~mask))
    assert restricted > 0  # the searches did restrict their backups (the test would pass vacuously otherwise)


def test_a_restricted_backup_is_the_full_backup_on_the_rows_kept_bit_for_bit() -> None:
    mdp = random_mdp(3, n_states=40, n_actions=5, n_features=3, sparsity=0.7)
    op = build_operator(mdp, factor=False)
    rng = np.random.default_rng(0)
    reward = mdp.features @ unit_l1(rng.uniform(-1.0, 1.0, size=3))
    base = op.reward_base(reward)
    values = rng.normal(size=mdp.n_states)
    full = op.backup(base, values)
    first = rng.random(full.size) < 0.5
    second = first & (rng.random(full.size) < 0.5)
    pruned = op.pruned(base, first)
    again = op.pruned(base, second, pruned)  # a restriction of a restriction
    for mask, restriction in ((first, pruned), (second, again)):
        q = restriction.backup(values, np.empty_like(full))
        assert np.array_equal(q[mask], full[mask])
        assert np.all(np.isneginf(q[~mask]))
