"""``irlx demo``: generate, import, inspect and remove demonstration sets."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from irlx import api
from irlx.cli.common import (
    NAME,
    NUMBER,
    TEXT,
    JsonOpt,
    LibraryOpt,
    ModelArg,
    MuTolOpt,
    StoreOpt,
    Typer,
    err,
    fmt,
    handled,
    open_store,
    out,
    print_json,
    print_rows,
    say,
    table,
)
from irlx.cli.learning import _LearnProgress
from irlx.defaults import EM_MAX_ITER as DEFAULT_CLUSTER_ITER
from irlx.defaults import EM_MAX_STRATEGIES as DEFAULT_MAX_STRATEGIES
from irlx.defaults import EM_RESTARTS as DEFAULT_RESTARTS
from irlx.defaults import EM_TOL as DEFAULT_CLUSTER_TOL
from irlx.defaults import EPSILON as DEFAULT_EPSILON
from irlx.defaults import HOLE_MAX_CANDIDATES as DEFAULT_MAX_CANDIDATES
from irlx.defaults import HOLE_MIN_SHARE as DEFAULT_MIN_SHARE
from irlx.defaults import HOLE_MIN_SINKS as DEFAULT_MIN_SINKS
from irlx.defaults import LIBRARY as DEFAULT_LIBRARY
from irlx.errors import UsageError

app = Typer(help="Generate, import and inspect demonstration sets.")

NewNameArg = Annotated[str, typer.Argument(help="Name of the new demo set.")]
NameArg = Annotated[str, typer.Argument(help="Demo set name.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace a demo set of that name.")]


@app.command("generate")
@handled
def demo_generate(
    mdp: ModelArg,
    name: NewNameArg,
    experts: Annotated[int | None, typer.Option(
        help="Number of random experts (weights uniform in [-1, 1]^k) [10].", show_default=False)] = None,
    demos: Annotated[int, typer.Option(help="Trajectories per expert.")] = 100,
    length: Annotated[int | None, typer.Option(help="Steps per trajectory [125; 50 with --hole-experts].",
                                               show_default=False)] = None,
    hole_experts: Annotated[bool, typer.Option("--hole-experts", help="Mini-golf: the best policy per hole.")] = False,
    candidates: Annotated[int | None, typer.Option(
        help="With --hole-experts: random weights to choose from [100].", show_default=False)] = None,
    min_sinks: Annotated[float | None, typer.Option(
        help=f"With --hole-experts: an expert's least sinks in its hole per selection episode [{DEFAULT_MIN_SINKS}].",
        show_default=False)] = None,
    min_share: Annotated[float | None, typer.Option(
        help=f"With --hole-experts: the least share of an expert's sinks in its own hole [{DEFAULT_MIN_SHARE}].",
        show_default=False)] = None,
    max_candidates: Annotated[int | None, typer.Option(
        help="With --hole-experts: random weights tried before a hole without an expert is refused"
             f" [{DEFAULT_MAX_CANDIDATES}].", show_default=False)] = None,
    seed: Annotated[int, typer.Option(help="Seed of the weights and the sampling.")] = 0,
    temperature: Annotated[float | None, typer.Option(
        help="Soft experts: each samples the maximum causal entropy policy of its unit-L1 weight / T (random "
             "experts, or with --hole-experts each hole's).",
        show_default=False)] = None,
    force: ForceOpt = False,
    mu_tol: MuTolOpt = None,
    store: StoreOpt = None,
) -> None:
    """Random experts, each demonstrating trajectories from its optimal policy (or mini-golf's hole experts)."""
    demo_set = api.generate_demo_set(open_store(store), mdp, name, mu_tol=mu_tol, experts=experts, demos=demos,
                                     length=length, hole_experts=hole_experts, candidates=candidates, seed=seed,
                                     force=force, announce=err.status, min_sinks=min_sinks, min_share=min_share,
                                     max_candidates=max_candidates, temperature=temperature)
    out.print(f"generated demo set [bold]{name}[/]: {len(demo_set.labels)} strategies x {demos} trajectories "
              f"of {demo_set.trajectories.shape[1]} steps on model {mdp}")


@app.command("import")
@handled
def demo_import(
    mdp: ModelArg,
    name: NewNameArg,
    file: Annotated[Path, typer.Argument(help="CSV with columns strategy,episode,t,state.")],
    force: ForceOpt = False,
    store: StoreOpt = None,
) -> None:
    """Import demonstrations from CSV (one row per visited state, in any order).

    Episodes are kept in the order their (strategy, episode) ids first appear in the file,
    strategies in the order their labels first appear; `demo export` writes the same file back.
    """
    demo_set = api.import_demo_set(open_store(store), mdp, name, file, force=force)
    out.print(f"imported demo set [bold]{name}[/]: {len(demo_set.labels)} strategies, "
              f"{demo_set.n_trajectories} trajectories on model {mdp}")


@app.command("export")
@handled
def demo_export(
    name: NameArg,
    file: Annotated[Path, typer.Argument(help="Output .csv (columns strategy,episode,t,state).")],
    store: StoreOpt = None,
) -> None:
    """Write a demo set as the CSV that `demo import` reads (import then export gives the same bytes)."""
    demo_set = api.export_demo_set(open_store(store), name, file)
    out.print(f"exported demo set [bold]{name}[/]: {demo_set.n_trajectories} trajectories to {file}")


StrategiesOpt = Annotated[str, typer.Option(
    "--strategies", "-k", help="Number of strategies K, or 'auto': every K from 1 to --max-strategies, by BIC.",
    metavar="K|auto")]


@app.command("cluster")
@handled
def demo_cluster(
    mdp: ModelArg,
    demos: Annotated[str, typer.Argument(help="Demo set (name or .csv path) whose labels, if any, are ignored.")],
    new: NewNameArg,
    strategies: StrategiesOpt,
    max_strategies: Annotated[int | None, typer.Option(
        help=f"With --strategies auto (only): the largest K tried [{DEFAULT_MAX_STRATEGIES}].",
        show_default=False)] = None,
    library: LibraryOpt = DEFAULT_LIBRARY,
    restarts: Annotated[int, typer.Option(help="EM restarts per K, each from its own seed; the best is kept.")]
        = DEFAULT_RESTARTS,
    max_iter: Annotated[int, typer.Option(help="EM iterations at most per restart.")] = DEFAULT_CLUSTER_ITER,
    tol: Annotated[float, typer.Option(help="Stop when an iteration raises the log-likelihood by at most this "
                                            "fraction of it.")] = DEFAULT_CLUSTER_TOL,
    epsilon: Annotated[float | None, typer.Option(
        help=f"Epsilon of the library's epsilon-better search (not with --no-transfer) [{DEFAULT_EPSILON}].",
        show_default=False)] = None,
    no_transfer: Annotated[bool, typer.Option("--no-transfer", help="Cold solves, every policy stored (baseline).")]
        = False,
    seed: Annotated[int, typer.Option(help="Seed of the restarts' starting partitions and the learner.")] = 0,
    force: ForceOpt = False,
    mu_tol: MuTolOpt = None,
    store: StoreOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Cluster unlabelled trajectories into strategies by EM; save them as a labelled set (cluster-0, ...).

    Each cluster is a soft (Boltzmann) policy over a library policy's action values; its
    policies come from, and are added to, the epsilon-better library (docs/clustering.md).
    `irlx learn MDP NEW` then learns the clusters like any labelled set.
    """
    wanted: int | str = strategies.strip().lower()
    if wanted != "auto":
        try:
            wanted = int(str(wanted))
        except ValueError:
            wanted = strategies  # refused by api.cluster, which checks every value of K
    # options that do not apply are refused, not ignored, as `irlx learn` refuses them
    if no_transfer and epsilon is not None:
        raise UsageError("--epsilon belongs to the library's epsilon-better search; --no-transfer solves every "
                         "policy cold and keeps it: give one")
    if isinstance(wanted, int) and max_strategies is not None:
        raise UsageError(f"--max-strategies bounds the K that --strategies auto tries; --strategies {wanted} "
                         "fixes K: give one")
    from irlx.clustering import EMSettings
    from irlx.limits import check_seed

    settings = EMSettings.drawing_from(check_seed(seed), restarts=restarts, max_iter=max_iter, tol=tol,
                                       epsilon=DEFAULT_EPSILON if epsilon is None else epsilon,
                                       transfer=not no_transfer)
    with _ClusterProgress(enabled=not as_json, max_iter=settings.max_iter, restarts=settings.restarts) as progress:
        outcome = api.cluster(open_store(store), mdp, demos, new, mu_tol=mu_tol, strategies=wanted,
                              max_strategies=DEFAULT_MAX_STRATEGIES if max_strategies is None else max_strategies,
                              library=library, settings=settings, force=force, progress=progress)
    fitted, kept = api.fitted_strategies(outcome), outcome.clustering.n_strategies
    if kept < fitted:
        dropped, which = fitted - kept, "asked for" if wanted != "auto" else "BIC chose"
        were = "was" if dropped == 1 else "were"
        say(f"irlx: {dropped} of the {fitted} clusters {which} {were} no trajectory's most probable and {were} "
            f"dropped; {kept} written, {'its weight' if kept == 1 else 'their weights'} renormalised")
    if as_json:
        print_json({**outcome.as_json(), "fitted_strategies": fitted})  # more than written: some were dropped
        return
    document = outcome.as_json()
    if outcome.criterion is not None:
        criteria = table(("K", NUMBER), ("BIC", NUMBER), ("", TEXT), title="BIC on the trajectory log-likelihood")
        mark = "chosen" if kept == fitted else f"chosen; {fitted - kept} dropped, {kept} written"
        for k, value in outcome.criterion.items():
            criteria.add_row(str(k), f"{value:.1f}", mark if k == fitted else "")
        out.print(criteria)
    clusters = table(("strategy", NAME), ("episodes", NUMBER), ("weight", NUMBER), ("beta", NUMBER),
                     ("reward weight", TEXT), title=f"{new} (from {demos} on model {mdp})")
    for row in document["strategies"]:
        clusters.add_row(row["name"], str(row["episodes"]), f"{row['weight']:.3f}", f"{row['beta']:.4g}",
                         fmt(row["reward_weight"], 3))
    out.print(clusters)
    fit = outcome.clustering
    agreement = "" if outcome.source_agreement is None else (
        f"; adjusted Rand index against the source's labels {outcome.source_agreement:.3f}")
    out.print(f"log-likelihood {fit.log_likelihood:.2f} after {fit.iterations} iterations, "
              f"{len(outcome.added_ids)} policies added to library {library!r} in {fit.seconds:.1f} s{agreement}")


class _ClusterProgress(_LearnProgress):
    """A rich progress bar over each restart's EM iterations, on stderr; a no-op for ``--json``."""

    def __init__(self, *, enabled: bool, max_iter: int, restarts: int) -> None:
        super().__init__(enabled=enabled, max_iter=max_iter)
        self.restarts = restarts
        self.task: Any = None
        self.current: tuple[int, int] | None = None

    def __enter__(self) -> _ClusterProgress | None:
        return self if super().__enter__() is not None else None

    def __call__(self, strategies: int, restart: int, iteration: int, log_likelihood: float) -> None:  # type: ignore[override]
        if self.current != (strategies, restart):
            if self.task is not None:
                self.bar.update(self.task, completed=self.max_iter)  # converged: the rest of its iterations
            self.current = (strategies, restart)
            run = (f"restart {restart}" if restart < self.restarts
                   else f"split-merge move {restart - self.restarts + 1}")  # docs/clustering.md, "Split and merge"
            self.task = self.bar.add_task(f"K={strategies} {run}", total=self.max_iter, error="")
        self.bar.update(self.task, completed=iteration, error=f"log-likelihood {log_likelihood:.2f}")


@app.command("list")
@handled
def demo_list(store: StoreOpt = None, as_json: JsonOpt = False) -> None:
    """The demo sets in the store."""
    target = open_store(store)
    columns = (("name", NAME), ("mdp", NAME), ("strategies", NUMBER), ("trajectories", NUMBER), ("length", NUMBER))
    print_rows(api.list_demo_sets(target), as_json=as_json, columns=columns, empty=f"no demo sets in {target.root}",
               cells=lambda row: [str(row[key]) for key, _ in columns])


@app.command("show")
@handled
def demo_show(name: NameArg, store: StoreOpt = None, as_json: JsonOpt = False) -> None:
    """Per strategy: trajectories, length and empirical feature expectation."""
    shown = api.show_demo_set(open_store(store), name)
    if as_json:
        print_json(shown)
        return
    strategies = table(("strategy", NAME), ("trajectories", NUMBER), ("length", NUMBER), ("empirical mu", TEXT),
                       title=f"{name} (model {shown['mdp']})")
    for row in shown["strategies"]:
        strategies.add_row(row["name"], str(row["trajectories"]), f"{row['mean_length']:g}", fmt(row["mu"]))
    out.print(strategies)


@app.command("remove")
@handled
def demo_remove(name: NameArg, store: StoreOpt = None) -> None:
    """Remove a demo set."""
    api.remove_demo_set(open_store(store), name)
    out.print(f"removed demo set {name}")
