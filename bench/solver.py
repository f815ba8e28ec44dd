"""The inner solver: irlx ``optimal_policy`` against pymdptoolbox, and warm against cold starts.

Timings are wall-clock ``perf_counter`` seconds; repeated figures are medians. The peer
(``mdptoolbox.mdp.ValueIteration``) gets its documented sparse input, a list of ``M``
CSR matrices ``P[a]`` (``N x N``) and the state reward ``R = Phi w`` as an ``(N,)``
vector, the same discount and ``epsilon`` equal to irlx's ``tol``. Its constructor is
timed once (it checks and bounds the model in Python loops) and its ``run`` repeatedly.
Both answers are compared exactly: each policy is evaluated by irlx's sparse LU.
"""

from __future__ import annotations

import cProfile
import pstats
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp

from irlx.model import MDP
from irlx.planning import (
    BellmanOperator,
    Evaluation,
    PolicyFactor,
    evaluate,
    optimal_policy,
    optimal_policy_above,
    policy_iteration,
)
from irlx.planning.certified import MU_TOL, PolicySystems, sweeps_first
from irlx.planning.evaluation import certified_mu
from irlx.planning.krylov import bicgstab

#: Alternating cold and warm solves timed per weight in :func:`warm_against_cold`, the fastest of each kept.
PAIRS = 3


def random_weight(rng: np.random.Generator, k: int) -> np.ndarray:
    """A weight uniform in [-1, 1]^k, L1-normalised (docs/algorithm.md, section 2)."""
    w = rng.uniform(-1.0, 1.0, size=k)
    return w / np.abs(w).sum()


def nearby_weight(w: np.ndarray, rng: np.random.Generator, noise: float) -> np.ndarray:
    """``w`` plus Gaussian noise of standard deviation ``noise``, renormalised to unit L1."""
    near = w + rng.normal(0.0, noise, size=w.shape)
    return near / np.abs(near).sum()


def _median_seconds(run: Callable[[], Any], repeats: int,
                    clock: Callable[[], float] = time.perf_counter) -> tuple[float, list[float], Any]:
    times, result = [], None
    for _ in range(repeats):
        began = clock()
        result = run()
        times.append(clock() - began)
    return statistics.median(times), times, result


def _cold_solve(mdp: MDP, w: np.ndarray, tol: float) -> Callable[[], Any]:
    return lambda: optimal_policy(mdp, w, tol=tol)


def irlx_cold(mdp: MDP, w: np.ndarray, *, tol: float, repeats: int) -> dict[str, Any]:
    """Cold ``optimal_policy`` solves; the first call also builds the cached operator and fill order."""
    began = time.perf_counter()
    first = optimal_policy(mdp, w, tol=tol)
    first_seconds = time.perf_counter() - began
    median, times, solution = _median_seconds(_cold_solve(mdp, w, tol), repeats)
    return {
        "first_call_seconds": first_seconds,
        "median_seconds": median,
        "seconds": times,
        "iterations": solution.iterations,
        "sweeps": solution.sweeps,
        "value": solution.value,
        "policy_equal_first": bool(np.array_equal(first.policy, solution.policy)),
        "_solution": solution,
    }


def peer_value_iteration(mdp: MDP, w: np.ndarray, *, tol: float, runs: int) -> dict[str, Any]:
    """pymdptoolbox ``ValueIteration``: constructor once, then ``run`` ``runs`` times from V = 0.

    The peer's runs alternate with irlx cold solves of the same reward, so both medians
    see the same machine state (other load drifts over the minute the constructor takes), and
    both are timed in process CPU (both are single-threaded): on a shared machine a wall time
    also counts the waits for a core.
    """
    from mdptoolbox.mdp import ValueIteration

    transitions = [sp.csr_matrix(mdp.action_matrix(a)) for a in range(mdp.n_actions)]
    reward = np.asarray(mdp.features @ w)
    began = time.process_time()
    peer = ValueIteration(transitions, reward, mdp.gamma, epsilon=tol)
    constructor = time.process_time() - began

    def run() -> tuple[np.ndarray, int]:
        peer.V = np.zeros(mdp.n_states)  # run() leaves V as a tuple: restart from its own initial value
        peer.iter = 0
        peer.run()
        return np.asarray(peer.policy, dtype=np.int64), int(peer.iter)

    ours = _cold_solve(mdp, w, tol)
    peer_times, irlx_times = [], []
    for _ in range(runs):
        irlx_times.append(_median_seconds(ours, 1, time.process_time)[0])
        seconds, _, (policy, iterations) = _median_seconds(run, 1, time.process_time)
        peer_times.append(seconds)
    return {
        "constructor_seconds": constructor,
        "run_median_seconds": statistics.median(peer_times),
        "run_seconds": peer_times,
        "irlx_interleaved_median_seconds": statistics.median(irlx_times),
        "irlx_interleaved_seconds": irlx_times,
        "iterations": iterations,
        "max_iter_bound": int(peer.max_iter),
        "_policy": policy,
    }


