"""``irlx solve``, ``irlx learn`` and ``irlx match``: one reward, many strategies, and matching from a library."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from irlx import api
from irlx.cli.common import (
    NAME,
    NUMBER,
    TEXT,
    WORD,
    JsonOpt,
    LibraryOpt,
    ModelArg,
    MuTolOpt,
    StoreOpt,
    WaitOpt,
    err,
    fmt,
    handled,
    open_store,
    out,
    print_json,
    say,
    table,
    vector,
)
from irlx.defaults import EPSILON as DEFAULT_EPSILON
from irlx.defaults import LEARNER_NAMES, MCE, THETA_CAP
from irlx.defaults import LIBRARY as DEFAULT_LIBRARY
from irlx.defaults import MATCH_TOL as DEFAULT_TOL
from irlx.defaults import PROJECTION_MAX_ITER as DEFAULT_MAX_ITER
from irlx.errors import UsageError

if TYPE_CHECKING:
    from irlx.library import StrategyKey
    from irlx.transfer import LearnOutcome

MuOpt = Annotated[list[str] | None, typer.Option("--mu", help="An expert feature expectation (repeatable).")]
#: every learner --learner takes: those behind the learners' protocol, and MCE
LEARNER_CHOICES = (*LEARNER_NAMES, MCE)
LEARNERS = "|".join(LEARNER_CHOICES)


def _check_learner(learner: str | None) -> None:
    if learner is not None and learner not in LEARNER_CHOICES:
        raise UsageError(f"--learner must be one of {', '.join(LEARNER_CHOICES)}, got {learner!r}")


@handled
def solve(
    mdp: ModelArg,
    weights: Annotated[str, typer.Option("--weights", "-w", help="Reward weights w1,...,wk (R = Phi w).")],
    start: Annotated[Path | None, typer.Option(help="Warm start from this policy (.npy of actions).")] = None,
    out_file: Annotated[Path | None, typer.Option("--out", help="Save the optimal policy (.npy).")] = None,
    tol: Annotated[float, typer.Option(help="Value tolerance before the exact optimality test.")] = 1e-8,
    mu_tol: MuTolOpt = None,
    store: StoreOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The optimal policy for one reward, with its exact value and feature expectation."""
    solution = api.solve(open_store(store), mdp, vector(weights, "--weights"), mu_tol=mu_tol, start=start,
                         out=out_file, tol=tol)
    if as_json:
        print_json({"policy": solution.policy.tolist(), "value": solution.value, "mu": solution.mu.tolist(),
                    "mu_bound": solution.mu_bound, "iterations": solution.iterations, "sweeps": solution.sweeps,
                    "seconds": solution.seconds})
        return
    out.print(f"value {solution.value:.10g}  mu {fmt(solution.mu, 6)}  (relative error <= {solution.mu_bound:.1e})")
    out.print(f"{solution.iterations} improvements, {solution.sweeps} evaluation sweeps, {solution.seconds:.3f} s"
              + (f"; policy saved to {out_file}" if out_file else ""))


