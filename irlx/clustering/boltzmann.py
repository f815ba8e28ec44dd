"""Soft (Boltzmann) policies and the likelihood of state-only trajectories under them (docs/clustering.md).

A demonstration records states, not actions, so the likelihood of a step ``s -> s'``
under a stochastic policy marginalises the action::

    p(s' | s) = sum_a pi(a | s) P(s' | s, a),    pi(a | s) ∝ exp(beta Q(s, a))

with ``Q`` the optimal action values of a library policy's own reward weight and
``beta >= 0`` an inverse temperature (``beta = 0``: uniformly random; large: the greedy
policy). A trajectory's log-likelihood is the sum over its steps, given its first state
(which the clusters share, so it cancels from every posterior). Every quantity is kept in
the log domain: a step that some action can make has a finite log-likelihood at every
finite ``beta``, so no trajectory's likelihood is ever zero.

Each distinct step ``(s, s')`` of a demo set is stored once, with how often each
trajectory makes it, so a policy's log-likelihood of every trajectory is one pass over
the distinct steps and a sparse product.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from irlx.errors import DemoError
from irlx.model import MDP

#: The inverse temperatures ``beta`` of the grid search (0, then log-spaced, 7 a decade); a fit
#: refines the best between its two neighbours, and no component of ``beta w`` exceeds the top. Advantages
#: of an L1-normalised weight lie within ``1 / (1 - gamma)`` but can be tiny where the rewarded features
#: vanish: far from a grid world's RBF centre 5% of states have action gaps below 4e-6, which ``beta = 1e4``
#: left nearly uniform though the expert acts on them (docs/clustering.md).
BETA_GRID = np.concatenate([[0.0], np.geomspace(1e-2, 1e6, 58)])


@dataclass(frozen=True, eq=False)
class ObservedSteps:
    """The distinct steps of a demo set and how often each trajectory makes them.

    Attributes:
        counts: ``(m, U)`` CSR, ``counts[n, u]`` = times trajectory ``n`` makes step ``u``.
        sources: ``(U,)`` the state ``s`` each distinct step leaves.
        log_transition: ``(U, M)`` ``log P(s' | s, a)`` of each step under each action (``-inf`` where 0).
    """

    counts: sp.csr_matrix
    sources: np.ndarray
    log_transition: np.ndarray

    @property
    def n_trajectories(self) -> int:
        return int(self.counts.shape[0])


def observed_steps(mdp: MDP, trajectories: np.ndarray) -> ObservedSteps:
    """Gather every step ``s_t -> s_{t+1}`` of ``(m, L)`` trajectories (``-1`` padding ends one).

    Raises:
        DemoError: a step that no action of the model can make (a demonstration of another
            model), since its likelihood would be zero under every policy.
    """
    trajectories = np.asarray(trajectories, dtype=np.int64)
    n, m_actions = mdp.n_states, mdp.n_actions
    src, dst = trajectories[:, :-1], trajectories[:, 1:]
    valid = (src >= 0) & (dst >= 0)
    episode = np.broadcast_to(np.arange(trajectories.shape[0])[:, None], src.shape)[valid]
    keys, inverse = np.unique(src[valid] * n + dst[valid], return_inverse=True)
    counts = sp.csr_matrix((np.ones(inverse.size), (episode, inverse)), shape=(trajectories.shape[0], keys.size))
    counts.sum_duplicates()
    sources, targets = np.divmod(keys, n)
    P = mdp.transitions
    probabilities = np.empty((keys.size, m_actions))
    for a in range(m_actions):
        probabilities[:, a] = np.asarray(P[a * n + sources, targets]).ravel()
    impossible = np.flatnonzero(probabilities.max(axis=1) <= 0)
    if impossible.size:
        u = int(impossible[0])
        raise DemoError(
            f"the step {sources[u]} -> {targets[u]} is impossible under every action of the model"
            f" ({impossible.size} such steps): these demonstrations were not recorded on it"
        )
    with np.errstate(divide="ignore"):
        log_transition = np.log(probabilities)
    return ObservedSteps(counts=counts, sources=sources, log_transition=log_transition)


def lookahead(mdp: MDP, values: np.ndarray, steps: ObservedSteps) -> np.ndarray:
    """``(U, M)`` ``gamma sum_s' P(s' | s, a) V(s')`` at each step's source ``s``, for state values ``V``.

    This is ``Q(s, a)`` less the state reward ``R(s)``, which is the same for every action
    and so cancels from the Boltzmann policy. ``V`` may be an ``(N, k)`` array (the
    per-state feature expectations ``Psi``), giving ``(U, M, k)``.
    """
    n, m_actions = mdp.n_states, mdp.n_actions
    ahead = mdp.gamma * (mdp.transitions @ values)
    return np.moveaxis(ahead.reshape(m_actions, n, *values.shape[1:])[:, steps.sources], 0, 1)


def step_log_likelihood(scores: np.ndarray, log_transition: np.ndarray) -> np.ndarray:
    """``(U,)`` ``log sum_a softmax(scores)_a P(s' | s, a)`` of each distinct step, ``scores = beta Q`` ``(U, M)``."""
    return _log_sum_exp(scores + log_transition)[0] - _log_sum_exp(scores)[0]


def _log_sum_exp(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise ``log sum exp`` of ``(U, M)`` ``x`` (each row with a finite entry) and the row softmax."""
    top = x.max(axis=1, keepdims=True)
    shifted = np.exp(x - top)
    total = shifted.sum(axis=1, keepdims=True)
    return np.log(total[:, 0]) + top[:, 0], shifted / total


def policy_log_likelihoods(mdp: MDP, values: np.ndarray, steps: ObservedSteps) -> np.ndarray:
    """``(m,)`` each trajectory's log-likelihood under Boltzmann over ``gamma P V``, ``V`` already scaled by ``beta``.

    For a library policy ``pi`` with ``Psi`` and a cluster's ``beta w``: ``values = Psi (beta w)``,
    so the scores are ``beta Q^pi_w`` less the state reward.
    """
    scores = lookahead(mdp, values, steps)
    return np.asarray(steps.counts @ step_log_likelihood(scores, steps.log_transition))


def trajectory_log_likelihoods(ahead: np.ndarray, steps: ObservedSteps, betas: np.ndarray) -> np.ndarray:
    """``(B, m)`` each trajectory's log-likelihood (given its first state) at each ``beta`` of ``betas``."""
    per_step = np.stack([step_log_likelihood(float(b) * ahead, steps.log_transition) for b in betas])
    return np.asarray(steps.counts @ per_step.T).T


def trajectory_scores(features: np.ndarray, log_transition: np.ndarray, counts: sp.csr_matrix,
                      scaled: np.ndarray) -> np.ndarray:
    """``(m, k)`` each trajectory's gradient of its log-likelihood in ``v = beta w``, for one fixed policy.

    ``features`` is the ``(U, M, k)`` lookahead of the policy's ``Psi``. A step's gradient is the
    difference of the feature means under ``softmax(scores + log P)`` and ``softmax(scores)``
    (as in :func:`fit_scaled_weight`); a trajectory's is the sum over its steps. At a cluster's
    fitted ``v`` the responsibility-weighted gradients cancel, and each trajectory's says in
    which direction of reward it would pull the cluster.
    """
    n_steps, n_actions, k = features.shape
    scores = (features.reshape(-1, k) @ scaled).reshape(n_steps, n_actions)
    _, moved = _log_sum_exp(scores + log_transition)
    _, chosen = _log_sum_exp(scores)
    return np.asarray(counts @ np.einsum("ua,uak->uk", moved - chosen, features))


def fit_scaled_weight(
    features: np.ndarray, log_transition: np.ndarray, step_weights: np.ndarray, start: np.ndarray,
    *, max_iter: int = 15, negligible: float = 1e-6,
) -> tuple[np.ndarray, float]:
    """The ``v = beta w`` of the highest ``sum_u c_u log p(step u)`` for one fixed policy, from ``start``.

    ``features`` is the ``(U, M, k)`` lookahead of the policy's ``Psi``, so ``scores = features
    v`` is ``beta`` times its action values under ``w``. Each step's log-likelihood is a
    difference of two log-sum-exps of ``scores``, so its gradient is the difference of the
    feature means under ``softmax(scores + log P)`` and ``softmax(scores)`` and its Hessian
    the difference of their covariances, both exact. Damped Newton (Levenberg-Marquardt)
    ascent, each component of ``v`` kept within ``BETA_GRID``'s top (beyond it the soft
    policy is greedy for every visible preference, and a right policy's deterministic
    limit would draw the search on without end), over the steps whose weight exceeds
    ``negligible`` times the largest. At most ``max_iter`` steps; returns ``v`` and that
    objective's value, never below ``start``'s.
    """
    keep = step_weights > negligible * step_weights.max()
    features, log_transition, c = features[keep], log_transition[keep], step_weights[keep]
    n_steps, n_actions, k = features.shape
    flat = features.reshape(-1, k)
    top = float(BETA_GRID[-1])

    def value(v: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        scores = (flat @ v).reshape(n_steps, n_actions)
        upper, moved = _log_sum_exp(scores + log_transition)
        lower, chosen = _log_sum_exp(scores)
        return float(c @ (upper - lower)), moved, chosen

    def derivatives(moved: np.ndarray, chosen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean_moved = np.einsum("ua,uak->uk", moved, features)
        mean_chosen = np.einsum("ua,uak->uk", chosen, features)
        gradient = c @ (mean_moved - mean_chosen)
        spread = ((moved - chosen) * c[:, None]).reshape(-1)
        hessian = (flat * spread[:, None]).T @ flat
        hessian -= (mean_moved * c[:, None]).T @ mean_moved - (mean_chosen * c[:, None]).T @ mean_chosen
        return gradient, hessian

    v = np.clip(np.asarray(start, dtype=np.float64), -top, top)
    current, moved, chosen = value(v)
    damping = 1e-3
    for _ in range(max_iter):
        gradient, hessian = derivatives(moved, chosen)
        scale = float(np.abs(np.diag(hessian)).mean()) + 1e-12
        while damping < 1e12:
            try:
                step = np.linalg.solve(-hessian + damping * scale * np.eye(k), gradient)
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            trial = np.clip(v + step, -top, top)
            found, trial_moved, trial_chosen = value(trial)
            if found > current:
                break
            damping *= 10.0
        else:
            break
        gain = found - current
        v, current, moved, chosen = trial, found, trial_moved, trial_chosen
        damping = max(damping / 10.0, 1e-9)
        if gain <= 1e-7 * abs(current):
            break
    return v, current
