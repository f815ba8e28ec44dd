"""Monte-Carlo rollouts against the memory bound of the rows they read.

A rollout step reads, for each episode, its row ``(s, pi(s))`` of the CSR running sum and
indices (16 bytes an entry), the row's start, end, offset and span, its uniform and the state
it writes (48 bytes). The bound is the time to copy that many bytes, measured alternately with
the rollouts so that both see the same load; the rows are read at random, so the bound is not
reachable, but it says how far from memory speed a step is. Beside it, the sampler as first
written (one ``searchsorted`` of the whole running sum per step), the same draws bit for bit.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from irlx.model import MDP
from irlx.planning import optimal_policy
from irlx.sampling import sample_trajectories

#: Rollouts timed: as many episodes and steps as the issue's measurement (a 100 x 100 grid policy).
EPISODES, LENGTH = 4000, 125
#: Bytes per step besides the row's entries: its start, end, offset and span, the uniform, the state.
STEP_BYTES = 6 * 8


def whole_array_search(mdp: MDP, policy: np.ndarray, episodes: int, length: int,
                       rng: np.random.Generator) -> np.ndarray:
    """The sampler as first written: each step one search of the whole running sum, clipped to the row."""
    n, P = mdp.n_states, mdp.transitions
    cum = np.cumsum(mdp.alpha)
    states = np.minimum(np.searchsorted(cum, rng.random(episodes) * cum[-1], side="right"), n - 1)
    out = np.empty((episodes, length), dtype=np.int64)
    out[:, 0] = states
    row_cum = np.cumsum(P.data)
    for t in range(1, length):
        rows = policy[states] * n + states
        lo, hi = P.indptr[rows], P.indptr[rows + 1]
        before = row_cum[lo] - P.data[lo]
        targets = before + rng.random(episodes) * (row_cum[hi - 1] - before)
        states = P.indices[np.clip(np.searchsorted(row_cum, targets, side="right"), lo, hi - 1)]
        out[:, t] = states
    return out


def rollouts_against_stream(mdp: MDP, w: np.ndarray, *, repeats: int, seed: int = 0) -> dict[str, Any]:
    """Steps per second of the sampler, of the whole-array search and of the copy bound, on one core.

    Timed in process CPU (each is single-threaded): on a shared machine a wall time also counts the waits for
    a core, which at a load of 10 on 2 cores halved the grid's figure.
    """
    policy = optimal_policy(mdp, w).policy
    sample_trajectories(mdp, policy, 10, 2, np.random.default_rng(seed))  # the cached running sum
    trajectories = sample_trajectories(mdp, policy, EPISODES, LENGTH, np.random.default_rng(seed))
    visited = trajectories[:, :-1]
    widths = np.diff(mdp.transitions.indptr)[policy[visited] * mdp.n_states + visited]
    read = int(widths.sum()) * 16 + visited.size * STEP_BYTES
    source, target = np.ones(read // 8), np.empty(read // 8)
    ours, reference, stream = [], [], []
    for r in range(max(repeats, 1)):
        began = time.process_time()
        got = sample_trajectories(mdp, policy, EPISODES, LENGTH, np.random.default_rng(seed + r))
        ours.append(time.process_time() - began)
        began = time.process_time()
        want = whole_array_search(mdp, policy, EPISODES, LENGTH, np.random.default_rng(seed + r))
        reference.append(time.process_time() - began)
        began = time.process_time()
        np.copyto(target, source)
        stream.append(time.process_time() - began)
        if not np.array_equal(got, want):
            raise AssertionError("the row-wise search and the whole-array search drew different trajectories")
    steps = visited.size
    mine, theirs, bound = statistics.median(ours), statistics.median(reference), statistics.median(stream)
    return {
        "episodes": EPISODES,
        "length": LENGTH,
        "mean_row_entries": float(widths.mean()),
        "bytes_per_step": read / steps,
        "steps_per_second": steps / mine,
        "whole_array_search_steps_per_second": steps / theirs,
        "copy_bound_steps_per_second": steps / bound,
        "copy_bandwidth_gb_s": 2 * read / bound / 1e9,
        "speedup_over_whole_array_search": theirs / mine,
        "fraction_of_copy_bound": bound / mine,
        "bit_identical": True,
    }