@handled
def learn(
    mdp: ModelArg,
    demos: Annotated[str | None, typer.Argument(help="Demo set name or .csv path (one strategy per label).")] = None,
    mu: MuOpt = None,
    epsilon: Annotated[float | None, typer.Option(
        help=f"Store a policy only if epsilon-better [{DEFAULT_EPSILON}].", show_default=False)] = None,
    no_transfer: Annotated[bool, typer.Option("--no-transfer", help="The baseline: from scratch, keep all.")] = False,
    library: LibraryOpt = DEFAULT_LIBRARY,
    max_iter: Annotated[int, typer.Option(help="Projection iterations per strategy.")] = DEFAULT_MAX_ITER,
    tol: Annotated[float, typer.Option(help="Match tolerance ||mu_E - mu_bar||_2.")] = DEFAULT_TOL,
    seed: Annotated[int, typer.Option(help="Seed of the first random weight / policy.")] = 0,
    relearn: Annotated[bool, typer.Option("--relearn", help="Learn again strategies already learned.")] = False,
    step: Annotated[str, typer.Option(
        metavar="[segment|hull]",
        help="segment: Algorithm 1's projection; hull: move to the closest library point each iteration (far fewer "
             "solves).")] = "segment",
    learner: Annotated[str, typer.Option(
        metavar=f"[{LEARNERS}]", help="The feature-matching learner (docs/algorithm.md, section 9).")] = "projection",
    theta_cap: Annotated[float | None, typer.Option(
        help=f"With --learner mce: the cap on every |theta_i|, the lowest temperature [{THETA_CAP:g}].",
        show_default=False)] = None,
    mu_tol: MuTolOpt = None,
    store: StoreOpt = None,
    as_json: JsonOpt = False,
    wait: WaitOpt = None,
) -> None:
    """Learn strategies into a library, reusing what it holds (Algorithm 1).

    A strategy is its source (demo set or --mu) and name (label): relearning replaces only its own record.
    """
    if no_transfer and (epsilon is not None or step != "segment"):  # the baseline has neither: refused, not ignored
        given = "--epsilon" if epsilon is not None else f"--step {step}"
        raise UsageError(f"{given} belongs to Algorithm 1's transfer; --no-transfer learns without it: give one")
    _check_learner(learner)
    mus = [vector(v, "--mu") for v in mu or []]
    with _LearnProgress(enabled=not as_json, max_iter=max_iter) as progress:
        outcome = api.learn(open_store(store, wait), mdp, mu_tol=mu_tol, demos=demos, mus=mus, library=library,
                            epsilon=DEFAULT_EPSILON if epsilon is None else epsilon, transfer=not no_transfer,
                            max_iter=max_iter, tol=tol, seed=seed, relearn=relearn, step=step, progress=progress,
                            learner=learner, theta_cap=theta_cap)
    if as_json:
        print_json(outcome.as_json())
        return
    if learner == MCE:
        _print_mce(outcome, mdp, library)
        return
    uniform = [("uniform\nerror", NUMBER)] if learner == "mwal" else []  # Syed's output beside the re-match
    learned = table(("strategy", NAME), ("status", WORD), ("error", NUMBER), *uniform, ("iters", NUMBER),
                    ("solves", NUMBER), ("skip\ndist", NUMBER), ("skip\nLP", NUMBER), ("discarded", NUMBER),
                    ("added", NUMBER), title=f"library {library} of {mdp}: {len(outcome.library)} policies"
                    + _norm_note(learner))
    for report in outcome.strategies:
        c = report.counters
        assert c is not None
        extra = ["-" if report.uniform is None else f"{report.uniform.error:.4g}"] if uniform else []
        learned.add_row(report.key.name, c.status, f"{report.point.error:.4g}", *extra, str(c.iterations),
                        str(c.solves), str(c.skipped_distance), str(c.skipped_lp), str(c.discarded),
                        str(c.policies_added))
    out.print(learned)
    out.print(f"added {len(outcome.added_ids)} policies in {outcome.seconds:.2f} s "
              f"({outcome.cpu_seconds:.2f} CPU s)")


def _print_mce(outcome: LearnOutcome, mdp: str, library: str) -> None:
    """``learn --learner mce``'s table: each strategy's answer (L2) and its fit, if one ran."""
    learned = table(("strategy", NAME), ("status", WORD), ("error", NUMBER), ("stored", WORD), ("iters", NUMBER),
                    ("start", NAME), ("||theta||_1", NUMBER), ("H", NUMBER), ("H/||theta||_1", NUMBER),
                    title=f"library {library} of {mdp}: {len(outcome.library.soft)} soft policies (mce, errors L2)")
    capped = []
    scales: dict[float, list[str]] = {}
    for report in outcome.strategies:
        assert report.fit is not None and report.counters is not None
        s = report.fit.strategy
        fitted = ["-", "-", "-"] if s is None else [f"{s.inverse_temperature:.4g}", f"{s.entropy:.4g}",
                                                    f"{s.slack:.3g}"]
        learned.add_row(report.key.name, report.counters.status, f"{report.point.error:.4g}",
                        "yes" if report.fit.stored else "no", str(report.fit.iterations), report.fit.start, *fitted)
        capped += [report.key.name] if s is not None and s.status == "capped" else []
        scales.setdefault(report.fit.target_scale, []).append(report.key.name)
    out.print(learned)
    for scale, names in scales.items():
        if scale != 1.0:
            say(f"irlx: {', '.join(names)}: mu_E rescaled by {scale:.6g} to the discounted mass 1/(1-gamma) every "
                "policy has (the features span a constant and the demonstrations, of finite length, have less); "
                "MCE matches that (docs/algorithm.md, section 9)")
    if capped:
        say(f"irlx: {', '.join(capped)}: theta reached the cap {outcome.theta_cap:g} on |theta_i|: no finite theta "
            "matches this mu_E (a deterministic expert, or demonstrations too few or too short for their mu to be "
            "reached by a soft policy); the fit stopped there, and theta/||theta||_1 is the direction it was heading")
    stored = sum(r.fit is not None and r.fit.stored for r in outcome.strategies)
    out.print(f"stored {stored} soft policies for {len(outcome.strategies)} strategies in "
              f"{outcome.cpu_seconds:.2f} CPU s")


