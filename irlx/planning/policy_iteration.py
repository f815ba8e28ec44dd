"""The inner optimal-policy solver: modified policy iteration with an exact finish (docs/planning.md).

Modified policy iteration on the self-loop-eliminated Bellman operator
(:mod:`irlx.planning.operator`): a full backup, then a few sweeps of the greedy policy's own
backup, until the greedy policy settles; then exact policy-iteration steps until the policy
is greedy for its own exact value. A warm start begins from the exact value of a given
policy (the paper's "value iteration starting from pi_init").
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from irlx.errors import SolverError
from irlx.model import MDP, check_weights
from irlx.planning.cache import planning_cache
from irlx.planning.certified import Certificate, PolicySystems, resolve_mu_tol, sweeps_first
from irlx.planning.evaluation import Evaluation, certified_mu, state_mu_of
from irlx.planning.operator import PrunedBackup, bellman_operator

#: Evaluation sweeps between two policy improvements (docs/planning.md, "Sweeps").
EVALUATION_SWEEPS = 12
#: The same under a floor (Lemma 1) from a cold start, where the policy, not the evaluation, limits how fast the
#: bound closes.
FLOOR_SWEEPS = 10
#: Sweeps between improvements while a warm-started search under a floor is undecided (its lower bound below the
#: floor): the upper bound that decides "discard" closes with each full backup far more than with sweeps
#: (docs/planning.md, "Lemma 1's decision").
DECIDING_SWEEPS = 2
#: Relative width within which actions count as tied; ties go to the lowest action index.
TIE_TOL = 1e-12
#: Actions within this of the best, relative to the value scale ``max |R| / (1 - gamma)``, are tied too: the
#: rounding of an exact evaluation is relative to the largest values (docs/planning.md, "Ties").
NOISE_TOL = 1e-10
#: A policy's values, when swept rather than factorised, are certified to this fraction of the noise width: the
#: optimality test then decides as it would on the exact values, barring gaps within a hundredth of that width.
VALUE_TOL = 1e-2
#: A warm start whose policy the first improvement would change in more than this fraction of the states is far
#: from the new optimum, and the search starts cold instead (docs/planning.md, "Warm or cold").
FAR_START = 0.15
#: About this many states, evenly spaced, estimate that fraction: the probe costs about this over N of a backup.
PROBE_STATES = 256
#: An action is eliminated only when proved suboptimal by this many tie widths beyond the bounds' own width, so
#: that no eliminated action could have been chosen, not even as a tie (docs/planning.md, "Action elimination").
PRUNE_MARGIN = 4.0
#: The full backups are restricted anew once the test would keep at most this fraction of the rows still active
#: (a restriction gathers the rows it keeps, which costs about what a backup over them does).
PRUNE_KEEP = 0.25
#: After a test that kept too many, the next waits until the bounds' width is at most this fraction of its width.
PRUNE_RETRY = 0.5


@dataclass(frozen=True, eq=False)
class Solution:
    """The optimal policy for one reward, with its certified feature expectation.

    ``iterations`` counts policy improvements (full Bellman backups over all actions),
    ``sweeps`` the partial-evaluation sweeps between them. ``mu_bound`` bounds ``mu``'s
    relative error ``||mu - mu_exact||_1 / ||mu_exact||_1``; ``certificate`` says how ``mu``
    was obtained. ``state_mu`` (``Psi``, ``N x k``) is solved the first time it is read, since
    a solve itself needs only one value and one occupancy right-hand side.
    """

    policy: np.ndarray
    mu: np.ndarray
    value: float
    iterations: int
    sweeps: int
    seconds: float
    mu_bound: float = float("nan")
    certificate: Certificate | None = None
    #: where the search began: ``"cold"``, ``"start"`` (the given start's values) or ``"far-start"`` (a start
    #: judged far from the optimum, so cold)
    started_from: str = "cold"
    occupancy: np.ndarray | None = field(default=None, repr=False)
    _state_mu: np.ndarray | None = field(default=None, repr=False)
    _systems: PolicySystems | None = field(default=None, repr=False)

    @property
    def state_mu(self) -> np.ndarray:
        """``Psi = (I - gamma P_pi)^{-1} Phi``; ``V_pi = Psi @ w`` for any reward weight ``w``."""
        if self._state_mu is not None:
            return self._state_mu
        assert self._systems is not None
        computed = state_mu_of(self._systems.mdp, self._systems)
        object.__setattr__(self, "_state_mu", computed)
        object.__setattr__(self, "_systems", None)  # the LU is no longer needed once Psi is known
        return computed

    def evaluation(self) -> Evaluation:
        """The solution as the certified :class:`Evaluation` of its policy (a free warm start)."""
        return Evaluation(policy=self.policy, state_mu=self.state_mu, mu=self.mu, mu_bound=self.mu_bound,
                          occupancy=self.occupancy)


Start = np.ndarray | Evaluation | Solution | None


def optimal_policy(
    mdp: MDP,
    w: np.ndarray,
    *,
    start: Start = None,
    tol: float = 1e-8,
    mu_tol: float | None = None,
    max_iterations: int = 10_000,
) -> Solution:
    """The optimal deterministic policy for ``R = Phi w``, verified exactly.

    Modified policy iteration: a full backup, then ``EVALUATION_SWEEPS`` sweeps of the
    greedy policy's own backup, until a full backup changes no state value by more than
    ``tol (1 - gamma) / gamma``. The greedy policy is then evaluated exactly (one sparse
    LU) and accepted only if it is greedy for its own exact value (the policy-iteration
    optimality test); otherwise policy iteration goes on from there. The returned policy
    is thus optimal up to the tie width (``TIE_TOL``, ``NOISE_TOL``), and its ``mu`` certified:
    its relative error is at most ``mu_tol`` (None: ``MU_TOL``), bounded by
    the residual of the occupancy system
    (``Solution.mu_bound``). On large models the exact evaluations are certified sweeps
    rather than LUs (docs/planning.md, "Certified evaluation").

    ``start`` is a policy, its :class:`Evaluation` or a :class:`Solution` (which make the
    warm start free) whose value under ``w`` initialises the search: the paper's "value
    iteration starting from pi_init"; its occupancy is the first guess of the new policy's.
    Ties break towards the lowest action index.
    """
    solution = _Search(mdp, w, start=start, tol=tol, mu_tol=resolve_mu_tol(mu_tol), floor=None).run(max_iterations)
    assert solution is not None  # no floor: the search always ends with a solution
    return solution


def optimal_policy_above(
    mdp: MDP,
    w: np.ndarray,
    floor: float,
    *,
    start: Start = None,
    tol: float = 1e-8,
    mu_tol: float | None = None,
    max_iterations: int = 10_000,
    upper: list[float] | None = None,
) -> Solution | None:
    """:func:`optimal_policy` if its value reaches ``floor``, else None: Lemma 1's decision.

    The iterates rise monotonically towards ``V*`` (they start below it: at ``min R /
    (1 - gamma)`` or at the exact value of ``start``), and a backup bounds it from above,
    ``V* <= T V + gamma / (1 - gamma) max(T V - V)``. Once ``alpha^T`` of that bound falls
    below ``floor`` no policy can reach it, so the search stops without the exact
    evaluation. A search that ends at the exact optimum first (a start already optimal, or a
    floor within the tolerance of ``V*``) answers from that optimum's exact value. This
    decides Lemma 1 (eq. 4) for ``floor = V_init + epsilon``, at the cost of a few sweeps
    when the answer is "discard". ``upper``, if given, receives a certified upper bound on
    ``max_pi w^T mu_pi`` (the optimum's value): the backup's bound at an early stop, else the optimum's.
    """
    search = _Search(mdp, w, start=start, tol=tol, mu_tol=resolve_mu_tol(mu_tol), floor=float(floor))
    solution = search.run(max_iterations)
    if upper is not None:
        upper.append(search.bound if solution is None else solution.value)
    return None if solution is None or solution.value < floor else solution


@dataclass(frozen=True, eq=False)
class _Exact:
    """A policy with its certified value under the search's reward: from a given :class:`Evaluation`, or solved."""

    policy: np.ndarray
    values: np.ndarray
    evaluation: Evaluation | None = None
    systems: PolicySystems | None = None

    @classmethod
    def of(cls, mdp: MDP, policy: np.ndarray | Evaluation, reward: np.ndarray, w: np.ndarray, *,
           tol: float, guess: np.ndarray | None) -> _Exact:
        """``policy``'s values within ``tol`` (sup norm), certified: BiCGSTAB or sweeps from ``guess``, or an LU."""
        if isinstance(policy, Evaluation):
            return cls(policy=policy.policy, values=policy.state_mu @ w, evaluation=policy)
        systems = PolicySystems(mdp, policy)
        if guess is None:
            guess = np.full(mdp.n_states, float(reward.mean()) / (1.0 - mdp.gamma))
        values, _ = systems.values(reward, tol, guess=guess, sweeps_first=sweeps_first(mdp))
        return cls(policy=policy, values=values, systems=systems)


class _Search:
    """One solve's state, advanced by :meth:`run` through its named steps."""

    def __init__(self, mdp: MDP, w: np.ndarray, *, start: Start, tol: float, mu_tol: float,
                 floor: float | None) -> None:
        self.began = time.perf_counter()
        self.w = check_weights(mdp, w)
        if not tol > 0:
            raise ValueError(f"tol must be positive, got {tol}")
        self.mdp, self.floor, self.mu_tol = mdp, floor, mu_tol
        if isinstance(start, Solution):
            start = start.evaluation()
        #: the start's occupancy: the first guess of every later policy's (its LU, if any, is not kept)
        self.start_occupancy = start.occupancy if isinstance(start, Evaluation) else None
        self.op = bellman_operator(mdp)
        self.reward = mdp.features @ self.w
        self.base = self.op.reward_base(self.reward)
        self.noise = NOISE_TOL * float(np.max(np.abs(self.reward))) / (1.0 - mdp.gamma)
        self.value_tol = VALUE_TOL * self.noise
        self.exact: _Exact | None = None
        self.warm = start is not None
        if start is None and floor is not None:
            # min R / (1 - gamma) lies below every value, so the iterates rise monotonically (Lemma 1's bounds)
            self.values = np.full(mdp.n_states, self.reward.min() / (1.0 - mdp.gamma))
        elif start is None:
            # each state's own reward forever: nearer V* than any constant where the reward varies smoothly, and
            # modified policy iteration converges from any start (docs/planning.md, "The starting values")
            self.values = self.reward / (1.0 - mdp.gamma)
        else:
            self.exact = self.evaluated(start, guess=None)
            self.values = self.exact.values
        self.started_from = "cold" if start is None else "start"
        if self.exact is not None and floor is None and far_start(mdp, self.reward, self.exact, self.noise):
            self.exact, self.values, self.started_from = None, self.reward / (1.0 - mdp.gamma), "far-start"
        self.threshold = tol * (1.0 - mdp.gamma) / mdp.gamma
        self.lookahead = mdp.gamma / (1.0 - mdp.gamma)
        self.iterations = self.sweeps = 0
        self.previous: np.ndarray | None = None  # the last swept greedy policy
        self.polishing = False  # True once the search has switched to exact policy-iteration steps
        self.states = np.arange(mdp.n_states)
        self.q_buffer = np.empty_like(self.base)
        #: the full backups over the actions not yet proved suboptimal (the plain operator only), once any are
        self.pruned: PrunedBackup | None = None
        self.prunable = self.op.matrix is not None and mdp.n_actions > 1
        value_scale = self.noise / NOISE_TOL
        self.failed_width = np.inf  # the width of the last test that kept too many actions to restrict
        self.prune_margin = PRUNE_MARGIN * max(self.noise, TIE_TOL * max(1.0, value_scale))

    def run(self, max_iterations: int) -> Solution | None:
        """Improve until optimal (a :class:`Solution`) or, under a floor, certified below it (None)."""
        while self.iterations < max_iterations:
            q, best = self.full_backup()
            policy = None  # while sweeping, chosen below unless the floor ends the search first
            if self.exact is not None:
                improvable = self.improvable(q, best)
                if not improvable.any():
                    self.canonicalise(q, best)
                    return self.solution()
                policy = self.exact.policy.copy()
                policy[improvable] = greedy(q[:, improvable], best[improvable], self.noise)
            change = best - self.values
            residual = float(np.max(np.abs(change)))
            if self.below_floor(best, residual):
                return None
            self.eliminate(q, best, change)
            if policy is None:
                # a plain argmax while sweeping: an action merely tied within the noise width could lower
                # values by that width and break the monotone rise, stalling the residual above the tolerance
                policy = first_max(q, best)
            if residual <= self.threshold or self.settled(policy, best) or self.polishing:
                self.evaluate_exactly(policy)
            else:
                self.sweep(policy, best)
        raise SolverError(f"optimal_policy did not converge in {max_iterations} improvements")

    def full_backup(self) -> tuple[np.ndarray, np.ndarray]:
        """``Q`` over every action, ``(M, N)``, and its max over actions (``-inf`` for the eliminated ones)."""
        if self.pruned is None:
            q = self.op.backup(self.base, self.values, out=self.q_buffer, reward=self.reward)
        else:
            q = self.pruned.backup(self.values, out=self.q_buffer)
        q = q.reshape(self.mdp.n_actions, self.mdp.n_states)
        self.iterations += 1
        return q, q.max(axis=0)

    def eliminate(self, q: np.ndarray, best: np.ndarray, change: np.ndarray) -> None:
        """MacQueen's test: leave out of later backups every action that the backup ``best = T V`` proves suboptimal.

        With ``c+ = max(T V - V, 0)`` and ``c- = max(V - T V, 0)`` over the states, ``V* <= V + c+ / (1 - gamma)``
        and ``V* >= T V - gamma c- / (1 - gamma)`` (``T`` is monotone with row sums at most ``gamma``), so
        ``Q*(s, a) <= Q(s, a) + gamma c+ / (1 - gamma)``: an action whose ``Q`` lies more than
        ``gamma (c+ + c-) / (1 - gamma)``, plus a margin of a few tie widths, below ``best`` is worse than
        ``V*(s)`` by that margin, optimal for no state value the search can meet at its end (docs/planning.md,
        "Action elimination"). The optimal actions are all kept, so ``V*`` stays the fixed point of the
        restricted backup and the floor's bounds hold for it.
        """
        if not self.prunable or (self.floor is not None and self.mdp.alpha @ best < self.floor):
            return  # undecided under a floor: a discard comes within a few backups, too soon for a restriction to pay
        width = self.lookahead * (max(float(change.max()), 0.0) + max(-float(change.min()), 0.0)) + self.prune_margin
        if width > PRUNE_RETRY * self.failed_width:
            return  # a test at about this width kept too many actions: wait until the bounds have closed more
        stride = max(1, self.mdp.n_states // PROBE_STATES)  # the test on a few states first
        sample = q[:, ::stride]
        if np.count_nonzero(sample >= best[::stride] - width) > PRUNE_KEEP * np.count_nonzero(sample > -np.inf):
            self.failed_width = width
            return
        kept = (q >= (best - width)[None, :]).ravel()
        active = q.size if self.pruned is None else self.pruned.rows.shape[0]
        if np.count_nonzero(kept) > PRUNE_KEEP * active:
            self.failed_width = width
            return
        self.pruned = self.op.pruned(self.base, kept, self.pruned)

    def improvable(self, q: np.ndarray, best: np.ndarray) -> np.ndarray:
        """Policy iteration's test on an exact value: the states whose action gains beyond the noise width.

        Every change is then a real improvement, so no cycle on rounding can start.
        """
        assert self.exact is not None
        return best > q[self.exact.policy, self.states] + self.noise

    def canonicalise(self, q: np.ndarray, best: np.ndarray) -> None:
        """Optimal within the tie width: ties go to the lowest action index whatever the start (one more LU)."""
        assert self.exact is not None
        canonical = greedy(q, best, self.noise)
        if not np.array_equal(canonical, self.exact.policy):
            guess, self.exact = self.exact.values, None
            self.exact = self.evaluated(canonical, guess=guess)

    def below_floor(self, best: np.ndarray, residual: float) -> bool:
        """Whether the upper bound ``alpha^T (T V) + gamma / (1 - gamma) residual`` is below the floor."""
        self.bound = float(self.mdp.alpha @ best + self.lookahead * residual)
        return self.floor is not None and self.bound < self.floor

    def settled(self, policy: np.ndarray, best: np.ndarray) -> bool:
        """Whether the greedy policy repeats, so that the exact test is worth its LU.

        By then the policy is final in practice, long before the residual reaches the tolerance.
        Under a floor the LU waits until the lower bound clears it (the answer is then "keep").
        """
        settled = self.previous is not None and np.array_equal(policy, self.previous)
        if settled and self.floor is not None:
            settled = self.mdp.alpha @ best >= self.floor
        return settled

    def evaluate_exactly(self, policy: np.ndarray) -> None:
        """Switch to exact policy-iteration steps: the policy's exact value becomes the iterate."""
        self.exact = None  # its systems go before the next policy's are built (large models: a copy of P_pi each)
        self.exact = self.evaluated(policy, guess=self.values)
        self.values = self.exact.values
        self.previous, self.polishing = None, True

    def evaluated(self, policy: np.ndarray | Evaluation, *, guess: np.ndarray | None) -> _Exact:
        """``policy`` with its certified values (``guess``: the search's current values, the sweeps' start)."""
        return _Exact.of(self.mdp, policy, self.reward, self.w, tol=self.value_tol, guess=guess)

    def sweep(self, policy: np.ndarray, best: np.ndarray) -> None:
        """Partial evaluation: a few sweeps of the greedy policy's own backup from the backed-up values."""
        self.exact, self.previous = None, policy
        if self.floor is None:
            count = EVALUATION_SWEEPS
        elif not self.warm:
            count = FLOOR_SWEEPS
        else:  # a warm start's Lemma 1 decision: few sweeps until the lower bound clears the floor ("keep")
            count = DECIDING_SWEEPS if self.mdp.alpha @ best < self.floor else EVALUATION_SWEEPS
        self.values = self.op.evaluate_partially(policy, self.reward, self.base, best, count)
        self.sweeps += count

    def solution(self) -> Solution:
        """The optimum with its certified mu: the start's, if it is the optimum, else solved (LU or swept)."""
        exact = self.exact
        assert exact is not None
        evaluation = exact.evaluation
        state_mu: np.ndarray | None  # known when the start's evaluation already holds it
        if evaluation is not None and evaluation.mu_bound <= self.mu_tol and evaluation.occupancy is not None:
            mu, d, bound = evaluation.mu, evaluation.occupancy, evaluation.mu_bound
            certificate, state_mu, systems = Certificate(bound, "start"), evaluation.state_mu, None
        else:
            systems = exact.systems if exact.systems is not None else PolicySystems(self.mdp, exact.policy)
            guess = self.start_occupancy if evaluation is None else evaluation.occupancy
            mu, d, certificate = certified_mu(self.mdp, systems, self.mu_tol, guess=guess)
            bound = certificate.bound
            state_mu = None if evaluation is None else evaluation.state_mu
        return Solution(
            policy=exact.policy,
            mu=mu,
            value=float(mu @ self.w),
            iterations=self.iterations,
            sweeps=self.sweeps,
            seconds=time.perf_counter() - self.began,
            mu_bound=bound,
            certificate=certificate,
            started_from=self.started_from,
            occupancy=d,
            _state_mu=state_mu,
            _systems=None if state_mu is not None else systems,
        )


def far_start(mdp: MDP, reward: np.ndarray, exact: _Exact, noise: float) -> bool:
    """Whether the first improvement from ``exact`` would change more than ``FAR_START`` of the states.

    Policy iteration's test on evenly spaced states (:func:`start_probe`): at an exact value an action
    gains in the plain backup ``R + gamma P V`` exactly where it gains in the self-loop-eliminated one.
    """
    states, rows = planning_cache(mdp).get("start_probe", lambda: start_probe(mdp))
    q = np.tile(reward[states], mdp.n_actions) + mdp.gamma * (rows @ exact.values)
    q = q.reshape(mdp.n_actions, states.size)
    gains = q.max(axis=0) - q[exact.policy[states], np.arange(states.size)]
    return int(np.count_nonzero(gains > noise)) > FAR_START * states.size


def start_probe(mdp: MDP) -> tuple[np.ndarray, sp.csr_matrix]:
    """About ``PROBE_STATES`` evenly spaced states and their stacked rows of ``P``, row ``a n + i`` for state ``i``."""
    n = mdp.n_states
    states = np.arange(0, n, max(1, n // PROBE_STATES))
    rows = (np.arange(mdp.n_actions)[:, None] * n + states[None, :]).ravel()
    return states, mdp.transitions[rows]


def first_max(q: np.ndarray, best: np.ndarray) -> np.ndarray:
    """``q.argmax(axis=0)`` given ``best = q.max(axis=0)``: one contiguous pass per action, not a strided scan."""
    policy = np.empty(q.shape[1], dtype=np.int64)
    hit = np.empty(q.shape[1], dtype=bool)
    for a in range(q.shape[0] - 1, -1, -1):  # downwards, so the lowest maximising action is written last
        np.equal(q[a], best, out=hit)
        np.copyto(policy, a, where=hit)
    return policy


def greedy(q: np.ndarray, best: np.ndarray, noise: float = 0.0) -> np.ndarray:
    """Lowest action index whose value is within ``TIE_TOL`` (relative) or ``noise`` (absolute) of the best."""
    slack = np.maximum(TIE_TOL * np.maximum(1.0, np.abs(best)), noise)
    return np.argmax(q >= best - slack, axis=0).astype(np.int64)
