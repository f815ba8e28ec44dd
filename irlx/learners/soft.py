"""``irlx learn --learner mce``: maximum causal entropy IRL per strategy, stored as the library's soft kind.

Each strategy's answer is one stochastic policy, the soft-optimal policy of ``r = Phi theta``
fitted by :func:`irlx.learners.mce.fit` (docs/algorithm.md, section 9). The library stores
it as a :class:`~irlx.library.SoftStrategy` (``theta``, the soft policy's exact ``mu``, its
discounted causal entropy, the fit's status), never as deterministic policies: a library
holding one is written in format 3, which an irlx reading only format 2 refuses.

Without transfer the dual is fitted from ``theta = 0`` (the uniform policy) and every fit is
stored. With transfer the fit starts from 0 or a stored soft strategy's ``theta``, whichever has
the lowest dual (:func:`best_start`, free from what the library holds). Given an
``epsilon``, the transfer also runs the paper's tests in their soft forms, as the hard learners
do (:func:`library_answer`): at ``w_hat = (mu_E - p) / ||mu_E - p||_1``, ``p`` the closest point
of the stored soft policies' hull, the soft distance and LP tests may prove that no policy is
epsilon-better than the library's best (then no fit: the strategy's answer is the hull's
mixture), and a fitted policy is stored only if it is epsilon-better there (Lemma 1's rule).
A fit matches ``mu_E`` within ``tol`` (sup norm), so when ``mu_E`` itself leads the best stored
policy at ``w_hat`` by less than ``epsilon - tol`` the fit would be dropped: it is not run.
Every ``mu_E`` here is MCE's target for it (:func:`irlx.learners.mce.target`: the expert's ``mu``
rescaled to the discounted mass every policy has, where the features span a constant).
A deterministic expert has no finite ``theta``: the fit stops at the cap on ``|theta_i|``
(status ``capped``), whose direction ``theta / ||theta||_1`` still makes the expert optimal.
"""

from __future__ import annotations

import hashlib
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from functools import partial

import numpy as np

from irlx.errors import ParameterError
from irlx.hull import HullPoint, closest_point
from irlx.learners.mce import THETA_CAP, MceFit, fit, soft_epsilon_better_ruled_out, target, target_scale
from irlx.library import Expert, Library, SoftStrategy, StrategyKey
from irlx.model import MDP
from irlx.planning.soft import SoftSolution, soft_solve
from irlx.projection import Progress, StrategyCounters, normalise
from irlx.sampling import sample_stochastic_mixture

#: The fit's tolerance on ``||mu_theta - mu_E||_inf`` (its gradient's sup norm).
DEFAULT_SOFT_TOL = 1e-8


@dataclass(frozen=True, eq=False)
class SoftResult:
    """One strategy: its fit (None when the library answered it), whether that was stored, and its answer.

    ``point`` is the strategy's answer, a mixture over the returned library's soft entries
    (``policy_ids`` index ``library.soft``), its ``error`` L2; ``counters`` count the soft
    solves (dual evaluations), the fits the soft tests skipped and the fits not stored.
    """

    key: StrategyKey
    expert_mu: np.ndarray
    strategy: SoftStrategy | None
    stored: bool
    point: HullPoint
    counters: StrategyCounters
    start: str
    iterations: int
    evaluations: int
    cpu_seconds: float
    target_scale: float = 1.0  # mu_E' / mu_E (irlx.learners.mce.target): 1 where mu_E has the model's mass

    def fit_json(self) -> dict[str, object]:
        """What ``learn --learner mce --json`` adds to a strategy: its fit (no fit: answered by the library)."""
        doc: dict[str, object] = {"kind": "soft", "stored": self.stored, "start": self.start,
                                  "iterations": self.iterations, "evaluations": self.evaluations,
                                  "target_scale": self.target_scale}
        s = self.strategy
        if s is not None:
            doc |= {"theta": s.theta.tolist(), "inverse_temperature": s.inverse_temperature, "entropy": s.entropy,
                    "slack": s.slack if np.isfinite(s.slack) else None, "fit_mu": s.mu.tolist(),
                    "fit_error": s.error, "fit_status": s.status}
        return doc