def textbook_value_iteration(mdp: MDP, w: np.ndarray, *, tol: float) -> tuple[np.ndarray, int]:
    """Value iteration as a textbook writes it with scipy.sparse: ``V <- max_a (R + gamma P_a V)`` by ``M @ V``.

    The stacked ``M = gamma P`` (``MN x N``), from ``V = 0`` until a backup changes no value by more than
    ``tol (1 - gamma) / gamma``, irlx's own stopping rule; the greedy policy, and no mu.
    """
    n, m = mdp.n_states, mdp.n_actions
    M = sp.csr_matrix(mdp.gamma * mdp.transitions)
    reward = np.tile(mdp.features @ w, m)
    values = np.zeros(n)
    threshold = tol * (1.0 - mdp.gamma) / mdp.gamma
    iterations = 0
    while True:
        q = (reward + M @ values).reshape(m, n)
        new = q.max(axis=0)
        iterations += 1
        if np.max(np.abs(new - values)) <= threshold:
            return q.argmax(axis=0), iterations
        values = new


def textbook_against_irlx(mdp: MDP, w: np.ndarray, *, tol: float, repeats: int) -> dict[str, Any]:
    """Textbook value iteration (no mu) against irlx cold solves with certified mu, alternating."""
    ours, theirs, bounds = [], [], []
    for _ in range(repeats):
        began = time.perf_counter()
        solution = optimal_policy(mdp, w, tol=tol)
        ours.append(time.perf_counter() - began)
        bounds.append(solution.mu_bound)
        began = time.perf_counter()
        policy, iterations = textbook_value_iteration(mdp, w, tol=tol)
        theirs.append(time.perf_counter() - began)
    mine, textbook = statistics.median(ours), statistics.median(theirs)
    return {"textbook_median_seconds": textbook, "textbook_iterations": iterations,
            "irlx_median_seconds": mine, "ratio": textbook / mine,
            "differing_states": int(np.count_nonzero(policy != solution.policy)), "mu_bound_max": max(bounds)}


def compare_policies(mdp: MDP, w: np.ndarray, ours: Evaluation | Any, theirs: np.ndarray) -> dict[str, Any]:
    """Exact values of both policies (irlx's LU): the alpha-weighted gap and the worst per-state gap."""
    mine = ours.state_mu @ w
    other = evaluate(mdp, theirs).state_mu @ w
    return {
        "differing_states": int(np.count_nonzero(ours.policy != theirs)),
        "value_irlx": float(mdp.alpha @ mine),
        "value_peer": float(mdp.alpha @ other),
        "value_gap": float(mdp.alpha @ (mine - other)),
        "max_state_gap": float(np.max(np.abs(mine - other))),
    }


