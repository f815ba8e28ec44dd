"""BiCGSTAB on a policy's diagonally scaled systems, for the certified evaluation (docs/planning.md).

Both of a policy's systems are ``(I - K) x = b`` with ``K`` the policy's self-loop-eliminated
rows ``G_pi`` (values) or their transpose (occupancy): the diagonal scaling the sweeps use.
The sweeps are the Neumann series of that system, a polynomial in ``K`` fixed in advance;
BiCGSTAB (van der Vorst 1992) picks its polynomial from the residuals. Where the spectrum of
``K`` is clustered (mini-golf: a shot spreads the ball far, so most modes decay at once) it
needs 10-15 iterations where the sweeps need 200; where it fills the disk of radius gamma (the
grid world's local moves) it is no better than the sweeps, and says so early by its rate.

It is not a certificate: its recursive residual only says when to stop, and the caller checks
the answer against the model's own arrays (:mod:`irlx.planning.certified`). A breakdown, a
stall, a rate too slow for the budget or an exhausted budget returns no answer, and the caller
falls back to the next route.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from irlx.scipy_private import Rows, csr_matvec_add

#: Iterations without the residual halving after which BiCGSTAB counts as stalled.
STALL_ITERATIONS = 20
#: From this iteration on, BiCGSTAB gives up once the rate reached so far predicts more iterations than its budget.
PREDICT_FROM = 12
#: Times BiCGSTAB restarts from its own iterate when its recursive residual has drifted from the true one.
RESTARTS = 2
#: A breakdown: ``|(s, r)|`` or ``|(s, v)|`` below this fraction of the product of the norms (``s`` the shadow).
BREAKDOWN = 1e-30


@dataclass(frozen=True)
class KrylovResult:
    """``x`` (None when BiCGSTAB gave up), the iterations spent and why it ended.

    ``status`` is one of ``"converged"``, ``"breakdown"``, ``"stall"``, ``"slow"`` (the rate
    predicted more than the budget, or fell behind the rival's pace), ``"budget"``, ``"drift"``
    (the true residual failed where the recursive one passed, after every restart).
    """

    x: np.ndarray | None
    iterations: int
    status: str


class ScaledSystem:
    """``A x = x - K x`` for a policy's scaled rows ``K`` (a CSR matrix or gathered rows)."""

    def __init__(self, rows: Rows | object) -> None:
        self.rows = rows
        self._product: np.ndarray | None = None

    def apply(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out = x - K x``, through one preallocated buffer."""
        if self._product is None or self._product.shape != x.shape:
            self._product = np.empty_like(x)
        product = self._product
        product.fill(0.0)
        csr_matvec_add(self.rows, x, product)
        np.subtract(x, product, out=out)
        return out


def bicgstab(system: ScaledSystem, b: np.ndarray, x0: np.ndarray, *, measure: Callable[[np.ndarray], float],
             goal: float, budget: int, pace: float | None = None) -> KrylovResult:
    """BiCGSTAB for ``system``'s ``A x = b`` from ``x0`` until ``measure(r) <= goal`` for the residual ``r``.

    The test is made on the recursive residual, then on the true one ``b - A x``; if that fails,
    BiCGSTAB restarts from ``x`` (at most ``RESTARTS`` times). ``budget`` bounds the iterations
    over every restart. ``pace``, when given, is the reduction per iteration a rival route
    achieves for the same work: from ``PREDICT_FROM`` iterations on, BiCGSTAB gives up as soon as
    it is behind it.
    """
    x = np.array(x0, dtype=np.float64, copy=True)
    spent = 0
    for _ in range(RESTARTS + 1):
        r = b - system.apply(x, np.empty_like(x))
        value = measure(r)
        if not math.isfinite(value):
            return KrylovResult(None, spent, "breakdown")
        if value <= goal:
            return KrylovResult(x, spent, "converged")
        status, spent = _iterate(system, x, r, measure, goal, budget, spent, pace)
        if status != "converged":
            return KrylovResult(None, spent, status)
    r = b - system.apply(x, np.empty_like(x))
    return KrylovResult(x, spent, "converged") if measure(r) <= goal else KrylovResult(None, spent, "drift")


class _Products:
    """Inner products and norms by numpy's own loops into one scratch vector, not BLAS.

    OpenBLAS hands a 10^5-entry dot product to its threads, whose start-up and spinning cost
    more than the product on a busy machine (7 ms a call where 0.1 ms is the loop's own time).
    """

    def __init__(self, like: np.ndarray) -> None:
        self.scratch = np.empty_like(like)

    def dot(self, a: np.ndarray, b: np.ndarray) -> float:
        np.multiply(a, b, out=self.scratch)
        return float(self.scratch.sum())

    def norm(self, a: np.ndarray) -> float:
        return math.sqrt(self.dot(a, a))


def _shadow(r: np.ndarray) -> np.ndarray:
    """The fixed shadow residual: ``r`` plus a dense deterministic vector of its size (a Weyl sequence).

    ``r`` alone is the textbook choice, but a sparse start (an ``alpha`` on a few states) or
    one that is an eigenvector of the system (a uniform ``alpha`` against a stochastic
    ``P^T``) spans too little of the shadow space, and BiCGSTAB breaks down.
    """
    weyl = np.modf(np.arange(1, r.shape[0] + 1) * 0.6180339887498949)[0] - 0.5
    products = _Products(r)
    return r + weyl * (products.norm(r) / max(products.norm(weyl), 1e-300))


def _iterate(system: ScaledSystem, x: np.ndarray, r: np.ndarray, measure: Callable[[np.ndarray], float],
             goal: float, budget: int, spent: int, pace: float | None) -> tuple[str, int]:
    """One BiCGSTAB run from ``x`` (updated in place) and its residual ``r``: ``(status, iterations so far)``."""
    shadow = _shadow(r)
    products = _Products(r)
    shadow_norm = products.norm(shadow)
    rho_prev = alpha = omega = 1.0
    p, v = np.zeros_like(r), np.zeros_like(r)
    s, t, step = np.empty_like(r), np.empty_like(r), np.empty_like(r)
    first = measure(r)
    history = [first]
    began = spent
    while spent < budget:
        spent += 1
        rho = products.dot(shadow, r)
        if not abs(rho) > BREAKDOWN * shadow_norm * products.norm(r) or omega == 0.0:
            return "breakdown", spent
        beta = (rho / rho_prev) * (alpha / omega)
        np.multiply(v, omega, out=step)
        p -= step  # p = r + beta (p - omega v)
        p *= beta
        p += r
        system.apply(p, v)
        denominator = products.dot(shadow, v)
        if not abs(denominator) > BREAKDOWN * shadow_norm * products.norm(v):
            return "breakdown", spent
        alpha = rho / denominator
        np.multiply(v, alpha, out=step)
        np.subtract(r, step, out=s)
        if measure(s) <= goal:
            np.multiply(p, alpha, out=step)
            x += step
            return "converged", spent
        system.apply(s, t)
        tt = products.dot(t, t)
        omega = products.dot(t, s) / tt if tt > 0.0 else 0.0
        np.multiply(p, alpha, out=step)
        x += step
        np.multiply(s, omega, out=step)
        x += step
        np.multiply(t, omega, out=step)
        np.subtract(s, step, out=r)
        rho_prev = rho
        value = measure(r)
        if not math.isfinite(value):
            return "breakdown", spent
        if value <= goal:
            return "converged", spent
        history.append(value)
        best = min(history)
        if len(history) > STALL_ITERATIONS and not best < 0.5 * min(history[:-STALL_ITERATIONS]):
            return "stall", spent
        done = spent - began
        if done >= PREDICT_FROM and (_predicted(first, best, goal, done) > budget - began
                                     or (pace is not None and best > first * pace**done)):
            return "slow", spent
    return "budget", spent


def _predicted(first: float, best: float, goal: float, done: int) -> float:
    """Iterations to bring ``first`` down to ``goal`` at the rate that brought it to ``best`` in ``done``."""
    if not 0.0 < best < first or not goal > 0.0:
        return math.inf
    return done * math.log(goal / first) / math.log(best / first)