@dataclass(frozen=True, eq=False)
class SoftOutcome:
    """What :func:`learn_soft` did: the library after it and one result per strategy (``learn_strategies`` reports
    them as a :class:`~irlx.transfer.LearnOutcome`)."""

    library: Library
    strategies: list[SoftResult]
    transfer: bool
    cap: float
    cpu_seconds: float
    epsilon: float | None = None


@dataclass(eq=False)
class FitMemo:
    """Fits already made, by everything a fit depends on: runs that fit the same target from the same start share one.

    An experiment's unit learns each setting from an empty library, so its transfer runs' fits that start
    from 0 (the start of the lowest dual) repeat its baseline's exactly. A hit returns the fit and the CPU
    seconds it took when made, which the run counts as its own: its record is the one it would be without
    the memo. Kept for one unit; a fit with a listener (``progress``) is never memoised.
    """

    entries: dict[bytes, tuple[MceFit, float]] = field(default_factory=dict)

    @staticmethod
    def key(mdp: MDP, goal: np.ndarray, start: np.ndarray | None, tol: float, cap: float, max_iter: int) -> bytes:
        digest = hashlib.sha256(mdp.fingerprint.encode())
        for part in (goal, np.array([]) if start is None else start, np.array([tol, cap, max_iter], dtype=float)):
            digest.update(np.ascontiguousarray(part, dtype=np.float64).tobytes() + b"|")
        digest.update(b"zero" if start is None else b"theta")
        return digest.digest()


def start_duals(mdp: MDP, library: Library, mu_expert: np.ndarray) -> np.ndarray:
    """The dual ``alpha^T V_theta - theta^T mu_E`` at ``theta = 0`` and at each stored soft strategy's ``theta``.

    Both are free: at 0 every soft value is ``log(M) / (1 - gamma)`` (the rows of ``P`` sum to 1), and
    ``alpha^T V_theta = theta^T mu_theta + H_theta`` for a stored soft policy, whose ``mu`` and ``H``
    the library holds. Entry 0 is the zero start's, entry ``i + 1`` ``library.soft[i]``'s.
    """
    zero = np.log(mdp.n_actions) / (1.0 - mdp.gamma)
    return np.array([zero] + [float(s.theta @ (s.mu - mu_expert)) + s.entropy for s in library.soft])


def best_start(mdp: MDP, library: Library, mu_expert: np.ndarray) -> tuple[np.ndarray | None, str]:
    """The transfer's first ``theta``: of 0 and the stored soft strategies' ``theta``, the one of the lowest dual.

    The fit minimises the dual, so the lowest start is the one nearest the answer in the fit's own
    measure; a stored ``theta`` for another strategy, however near its ``mu``, may start far above
    0 when it is large (a capped fit's: mini-golf). Ties go to 0, then to the first stored.
    Returns ``(theta, its strategy's label)``, or ``(None, "zero")`` for 0.
    """
    duals = start_duals(mdp, library, mu_expert)
    best = int(np.argmin(duals))
    if best == 0:
        return None, "zero"
    chosen = library.soft[best - 1]
    return chosen.theta.copy(), chosen.key.label()


@dataclass(frozen=True, eq=False)
class LibraryAnswer:
    """What the stored soft policies say of ``mu_E`` before a fit (:func:`library_answer`).

    ``point`` is the closest point of their hull; ``w_hat`` the unit-L1 direction
    ``mu_E - point.mu`` (None: matched within tol); ``init`` the index of the best stored
    policy at ``w_hat`` (eq. 3); ``ruled_out`` the soft test that proves no policy is
    epsilon-better than it (``distance``, ``lp``), or None.
    """

    point: HullPoint
    w_hat: np.ndarray | None
    init: int
    ruled_out: str | None


