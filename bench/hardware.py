"""One Bellman sweep against the memory bound: streaming the transition arrays once.

A plain full backup (every state and action) reads the stacked CSR's ``data`` (float64)
and ``indices`` (int32) once, plus the value vector and the output. The bound is the
time to copy arrays of exactly those sizes, measured alternately with the sweeps so all
see the same machine load. Two sweeps are timed: the one the solver runs (factored into
common and specific successors where that reads less, as on the grid world, so it may
beat the bound) and the plain stacked-CSR one (how close the kernel itself comes to it).
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from irlx.model import MDP
from irlx.planning import bellman_operator, build_operator


def sweep_against_stream(mdp: MDP, w: np.ndarray, *, repeats: int) -> dict[str, Any]:
    """Median seconds of one full backup and of one copy of equally large arrays; their ratio."""
    op = bellman_operator(mdp)
    plain = op if op.common is None else build_operator(mdp, factor=False)
    base = op.reward_base(mdp.features @ w)
    values = np.zeros(mdp.n_states)
    data, indices = plain.matrix.data, plain.matrix.indices
    data_copy, indices_copy = np.empty_like(data), np.empty_like(indices)
    sweep_times, plain_times, stream_times = [], [], []
    out = op.backup(base, values)  # touch everything once; then into that buffer, as a solve does
    plain.backup(base, values, out=out)
    for _ in range(max(repeats, 1) * 3):
        began = time.perf_counter()
        op.backup(base, values, out=out)
        sweep_times.append(time.perf_counter() - began)
        began = time.perf_counter()
        plain.backup(base, values, out=out)
        plain_times.append(time.perf_counter() - began)
        began = time.perf_counter()
        np.copyto(data_copy, data)
        np.copyto(indices_copy, indices)
        stream_times.append(time.perf_counter() - began)
    sweep, stream = statistics.median(sweep_times), statistics.median(stream_times)
    plain_sweep = statistics.median(plain_times)
    streamed = data.nbytes + indices.nbytes
    return {
        "nnz": int(plain.matrix.nnz),
        "factored": op.common is not None,
        "factored_nnz": None if op.common is None else int(op.common.nnz + op.specific.nnz),
        "bytes": int(streamed),
        "sweep_median_seconds": sweep,
        "plain_sweep_median_seconds": plain_sweep,
        "stream_median_seconds": stream,
        "copy_bandwidth_gb_s": 2 * streamed / stream / 1e9,
        "ratio": sweep / stream,
        "plain_ratio": plain_sweep / stream,
    }
