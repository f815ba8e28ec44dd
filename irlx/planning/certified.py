"""Certified solves of a policy's two systems: every answer comes with a bound on its error (docs/planning.md).

A policy's occupancy ``d`` solves ``(I - gamma P_pi^T) d = alpha`` and its values ``V`` solve
``(I - gamma P_pi) V = R``. Whatever computed them, the residual certifies them: with
``r = alpha - (I - gamma P_pi^T) d``, ``||d - d*||_1 <= ||r||_1 / (1 - gamma)``, and with
``r = R - (I - gamma P_pi) V``, ``||V - V*||_inf <= ||r||_inf / (1 - gamma)``. So
``mu = Phi^T d`` is within ``max_s ||Phi_s||_1 ||d - d*||_1`` of the exact one in L1.

Four routes, the cheapest that applies first, each checked by its residual:

- the caller's guess (a start policy's occupancy or values), already within the tolerance;
- BiCGSTAB on the diagonally scaled system from that guess (:mod:`irlx.planning.krylov`),
  abandoned early where its rate shows it would cost more than the route after it;
- sweeps of the policy's self-loop-eliminated rows (the Neumann series, preconditioned by
  the diagonal) from that guess: linear in the nonzeros, no factorisation, no fill; stopped
  when the residual certifies the tolerance, abandoned when it stalls or the budget runs out;
- a sparse LU (:class:`~irlx.planning.factor.PolicyFactor`), refined against itself, the
  fallback for every failure of the above.

No route returns without its bound; one that cannot meet the tolerance raises
:class:`~irlx.errors.SolverError` with the best bound it reached.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from irlx.defaults import MU_TOL  # the requested bound on mu's relative error, ||mu - mu*||_1 / ||mu||_1
from irlx.errors import ParameterError, SolverError
from irlx.model import MDP
from irlx.planning.cache import planning_cache
from irlx.planning.factor import PolicyFactor
from irlx.planning.krylov import ScaledSystem, bicgstab
from irlx.planning.operator import bellman_operator
from irlx.scipy_private import csr_matvec_add

#: Sweeps without the residual halving after which the sweeps count as stalled and the LU takes over.
STALL_SWEEPS = 60
#: Models with at most this many states evaluate by LU first: below it a tuned LU costs about as much as the
#: sweeps, above it its fill grows faster than the model (docs/planning.md, "Certified evaluation").
DIRECT_MAX_STATES = 50_000
#: Sweeps are tried only when at most this many are predicted (``log(tol / r0) / log(gamma)``).
MAX_SWEEPS = 3000
#: BiCGSTAB's iterations at most where an LU is the next route (mini-golf certifies in 10-15; docs/planning.md).
KRYLOV_ITERATIONS = 40
#: Where an LU is the next route, BiCGSTAB stops an occupancy at this fraction of the accuracy mu asks (or ten
#: times the rounding allowance, if more): a few more iterations where it converges fast keep mu as close to the
#: exact one as an LU's, so no result moves with the route. Where sweeps come next it stops where they would, at
#: half the accuracy asked; so do the values, asked for a hundredth of the noise width already.
KRYLOV_MARGIN = 1e-3
#: Sweeps one BiCGSTAB iteration costs (two products with the rows and about ten vector passes), for its budget
#: where sweeps are the next route.
KRYLOV_SWEEPS_PER_ITERATION = 2.5
#: Where sweeps come next, BiCGSTAB must shrink its residual this many times faster (in orders of magnitude per
#: work) than they would: on the grid world it only keeps level with them, and trying it is then a loss.
KRYLOV_AHEAD = 2.0
#: BiCGSTAB is tried on a model whose LU is available until it has been abandoned this many times more than it
#: succeeded there (its spectrum does not suit it: the grid world).
KRYLOV_GIVE_UP = 2
#: Unit roundoff, for the rounding allowance added to every bound.
_EPS = float(np.finfo(np.float64).eps)


def use_krylov(mdp: MDP, on: bool) -> None:
    """Whether ``mdp``'s certified solves may try BiCGSTAB (on unless switched off: a test comparing the routes).

    A setting of the model's planning cache, like every other thing its solves keep.
    """
    planning_cache(mdp).put("krylov", bool(on))


def resolve_mu_tol(mu_tol: float | None) -> float:
    """``mu_tol`` if given (a caller's ``--mu-tol``), else ``MU_TOL``; a tolerance outside (0, 1) is refused."""
    if mu_tol is None:
        return MU_TOL
    if not (math.isfinite(mu_tol) and 0.0 < mu_tol < 1.0):
        raise ParameterError("mu_tol", f"must be a relative error between 0 and 1, got {mu_tol}")
    return mu_tol


def mu_rounding_floor(mdp: MDP) -> float:
    """About the least relative error of mu that double precision lets a residual certify on ``mdp``.

    :meth:`PolicySystems.occupancy_rounding` for an occupancy of mass ``1 / (1 - gamma)``, with
    every state that some action reaches ``s'`` from counted in column ``s'`` (a bound over
    policies), relative to the mu of an occupancy spread evenly over the states. It grows as
    ``1 / (1 - gamma)``: about ``5e-10`` at gamma 0.99999 on the grid world, above the default
    ``MU_TOL``; a solve that cannot reach its tolerance says so with the policy's own figure.
    """
    gamma = mdp.gamma
    n = mdp.n_states
    width = int(np.max(np.bincount(union_pattern(mdp).indices, minlength=n), initial=0)) + 2
    n_u = width * _EPS
    mass = 1.0 / (1.0 - gamma)
    absolute = n_u / (1.0 - n_u) * (1.0 + (1.0 + gamma) * mass) / (1.0 - gamma)
    rows = mdp.features.sum(axis=1)
    mean = float(rows.mean()) * mass
    return float(rows.max()) * absolute / mean if mean > 0 else math.inf


def union_pattern(mdp: MDP) -> sp.csr_matrix:
    """``(N, N)``: an entry ``(s, s')`` wherever some action moves ``s`` to ``s'`` (stored zeros too), each once.

    Summed one action's block at a time, so that it takes memory for the union, not for every stacked entry; a
    block whose pattern is the first block's (every action of the grid world reaches the same cells) adds nothing
    and is skipped after one comparison.
    """
    P, n = mdp.transitions, mdp.n_states
    union = sp.csr_matrix((n, n), dtype=np.int32)
    first = slice(P.indptr[0], P.indptr[n])
    for a in range(mdp.n_actions):
        lo, hi = P.indptr[a * n], P.indptr[(a + 1) * n]
        indptr = P.indptr[a * n:(a + 1) * n + 1] - lo
        if a and np.array_equal(indptr, P.indptr[:n + 1]) and np.array_equal(P.indices[lo:hi], P.indices[first]):
            continue  # the same pattern as the first block
        block = sp.csr_matrix((np.ones(hi - lo, dtype=np.int32), P.indices[lo:hi], indptr), shape=(n, n))
        union = union + block  # ones: no sum is zero, so no entry drops out
    return union


def sweeps_first(mdp: MDP) -> bool:
    """Whether ``mdp`` is evaluated by certified sweeps before any LU (more than ``DIRECT_MAX_STATES`` states)."""
    return mdp.n_states > DIRECT_MAX_STATES


@dataclass(frozen=True)
class Certificate:
    """How a solve's answer was obtained and how far from the exact one it can be.

    ``bound`` is the certified error (absolute: L1 for an occupancy, sup norm for values),
    ``method`` one of ``"start"`` (the guess already met it), ``"krylov"``, ``"sweeps"``, ``"lu"``;
    ``sweeps`` counts the sweeps spent and ``iterations`` the BiCGSTAB iterations, also on a route
    later abandoned.
    """

    bound: float
    method: str
    sweeps: int = 0
    iterations: int = 0


@dataclass
class KrylovRecord:
    """How BiCGSTAB has fared on one model (kept in its planning cache): whether it is still worth a try."""

    converged: int = 0
    abandoned: int = 0

    def worth_trying(self) -> bool:
        return self.abandoned < self.converged + KRYLOV_GIVE_UP

    def note(self, success: bool) -> None:
        if success:
            self.converged += 1
        else:
            self.abandoned += 1


def krylov_record(mdp: MDP, system: str) -> KrylovRecord:
    """The model's :class:`KrylovRecord` for ``system`` (``"values"`` or ``"occupancy"``), made on first use."""
    return planning_cache(mdp).get(f"krylov_{system}", KrylovRecord)


def krylov_worth_trying(mdp: MDP, system: str) -> bool:
    """Whether BiCGSTAB is still worth a try on ``system`` of this model.

    The values try it only while the occupancy does too: where the occupancy needs an LU (or
    sweeps) BiCGSTAB has shown the model's spectrum does not suit it, and a policy whose
    occupancy needs its LU gets its values from that LU at the cost of one triangular solve.
    """
    if not planning_cache(mdp).get("krylov", lambda: True):
        return False
    occupancy = krylov_record(mdp, "occupancy").worth_trying()
    return occupancy if system == "occupancy" else occupancy and krylov_record(mdp, "values").worth_trying()


class PolicySystems:
    """A policy's self-loop-eliminated rows ``G_pi`` (values) and their transpose (occupancy), built on demand.

    ``G_pi = gamma P_pi`` without its diagonal, row ``s`` divided by ``1 - gamma P(s|s, pi(s))``
    (the operator's rows of the policy); ``scale`` is that divisor's inverse. The value
    system is then ``V = scale R + G_pi V`` and, for ``z = d / scale``, the occupancy system
    ``z = alpha + G_pi^T z``, each residual the difference of two successive sweeps.
    """

    def __init__(self, mdp: MDP, policy: np.ndarray) -> None:
        self.mdp, self.policy = mdp, policy
        n = mdp.n_states
        op = bellman_operator(mdp)
        self.rows_index = policy * n + np.arange(n)
        self.scale = op.scale[self.rows_index]
        self._op = op
        self._rows: sp.csr_matrix | None = None
        self._transposed: sp.csr_matrix | None = None
        self._factor: PolicyFactor | None = None
        self._matrix: sp.csr_matrix | None = None
        self._width: int | None = None
        self._row_width: int | None = None
        self.feature_sums = mdp.features.sum(axis=1)  # ||Phi_s||_1: the features lie in [0, 1]
        self.feature_rows = float(np.max(self.feature_sums, initial=0.0))

    @property
    def rows(self):
        if self._rows is None:
            self._rows = self._op.policy_rows(self.rows_index)
        return self._rows

    @property
    def transposed(self) -> sp.csr_matrix:
        if self._transposed is None:
            rows = self.rows
            n = self.mdp.n_states
            self._transposed = sp.csr_matrix((rows.data, rows.indices, rows.indptr), shape=(n, n)).T.tocsr()
        return self._transposed

    def factor(self) -> PolicyFactor:
        """The policy's LU (made once, on first use)."""
        if self._factor is None:
            self._factor = PolicyFactor(self.mdp, self.policy)
        return self._factor

    def has_factor(self) -> bool:
        return self._factor is not None

    @property
    def matrix(self) -> sp.csr_matrix:
        """``P_pi``, gathered from the model's own transitions: what every certificate is checked against."""
        if self._matrix is None:
            self._matrix = self.mdp.transitions[self.rows_index]
        return self._matrix

    def check_occupancy(self, d: np.ndarray) -> tuple[np.ndarray, float]:
        """``(r, relative bound of mu)`` for ``r = alpha - (I - gamma P_pi^T) d``, from the model's arrays alone.

        Independent of the sweeps' rows and of any LU, so a fault in either cannot certify itself.
        """
        r = self.mdp.alpha - d + self.mdp.gamma * (self.matrix.T @ d)
        bound = float(np.abs(r).sum()) / (1.0 - self.mdp.gamma) + self.occupancy_rounding(d)
        return r, self.mu_relative_bound(d, bound) if np.isfinite(bound) else math.inf

    def check_values(self, reward: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, float]:
        """``(r, sup-norm bound)`` for ``r = R - (I - gamma P_pi) V``, from the model's arrays alone."""
        r = reward - values + self.mdp.gamma * (self.matrix @ values)
        bound = float(np.max(np.abs(r), initial=0.0)) / (1.0 - self.mdp.gamma) + self.value_rounding(reward)
        return r, bound if np.isfinite(bound) else math.inf

    def value_rounding(self, reward: np.ndarray) -> float:
        """What rounding can hide from a value residual, in ``||V - V*||_inf`` (as :meth:`occupancy_rounding`)."""
        if self._row_width is None:
            self._row_width = int(np.max(np.diff(self.matrix.indptr), initial=0)) + 2
        n_u = self._row_width * _EPS
        gamma = self.mdp.gamma
        largest = float(np.max(np.abs(reward), initial=0.0))
        return n_u / (1.0 - n_u) * (largest + (1.0 + gamma) * largest / (1.0 - gamma)) / (1.0 - gamma)

    # -- the occupancy -------------------------------------------------------------------------------------

    def occupancy_residual(self, d: np.ndarray) -> tuple[np.ndarray, float]:
        """``(alpha + G^T z, ||r||_1)`` for ``z = d / scale``: the next sweep's ``z`` and ``d``'s residual."""
        z = d / self.scale
        following = self.mdp.alpha.copy()
        csr_matvec_add(self.transposed, z, following)
        return following, float(np.abs(following - z).sum())

    def occupancy_rounding(self, d: np.ndarray) -> float:
        """What rounding can hide from a computed residual, as an allowance in ``||d - d*||_1``.

        Each entry of ``alpha - d + gamma P_pi^T d`` sums at most ``w + 2`` products (``w`` the
        most entries in a column of ``P_pi``), so its rounding error is at most
        ``gamma_{w+2} (|alpha| + |d| + gamma P_pi^T |d|)`` (Higham's ``gamma_n = n u / (1 - n u)``);
        in L1 that is ``gamma_{w+2} (1 + (1 + gamma) ||d||_1)``, divided by ``1 - gamma`` as the residual is.
        """
        if self._width is None:
            columns = np.bincount(self.matrix.indices, minlength=self.mdp.n_states)  # entries per column
            self._width = int(np.max(columns, initial=0)) + 2
        n_u = self._width * _EPS
        gamma = self.mdp.gamma
        return n_u / (1.0 - n_u) * (1.0 + (1.0 + gamma) * float(np.abs(d).sum())) / (1.0 - gamma)

    def mu_relative_bound(self, d: np.ndarray, bound: float) -> float:
        """mu's relative error bound ``||mu - mu*||_1 / ||mu*||_1`` given ``||d - d*||_1 <= bound``."""
        absolute = self.feature_rows * bound
        if absolute == 0.0:
            return 0.0
        size = float(self.feature_sums @ d) - absolute  # ||mu||_1 = sum_s ||Phi_s||_1 d(s), Phi >= 0
        return absolute / size if size > 0 else math.inf

    def occupancy(self, mu_tol: float, *, guess: np.ndarray | None = None,
                  sweeps_first: bool = True) -> tuple[np.ndarray, Certificate]:
        """``d`` whose ``mu = Phi^T d`` is within ``mu_tol`` relative error, by the cheapest certified route.

        ``sweeps_first`` allows the sweeps (a large model, or a guess worth sweeping from);
        BiCGSTAB is tried whenever the policy has no LU yet and it has not failed on this model
        too often (:class:`KrylovRecord`). The certificate's ``bound`` is mu's relative error
        bound (see :meth:`mu_relative_bound`).
        """
        gamma = self.mdp.gamma
        spent = iterations = 0
        krylov = not self.has_factor() and krylov_worth_trying(self.mdp, "occupancy")
        if sweeps_first or krylov:
            d = guess if guess is not None else self.mdp.alpha * self.scale
            following, residual = self.occupancy_residual(d)
            bound = residual / (1.0 - gamma) + self.occupancy_rounding(d)
            if guess is not None and self.mu_relative_bound(d, bound) <= mu_tol:
                relative = self.check_occupancy(d)[1]
                if relative <= mu_tol:
                    return d, Certificate(relative, "start")
            # ||mu*||_1 estimated from d's shape, its mass being 1 / (1 - gamma) (alpha sums to 1)
            mass = float(np.abs(d).sum())
            estimate = float(self.feature_sums @ d) / (mass * (1.0 - gamma)) if mass > 0 else 0.0
            goal = mu_tol * estimate / max(self.feature_rows, 1e-300) / (1.0 + mu_tol)
            predicted = _predicted_sweeps(bound, goal, gamma)
            budget = self._krylov_budget(predicted, sweeps_first) if krylov else 0
            if budget:
                # z = d / scale solves (I - G^T) z = alpha with d's own residual
                found, relative, iterations = self._krylov(
                    "occupancy", self.mdp.alpha, d / self.scale, measure=_l1,
                    goal=self._krylov_goal(goal, d, sweeps_first) * (1.0 - gamma),
                    budget=budget, answer=lambda z: z * self.scale, check=lambda d: self.check_occupancy(d)[1],
                    tol=mu_tol, pace=self._sweeps_pace(sweeps_first))
                if found is not None:
                    return found, Certificate(relative, "krylov", iterations=iterations)
            if sweeps_first and predicted <= MAX_SWEEPS:
                found, _, spent = _sweep_occupancy(self, following, residual, mu_tol, goal)
                if found is not None:
                    relative = self.check_occupancy(found)[1]
                    if relative <= mu_tol:
                        return found, Certificate(relative, "sweeps", spent, iterations)
        d, relative = self._occupancy_by_lu(mu_tol)
        return d, Certificate(relative, "lu", spent, iterations)

    def _krylov_budget(self, predicted_sweeps: float, sweeps_next: bool) -> int:
        """BiCGSTAB's iterations: what the sweeps would cost when they come next, else ``KRYLOV_ITERATIONS``.

        Zero (no try) when a few sweeps finish the work.
        """
        if not sweeps_next or not math.isfinite(predicted_sweeps):
            return KRYLOV_ITERATIONS
        return int(min(predicted_sweeps, MAX_SWEEPS) / KRYLOV_SWEEPS_PER_ITERATION)

    def _sweeps_pace(self, sweeps_next: bool) -> float | None:
        """The pace BiCGSTAB must keep when sweeps come next: ``KRYLOV_AHEAD`` times their rate for its work."""
        return self.mdp.gamma ** (KRYLOV_AHEAD * KRYLOV_SWEEPS_PER_ITERATION) if sweeps_next else None

    def _krylov_goal(self, goal: float, d: np.ndarray, sweeps_next: bool) -> float:
        """The L1 accuracy BiCGSTAB aims ``d`` at: ``KRYLOV_MARGIN`` of ``goal`` before an LU, half before sweeps."""
        return 0.5 * goal if sweeps_next else max(KRYLOV_MARGIN * goal, 10.0 * self.occupancy_rounding(d))

    def _krylov(self, system: str, b: np.ndarray, x0: np.ndarray, *, measure: Callable[[np.ndarray], float],
                goal: float, budget: int, answer: Callable[[np.ndarray], np.ndarray],
                check: Callable[[np.ndarray], float], tol: float,
                pace: float | None) -> tuple[np.ndarray | None, float, int]:
        """BiCGSTAB on the scaled ``system`` (``"values"``: ``I - G``; ``"occupancy"``: ``I - G^T``).

        ``pace``: the sweeps' reduction for one iteration's work, when they are the next route.
        Returns ``(answer(x), its checked bound, iterations)``, the answer None unless the
        independent ``check`` certifies it within ``tol``; the outcome goes to the model's record.
        """
        rows = self.rows if system == "values" else self.transposed
        result = bicgstab(ScaledSystem(rows), b, x0, measure=measure, goal=goal, budget=budget, pace=pace)
        found = None if result.x is None else answer(result.x)
        bound = math.inf if found is None else check(found)
        krylov_record(self.mdp, system).note(bound <= tol)
        return (found if bound <= tol else None), bound, result.iterations

    def _occupancy_by_lu(self, mu_tol: float) -> tuple[np.ndarray, float]:
        factor = self.factor()
        d = factor.solve(self.mdp.alpha, values=False)
        best = math.inf
        for _ in range(3):  # refinement against the same LU: each step solves for the residual's correction
            r, relative = self.check_occupancy(d)
            best = min(best, relative)
            if relative <= mu_tol:
                return d, relative
            d = d + factor.solve(r, values=False)
        floor = self.mu_relative_bound(d, self.occupancy_rounding(d))
        why = "" if floor <= 0.5 * mu_tol else (
            f"; at gamma {self.mdp.gamma:.10g} the rounding of double precision alone allows {floor:.3g}, so a "
            f"looser tolerance ({{mu_tol}} {looser_mu_tol(floor)}) or a smaller gamma is needed")
        raise SolverError(f"mu cannot be certified to a relative error of {mu_tol:.3g}: the LU reached {best:.3g}{why}",
                          parameter="mu_tol")

    # -- the values ----------------------------------------------------------------------------------------

    def value_residual(self, base: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, float]:
        """``(scale R + G V, ||r||_inf)``: the next sweep and ``V``'s residual in the original system."""
        following = base.copy()
        csr_matvec_add(self.rows, values, following)
        return following, float(np.max(np.abs(following - values) / self.scale, initial=0.0))

    def values(self, reward: np.ndarray, tol: float, *, guess: np.ndarray | None = None,
               sweeps_first: bool = True) -> tuple[np.ndarray, Certificate]:
        """``V`` with ``||V - V*||_inf <= tol``, by the cheapest route that certifies it (as :meth:`occupancy`)."""
        gamma = self.mdp.gamma
        base = self.scale * reward
        spent = iterations = 0
        rounding = self.value_rounding(reward)
        # before sweeps (a large model) only once the occupancy has shown BiCGSTAB suits the model: the sweeps
        # from the search's values are few, and a try that fails would cost a good part of them
        krylov = not self.has_factor() and krylov_worth_trying(self.mdp, "values") and (
            not sweeps_first or krylov_record(self.mdp, "occupancy").converged > 0)
        if guess is not None and (sweeps_first or krylov):
            following, residual = self.value_residual(base, guess)
            bound = residual / (1.0 - gamma) + rounding
            if bound <= tol:
                return guess, Certificate(bound, "start")
            predicted = _predicted_sweeps(bound, tol, gamma)
            budget = self._krylov_budget(predicted, sweeps_first) if krylov and tol > rounding else 0
            if budget:
                found, bound, iterations = self._krylov(
                    "values", base, guess, measure=self._value_measure,
                    goal=0.5 * (tol - rounding) * (1.0 - gamma),
                    budget=budget, answer=lambda values: values,
                    check=lambda values: self.check_values(reward, values)[1], tol=tol,
                    pace=self._sweeps_pace(sweeps_first))
                if found is not None:
                    return found, Certificate(bound, "krylov", iterations=iterations)
            if sweeps_first and predicted <= MAX_SWEEPS:
                found, _, spent = _sweep_values(self, base, following, residual, tol, rounding)
                if found is not None:
                    bound = self.check_values(reward, found)[1]
                    if bound <= tol:
                        return found, Certificate(bound, "sweeps", spent, iterations)
        factor = self.factor()
        values = factor.solve(reward, values=True)
        best = (math.inf, values)
        for _ in range(3):  # refinement against the same LU
            r, bound = self.check_values(reward, values)
            best = min(best, (bound, values), key=lambda pair: pair[0])
            if bound <= tol:
                break
            values = values + factor.solve(r, values=True)
        # an LU's values are as exact as this arithmetic allows even where the rounding allowance exceeds tol
        # (gamma near 1); the optimality test works to that rounding, so they are kept with their bound
        return best[1], Certificate(best[0], "lu", spent, iterations)

    def _value_measure(self, r: np.ndarray) -> float:
        """``||r||_inf`` in the original value system of a residual ``r`` of the scaled one."""
        return float(np.max(np.abs(r) / self.scale, initial=0.0))


def looser_mu_tol(floor: float) -> str:
    """A tolerance a solve can certify where rounding allows ``floor``: the power of ten at least ten times it."""
    return f"1e{math.ceil(math.log10(10.0 * floor))}"


def _l1(r: np.ndarray) -> float:
    return float(np.abs(r).sum())


def _predicted_sweeps(bound: float, tol: float, gamma: float) -> float:
    """Sweeps the Neumann series needs to shrink ``bound`` to ``tol`` at the contraction ``gamma``."""
    if bound <= tol:
        return 0.0
    if not math.isfinite(bound) or tol <= 0:
        return math.inf
    return math.log(tol / bound) / math.log(gamma)


def _stalled(history: list[float]) -> bool:
    """Whether the residual has not halved over the last ``STALL_SWEEPS`` sweeps."""
    return len(history) > STALL_SWEEPS and not history[-1] < 0.5 * history[-1 - STALL_SWEEPS]


def _sweep_occupancy(systems: PolicySystems, z: np.ndarray, residual: float, mu_tol: float,
                     goal: float) -> tuple[np.ndarray | None, float, int]:
    """Sweeps ``z <- alpha + G^T z`` until ``d = scale z`` gives mu within ``mu_tol``: ``(d, bound, sweeps)``.

    ``goal`` is the predicted L1 accuracy needed, for the budget; ``d`` is None when the sweeps stall.
    """
    gamma = systems.mdp.gamma
    budget = min(MAX_SWEEPS, int(_predicted_sweeps(residual / (1.0 - gamma), goal, gamma) * 1.5) + 20)
    alpha, transposed = systems.mdp.alpha, systems.transposed
    history = [residual]
    following = np.empty_like(z)
    for sweep in range(1, budget + 1):
        np.copyto(following, alpha)
        csr_matvec_add(transposed, z, following)
        residual = float(np.abs(following - z).sum())  # the residual of scale * z
        z, following = following, z
        # ``scale * z`` (z now one sweep further) has residual G^T r, at most gamma times r in L1
        if gamma * residual / (1.0 - gamma) <= goal:
            d = z * systems.scale
            relative = systems.mu_relative_bound(d, gamma * residual / (1.0 - gamma) + systems.occupancy_rounding(d))
            if relative <= mu_tol:
                return d, relative, sweep
        history.append(residual)
        if not math.isfinite(residual) or _stalled(history):
            return None, math.inf, sweep
    return None, math.inf, budget


def _sweep_values(systems: PolicySystems, base: np.ndarray, values: np.ndarray, residual: float, tol: float,
                  rounding: float) -> tuple[np.ndarray | None, float, int]:
    """Sweeps ``V <- scale R + G V`` until certified to ``tol``: ``(V, bound, sweeps)`` or None."""
    gamma = systems.mdp.gamma
    budget = min(MAX_SWEEPS, int(_predicted_sweeps(residual / (1.0 - gamma), tol, gamma) * 1.5) + 20)
    rows = systems.rows
    history = [residual]
    current, following = values, np.empty_like(values)
    for sweep in range(1, budget + 1):
        np.copyto(following, base)
        csr_matvec_add(rows, current, following)
        residual = float(np.max(np.abs(following - current) / systems.scale, initial=0.0))
        current, following = following, current
        bound = gamma * residual / (1.0 - gamma) + rounding
        if bound <= tol:
            return current.copy(), bound, sweep
        history.append(residual)
        if not math.isfinite(residual) or _stalled(history):
            return None, math.inf, sweep
    return None, math.inf, budget
