"""Sampled trajectories and empirical feature expectations (docs/algorithm.md, section 1).

Trajectories are ``(m, L)`` arrays of state indices. Sampling draws one uniform number
per step and inverts the cumulative row of the chosen ``(s, a)`` in the stacked CSR, all
episodes advancing together; a mixed policy picks its component once per episode, at
``t = 0`` (the paper's footnote 3). A stochastic policy (a soft expert's, docs/algorithm.md,
section 9) draws its action the same way, by inverting the policy's cumulative row with one
more uniform number per step. Randomness enters only through the ``rng`` argument.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from irlx.errors import ModelError
from irlx.model import MDP, check_policy
from irlx.planning.cache import planning_cache


def sample_trajectories(
    mdp: MDP,
    policy: np.ndarray,
    n_episodes: int,
    length: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """``n_episodes`` trajectories of ``length`` states from ``alpha`` under a deterministic policy."""
    policy = check_policy(mdp, policy)
    return _rollout(mdp, policy[None, :], np.zeros(n_episodes, dtype=np.int64), length, rng)


def sample_mixture(
    mdp: MDP,
    policies: np.ndarray,
    weights: np.ndarray,
    n_episodes: int,
    length: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Trajectories of a mixed policy: component ``i`` drawn with probability ``weights[i]`` per episode.

    Returns ``(trajectories, components)``, the latter the component index of each episode.
    """
    policies = np.atleast_2d(np.asarray(policies))
    for policy in policies:
        check_policy(mdp, policy)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.shape != (policies.shape[0],) or np.any(weights < 0) or not np.isclose(weights.sum(), 1.0):
        raise ModelError("mixture weights must be a distribution with one entry per policy")
    components = rng.choice(policies.shape[0], size=n_episodes, p=weights / weights.sum())
    return _rollout(mdp, policies.astype(np.int64), components, length, rng), components


