"""The mini-golf experts (Sec. IV-B, ALGORITHM.md section 7) and per-hole success counts.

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
from irlx.sampling import sample_mixture, sample_trajectories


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


def hole_experts(
    mdp: MDP,
    field: Field,
    *,
    candidates: int = 100,
    episodes: int = 100,
    length: int = 50,
    rng: np.random.Generator,
    max_rounds: int = 10,
) -> list[HoleExpert]:
    """One expert per hole, chosen among the optimal policies of random weights.

    Weights are uniform in [-1, 1]^k, L1-normalised, drawn ``candidates`` at a time. Each
    hole takes the candidate sinking there most often over ``episodes`` episodes of
    ``length`` shots (ties: higher value), among candidates not already taken by an
    earlier hole, so the experts are distinct, and among those sinking there at least as
    often as in any other hole, so that each expert plays its own hole. The paper draws 100
    once; when no candidate qualifies for a hole (a rarely preferred hole), another
    ``candidates`` are drawn, up to ``max_rounds`` rounds, so that every hole gets its strategy.
    """
    if candidates < 1 or episodes < 1 or length < 1:
        raise IrlxError(f"need at least one candidate, episode and shot, got {candidates}, {episodes}, {length}")
    n_holes = len(field.holes)
    weights = np.zeros((0, mdp.n_features))
    solutions: list = []
    counts = np.zeros((0, n_holes), dtype=np.int64)
    for _ in range(max_rounds):
        batch = rng.uniform(-1.0, 1.0, size=(candidates, mdp.n_features))
        batch /= np.abs(batch).sum(axis=1, keepdims=True)
        batch_solutions = [optimal_policy(mdp, w) for w in batch]
        batch_counts = np.array([sink_counts(field, sample_trajectories(mdp, s.policy, episodes, length, rng))
                                 for s in batch_solutions])
        weights = np.vstack([weights, batch])
        solutions += batch_solutions
        counts = np.vstack([counts, batch_counts])
        chosen = _choose(counts, np.array([s.value for s in solutions]))
        if all(choice is not None for choice in chosen):
            break
    else:
        missing = [f"{h + 1} ({field.holes[h].name})" for h, c in enumerate(chosen) if c is None]
        raise IrlxError(
            f"no candidate policy sinks in hole {', '.join(missing)} of {field.source} after {len(solutions)}"
            " random weights; check the field"
        )
    return [HoleExpert(hole, solutions[c].policy, weights[c], solutions[c].mu, solutions[c].value, counts[c])
            for hole, c in enumerate(chosen)]


def _choose(counts: np.ndarray, values: np.ndarray) -> list[int | None]:
    """Per hole, the untaken candidate with most sinks there (ties: higher value); None if none qualifies.

    A candidate qualifies for a hole only if it sinks there, and there at least as often as
    in any other hole: a policy playing hole 1 that once rolled into hole 3 is no hole-3 expert.
    """
    taken: set[int] = set()
    chosen: list[int | None] = []
    favourite = counts.max(axis=1)
    for hole in range(counts.shape[1]):
        order = np.lexsort((-values, -counts[:, hole]))  # most sinks first, then higher value
        eligible = (int(i) for i in order if counts[i, hole] > 0 and counts[i, hole] == favourite[i])
        choice = next((i for i in eligible if i not in taken), None)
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
) -> DemoSet:
    """A demo set of the hole experts: ``demos`` episodes of ``length`` shots per hole (labels ``hole-1``...)."""
    field = field_of(mdp)
    rng = np.random.default_rng(seed)
    experts = hole_experts(mdp, field, candidates=candidates, episodes=selection_episodes, length=length, rng=rng)
    trajectories = [sample_trajectories(mdp, e.policy, demos, length, rng) for e in experts]
    return DemoSet(
        trajectories=np.concatenate(trajectories),
        strategy=np.repeat(np.arange(len(experts)), demos),
        labels=tuple(f"hole-{e.hole + 1}" for e in experts),
        fingerprint=mdp.fingerprint,
        expert_weights=np.array([e.weight for e in experts]),
        params={"source": "hole-experts", "candidates": candidates, "demos": demos, "length": length,
                "selection_episodes": selection_episodes, "seed": seed,
                "selection_counts": [e.counts.tolist() for e in experts]},
    )
