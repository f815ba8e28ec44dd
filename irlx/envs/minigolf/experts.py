"""The mini-golf experts (Sec. IV-B; docs/algorithm.md) and per-hole success counts.

The expert computes optimal policies for random weights, plays each for a number of
episodes, and keeps for every hole the policy that sinks there most often (ties: the
higher value under its own weight). A sunk ball sits in its hole's cell for one step and
is then reset onto the tee, so a visit to a hole cell is one success.

A field with ``[experts] sunk_ball = "absorbing"`` has its experts plan in
:func:`absorbing_model`, where a sunk ball stays in its hole; they play, their demonstrations
are drawn and their ``mu`` is computed in the field's model, where it returns to the tee
(docs/algorithm.md, "The hole features").

:func:`soft_hole_experts` makes the chosen experts soft (``demo generate --hole-experts
--temperature T``, an experiment's ``[experts] temperature``): each the soft-optimal policy of
its weight over ``T``, planned where the expert planned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from irlx.defaults import HOLE_MAX_CANDIDATES as DEFAULT_MAX_CANDIDATES
from irlx.defaults import HOLE_MIN_SHARE as DEFAULT_MIN_SHARE
from irlx.defaults import HOLE_MIN_SINKS as DEFAULT_MIN_SINKS
from irlx.demos import DemoSet, check_temperature
from irlx.envs.minigolf.field import Field
from irlx.envs.minigolf.model import field_of, hole_cells
from irlx.errors import IrlxError
from irlx.model import MDP
from irlx.planning import evaluate, optimal_policy
from irlx.planning.soft import soft_solve, stochastic_occupancy
from irlx.sampling import (
    sample_each,
    sample_mixture,
    sample_stochastic,
    sample_stochastic_mixture,
    sample_trajectories,
)
from irlx.streams import DEMOS, EXPERTS, stream


@dataclass(frozen=True, eq=False)
class HoleExpert:
    """The policy chosen for one hole, with the weight it is optimal for and its record.

    ``policy`` is ``(N,)`` actions, or for a soft expert (:func:`soft_hole_experts`) ``(N, M)``
    probabilities; ``counts`` are the selection's, of the deterministic policy chosen.
    """

    hole: int
    policy: np.ndarray
    weight: np.ndarray
    mu: np.ndarray
    value: float
    counts: np.ndarray


def absorbing_model(mdp: MDP, field: Field) -> MDP:
    """``mdp`` with every action from a hole's cell leaving the ball there: a sunk ball stays sunk.

    The model the experts of a ``sunk_ball = "absorbing"`` field plan in. With the paper's plain
    hole distances, a reward preferring hole ``h`` is highest in ``h``'s cell, so staying sunk is
    the best a ball can do there; in the field's own model, where the ball then returns to the
    tee, circling next to the hole pays more than sinking (docs/algorithm.md).
    """
    n = mdp.n_states
    rows = (np.arange(mdp.n_actions)[:, None] * n + hole_cells(field)[None, :]).ravel()
    keep = np.ones(mdp.n_actions * n)
    keep[rows] = 0.0
    loops = sp.csr_matrix((np.ones(rows.size), (rows, rows % n)), shape=mdp.transitions.shape)
    return MDP.from_arrays(sp.csr_matrix(sp.diags(keep) @ mdp.transitions + loops), mdp.features, mdp.alpha,
                           mdp.gamma, kind=mdp.kind, params={**mdp.params, "sunk_ball": "absorbing"})


def sink_counts(field: Field, trajectories: np.ndarray) -> np.ndarray:
    """Sinks per hole in ``(episodes, length)`` trajectories: visits to each hole's cell."""
    cells = hole_cells(field)
    return (trajectories[..., None] == cells).sum(axis=tuple(range(trajectories.ndim)))