def sample_stochastic(
    mdp: MDP,
    policy: np.ndarray,
    n_episodes: int,
    length: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """``n_episodes`` trajectories of ``length`` states from ``alpha`` under a stochastic policy.

    ``policy`` is ``(N, M)``, each row ``pi(. | s)`` a distribution. Each step draws the
    action by inverting the row's cumulative sum, then the successor as for a deterministic
    policy.
    """
    policy = np.asarray(policy, dtype=np.float64)
    n, m = mdp.n_states, mdp.n_actions
    if policy.shape != (n, m) or not np.all(np.isfinite(policy)) or np.any(policy < 0):
        raise ModelError(f"a stochastic policy must be ({n}, {m}) non-negative numbers, got {policy.shape}")
    if not np.allclose(policy.sum(axis=1), 1.0, rtol=0.0, atol=1e-9):
        raise ModelError("each row of a stochastic policy must sum to 1")
    if length < 1 or n_episodes < 1:
        raise ModelError(f"need at least one episode of at least one step, got {n_episodes} x {length}")
    action_cum = np.cumsum(policy, axis=1)
    P = mdp.transitions
    cum = np.cumsum(mdp.alpha)
    states = np.minimum(np.searchsorted(cum, rng.random(n_episodes) * cum[-1], side="right"), n - 1)
    out = np.empty((n_episodes, length), dtype=np.int64)
    out[:, 0] = states
    row_cum = _row_cumsum(mdp)
    for t in range(1, length):
        rows_cum = action_cum[states]
        u = rng.random(n_episodes) * rows_cum[:, -1]
        actions = np.minimum((rows_cum <= u[:, None]).sum(axis=1), m - 1)
        rows = actions * n + states
        lo, hi = P.indptr[rows], P.indptr[rows + 1]
        u = rng.random(n_episodes)
        before = row_cum[lo] - P.data[lo]
        targets = before + u * (row_cum[hi - 1] - before)
        states = P.indices[np.clip(np.searchsorted(row_cum, targets, side="right"), lo, hi - 1)]
        out[:, t] = states
    return out


def sample_stochastic_mixture(
    mdp: MDP,
    policies: Sequence[np.ndarray] | np.ndarray,
    weights: np.ndarray,
    n_episodes: int,
    length: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """Trajectories of a mixture of stochastic ``(N, M)`` policies: one component drawn per episode.

    As :func:`sample_mixture` for deterministic ones (section 1), so the episodes' expected
    discounted feature sum is ``sum_i weights_i mu_i``. The components are drawn first, then
    each drawn component's episodes in the order of the components.
    """
    weights = np.asarray(weights, dtype=np.float64)
    components = rng.choice(len(policies), size=n_episodes, p=weights / weights.sum())
    out = np.empty((n_episodes, length), dtype=np.int64)
    for c in np.unique(components):
        rows = components == c
        out[rows] = sample_stochastic(mdp, policies[c], int(rows.sum()), length, rng)
    return out


def discounts(gamma: float, length: int) -> np.ndarray:
    """``gamma^t`` for ``t < length``."""
    return gamma ** np.arange(length, dtype=np.float64)


def empirical_feature_expectations(mdp: MDP, trajectories: np.ndarray) -> np.ndarray:
    """``mu_hat = (1/m) sum_i sum_{t<L} gamma^t phi(s_t^i)`` over ``(m, L)`` trajectories.

    Entries ``-1`` pad episodes shorter than ``L`` and contribute nothing.
    """
    return episode_features(mdp, trajectories).mean(axis=0)


def episode_features(mdp: MDP, trajectories: np.ndarray) -> np.ndarray:
    """``(m, k)``: each episode's ``sum_{t<L} gamma^t phi(s_t)`` (``-1`` padding contributes nothing)."""
    trajectories = np.asarray(trajectories)
    if trajectories.ndim != 2 or trajectories.shape[0] == 0:
        raise ModelError(f"trajectories must be a non-empty (episodes, length) array, got {trajectories.shape}")
    weights = discounts(mdp.gamma, trajectories.shape[1])[None, :] * (trajectories >= 0)
    per_step = mdp.features[np.maximum(trajectories, 0)]
    return np.einsum("it,itk->ik", weights, per_step)


#: Steps whose uniforms are drawn in one call: one block of ``STEP_BLOCK x episodes`` numbers at a time
#: is the same stream as one draw per step, and bounds the memory they take.
STEP_BLOCK = 64


def sample_each(
    mdp: MDP,
    policies: np.ndarray,
    n_episodes: int,
    length: int,
    rng: np.random.Generator,
) -> np.ndarray:
    """``(policies, n_episodes, length)``: what :func:`sample_trajectories` draws for each policy in turn, at once.

    The same numbers from ``rng`` as that many calls one after another (each takes its episodes'
    first uniforms, then one per episode and step, in order), so the same trajectories bit for
    bit; all episodes advance together, which costs far less than many rollouts of a few episodes.
    """
    policies = np.atleast_2d(np.asarray(policies))
    for policy in policies:
        check_policy(mdp, policy)
    if length < 1 or n_episodes < 1:
        raise ModelError(f"need at least one episode of at least one step, got {n_episodes} x {length}")
    uniforms = rng.random((policies.shape[0], length, n_episodes))
    components = np.repeat(np.arange(policies.shape[0]), n_episodes)
    steps = (uniforms[:, t].ravel() for t in range(1, length))
    out = _walk(mdp, policies.astype(np.int64), components, uniforms[:, 0].ravel(), length, steps)
    return out.reshape(policies.shape[0], n_episodes, length)


def _rollout(
    mdp: MDP, policies: np.ndarray, components: np.ndarray, length: int, rng: np.random.Generator
) -> np.ndarray:
    """``(episodes, length)`` states: each episode's component acts from a state drawn from ``alpha``."""
    if length < 1 or components.size < 1:
        raise ModelError(f"need at least one episode of at least one step, got {components.size} x {length}")
    m = components.size
    first = rng.random(m)

    def steps() -> Iterator[np.ndarray]:
        for block in range(1, length, STEP_BLOCK):
            yield from rng.random((min(STEP_BLOCK, length - block), m))

    return _walk(mdp, policies, components, first, length, steps())


def _walk(mdp: MDP, policies: np.ndarray, components: np.ndarray, first: np.ndarray, length: int,
          steps: Iterator[np.ndarray]) -> np.ndarray:
    """The rollout of ``components`` from the uniforms ``first`` (the start states) and ``steps`` (one per step).

    Each step takes the first entry of the episode's row ``(s, a)`` whose running sum (over the
    whole CSR data) exceeds ``before + u (end - before)``, where ``before`` is the running sum just
    ahead of the row and ``end`` the one at its last entry: the successor is ``s'`` with probability
    ``P(s' | s, a)`` up to rounding. The entry is found by a branchless binary search within the
    row (a row holds at most a few dozen entries), which reads one or two cache lines of the running
    sum where a search of the whole array reads a dozen (docs/planning.md, "Sampling").
    """
    n, m = mdp.n_states, components.size
    cum = np.cumsum(mdp.alpha)
    states = np.minimum(np.searchsorted(cum, first * cum[-1], side="right"), n - 1)
    out = np.empty((m, length), dtype=np.int64)
    out[:, 0] = states
    if length == 1:
        return out
    P = mdp.transitions
    row_cum = _row_cumsum(mdp)
    # per (component, state): the row's first and last entry, the sum ahead of it and its span
    rows = (policies.astype(np.int64) * n + np.arange(n)).ravel()
    start, last = P.indptr[rows].astype(np.int64), P.indptr[rows + 1].astype(np.int64) - 1
    before = row_cum[start] - P.data[start]
    span = row_cum[last] - before
    # powers of two summing to at least the widest row's entries before its last: the search's steps
    powers = [1 << j for j in reversed(range(int((last - start).max()).bit_length()))]
    at = components.astype(np.int64) * n
    indices = P.indices
    for t, u in enumerate(steps, start=1):
        i = at + states
        target = before[i] + u * span[i]
        pos, end = start[i], last[i]
        # pos ends at start + the number of the row's entries before its last whose running sum
        # is <= target: the global searchsorted(side="right") of the target clipped to the row
        for power in powers:
            candidate = pos + power
            pos = np.where((candidate <= end) & (row_cum[candidate - 1] <= target), candidate, pos)
        states = indices[pos]
        out[:, t] = states
    return out


def _row_cumsum(mdp: MDP) -> np.ndarray:
    """The global running sum of the CSR data, kept in the model's cache: a row's entries cut it into its CDF.

    Summing non-negative numbers in order, it never decreases, even rounded. It is followed by
    as many ``+inf`` as the widest row holds, so that a search step past the last row reads no
    further than the array.
    """
    def build() -> np.ndarray:
        P = mdp.transitions
        pad = int(np.diff(P.indptr).max()) if P.indptr.size > 1 else 0
        cum = np.empty(P.data.size + pad + 1)
        np.cumsum(P.data, out=cum[:P.data.size])
        cum[P.data.size:] = np.inf
        return cum

    return planning_cache(mdp).get("row_cumsum", build)