def warm_against_cold(
    mdp: MDP, w: np.ndarray, *, tol: float, repeats: int, noise: float, rng: np.random.Generator
) -> dict[str, Any]:
    """Solves of ``w`` warm-started from the optimum of a nearby weight, against cold solves.

    Each repetition draws a fresh nearby weight; its optimal policy and exact evaluation
    are prepared untimed (the learner has them from its library). Timed ``PAIRS`` times, alternating,
    the fastest of each kept: a cold solve and a warm solve from the :class:`Evaluation` (a free
    start); once, a solve from the bare policy (which pays one exact evaluation first). These are
    CPU times of the process (``time.process_time``: the solves are single-threaded), since on a
    shared machine a wall time also counts the waits for a core, which alone moved single weights'
    ratios from 1.3x to 0.7x. The ratio is the median over the weights of cold / warm, printed beside
    the least. Also timed:
    the certified evaluation of the optimum alone (:func:`ending_evaluation`, by the route the
    model's solves take), which every solve ends with unless its start is already the optimum;
    ``cold / exact`` is therefore the most a start that is not the optimum can gain while ``mu``
    stays exact.
    """
    cold, warm, warm_policy, exact, checks, bounds, started = [], [], [], [], [], [], []
    routes: set[str] = set()
    iterations: dict[str, list[int]] = {"cold": [], "warm": []}
    for _ in range(repeats):
        start = evaluate(mdp, optimal_policy(mdp, nearby_weight(w, rng, noise), tol=tol).policy)
        pair: dict[str, list[float]] = {"cold": [], "warm": []}
        for _ in range(PAIRS):
            began = time.process_time()
            c = optimal_policy(mdp, w, tol=tol)
            pair["cold"].append(time.process_time() - began)
            began = time.process_time()
            h = optimal_policy(mdp, w, tol=tol, start=start)
            pair["warm"].append(time.process_time() - began)
        cold.append(min(pair["cold"]))
        warm.append(min(pair["warm"]))
        began = time.process_time()
        p = optimal_policy(mdp, w, tol=tol, start=start.policy)
        warm_policy.append(time.process_time() - began)
        seconds, route = ending_evaluation(mdp, w, c.policy, start)
        exact.append(seconds)
        routes.add(route)
        iterations["cold"].append(c.iterations)
        iterations["warm"].append(h.iterations)
        started.append(h.started_from)
        checks.append(bool(np.array_equal(c.policy, h.policy) and np.array_equal(c.policy, p.policy)))
        checks[-1] &= abs(c.value - h.value) <= 1e-9
        bounds += [c.mu_bound, h.mu_bound, p.mu_bound]
    cold_m, warm_m, warm_p = statistics.median(cold), statistics.median(warm), statistics.median(warm_policy)
    exact_m = statistics.median(exact)
    ratios = [c / h for c, h in zip(cold, warm, strict=True)]
    return {
        "noise": noise,
        "exact_evaluation_median_seconds": exact_m,
        "exact_evaluation_route": " / ".join(sorted(routes)),
        "bound_cold_vs_exact_evaluation": cold_m / exact_m,
        "cold_median_seconds": cold_m,
        "warm_median_seconds": warm_m,
        "warm_from_policy_median_seconds": warm_p,
        "ratios": ratios,
        "ratio": statistics.median(ratios),
        "least_ratio": min(ratios),
        "ratio_from_policy": cold_m / warm_p,
        "cold_iterations": iterations["cold"],
        "warm_iterations": iterations["warm"],
        "started_from": started,
        "same_optimum": all(checks),
        "mu_bound_max": max(bounds),
    }


def ending_evaluation(mdp: MDP, w: np.ndarray, policy: np.ndarray, start: Evaluation) -> tuple[float, str]:
    """The seconds and route of the certified evaluation a warm solve from ``start`` ends with at ``policy``.

    What :func:`~irlx.planning.optimal_policy` runs there: the optimum's own systems, its values
    certified to the search's value tolerance from the start's values and its occupancy to
    ``MU_TOL`` from the start's occupancy, each by the first route that certifies (a sparse LU,
    BiCGSTAB or sweeps, docs/planning.md, "Certified evaluation"). The route is
    ``"values-ROUTE + occupancy-ROUTE"``.
    """
    reward = mdp.features @ w
    noise = policy_iteration.NOISE_TOL * float(np.max(np.abs(reward))) / (1.0 - mdp.gamma)
    began = time.process_time()  # CPU time, as the solves it is held against (warm_against_cold)
    systems = PolicySystems(mdp, policy)
    _, values = systems.values(reward, policy_iteration.VALUE_TOL * noise, guess=start.state_mu @ w,
                               sweeps_first=sweeps_first(mdp))
    _, _, occupancy = certified_mu(mdp, systems, MU_TOL, guess=start.occupancy)
    return time.process_time() - began, f"values-{values.method} + occupancy-{occupancy.method}"