def hole_success_counts(
    mdp: MDP,
    field: Field,
    policies: np.ndarray,
    mixture: np.ndarray,
    episodes: int,
    length: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Sinks per hole of a mixed policy (one policy drawn per episode) over ``episodes`` episodes (Fig. 5).

    ``policies`` are deterministic, ``(p, N)``, or soft experts', ``(p, N, M)``.
    """
    if np.ndim(policies) == 3:
        trajectories = sample_stochastic_mixture(mdp, policies, np.asarray(mixture), episodes, length, rng)
    else:
        trajectories, _ = sample_mixture(mdp, np.atleast_2d(policies), np.asarray(mixture), episodes, length, rng)
    return sink_counts(field, trajectories)


def hole_experts(
    mdp: MDP,
    field: Field,
    *,
    candidates: int = 100,
    episodes: int = 100,
    length: int = 50,
    rng: np.random.Generator,
    min_sinks: float = DEFAULT_MIN_SINKS,
    min_share: float = DEFAULT_MIN_SHARE,
    max_candidates: int = DEFAULT_MAX_CANDIDATES,
    mu_tol: float | None = None,
) -> list[HoleExpert]:
    """One expert per hole, chosen among the optimal policies of random weights (Sec. IV-B).

    Weights are uniform in [-1, 1]^k, L1-normalised, drawn ``candidates`` at a time; each
    candidate is played for ``episodes`` episodes of ``length`` shots. A candidate qualifies
    for a hole if it sinks there at least ``min_sinks`` times per episode on average and that
    hole holds at least ``min_share`` of all its sinks; each hole takes the qualifying
    candidate sinking there most often (ties: the higher value under its own weight), never
    one an earlier hole took, so the experts are distinct. The paper draws 100 once; while
    some hole has no qualifying candidate another ``candidates`` are drawn, up to
    ``max_candidates`` in all. Each hole still without an expert then tries its own weight, ``-1``
    on its distance and 0 elsewhere ("be in this hole"; with ``sunk_ball = "absorbing"`` its plan
    sinks there as soon as it can); a hole that this too leaves without an expert is refused with
    an IrlxError naming each such hole and the best its candidates did there.

    On a ``sunk_ball = "absorbing"`` field the candidates are optimal in :func:`absorbing_model`
    (their values, for the ties, are the ones they are optimal for); each chosen expert's
    ``mu`` and ``value`` are then its own in ``mdp``, the model its demonstrations are drawn in.
    """
    if candidates < 1 or episodes < 1 or length < 1:
        raise IrlxError(f"need at least one candidate, episode and shot, got {candidates}, {episodes}, {length}")
    if not (min_sinks >= 0 and 0 <= min_share <= 1 and max_candidates >= 1):
        raise IrlxError(f"a hole expert's minimum needs min_sinks >= 0, min_share in [0, 1] and max_candidates >= 1,"
                        f" got {min_sinks}, {min_share}, {max_candidates}")
    n_holes = len(field.holes)
    planner = absorbing_model(mdp, field) if field.sunk_ball == "absorbing" else mdp
    weights = np.zeros((0, mdp.n_features))
    solutions: list = []
    counts = np.zeros((0, n_holes), dtype=np.int64)

    def play(batch: np.ndarray) -> list[int | None]:
        """Solve and play each weight of ``batch`` as a candidate; the choice over every candidate so far."""
        nonlocal weights, solutions, counts
        batch_solutions = [optimal_policy(planner, w, mu_tol=mu_tol) for w in batch]
        # every candidate's episodes in one rollout: the draws of one sample_trajectories call each, in turn
        played = sample_each(mdp, np.array([s.policy for s in batch_solutions]), episodes, length, rng)
        batch_counts = np.array([sink_counts(field, trajectories) for trajectories in played])
        weights = np.vstack([weights, batch])
        solutions = solutions + batch_solutions
        counts = np.vstack([counts, batch_counts])
        return _choose(counts, np.array([s.value for s in solutions]), min_sinks * episodes, min_share)

    while True:
        batch = rng.uniform(-1.0, 1.0, size=(min(candidates, max(max_candidates - len(solutions), 1)),
                                             mdp.n_features))
        chosen = play(batch / np.abs(batch).sum(axis=1, keepdims=True))
        if all(choice is not None for choice in chosen) or len(solutions) >= max_candidates:
            break
    drawn = len(solutions)
    missing = [h for h, c in enumerate(chosen) if c is None]
    if missing:
        # each hole left without an expert tries its own weight, -1 on its distance and 0 elsewhere
        chosen = play(-np.eye(mdp.n_features)[[len(field.walls) + h for h in missing]])
        missing = [h for h, c in enumerate(chosen) if c is None]
    if missing:
        rates = counts / episodes
        share = counts / np.maximum(counts.sum(axis=1, keepdims=True), 1)
        worst = "; ".join(
            f"hole {h + 1} ({field.holes[h].name}): "
            + (f"at best {rates[:, h].max():.3g} sinks per episode ({_best_share(share[:, h], rates[:, h]):.0%}"
               " of that candidate's sinks)" if counts[:, h].any() else "no candidate sinks there")
            for h in missing)
        raise IrlxError(
            f"{field.source}: no hole expert meets the minimum ({min_sinks:g} sinks per episode, {min_share:.0%}"
            f" of its sinks in its hole) among {drawn} random weights and each such hole's own: {worst}")
    experts = []
    for hole, c in enumerate(chosen):
        assert c is not None
        if planner is mdp:
            mu, value = solutions[c].mu, solutions[c].value
        else:
            mu = evaluate(mdp, solutions[c].policy, mu_tol=mu_tol).mu
            value = float(weights[c] @ mu)
        experts.append(HoleExpert(hole, solutions[c].policy, weights[c], mu, value, counts[c]))
    return experts


def soft_hole_experts(mdp: MDP, field: Field, experts: list[HoleExpert], temperature: float) -> list[HoleExpert]:
    """The hole experts made soft: each the soft-optimal policy of ``theta = (w / ||w||_1) / temperature``.

    It is planned where the deterministic expert planned (:func:`absorbing_model` on a
    ``sunk_ball = "absorbing"`` field), and its ``mu`` (by one certified solve of its occupancy)
    and ``value`` are its own in ``mdp``, the model its demonstrations are drawn in. The choice
    of experts is the deterministic one's, and so are the ``counts`` kept. A soft expert is what
    maximum causal entropy IRL assumes; it sinks less (docs/experiments.md, "Learners").
    """
    check_temperature(temperature)
    planner = absorbing_model(mdp, field) if field.sunk_ball == "absorbing" else mdp
    soft = []
    for expert in experts:
        solution = soft_solve(planner, expert.weight / np.abs(expert.weight).sum() / temperature)
        mu = solution.mu if planner is mdp else mdp.features.T @ stochastic_occupancy(mdp, solution.policy)[0]
        soft.append(HoleExpert(expert.hole, solution.policy, expert.weight, mu, float(expert.weight @ mu),
                               expert.counts))
    return soft


def _best_share(share: np.ndarray, rate: np.ndarray) -> float:
    """The own-hole share of the candidate sinking most often in a hole."""
    return float(share[int(np.argmax(rate))])


def _choose(counts: np.ndarray, values: np.ndarray, min_count: float, min_share: float) -> list[int | None]:
    """Per hole, the untaken qualifying candidate with most sinks there (ties: higher value); None if none.

    A candidate qualifies for a hole if it sinks there at least ``min_count`` times (and at
    least once) and at least ``min_share`` of its sinks are there: a policy playing hole 1
    that sometimes rolls into hole 3 is no hole-3 expert.
    """
    taken: set[int] = set()
    chosen: list[int | None] = []
    total = np.maximum(counts.sum(axis=1), 1)
    for hole in range(counts.shape[1]):
        own = counts[:, hole]
        qualifies = (own > 0) & (own >= min_count) & (own >= min_share * total)
        order = np.lexsort((-values, -own))  # most sinks first, then higher value
        choice = next((int(i) for i in order if qualifies[i] and int(i) not in taken), None)
        if choice is not None:
            taken.add(choice)
        chosen.append(choice)
    return chosen


def generate_hole_demos(
    mdp: MDP,
    *,
    candidates: int = 100,
    demos: int = 100,
    length: int = 50,
    selection_episodes: int = 100,
    seed: int = 0,
    min_sinks: float = DEFAULT_MIN_SINKS,
    min_share: float = DEFAULT_MIN_SHARE,
    max_candidates: int = DEFAULT_MAX_CANDIDATES,
    mu_tol: float | None = None,
    temperature: float | None = None,
) -> DemoSet:
    """A demo set of the hole experts: ``demos`` episodes of ``length`` shots per hole (labels ``hole-1``...).

    ``min_sinks``, ``min_share`` and ``max_candidates`` are :func:`hole_experts`' minimum; with
    ``temperature`` the chosen experts demonstrate soft (:func:`soft_hole_experts`).
    """
    check_temperature(temperature)
    field = field_of(mdp)
    experts = hole_experts(mdp, field, candidates=candidates, episodes=selection_episodes, length=length,
                           rng=stream(seed, EXPERTS), min_sinks=min_sinks, min_share=min_share,
                           max_candidates=max_candidates, mu_tol=mu_tol)
    if temperature is not None:
        experts = soft_hole_experts(mdp, field, experts, temperature)
    sample = sample_trajectories if temperature is None else sample_stochastic
    # each hole's demonstrations from its own stream, none from the experts' (docs/experiments.md)
    trajectories = [sample(mdp, e.policy, demos, length, stream(seed, DEMOS, e.hole)) for e in experts]
    return DemoSet(
        trajectories=np.concatenate(trajectories),
        strategy=np.repeat(np.arange(len(experts)), demos),
        labels=tuple(f"hole-{e.hole + 1}" for e in experts),
        fingerprint=mdp.fingerprint,
        expert_weights=np.array([e.weight for e in experts]),
        params={"source": "hole-experts", "candidates": candidates, "demos": demos, "length": length,
                "selection_episodes": selection_episodes, "seed": seed, "min_sinks": min_sinks,
                "min_share": min_share, "max_candidates": max_candidates,
                "selection_counts": [e.counts.tolist() for e in experts]}
        | ({} if temperature is None else {"temperature": temperature}),
    )
