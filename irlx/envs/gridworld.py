"""The grid world of the paper's Sec. IV-A (docs/algorithm.md).

A ``size x size`` grid, state ``s = row * size + col``; 9 actions, the 8 neighbour moves
and stay (action 8). The intended move happens with probability ``success``, otherwise
one of the 9 moves uniformly at random, so the intended one gets ``success + (1 -
success) / 9``; a move off the grid stays in place. Uniform ``alpha``; ``n_features``
Gaussian RBF features centred at random states with widths uniform in [1, 20].
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from irlx.errors import ModelError
from irlx.model import MDP
from irlx.streams import MODEL, stream

#: (row, col) offsets of the 9 actions; the last one is "stay".
MOVES = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1), (0, 0)])


def gridworld(
    size: int = 100,
    *,
    n_features: int = 5,
    success: float = 0.7,
    gamma: float = 0.9,
    seed: int = 0,
    width_range: tuple[float, float] = (1.0, 20.0),
) -> MDP:
    """Build the grid world, vectorised: one CSR assembly of all (state, action, move) triples."""
    if size < 1:
        raise ModelError(f"grid size must be at least 1, got {size}")
    if n_features < 1:
        raise ModelError(f"the grid world needs at least one feature, got {n_features}")
    if not 0.0 <= success <= 1.0:
        raise ModelError(f"success probability must lie in [0, 1], got {success}")
    rng = stream(seed, MODEL)  # the model's own stream, never the experts' (docs/experiments.md)
    n_states, n_moves = size * size, len(MOVES)
    rows, cols = np.divmod(np.arange(n_states), size)

    # destination of every move from every state, off-grid moves staying put
    dest_r = rows[None, :] + MOVES[:, 0, None]
    dest_c = cols[None, :] + MOVES[:, 1, None]
    off = (dest_r < 0) | (dest_r >= size) | (dest_c < 0) | (dest_c >= size)
    dest = np.where(off, rows[None, :] * size + cols[None, :], dest_r * size + dest_c)  # (moves, N)

    # P(s' | s, a) = (number of the 9 moves from s that land on s') * (1 - success) / 9
    #               + success * [s' is where the intended move a lands]
    # computed as exactly that one product and one sum, never as a running sum over moves: two
    # actions whose intended moves land on the same cell (off the grid and "stay", at an edge)
    # then get bit-identical rows, so ties between them are exact.
    spread = np.repeat(np.arange(n_states), n_moves)  # row s lists its 9 moves' destinations
    counts = sp.csr_matrix((np.ones(spread.size), (spread, dest.T.ravel())), shape=(n_states, n_states))
    counts.sum_duplicates()  # small whole numbers: exact
    noise = counts.multiply((1.0 - success) / n_moves).tocsr()
    P = _stack_with_intended(noise, dest, success)

    centres = rng.choice(n_states, size=n_features, replace=n_features > n_states)
    widths = rng.uniform(*width_range, size=n_features)
    d2 = (rows[:, None] - rows[centres][None, :]) ** 2 + (cols[:, None] - cols[centres][None, :]) ** 2
    phi = np.exp(-d2 / (2.0 * widths**2))

    params = {"size": size, "features": n_features, "success": success, "seed": seed,
              "centres": centres.tolist(), "widths": widths.tolist()}
    return MDP(P, phi, np.full(n_states, 1.0 / n_states), float(gamma),
               kind="gridworld", params=params)


def _stack_with_intended(noise: sp.csr_matrix, dest: np.ndarray, success: float) -> sp.csr_matrix:
    """The stacked ``P``: action ``a``'s rows are ``noise`` plus ``success`` where its intended move lands.

    Written straight into the final arrays, in the model's canonical form (sorted, summed,
    64-bit indices), instead of stacking ``M`` copies of ``noise``, adding the intended moves
    and copying the result: at 4 x 10^6 states that held three copies of all 3 x 10^8
    transitions at once. Every intended cell is among its row's noise cells, so the pattern
    is the noise's in every block and each value is the one sum ``noise + success``.
    """
    n_moves, n_states = dest.shape
    per_block = noise.nnz
    keys = np.repeat(np.arange(n_states, dtype=np.int64), np.diff(noise.indptr)) * n_states + noise.indices
    indices = np.tile(noise.indices.astype(np.int64), n_moves)
    data = np.tile(noise.data, n_moves)
    intended = np.arange(n_states, dtype=np.int64) * n_states
    for a in range(n_moves):
        at = a * per_block + np.searchsorted(keys, intended + dest[a])  # the intended cell in each row
        data[at] = data[at] + success
    del keys
    indptr = np.concatenate([[0], (np.arange(1, n_moves + 1, dtype=np.int64)[:, None] * per_block
                                   - per_block + noise.indptr[1:].astype(np.int64)[None, :]).ravel()])
    P = sp.csr_matrix((n_moves * n_states, n_states))
    P.data, P.indices, P.indptr = data, indices, indptr
    P.has_sorted_indices = True
    P.eliminate_zeros()  # success 0 or 1 leaves exact zeros; the model stores none
    return P