def _norm_note(learner: str | None) -> str:
    """The table title's note on the norm of the errors: none for the projection's L2."""
    return "" if learner in (None, "projection") else f"; {learner}, errors in the sup norm"


class _LearnProgress:
    """A rich progress bar per strategy, on stderr; a no-op for ``--json``."""

    def __init__(self, *, enabled: bool, max_iter: int) -> None:
        self.enabled = enabled and err.is_terminal
        self.max_iter = max_iter
        self.tasks: dict[StrategyKey, Any] = {}
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[error]}"),
                            TimeElapsedColumn(), console=err, transient=False)

    def __enter__(self) -> _LearnProgress | None:
        if not self.enabled:
            return None
        self.bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self.bar.stop()

    def __call__(self, key: StrategyKey, iteration: int, error: float) -> None:
        if key not in self.tasks:
            self.tasks[key] = self.bar.add_task(key.label(), total=self.max_iter, error="")
        self.bar.update(self.tasks[key], completed=iteration, error=f"error {error:.4g}")


@handled
def match(
    mdp: ModelArg,
    demos: Annotated[str | None, typer.Argument(help="Demo set name or .csv path.")] = None,
    mu: MuOpt = None,
    library: LibraryOpt = DEFAULT_LIBRARY,
    rollouts: Annotated[int, typer.Option(help="Episodes to execute the mixture for the empirical error.")] = 0,
    length: Annotated[int, typer.Option(help="Steps per rollout episode.")] = 50,
    seed: Annotated[int, typer.Option(help="Seed of the rollouts.")] = 0,
    learner: Annotated[str | None, typer.Option(
        metavar=f"[{LEARNERS}]", help="Match in this learner's norm [the one that learned the strategy, else "
                                      "projection].", show_default=False)] = None,
    stationary: Annotated[Path | None, typer.Option(
        "--stationary", help="Write each mixture as one stationary policy: an .npz of (N, M) arrays by strategy "
                             "name (occupancy averaging).")] = None,
    store: StoreOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The library mixture closest to each strategy (eq. 2), its exact and, with --rollouts, empirical error.

    With --rollouts the empirical error is printed beside its two-sided noise floor: the empirical error of
    a learner that returns the expert's true mu, at the demo set's and the rollouts' sample sizes
    (docs/experiments.md).
    """
    mus = [vector(v, "--mu") for v in mu or []]
    _check_learner(learner)
    if stationary is not None:
        from irlx.store import output_path

        output_path(stationary, (".npz",), "the stationary policies")  # refused before any work
    opened = open_store(store)
    lib, results = api.match(opened, mdp, demos=demos, mus=mus, library=library, rollouts=rollouts,
                             length=length, seed=seed, learner=learner)
    if stationary is not None:
        api.write_stationary_policies(stationary, opened.load_model(mdp), lib, results)
    if as_json:
        print_json({"mdp": mdp, "library": library, "strategies": [r.as_json() for r in results]})
        return
    sampled = rollouts > 0
    mixed = any(r.learner != "projection" for r in results)  # name the norm of each error where one is not L2
    columns = [("strategy", NAME), *([("learner", WORD)] if mixed else []), ("policies", TEXT), ("lambda", TEXT),
               ("error", NUMBER)]
    if sampled:
        # the two-sided noise floor: the empirical error of a learner returning the expert's true mu
        columns += [("empirical\nerror", NUMBER), ("noise\nfloor", NUMBER)]
    soft = sum(r.learner == MCE for r in results)
    size = (f"{len(lib.soft)} soft policies" if soft == len(results) else
            f"{len(lib)} policies, {len(lib.soft)} soft" if soft else f"{len(lib)} policies")
    matched = table(*columns, title=f"library {library} of {mdp}: {size}")
    for r in results:
        cells = [r.key.name, *([r.learner] if mixed else []), ", ".join(map(str, r.point.policy_ids.tolist())),
                 fmt(r.point.mixture, 3), f"{r.point.error:.4g}"]
        if sampled:
            cells += ["-" if r.empirical_error is None else f"{r.empirical_error:.4g}",
                      "-" if r.noise_floor is None else f"{r.noise_floor:.4g}"]
        matched.add_row(*cells)
    out.print(matched)
