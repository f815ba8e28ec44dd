"""Maximum causal entropy IRL (Ziebart 2010), discounted and stationary (docs/algorithm.md, section 9).

For a reward ``r = Phi theta`` (``theta`` unnormalised: its size is the inverse temperature)
the soft Bellman equation ``V(s) = log sum_a exp(r(s) + gamma sum_s' P(s' | s, a) V(s'))``
has one solution, and the soft policy ``pi(a | s) = exp(Q(s, a) - V(s))`` maximises
``theta^T mu_pi + H_pi`` over all stationary policies, ``H_pi`` the discounted causal
entropy; :func:`irlx.planning.soft.soft_solve` finds it. :func:`fit`
minimises the convex dual ``alpha^T V_theta - theta^T mu_E``, whose gradient is
``mu_theta - mu_E``, with scipy's L-BFGS-B, each ``|theta_i|`` capped: a deterministic expert
has no finite ``theta``, and the cap is the lowest temperature irlx allows (status ``capped``).

Where the features span a constant reward (``Phi c = 1``: one-hot features, or features summing
to a constant, as mini-golf's), every policy's ``mu`` has ``c^T mu = 1 / (1 - gamma)``, while
demonstrations of ``L`` steps give ``c^T mu_E = (1 - gamma^L) / (1 - gamma)``: the dual then
falls without end along ``c``, a direction that changes no policy. :func:`target` rescales such
an ``mu_E`` to the mass every policy has, and :func:`fit` matches that (docs/algorithm.md,
section 9, "The demonstrations' missing mass").
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from irlx.defaults import THETA_CAP
from irlx.errors import UsageError
from irlx.hull import epsilon_better_possible
from irlx.model import MDP
from irlx.planning.cache import planning_cache
from irlx.planning.soft import SoftSolution, soft_solve

#: The features span a constant reward when the least-squares ``c`` of ``Phi c = 1`` leaves no residual
#: above this (a sum of features that is exactly constant leaves rounding, about 1e-15).
CONSTANT_TOL = 1e-9
#: Above this many features only a constant row sum is looked for: the least-squares solve costs ``N k^2``
#: (4536 x 13 on mini-golf: under a millisecond; one-hot features of 10^4 states: minutes).
CONSTANT_SOLVE_FEATURES = 512


def constant_weight(mdp: MDP) -> np.ndarray | None:
    """``c`` with ``Phi c = 1``, a weight whose reward is the constant 1; None where the features span no constant.

    The rows of ``P`` and ``alpha`` sum to 1, so every policy's occupancy has mass ``1 / (1 - gamma)`` and
    ``c^T mu_pi = 1 / (1 - gamma)`` for every policy. Rows of one sum ``s`` (one-hot features) give
    ``c = 1 / s``; else, up to ``CONSTANT_SOLVE_FEATURES`` features, the least-squares solution of
    ``Phi c = 1``. Made once a model.
    """
    def build() -> np.ndarray | None:
        features = mdp.features
        sums = features.sum(axis=1)
        if abs(float(sums[0])) > 0.0 and float(np.abs(sums - sums[0]).max()) <= CONSTANT_TOL * abs(float(sums[0])):
            weight = np.full(mdp.n_features, 1.0 / float(sums[0]))
        elif mdp.n_features <= CONSTANT_SOLVE_FEATURES:
            weight = np.linalg.lstsq(features, np.ones(mdp.n_states), rcond=None)[0]
        else:
            return None
        if float(np.abs(features @ weight - 1.0).max()) > CONSTANT_TOL:
            return None
        return weight

    return planning_cache(mdp).get("constant_weight", build)


def target_scale(mdp: MDP, mu_expert: np.ndarray) -> float:
    """By how much :func:`target` rescales ``mu_E``: ``1 / ((1 - gamma) c^T mu_E)``, or exactly 1 where it does not.

    ``mu_E`` is left as it is (1) where the features span no constant, where its mass is already the
    model's (to 1e-12) or where it has none to rescale.
    """
    weight = constant_weight(mdp)
    if weight is None:
        return 1.0
    mass, full = float(weight @ np.asarray(mu_expert, dtype=np.float64)), 1.0 / (1.0 - mdp.gamma)
    if not (mass > 0.0 and np.isfinite(mass)) or abs(mass - full) <= 1e-12 * full:
        return 1.0
    return full / mass


def target(mdp: MDP, mu_expert: np.ndarray) -> np.ndarray:
    """The ``mu`` MCE matches for ``mu_E``: ``mu_E`` rescaled to the discounted mass every policy has.

    Where the features span a constant (:func:`constant_weight`), ``c^T mu_E`` is the mass of the
    demonstrations' discounted weights, ``(1 - gamma^L) / (1 - gamma)`` for episodes of ``L`` steps,
    and every policy has ``1 / (1 - gamma)``: matching ``mu_E`` itself would drive ``theta`` along
    ``-c`` without end (the dual falls by ``1 / (1 - gamma) - c^T mu_E`` per unit), a direction that
    changes no policy. Rescaled by :func:`target_scale`, the unseen tail of each episode counts as
    its seen part's average.
    """
    mu_expert = np.asarray(mu_expert, dtype=np.float64)
    scale = target_scale(mdp, mu_expert)
    return mu_expert if scale == 1.0 else mu_expert * scale


def dual(mdp: MDP, theta: np.ndarray, mu_expert: np.ndarray, *,
         start: SoftSolution | None = None) -> tuple[float, np.ndarray, SoftSolution]:
    """The convex dual ``alpha^T V_theta - theta^T mu_E``, its gradient ``mu_theta - mu_E``, and the solution.

    ``start`` is a nearby ``theta``'s solution: its values and occupancy are the solve's guesses (fewer
    iterations, the same answer).
    """
    solution = _solve_near(mdp, theta, start)
    return solution.value - float(theta @ mu_expert), solution.mu - mu_expert, solution


def _solve_near(mdp: MDP, theta: np.ndarray, near: SoftSolution | None) -> SoftSolution:
    """``soft_solve`` from a nearby ``theta``'s solution's values and occupancy (from nothing without one)."""
    if near is None:
        return soft_solve(mdp, theta)
    return soft_solve(mdp, theta, start=near.values, start_occupancy=near.occupancy)


@dataclass(frozen=True, eq=False)
class MceFit:
    """A fitted ``theta``: its soft solution, ``||mu_theta - mu_E'||_2``, the dual, the optimiser's counts.

    ``target`` is ``mu_E'``, the ``mu`` matched: :func:`target` of the expert's ``mu_E``.

    ``status``: ``matched`` (error within tol), ``capped`` (some ``|theta_i|`` at the cap: the
    expert is (nearly) deterministic; ``theta / ||theta||_1`` still points the right way), or
    ``stopped`` (L-BFGS-B ended on its own criteria short of tol).
    """

    theta: np.ndarray
    solution: SoftSolution
    error: float
    dual: float
    iterations: int
    evaluations: int
    status: str
    target: np.ndarray


def fit(mdp: MDP, mu_expert: np.ndarray, *, start: np.ndarray | None = None, tol: float = 1e-8,
        cap: float = THETA_CAP, max_iterations: int = 500,
        on_iteration: Callable[[int, float], None] | None = None) -> MceFit:
    """Maximum causal entropy IRL for one expert: ``theta`` whose soft policy matches ``mu_E``.

    ``start`` is the first ``theta`` (the transfer's best stored one; None: 0, the
    uniform policy). The fit matches :func:`target` of ``mu_E`` (``mu_E`` at the model's mass);
    the dual's gradient is the feature error, so L-BFGS-B stops when its sup norm is within
    ``tol`` (or the cap binds). ``on_iteration(i, error)`` hears of each L-BFGS-B iteration
    ``i`` (from 1) and the L2 feature error of its latest evaluation.
    """
    mu_expert = target(mdp, mu_expert)
    if not cap > 0:
        raise UsageError(f"the theta cap must be positive, got {cap}")
    k = mdp.n_features
    theta0 = np.zeros(k) if start is None else np.clip(np.asarray(start, dtype=np.float64), -cap, cap)
    evaluations = 0
    last: list[SoftSolution] = []  # the latest evaluation: the answer's, when L-BFGS-B ends there

    def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
        nonlocal evaluations
        evaluations += 1
        value, gradient, solution = dual(mdp, np.array(theta, dtype=np.float64), mu_expert,
                                         start=last[0] if last else None)
        last[:] = [solution]
        return value, gradient

    iterations = 0

    def report(_: np.ndarray) -> None:  # given to L-BFGS-B only with an on_iteration, after an evaluation
        nonlocal iterations
        iterations += 1
        assert on_iteration is not None
        on_iteration(iterations, float(np.linalg.norm(last[0].mu - mu_expert)))

    result = minimize(objective, theta0, jac=True, method="L-BFGS-B", bounds=[(-cap, cap)] * k,
                      callback=report if on_iteration is not None else None,
                      options={"gtol": tol, "ftol": 0.0, "maxiter": max_iterations, "maxcor": 20})
    theta = np.asarray(result.x, dtype=np.float64)
    if last and np.array_equal(last[0].theta, theta):
        solution = last[0]
    else:
        evaluations += 1
        solution = _solve_near(mdp, theta, last[0] if last else None)
    error = float(np.linalg.norm(solution.mu - mu_expert))
    if float(np.abs(solution.mu - mu_expert).max()) <= tol:
        status = "matched"
    elif np.any(np.abs(theta) >= cap * (1.0 - 1e-12)):
        status = "capped"
    else:
        status = "stopped"
    return MceFit(theta, solution, error, solution.value - float(theta @ mu_expert), int(result.nit), evaluations,
                  status, mu_expert)


def soft_slack(theta: np.ndarray, entropy: float) -> float:
    """``H / ||theta||_1``: by how much any policy can beat a soft-optimal one at its unit-L1 weight.

    The soft policy maximises ``theta^T mu + H`` and every policy has ``H >= 0``, so every
    policy's ``mu`` has ``theta^T (mu - mu_soft) <= H_soft``; divided by ``||theta||_1``.
    """
    return float(entropy) / float(np.abs(theta).sum())


def soft_epsilon_better_ruled_out(mdp: MDP, w_hat: np.ndarray, mus: np.ndarray, weights: np.ndarray,
                                  slacks: np.ndarray, epsilon: float) -> str | None:
    """The soft forms of the distance test (eq. 10) and the LP test (eq. 11), over stored soft policies.

    ``mus``, ``weights`` (unit L1, ``theta_i / ||theta_i||_1``) and ``slacks`` (``H_i / ||theta_i||_1``)
    describe the stored soft policies; ``pi_init`` is the best of them at ``w_hat`` (eq. 3).
    Returns ``"distance"`` or ``"lp"``, the test that proves no policy is epsilon-better than
    ``pi_init`` at ``w_hat``, or None when one may be. Each reduces to the hard test as every
    slack goes to 0 (the temperature to 0).
    """
    upper = 1.0 / (1.0 - mdp.gamma)
    init = int(np.argmax(mus @ w_hat))
    # w_hat^T (mu - mu_init) <= (w_hat - w_i)^T (mu - mu_i) + w_i^T (mu - mu_i)
    #                        <= ||w_hat - w_i||_2 sqrt(k) / (1 - gamma) + s_i
    radius = (epsilon - np.asarray(slacks)) * (1.0 - mdp.gamma) / np.sqrt(mdp.n_features)
    if np.any(np.linalg.norm(weights - w_hat, axis=1) < radius):
        return "distance"
    if not epsilon_better_possible(w_hat, mus[init], weights, mus, epsilon, upper, slack=slacks):
        return "lp"
    return None
