"""The fit memo of an experiment's unit: a run that borrows fits learns exactly what it learns without them."""

from __future__ import annotations

import numpy as np

from irlx.learners.soft import FitMemo, learn_soft
from irlx.library import Expert, Library, StrategyKey
from irlx.planning.soft import soft_solve
from tests.conftest import random_mdp


def experts(mdp) -> list[Expert]:
    rng = np.random.default_rng(5)
    return [Expert(StrategyKey("t", f"s{i}"), soft_solve(mdp, rng.uniform(-3.0, 3.0, mdp.n_features)).mu)
            for i in range(3)]


def fingerprint(outcome) -> list[tuple]:
    """Everything a record takes from a run but its CPU seconds."""
    rows = []
    for r in outcome.strategies:
        s = r.strategy
        rows.append((r.key.name, r.stored, r.start, r.iterations, r.evaluations, r.counters.status, r.counters.solves,
                     r.point.policy_ids.tolist(), r.point.mixture.tolist(), r.point.error,
                     None if s is None else (s.theta.tolist(), s.mu.tolist(), s.entropy, s.error, s.status)))
    return rows


def test_a_run_with_borrowed_fits_is_the_run_without_them_and_counts_their_cpu() -> None:
    mdp = random_mdp(4, n_states=6, n_actions=3, n_features=3)
    given = experts(mdp)
    memo = FitMemo()
    baseline = learn_soft(mdp, given, Library.empty("a", mdp), transfer=False, tol=1e-8, memo=memo)
    assert len(memo.entries) == 3  # one fit per strategy, each from 0
    made = sum(cost for _, cost in memo.entries.values())
    alone = learn_soft(mdp, given, Library.empty("b", mdp), transfer=True, epsilon=0.1, tol=1e-8)
    borrowed = learn_soft(mdp, given, Library.empty("c", mdp), transfer=True, epsilon=0.1, tol=1e-8, memo=memo)
    assert fingerprint(borrowed) == fingerprint(alone)
    assert fingerprint(learn_soft(mdp, given, Library.empty("d", mdp), transfer=False, tol=1e-8, memo=memo)) == \
        fingerprint(baseline)
    # the transfer run's first strategy starts from 0 on an empty library: its baseline's fit, lent with its CPU
    assert borrowed.strategies[0].start == "zero"
    lent = memo.entries[FitMemo.key(mdp, given[0].mu, None, 1e-8, 1e3, 500)][1]
    assert borrowed.cpu_seconds >= lent and borrowed.strategies[0].cpu_seconds >= lent
    assert made > 0.0
    # strategies learned again start from stored theta: those fits are their own, not the baseline's from 0
    again = learn_soft(mdp, given + given, Library.empty("e", mdp), transfer=True, tol=1e-8)
    assert {r.start for r in again.strategies} - {"zero"}
    assert fingerprint(learn_soft(mdp, given + given, Library.empty("f", mdp), transfer=True, tol=1e-8,
                                  memo=memo)) == fingerprint(again)


def test_a_fit_with_a_listener_is_made_not_borrowed() -> None:
    mdp = random_mdp(4, n_states=6, n_actions=3, n_features=3)
    given = experts(mdp)[:1]
    memo = FitMemo()
    learn_soft(mdp, given, Library.empty("a", mdp), transfer=False, tol=1e-8, memo=memo)
    heard: list[int] = []
    learn_soft(mdp, given, Library.empty("b", mdp), transfer=False, tol=1e-8, memo=memo,
               progress=lambda key, i, error: heard.append(i))
    assert heard and heard[0] == 1  # the listener heard the fit's own iterations