def soft_arrays(library: Library) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The stored soft policies' ``mu``, unit-L1 weights ``theta_i / ||theta_i||_1`` and slacks ``H_i / ||theta_i||_1``.

    A ``theta = 0`` (the uniform policy) has no direction: its weight is 0 and its slack
    infinite, so no test leans on it.
    """
    k = library.n_features
    mus = np.array([s.mu for s in library.soft]).reshape(-1, k)
    weights = np.array([s.theta / max(float(np.abs(s.theta).sum()), 1e-300) for s in library.soft]).reshape(-1, k)
    slacks = np.array([s.slack for s in library.soft])
    return mus, weights, slacks


def library_answer(mdp: MDP, library: Library, mu_expert: np.ndarray, *, epsilon: float,
                   tol: float) -> LibraryAnswer:
    """The paper's transfer over the stored soft policies: the hull start (eq. 2), then the soft tests at its direction.

    ``w_hat = normalise(mu_E - p)`` for the hull point ``p`` closest to ``mu_E`` (the direction
    the projection would solve for next, section 4). If no policy is epsilon-better than the
    stored best ``pi_init`` at ``w_hat``, the expert's own policy is not either, so
    ``||mu_E - p||_2^2 / ||mu_E - p||_1 <= w_hat^T (mu_E - mu_init) < epsilon`` (``p`` is the
    closest point, so ``w_hat^T mu_init <= w_hat^T p``): ``||mu_E - p||_2 < epsilon sqrt(k)``.
    """
    mus, weights, slacks = soft_arrays(library)
    point = closest_point(mus, mu_expert)
    w_hat = normalise(mu_expert - point.mu)
    if w_hat is None or float(np.abs(mu_expert - point.mu).max()) <= tol:
        return LibraryAnswer(point, None, int(point.policy_ids[0]), None)
    init = int(np.argmax(mus @ w_hat))
    return LibraryAnswer(point, w_hat, init, soft_epsilon_better_ruled_out(mdp, w_hat, mus, weights, slacks, epsilon))


def learn_soft(mdp: MDP, experts: list[Expert], library: Library, *, transfer: bool = True,
               epsilon: float | None = None, tol: float = DEFAULT_SOFT_TOL, cap: float = THETA_CAP,
               max_iter: int = 500, progress: Progress | None = None, memo: FitMemo | None = None) -> SoftOutcome:
    """Fit each expert in turn; each stored fit is recorded in the returned library (its soft kind).

    Without transfer every strategy is fitted from 0 and stored, its answer its own soft
    policy. With transfer each fit starts from :func:`best_start`'s ``theta``; with an
    ``epsilon`` too, the soft tests of :func:`library_answer` decide whether to fit and
    whether to store (the module's docstring), and a strategy's answer is the mixture of the
    stored soft policies closest to ``mu_E`` (eq. 2, L2), its own fit included when stored.
    ``progress(key, iteration, error)`` hears of each fit's L-BFGS-B iterations. ``memo`` lends
    fits already made with the same inputs (:class:`FitMemo`), their CPU counted as this run's.
    """
    library.check_model(mdp)
    if not (tol > 0 and np.isfinite(tol)):
        raise ParameterError("tol", f"must be a positive number for the mce learner, got {tol}")
    if not (cap > 0 and np.isfinite(cap)):
        raise ParameterError("cap", f"must be a positive number, got {cap}")
    if max_iter < 1:
        raise ParameterError("max_iter", f"must be at least 1, got {max_iter}")
    if epsilon is not None and not (epsilon > 0 and np.isfinite(epsilon)):
        raise ParameterError("epsilon", f"must be a positive number, got {epsilon}")
    tested = transfer and epsilon is not None
    checked = [Expert(key, library.check_mu(mu, f"expert mu of {key.name!r}")) for key, mu in experts]
    began = time.process_time()
    lent = 0.0  # the CPU seconds of fits the memo lent, counted as this run's
    results: list[tuple[Expert, SoftStrategy | None, bool, HullPoint, list[SoftStrategy], StrategyCounters, str,
                        int, int, float]] = []
    entry: SoftStrategy | None  # a strategy's fit; None where the library answered it
    for key, mu_expert in checked:
        cpu = time.process_time()
        counters = StrategyCounters(iterations=1)
        goal = target(mdp, mu_expert)  # what the fit matches: mu_E at the model's mass
        answer = library_answer(mdp, library, goal, epsilon=epsilon, tol=tol) if (
            tested and epsilon is not None and library.soft) else None
        if answer is not None and (answer.w_hat is None or answer.ruled_out is not None):
            counters.status = "matched" if answer.w_hat is None else "ruled-out"
            counters.skipped_distance += answer.ruled_out == "distance"
            counters.skipped_lp += answer.ruled_out == "lp"
            results.append((Expert(key, mu_expert), None, False, answer.point,
                            [library.soft[i] for i in answer.point.policy_ids], counters, "library", 0, 0,
                            time.process_time() - cpu))
            continue
        if answer is not None:
            assert answer.w_hat is not None and epsilon is not None
            lead = float(answer.w_hat @ (goal - soft_arrays(library)[0][answer.init]))
            if lead + tol < epsilon:
                # a fit that matches mu_E within tol (sup) leads pi_init by at most lead + tol at the unit-L1
                # w_hat: below epsilon, so Lemma 1's rule would drop it; the fit is not run
                counters.discarded += 1
                counters.status = "discarded"
                results.append((Expert(key, mu_expert), None, False, answer.point,
                                [library.soft[i] for i in answer.point.policy_ids], counters, "library", 0, 0,
                                time.process_time() - cpu))
                continue
        start, origin = best_start(mdp, library, goal) if transfer else (None, "zero")
        memo_key = None if memo is None or progress is not None else FitMemo.key(mdp, goal, start, tol, cap, max_iter)
        if memo is not None and memo_key in memo.entries:
            fitted, cost = memo.entries[memo_key]
            lent += cost
            cpu -= cost  # this strategy's seconds include the lent fit's
        else:
            fit_began = time.process_time()
            fitted = fit(mdp, goal, start=start, tol=tol, cap=cap, max_iterations=max_iter,
                         on_iteration=None if progress is None else partial(progress, key))
            if memo is not None and memo_key is not None:
                memo.entries[memo_key] = (fitted, time.process_time() - fit_began)
        counters.solves += fitted.evaluations
        counters.certified(fitted.solution.mu_bound)
        counters.status = fitted.status
        entry = SoftStrategy(key, mu_expert, fitted.theta, fitted.solution.mu, fitted.solution.entropy, fitted.error,
                             fitted.status, time.time())
        if answer is not None:  # Lemma 1's rule: stored only when epsilon-better than pi_init at w_hat
            assert answer.w_hat is not None and epsilon is not None
            mus = soft_arrays(library)[0]  # (a fit short of tol may still fall below epsilon)
            keep = float(answer.w_hat @ (fitted.solution.mu - mus[answer.init])) >= epsilon
        else:
            keep = True
        if keep:
            library = library.with_soft((entry,))
            counters.policies_added += 1
            index = next(i for i, s in enumerate(library.soft) if s is entry)
        else:
            counters.discarded += 1
            counters.status = "discarded"
        if tested:
            point = closest_point(soft_arrays(library)[0], goal)
        else:  # its own soft policy
            point = HullPoint(np.array([index]), np.ones(1), entry.mu.copy(), entry.error)
        results.append((Expert(key, mu_expert), entry, keep, point, [library.soft[i] for i in point.policy_ids],
                        counters, origin, fitted.iterations, fitted.evaluations, time.process_time() - cpu))
    final = {id(s): i for i, s in enumerate(library.soft)}
    strategies = []
    for expert, entry, stored, point, members, counters, origin, iterations, evaluations, seconds in results:
        # ids into the final library; an entry that a later strategy of the run replaced: matched again
        if all(id(m) in final for m in members):
            point = replace(point, policy_ids=np.array([final[id(m)] for m in members], dtype=np.int64))
        else:
            point = closest_point(soft_arrays(library)[0], target(mdp, expert.mu))
        counters.cpu_seconds = seconds
        strategies.append(SoftResult(expert.key, expert.mu, entry, stored, point, counters, origin, iterations,
                                     evaluations, seconds, target_scale(mdp, expert.mu)))
    return SoftOutcome(library, strategies, transfer, cap, time.process_time() - began + lent,
                       epsilon=epsilon if tested else None)


#: Soft solutions :func:`soft_solutions` keeps, the latest first: the strategies ``match`` plays mix the same few
#: stored soft policies, and ``--stationary`` needs them again (a mini-golf solution holds about 1 MB).
SOLUTIONS_KEPT = 16
_SOLUTIONS: OrderedDict[tuple[str, bytes], SoftSolution] = OrderedDict()
_SOLUTIONS_LOCK = threading.Lock()


def soft_solutions(mdp: MDP, library: Library, point: HullPoint) -> list[SoftSolution]:
    """The soft policies of ``point``'s mixture (its ids index ``library.soft``), each solved from its ``theta``.

    A ``theta`` solved before on a model of the same fingerprint (one of the ``SOLUTIONS_KEPT`` latest, in
    this process) is not solved again: the solution is a function of the model and ``theta`` alone.
    """
    out = []
    for i in point.policy_ids:
        theta = np.ascontiguousarray(library.soft[i].theta, dtype=np.float64)
        key = (mdp.fingerprint, theta.tobytes())
        with _SOLUTIONS_LOCK:
            solution = _SOLUTIONS.get(key)
            if solution is not None:
                _SOLUTIONS.move_to_end(key, last=False)
        if solution is None:
            solution = soft_solve(mdp, theta)
            with _SOLUTIONS_LOCK:
                _SOLUTIONS[key] = solution
                _SOLUTIONS.move_to_end(key, last=False)
                while len(_SOLUTIONS) > SOLUTIONS_KEPT:
                    _SOLUTIONS.popitem(last=True)
        out.append(solution)
    return out


def sample_soft_mixture(mdp: MDP, solutions: list[SoftSolution], mixture: np.ndarray, n_episodes: int, length: int,
                        rng: np.random.Generator) -> np.ndarray:
    """Trajectories of a mixture of soft policies: each episode plays component ``i`` with probability ``lambda_i``."""
    return sample_stochastic_mixture(mdp, [s.policy for s in solutions], mixture, n_episodes, length, rng)


def soft_stationary_policy(mdp: MDP, solutions: list[SoftSolution], mixture: np.ndarray) -> np.ndarray:
    """One stationary policy with the mixture's occupancy: ``pi(a|s) ~ sum_i lambda_i d_i(s) pi_i(a|s)``.

    The state-action occupancies ``x_i(s, a) = d_i(s) pi_i(a|s)`` each satisfy the linear flow
    constraints ``sum_a x(s', a) = alpha(s') + gamma sum_{s,a} P(s'|s,a) x(s, a)``, so their
    mixture ``x`` does too, and the policy ``x(s, a) / sum_a x(s, a)`` has the discounted
    occupancy ``sum_i lambda_i d_i``: its ``mu`` is the mixture's (LPAL's occupancy averaging,
    docs/algorithm.md section 9, with stochastic components). A state no component visits
    gets the first component's row. The result is ``(N, M)``, each row a distribution.
    """
    mass = np.zeros((mdp.n_states, mdp.n_actions))
    for solution, share in zip(solutions, np.asarray(mixture, dtype=np.float64), strict=True):
        mass += (share * solution.occupancy)[:, None] * solution.policy
    total = mass.sum(axis=1)
    unvisited = total <= 0.0
    mass[unvisited] = solutions[0].policy[unvisited]
    return mass / mass.sum(axis=1, keepdims=True)
