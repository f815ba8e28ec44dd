"""The mini-golf experts (Sec. IV-B; docs/algorithm.md) and per-hole success counts.

The expert computes optimal policies for random weights, plays each for a number of
episodes, and keeps for every hole the policy that sinks there most often (ties: the
higher value under its own weight). A sunk ball sits in its hole's cell for one step and
is then reset onto the tee, so a visit to a hole cell is one success.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from irlx.demos import DemoSet
from irlx.envs.minigolf.field import Field
from irlx.envs.minigolf.model import field_of, hole_cells
from irlx.errors import IrlxError
from irlx.model import MDP
from irlx.planning import optimal_policy
from irlx.sampling import sample_each, sample_mixture, sample_trajectories
from irlx.streams import DEMOS, EXPERTS, stream


@dataclass(frozen=True, eq=False)
class HoleExpert:
    """The policy chosen for one hole, with the weight it is optimal for and its record."""

    hole: int
    policy: np.ndarray
    weight: np.ndarray
    mu: np.ndarray
    value: float
    counts: np.ndarray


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
    """Sinks per hole of a mixed policy (one policy drawn per episode) over ``episodes`` episodes (Fig. 5)."""
    trajectories, _ = sample_mixture(mdp, np.atleast_2d(policies), np.asarray(mixture), episodes, length, rng)
    return sink_counts(field, trajectories)


#: The least a hole expert must do in its selection episodes (docs/algorithm.md): sink in its own
#: hole at least this often per episode on average ...
DEFAULT_MIN_SINKS = 1.0
#: ... with at least this share of all its sinks in that hole ...
DEFAULT_MIN_SHARE = 0.9
#: ... found among at most this many random weights (the paper draws 100).
DEFAULT_MAX_CANDIDATES = 1000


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
) -> list[HoleExpert]:
    """One expert per hole, chosen among the optimal policies of random weights (Sec. IV-B).

    Weights are uniform in [-1, 1]^k, L1-normalised, drawn ``candidates`` at a time; each
    candidate is played for ``episodes`` episodes of ``length`` shots. A candidate qualifies
    for a hole if it sinks there at least ``min_sinks`` times per episode on average and that
    hole holds at least ``min_share`` of all its sinks; each hole takes the qualifying
    candidate sinking there most often (ties: the higher value under its own weight), never
    one an earlier hole took, so the experts are distinct. The paper draws 100 once; while
    some hole has no qualifying candidate another ``candidates`` are drawn, up to
    ``max_candidates`` in all, and then the search is refused with an IrlxError naming each
    hole still without an expert and the best its candidates did there.
    """
    if candidates < 1 or episodes < 1 or length < 1:
        raise IrlxError(f"need at least one candidate, episode and shot, got {candidates}, {episodes}, {length}")
    if not (min_sinks >= 0 and 0 <= min_share <= 1 and max_candidates >= 1):
        raise IrlxError(f"a hole expert's minimum needs min_sinks >= 0, min_share in [0, 1] and max_candidates >= 1,"
                        f" got {min_sinks}, {min_share}, {max_candidates}")
    n_holes = len(field.holes)
    weights = np.zeros((0, mdp.n_features))
    solutions: list = []
    counts = np.zeros((0, n_holes), dtype=np.int64)
    while True:
        batch = rng.uniform(-1.0, 1.0, size=(min(candidates, max(max_candidates - len(solutions), 1)),
                                             mdp.n_features))
        batch /= np.abs(batch).sum(axis=1, keepdims=True)
        batch_solutions = [optimal_policy(mdp, w) for w in batch]
        # every candidate's episodes in one rollout: the draws of one sample_trajectories call each, in turn
        played = sample_each(mdp, np.array([s.policy for s in batch_solutions]), episodes, length, rng)
        batch_counts = np.array([sink_counts(field, trajectories) for trajectories in played])
        weights = np.vstack([weights, batch])
        solutions += batch_solutions
        counts = np.vstack([counts, batch_counts])
        chosen = _choose(counts, np.array([s.value for s in solutions]), min_sinks * episodes, min_share)
        if all(choice is not None for choice in chosen) or len(solutions) >= max_candidates:
            break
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
            f" of its sinks in its hole) among {len(solutions)} random weights: {worst}")
    return [HoleExpert(hole, solutions[c].policy, weights[c], solutions[c].mu, solutions[c].value, counts[c])
            for hole, c in enumerate(chosen)]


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
) -> DemoSet:
    """A demo set of the hole experts: ``demos`` episodes of ``length`` shots per hole (labels ``hole-1``...).

    ``min_sinks``, ``min_share`` and ``max_candidates`` are :func:`hole_experts`' minimum.
    """
    field = field_of(mdp)
    experts = hole_experts(mdp, field, candidates=candidates, episodes=selection_episodes, length=length,
                           rng=stream(seed, EXPERTS), min_sinks=min_sinks, min_share=min_share,
                           max_candidates=max_candidates)
    # each hole's demonstrations from its own stream, none from the experts' (docs/experiments.md)
    trajectories = [sample_trajectories(mdp, e.policy, demos, length, stream(seed, DEMOS, e.hole)) for e in experts]
    return DemoSet(
        trajectories=np.concatenate(trajectories),
        strategy=np.repeat(np.arange(len(experts)), demos),
        labels=tuple(f"hole-{e.hole + 1}" for e in experts),
        fingerprint=mdp.fingerprint,
        expert_weights=np.array([e.weight for e in experts]),
        params={"source": "hole-experts", "candidates": candidates, "demos": demos, "length": length,
                "selection_episodes": selection_episodes, "seed": seed, "min_sinks": min_sinks,
                "min_share": min_share, "max_candidates": max_candidates,
                "selection_counts": [e.counts.tolist() for e in experts]},
    )
