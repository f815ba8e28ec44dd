"""MWAL (Syed & Schapire 2007) with and without the paper's transfer (docs/algorithm.md, section 9).

The features are doubled to ``[Phi, -Phi]`` so that multiplicative weights over the ``2k``
coordinates, folded to ``w = W_+ - W_-``, cover irlx's signed weights. Each iteration's best
response is the optimal policy of ``w / ||w||_1``: exactly the projection's solve, so with
transfer it goes through the library's epsilon-better tests (eq. 3, 10, 11, Lemma 1) and may
be a stored policy, optimal within epsilon. The output is Syed's uniform mixture of the ``T``
iterates and, beside it, the iterates (with transfer: the whole library) re-matched in the
sup norm, the norm of MWAL's game.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from irlx.hull import HullPoint
from irlx.learners.protocol import Learner, Run, Settings
from irlx.learners.working import WorkingLibrary
from irlx.library import StrategyKey
from irlx.model import MDP
from irlx.planning import optimal_policy
from irlx.projection import NewPolicy, StrategyCounters, normalise


@dataclass(frozen=True)
class GameBounds:
    """What MWAL's run proves about the sup-norm LP optimum ``e* = min_psi ||mu_psi - mu_E||_inf`` (LPAL's).

    ``lower <= e* <= uniform_error`` always; ``uniform_error - lower <= regret_bound`` by the
    multiplicative-weights regret bound, with ``epsilon`` added under transfer (section 9).
    """

    uniform_error: float
    lower: float
    regret_bound: float


def regret(T: int, k: int) -> float:
    """Freund & Schapire's average-regret bound in the game's [0, 1] units: ``sqrt(2 ln 2k / T) + ln 2k / T``."""
    n = 2 * k
    return math.sqrt(2.0 * math.log(n) / T) + math.log(n) / T


def _payoffs(mu: np.ndarray, mu_expert: np.ndarray, gamma: float) -> np.ndarray:
    """Syed's ``G_i(mu) = ((1 - gamma) x_i + 2) / 4`` in [0, 1] for ``x = [mu - mu_E, mu_E - mu]``."""
    x = np.concatenate([mu - mu_expert, mu_expert - mu])
    return ((1.0 - gamma) * x + 2.0) / 4.0


def game(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings, *,
         transfer: bool) -> tuple[Run, GameBounds]:
    """``T = max_iter`` rounds of MWAL; each best response stored as the learner's library rules say.

    Round 1's folded weight is 0, for which every policy is a best response: with transfer
    the stored policy closest to ``mu_E`` in the sup norm (free), else the optimal policy of
    a random unit-L1 weight (one solve, as the projection's ``pi_0``).
    """
    k, gamma, T = mdp.n_features, mdp.gamma, settings.max_iter
    beta = 1.0 / (1.0 + math.sqrt(2.0 * math.log(2 * k) / T))
    counters = StrategyCounters()
    W = np.ones(2 * k)
    iterates: list[int] = []
    payoff = 0.0
    for t in range(1, T + 1):
        shares = W / W.sum()
        w_hat = normalise(shares[:k] - shares[k:])
        counters.iterations += 1
        index = _best_response(mdp, work, key, mu_expert, w_hat, t, iterates, settings, counters, transfer)
        mu = work.mu[index]
        gains = _payoffs(mu, mu_expert, gamma)
        payoff += float(shares @ gains)
        W = W * beta ** gains
        W /= W.max()  # the shares are unchanged; the weights never underflow
        iterates.append(index)
        if settings.progress is not None:
            running = np.mean([work.mu[i] for i in iterates], axis=0)
            settings.progress(key, t, float(np.abs(running - mu_expert).max()))
    ids, counts = np.unique(np.asarray(iterates), return_counts=True)
    mixture = counts / T
    mu_uniform = mixture @ work.mus()[ids]
    error = float(np.abs(mu_uniform - mu_expert).max())
    counters.status = "matched" if error <= settings.tol else "max_iter"
    uniform = HullPoint(policy_ids=ids, mixture=mixture, mu=mu_uniform, error=error)
    # min_i G_i(uniform) <= v* <= mean payoff (+ (1 - gamma) eps / 4 with transfer), G = (2 - (1 - gamma) e) / 4
    slack = settings.epsilon if transfer else 0.0
    lower = max(0.0, (2.0 - 4.0 * payoff / T) / (1.0 - gamma) - slack)
    bounds = GameBounds(error, lower, 4.0 * regret(T, k) / (1.0 - gamma) + slack)
    return Run(counters, uniform), bounds


def _best_response(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, w_hat: np.ndarray | None,
                   t: int, iterates: list[int], settings: Settings, counters: StrategyCounters,
                   transfer: bool) -> int:
    """The working-library id of round ``t``'s best response to ``w_hat`` (None: the zero weight)."""
    epsilon = settings.epsilon if transfer else float("nan")
    if w_hat is None:
        if iterates:
            return iterates[-1]  # every policy is a best response to the zero weight
        if transfer and len(work):
            return int(nearest_sup(work, mu_expert))
        w_hat = normalise(settings.rng.uniform(-1.0, 1.0, size=mdp.n_features))
        assert w_hat is not None
    elif transfer and len(work):
        init, found = work.epsilon_better(mdp, w_hat, epsilon=epsilon, counters=counters,
                                          solver_tol=settings.solver_tol)
        if found is None:
            return init
        counters.policies_added += 1
        return work.add(NewPolicy(found.policy, w_hat, found.mu, key, t, epsilon), found.evaluation())
    solution = optimal_policy(mdp, w_hat, tol=settings.solver_tol, mu_tol=settings.mu_tol)
    counters.solves += 1
    counters.policies_added += 1
    counters.certified(solution.mu_bound)
    return work.add(NewPolicy(solution.policy, w_hat, solution.mu, key, t, epsilon), solution.evaluation())


def nearest_sup(work: WorkingLibrary, mu_expert: np.ndarray) -> int:
    """The stored policy nearest ``mu_E`` in the sup norm (ties to the lowest id)."""
    return int(np.argmin(np.abs(work.mus() - mu_expert).max(axis=1)))


def with_transfer(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings) -> Run:
    """MWAL whose best responses come through the library (epsilon-optimal; section 9)."""
    return game(mdp, work, key, mu_expert, settings, transfer=True)[0]


def from_scratch(mdp: MDP, work: WorkingLibrary, key: StrategyKey, mu_expert: np.ndarray, settings: Settings) -> Run:
    """Syed & Schapire's MWAL: a cold exact solve every round, every best response stored."""
    return game(mdp, work, key, mu_expert, settings, transfer=False)[0]


LEARNER = Learner("mwal", "sup", with_transfer, from_scratch)