#: The functions a solve's profile is split by, found in cProfile's table by their code objects.
PROFILED: dict[str, Callable[..., Any]] = {
    "factor": PolicyFactor.__init__,
    "factor_solve": PolicyFactor.solve,
    "krylov": bicgstab,
    "backup": BellmanOperator.backup,
    "policy_backup": BellmanOperator.policy_backup,
    "greedy": policy_iteration.greedy,
    "first_max": policy_iteration.first_max,
}


def _code_key(function: Callable[..., Any]) -> tuple[str, int, str]:
    """cProfile's key of a Python function: its file, first line and name."""
    code = function.__code__
    return code.co_filename, code.co_firstlineno, code.co_name


def profile_solve(mdp: MDP, w: np.ndarray, *, tol: float, start: Evaluation | None = None) -> dict[str, Any]:
    """Where one solve's time goes: exact evaluations (LU and solves, BiCGSTAB), full backups, row extraction, rest.

    "rest" is mostly the partial-evaluation sweeps, which run inline in ``optimal_policy``.
    """
    profiler = cProfile.Profile()
    profiler.enable()
    solution = optimal_policy(mdp, w, tol=tol, start=start)
    profiler.disable()
    stats = pstats.Stats(profiler).stats  # type: ignore[attr-defined]
    parts = {name: 0.0 for name in PROFILED}
    calls = dict.fromkeys(parts, 0)
    where = {_code_key(function): name for name, function in PROFILED.items()}
    for key, (_cc, n_calls, _tt, cumulative, _callers) in stats.items():
        name = where.get(key)
        if name is not None:
            parts[name] += cumulative
            calls[name] += n_calls
    total = solution.seconds
    rest = max(total - sum(parts.values()), 0.0)
    return {
        "seconds": total,
        "iterations": solution.iterations,
        "sweeps": solution.sweeps,
        "exact_evaluations": {"calls": calls["factor"] + calls["krylov"],
                              "seconds": parts["factor"] + parts["factor_solve"] + parts["krylov"]},
        "full_backups": {"calls": calls["backup"], "seconds": parts["backup"]},
        "row_extraction": {"calls": calls["policy_backup"], "seconds": parts["policy_backup"]},
        "greedy": {"calls": calls["greedy"] + calls["first_max"], "seconds": parts["greedy"] + parts["first_max"]},
        "sweeps_and_rest_seconds": rest,
    }


def warm_decision_against_cold(
    mdp: MDP, w: np.ndarray, *, tol: float, repeats: int, noise: float, epsilon: float, rng: np.random.Generator
) -> dict[str, Any]:
    """The learner's warm decision against a cold solve: ``optimal_policy_above`` with Lemma 1's floor.

    As in Algorithm 1, the start is the (exactly evaluated) optimum of a nearby weight and
    the floor is its value under ``w`` plus ``epsilon``; the decision is "discard" (None)
    when no policy is ``epsilon``-better, without an exact evaluation.
    """
    cold, decide, discarded = [], [], 0
    for _ in range(repeats):
        start = evaluate(mdp, optimal_policy(mdp, nearby_weight(w, rng, noise), tol=tol).policy)
        floor = float(start.mu @ w) + epsilon
        began = time.perf_counter()
        optimal_policy(mdp, w, tol=tol)
        cold.append(time.perf_counter() - began)
        began = time.perf_counter()
        answer = optimal_policy_above(mdp, w, floor, start=start, tol=tol)
        decide.append(time.perf_counter() - began)
        discarded += answer is None
    cold_m, decide_m = statistics.median(cold), statistics.median(decide)
    return {"epsilon": epsilon, "cold_median_seconds": cold_m, "decision_median_seconds": decide_m,
            "discarded": discarded, "repeats": repeats, "ratio": cold_m / decide_m}
