"""The ``irlx`` command line: each command parses, makes one library call, prints.

Only this module imports typer and prints. Every :class:`IrlxError` becomes one line on
stderr and exit status 2; ``--json`` prints one JSON document on stdout instead of the
tables; progress bars go to stderr so that stdout stays clean for scripts.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from irlx import api
from irlx.demos import generate_demos, read_demo_csv
from irlx.errors import IrlxError
from irlx.library import DEFAULT_LIBRARY
from irlx.solvers import optimal_policy
from irlx.store import Store, read_model_file, write_model_npz
from irlx.transfer import DEFAULT_EPSILON, DEFAULT_MAX_ITER, DEFAULT_TOL

app = typer.Typer(
    name="irlx",
    help="Learn many expert strategies by inverse RL, with transfer through an epsilon-better policy library.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
mdp_app = typer.Typer(help="Create, import, inspect and remove models.", no_args_is_help=True)
demo_app = typer.Typer(help="Generate, import and inspect demonstration sets.", no_args_is_help=True)
library_app = typer.Typer(help="Inspect, export and remove policy libraries.", no_args_is_help=True)
experiment_app = typer.Typer(help="Run the paper's experiments declared in experiments/*.toml.", no_args_is_help=True)
create_app = typer.Typer(help="Build a built-in environment into the store.", no_args_is_help=True)
app.add_typer(mdp_app, name="mdp")
app.add_typer(demo_app, name="demo")
app.add_typer(library_app, name="library")
app.add_typer(experiment_app, name="experiment")
mdp_app.add_typer(create_app, name="create")

out = Console(soft_wrap=True)
err = Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])

StoreOpt = Annotated[
    Path | None,
    typer.Option("--store", envvar="IRLX_STORE", help="Store folder (default ./store).", show_default=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON document instead of tables.")]
LibraryOpt = Annotated[str, typer.Option("--library", "-l", help="Library name.")]


def handled(command: F) -> F:
    """Turn library errors into one clear line on stderr and exit status 2."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except IrlxError as exc:
            err.print(f"irlx: error: {exc}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            err.print("irlx: interrupted; the store is unchanged by the unfinished command", markup=False)
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


def _store(store: Path | None) -> Store:
    return Store.open(store)


def _vector(text: str, what: str) -> list[float]:
    try:
        values = [float(x) for x in text.replace(" ", "").split(",") if x != ""]
    except ValueError:
        raise IrlxError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise IrlxError(f"{what} must be finite comma-separated numbers, got {text!r}")
    return values


def _print_json(document: Any) -> None:
    sys.stdout.write(json.dumps(document, default=_json_default) + "\n")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _fmt(vector: np.ndarray, digits: int = 4) -> str:
    return "[" + ", ".join(f"{x:.{digits}g}" for x in np.asarray(vector)) + "]"


# ---- mdp ---------------------------------------------------------------------------------
@create_app.command("gridworld")
@handled
def create_gridworld(
    name: Annotated[str, typer.Argument(help="Name of the new model.")],
    size: Annotated[int, typer.Option(help="Cells per side.")] = 100,
    features: Annotated[int, typer.Option(help="Number of RBF features.")] = 5,
    success: Annotated[float, typer.Option(help="Probability of the intended move.")] = 0.7,
    gamma: Annotated[float, typer.Option(help="Discount factor.")] = 0.9,
    seed: Annotated[int, typer.Option(help="Seed of the feature centres and widths.")] = 0,
    force: Annotated[bool, typer.Option("--force", help="Replace a model of that name.")] = False,
    store: StoreOpt = None,
) -> None:
    """The paper's grid world (Sec. IV-A): SIZE x SIZE cells, 9 actions, RBF features."""
    from irlx.envs.gridworld import gridworld

    target = _store(store)
    target.model_path(name)
    mdp = gridworld(size, n_features=features, success=success, gamma=gamma, seed=seed)
    path = target.save_model(name, mdp, overwrite=force)
    out.print(f"created model [bold]{name}[/]: {mdp.n_states} states, {mdp.n_actions} actions, "
              f"{mdp.n_features} features, fingerprint {mdp.fingerprint} ({path})")


@create_app.command("minigolf")
@handled
def create_minigolf(
    name: Annotated[str, typer.Argument(help="Name of the new model.")],
    field: Annotated[Path, typer.Option(help="Field file (TOML).")] = Path("experiments/fields/paper.toml"),
    gamma: Annotated[float, typer.Option(help="Discount factor.")] = 0.9,
    seed: Annotated[int, typer.Option(help="Seed of the shot-noise draws.")] = 0,
    force: Annotated[bool, typer.Option("--force", help="Replace a model of that name.")] = False,
    store: StoreOpt = None,
) -> None:
    """The mini-golf field (Sec. IV-B): ball cells as states, 4 directions x 6 speeds, 13 distance features."""
    from irlx.envs.minigolf import build_minigolf, load_field

    target = _store(store)
    target.model_path(name)
    loaded = load_field(field)
    with err.status(f"simulating every shot on {loaded.width} x {loaded.height} cells"):
        mdp = build_minigolf(loaded, gamma=gamma, seed=seed)
    path = target.save_model(name, mdp, overwrite=force)
    out.print(f"created model [bold]{name}[/]: {mdp.n_states} states, {mdp.n_actions} actions, "
              f"{mdp.n_features} features, {mdp.nnz} transitions, fingerprint {mdp.fingerprint} ({path})")


@mdp_app.command("import")
@handled
def mdp_import(
    name: Annotated[str, typer.Argument(help="Name of the new model.")],
    file: Annotated[Path, typer.Argument(help=".npz or .h5 with P, phi, alpha, gamma.")],
    force: Annotated[bool, typer.Option("--force", help="Replace a model of that name.")] = False,
    store: StoreOpt = None,
) -> None:
    """Import a model: P dense (A, S, S) or CSR parts of the stacked (A*S, S) matrix, phi, alpha, gamma."""
    target = _store(store)
    target.model_path(name)
    mdp = read_model_file(file)
    target.save_model(name, mdp, overwrite=force)
    out.print(f"imported model [bold]{name}[/]: {mdp.n_states} states, {mdp.n_actions} actions, "
              f"{mdp.n_features} features, fingerprint {mdp.fingerprint}")


@mdp_app.command("export")
@handled
def mdp_export(
    name: Annotated[str, typer.Argument(help="Model name.")],
    file: Annotated[Path, typer.Argument(help="Output .npz (the arrays `mdp import` reads).")],
    store: StoreOpt = None,
) -> None:
    """Export a model's arrays to .npz; importing the file gives the same fingerprint."""
    mdp = _store(store).load_model(name)
    write_model_npz(file, mdp)
    out.print(f"exported model [bold]{name}[/] to {file}")


@mdp_app.command("list")
@handled
def mdp_list(store: StoreOpt = None, as_json: JsonOpt = False) -> None:
    """The models in the store."""
    target = _store(store)
    infos = [target.model_info(name) for name in target.model_names()]
    if as_json:
        _print_json(infos)
        return
    table = Table("name", "kind", "states", "actions", "features", "gamma", "nnz", "fingerprint")
    for info in infos:
        table.add_row(info["name"], info["kind"], str(info["states"]), str(info["actions"]), str(info["features"]),
                      f"{info['gamma']:g}", str(info["nnz"]), info["fingerprint"])
    out.print(table if infos else f"no models in {target.root}")


@mdp_app.command("show")
@handled
def mdp_show(name: Annotated[str, typer.Argument(help="Model name.")], store: StoreOpt = None,
             as_json: JsonOpt = False) -> None:
    """A model's size, discount, fingerprint and parameters."""
    target = _store(store)
    info = target.model_info(name)
    if as_json:
        _print_json(info)
        return
    table = Table(show_header=False)
    for key, value in info.items():
        table.add_row(key, json.dumps(value) if key == "params" else str(value))
    table.add_row("libraries", ", ".join(target.library_names(name)) or "-")
    out.print(table)


@mdp_app.command("remove")
@handled
def mdp_remove(name: Annotated[str, typer.Argument(help="Model name.")], store: StoreOpt = None) -> None:
    """Remove a model (refused while it still has libraries)."""
    _store(store).remove_model(name)
    out.print(f"removed model {name}")


# ---- demos -------------------------------------------------------------------------------
@demo_app.command("generate")
@handled
def demo_generate(
    mdp: Annotated[str, typer.Argument(help="Model name.")],
    name: Annotated[str, typer.Argument(help="Name of the new demo set.")],
    experts: Annotated[int, typer.Option(help="Number of random experts (weights uniform in [-1, 1]^k).")] = 10,
    demos: Annotated[int, typer.Option(help="Trajectories per expert.")] = 100,
    length: Annotated[int | None, typer.Option(help="Steps per trajectory [125; 50 with --hole-experts].",
                                               show_default=False)] = None,
    hole_experts: Annotated[bool, typer.Option("--hole-experts", help="Mini-golf: the best policy per hole.")] = False,
    candidates: Annotated[int, typer.Option(help="With --hole-experts: random weights to choose from.")] = 100,
    seed: Annotated[int, typer.Option(help="Seed of the weights and the sampling.")] = 0,
    force: Annotated[bool, typer.Option("--force", help="Replace a demo set of that name.")] = False,
    store: StoreOpt = None,
) -> None:
    """Random experts, each demonstrating trajectories from its optimal policy (or mini-golf's hole experts)."""
    target = _store(store)
    target.demos_path(name)
    model = target.load_model(mdp)
    if hole_experts:
        from irlx.envs.minigolf.experts import generate_hole_demos

        length = 50 if length is None else length
        with err.status(f"solving {candidates} candidate experts and playing {candidates * demos} episodes"):
            demo_set = generate_hole_demos(model, candidates=candidates, demos=demos, length=length, seed=seed)
    else:
        length = 125 if length is None else length
        with err.status(f"solving {experts} experts and sampling {experts * demos} trajectories"):
            demo_set = generate_demos(model, experts=experts, demos=demos, length=length, seed=seed)
    target.save_demos(name, demo_set, mdp_name=mdp, overwrite=force)
    out.print(f"generated demo set [bold]{name}[/]: {len(demo_set.labels)} strategies x {demos} trajectories "
              f"of {length} steps on model {mdp}")


@demo_app.command("import")
@handled
def demo_import(
    mdp: Annotated[str, typer.Argument(help="Model name.")],
    name: Annotated[str, typer.Argument(help="Name of the new demo set.")],
    file: Annotated[Path, typer.Argument(help="CSV with columns strategy,episode,t,state.")],
    force: Annotated[bool, typer.Option("--force", help="Replace a demo set of that name.")] = False,
    store: StoreOpt = None,
) -> None:
    """Import demonstrations from CSV (one row per visited state)."""
    target = _store(store)
    target.demos_path(name)
    model = target.load_model(mdp)
    demo_set = read_demo_csv(file, model)
    target.save_demos(name, demo_set, mdp_name=mdp, overwrite=force)
    out.print(f"imported demo set [bold]{name}[/]: {len(demo_set.labels)} strategies, "
              f"{demo_set.n_trajectories} trajectories on model {mdp}")


@demo_app.command("list")
@handled
def demo_list(store: StoreOpt = None, as_json: JsonOpt = False) -> None:
    """The demo sets in the store."""
    target = _store(store)
    rows = []
    for name in target.demo_names():
        demo_set, mdp = target.load_demos(name)
        rows.append({"name": name, "mdp": mdp, "strategies": len(demo_set.labels),
                     "trajectories": demo_set.n_trajectories, "length": int(demo_set.trajectories.shape[1])})
    if as_json:
        _print_json(rows)
        return
    table = Table("name", "mdp", "strategies", "trajectories", "length")
    for row in rows:
        table.add_row(*(str(row[k]) for k in ("name", "mdp", "strategies", "trajectories", "length")))
    out.print(table if rows else f"no demo sets in {target.root}")


@demo_app.command("show")
@handled
def demo_show(name: Annotated[str, typer.Argument(help="Demo set name.")], store: StoreOpt = None,
              as_json: JsonOpt = False) -> None:
    """Per strategy: trajectories, length and empirical feature expectation."""
    target = _store(store)
    demo_set, mdp_name = target.load_demos(name)
    model = target.load_model(mdp_name)
    mus = demo_set.feature_expectations(model)
    lengths = demo_set.lengths()
    rows = []
    for index, label in enumerate(demo_set.labels):
        mask = demo_set.strategy == index
        row: dict[str, Any] = {"name": label, "trajectories": int(mask.sum()),
                               "mean_length": float(lengths[mask].mean()), "mu": mus[label].tolist()}
        if demo_set.expert_weights is not None:
            row["weights"] = demo_set.expert_weights[index].tolist()
        rows.append(row)
    if as_json:
        _print_json({"name": name, "mdp": mdp_name, "params": demo_set.params, "strategies": rows})
        return
    table = Table("strategy", "trajectories", "length", "empirical mu", title=f"{name} (model {mdp_name})")
    for row in rows:
        table.add_row(row["name"], str(row["trajectories"]), f"{row['mean_length']:g}", _fmt(np.array(row["mu"])))
    out.print(table)


@demo_app.command("remove")
@handled
def demo_remove(name: Annotated[str, typer.Argument(help="Demo set name.")], store: StoreOpt = None) -> None:
    """Remove a demo set."""
    _store(store).remove_demos(name)
    out.print(f"removed demo set {name}")


# ---- solve -------------------------------------------------------------------------------
@app.command()
@handled
def solve(
    mdp: Annotated[str, typer.Argument(help="Model name.")],
    weights: Annotated[str, typer.Option("--weights", "-w", help="Reward weights w1,...,wk (R = Phi w).")],
    start: Annotated[Path | None, typer.Option(help="Warm start from this policy (.npy of actions).")] = None,
    out_file: Annotated[Path | None, typer.Option("--out", help="Save the optimal policy (.npy).")] = None,
    tol: Annotated[float, typer.Option(help="Value tolerance before the exact optimality test.")] = 1e-8,
    store: StoreOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The optimal policy for one reward, with its exact value and feature expectation."""
    model = _store(store).load_model(mdp)
    w = np.array(_vector(weights, "--weights"))
    start_policy = None
    if start is not None:
        try:
            start_policy = np.load(start, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise IrlxError(f"{start}: cannot read a policy (.npy of actions): {exc}") from None
    if not tol > 0:
        raise IrlxError(f"--tol must be positive, got {tol}")
    solution = optimal_policy(model, w, start=start_policy, tol=tol)
    if out_file is not None:
        np.save(out_file, solution.policy)
    if as_json:
        _print_json({"policy": solution.policy.tolist(), "value": solution.value, "mu": solution.mu.tolist(),
                     "iterations": solution.iterations, "sweeps": solution.sweeps, "seconds": solution.seconds})
        return
    out.print(f"value {solution.value:.10g}  mu {_fmt(solution.mu, 6)}")
    out.print(f"{solution.iterations} improvements, {solution.sweeps} evaluation sweeps, {solution.seconds:.3f} s"
              + (f"; policy saved to {out_file}" if out_file else ""))


# ---- learn and match ---------------------------------------------------------------------
@app.command()
@handled
def learn(
    mdp: Annotated[str, typer.Argument(help="Model name.")],
    demos: Annotated[str | None, typer.Argument(help="Demo set name or .csv path (one strategy per label).")] = None,
    mu: Annotated[list[str] | None, typer.Option("--mu", help="An expert feature expectation (repeatable).")] = None,
    epsilon: Annotated[float, typer.Option(help="Store a policy only if epsilon-better.")] = DEFAULT_EPSILON,
    no_transfer: Annotated[bool, typer.Option("--no-transfer", help="The baseline: from scratch, keep all.")] = False,
    library: LibraryOpt = DEFAULT_LIBRARY,
    max_iter: Annotated[int, typer.Option(help="Projection iterations per strategy.")] = DEFAULT_MAX_ITER,
    tol: Annotated[float, typer.Option(help="Match tolerance ||mu_E - mu_bar||_2.")] = DEFAULT_TOL,
    seed: Annotated[int, typer.Option(help="Seed of the first random weight / policy.")] = 0,
    relearn: Annotated[bool, typer.Option("--relearn", help="Learn again strategies already learned.")] = False,
    step: Annotated[str, typer.Option(help="segment: Algorithm 1's projection; hull: move to the closest library "
                                           "point each iteration (far fewer solves).")] = "segment",
    store: StoreOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Learn strategies into a library, reusing what it holds (Algorithm 1).

    A strategy is its source (demo set or --mu) and name (label): relearning replaces only its own record.
    """
    if step not in ("segment", "hull"):
        raise IrlxError(f"--step must be segment or hull, got {step!r}")
    target = _store(store)
    mus = [_vector(v, "--mu") for v in mu or []]
    with _LearnProgress(enabled=not as_json, max_iter=max_iter) as progress:
        outcome = api.learn(target, mdp, demos=demos, mus=mus, library=library, epsilon=epsilon,
                            transfer=not no_transfer, max_iter=max_iter, tol=tol, seed=seed, relearn=relearn,
                            step=step, progress=progress)
    if as_json:
        _print_json(outcome.as_json())
        return
    table = Table("strategy", "status", "error", "iters", "solves", "skip dist", "skip LP", "discarded", "added",
                  "seconds", title=f"library {library} of {mdp}: {len(outcome.library)} policies")
    for report in outcome.strategies:
        c = report.counters
        table.add_row(report.name, c.status, f"{report.match.error:.4g}", str(c.iterations), str(c.solves),
                      str(c.skipped_distance), str(c.skipped_lp), str(c.discarded), str(c.policies_added),
                      f"{c.seconds:.2f}")
    out.print(table)
    out.print(f"added {len(outcome.added_ids)} policies in {outcome.seconds:.2f} s "
              f"({outcome.cpu_seconds:.2f} CPU s)")


class _LearnProgress:
    """A rich progress bar per strategy, on stderr; a no-op for ``--json``."""

    def __init__(self, *, enabled: bool, max_iter: int) -> None:
        self.enabled = enabled and err.is_terminal
        self.max_iter = max_iter
        self.tasks: dict[str, Any] = {}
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

    def __call__(self, name: str, iteration: int, error: float) -> None:
        if name not in self.tasks:
            self.tasks[name] = self.bar.add_task(name, total=self.max_iter, error="")
        self.bar.update(self.tasks[name], completed=iteration, error=f"error {error:.4g}")


@app.command()
@handled
def match(
    mdp: Annotated[str, typer.Argument(help="Model name.")],
    demos: Annotated[str | None, typer.Argument(help="Demo set name or .csv path.")] = None,
    mu: Annotated[list[str] | None, typer.Option("--mu", help="An expert feature expectation (repeatable).")] = None,
    library: LibraryOpt = DEFAULT_LIBRARY,
    rollouts: Annotated[int, typer.Option(help="Episodes to execute the mixture for the empirical error.")] = 0,
    length: Annotated[int, typer.Option(help="Steps per rollout episode.")] = 50,
    seed: Annotated[int, typer.Option(help="Seed of the rollouts.")] = 0,
    store: StoreOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The library mixture closest to each strategy (eq. 2), its exact and empirical error."""
    target = _store(store)
    mus = [_vector(v, "--mu") for v in mu or []]
    lib, results = api.match(target, mdp, demos=demos, mus=mus, library=library, rollouts=rollouts, length=length,
                             seed=seed)
    if as_json:
        _print_json({"mdp": mdp, "library": library, "strategies": [r.as_json() for r in results]})
        return
    table = Table("strategy", "policies", "lambda", "error", "empirical error",
                  title=f"library {library} of {mdp}: {len(lib)} policies")
    for r in results:
        table.add_row(r.name, ",".join(map(str, r.policy_ids.tolist())), _fmt(r.mixture, 3), f"{r.error:.4g}",
                      "-" if r.empirical_error is None else f"{r.empirical_error:.4g}")
    out.print(table)


# ---- library -----------------------------------------------------------------------------
@library_app.command("list")
@handled
def library_list(mdp: Annotated[str, typer.Argument(help="Model name.")], store: StoreOpt = None,
                 as_json: JsonOpt = False) -> None:
    """The libraries of a model."""
    target = _store(store)
    target.model_info(mdp)
    rows = []
    for name in target.library_names(mdp):
        lib = target.load_library(mdp, name)
        rows.append({"name": name, "policies": len(lib), "strategies": len(lib.strategies)})
    if as_json:
        _print_json(rows)
        return
    table = Table("library", "policies", "strategies", title=f"libraries of {mdp}")
    for row in rows:
        table.add_row(row["name"], str(row["policies"]), str(row["strategies"]))
    out.print(table if rows else f"model {mdp} has no library yet")


@library_app.command("show")
@handled
def library_show(mdp: Annotated[str, typer.Argument(help="Model name.")], library: LibraryOpt = DEFAULT_LIBRARY,
                 store: StoreOpt = None, as_json: JsonOpt = False) -> None:
    """A library's policies (weight, mu, value, provenance) and the strategies learned into it.

    Demo sets sharing a label keep a strategy record each, shown with its source; SOURCE/NAME names one.
    """
    lib = _store(store).load_library(mdp, library)
    policies = [
        {"id": i, "weight": lib.weights[i].tolist(), "mu": lib.mu[i].tolist(), "value": float(lib.values[i]),
         "epsilon": None if np.isnan(lib.epsilon[i]) else float(lib.epsilon[i]), "strategy": lib.origin[i],
         "source": lib.sources()[i] or None, "iteration": int(lib.iteration[i]), "added_at": float(lib.added_at[i])}
        for i in range(len(lib))
    ]
    strategies = [
        {"name": s.name, "source": s.source, "qualified_name": s.qualified_name, "error": s.error,
         "policy_ids": s.policy_ids.tolist(), "lambda": s.mixture.tolist(), "expert_mu": s.expert_mu.tolist(),
         "epsilon": None if np.isnan(s.epsilon) else s.epsilon}
        for s in lib.strategies
    ]
    if as_json:
        _print_json({"mdp": mdp, "library": library, "fingerprint": lib.fingerprint, "policies": policies,
                     "strategies": strategies})
        return
    table = Table("id", "value", "epsilon", "from", "iter", "weight", title=f"library {library} of {mdp}")
    for p in policies:
        table.add_row(str(p["id"]), f"{p['value']:.4g}", "-" if p["epsilon"] is None else f"{p['epsilon']:g}",
                      lib.origin_name(p["id"]), str(p["iteration"]), _fmt(np.array(p["weight"]), 3))
    out.print(table)
    learned = Table("strategy", "source", "error", "policies", "lambda", title="strategies learned")
    for s in strategies:
        learned.add_row(s["name"], s["source"] or "-", f"{s['error']:.4g}", ",".join(map(str, s["policy_ids"])),
                        _fmt(np.array(s["lambda"]), 3))
    out.print(learned)


@library_app.command("export")
@handled
def library_export(mdp: Annotated[str, typer.Argument(help="Model name.")],
                   file: Annotated[Path, typer.Argument(help="Output .npz: policies, weights, mu.")],
                   library: LibraryOpt = DEFAULT_LIBRARY, store: StoreOpt = None) -> None:
    """Export a library as an npz with policies (T x N), weights (T x k) and mu (T x k)."""
    lib = _store(store).load_library(mdp, library)
    with open(file, "wb") as handle:
        np.savez(handle, policies=lib.policies, weights=lib.weights, mu=lib.mu, values=lib.values)
    out.print(f"exported {len(lib)} policies of library {library} to {file}")


@library_app.command("remove")
@handled
def library_remove(mdp: Annotated[str, typer.Argument(help="Model name.")],
                   name: Annotated[str, typer.Argument(help="Library name.")], store: StoreOpt = None) -> None:
    """Remove a library."""
    _store(store).remove_library(mdp, name)
    out.print(f"removed library {name} of {mdp}")


# ---- pictures ------------------------------------------------------------------------------
@app.command("render")
@handled
def render_command(
    mdp: Annotated[str, typer.Argument(help="Model name.")],
    out_file: Annotated[Path, typer.Argument(help="Output picture (.png).")],
    library: Annotated[str | None, typer.Option(help="Play a library's learned strategy or policy.")] = None,
    demos: Annotated[str | None, typer.Option(help="Draw trajectories of a demo set.")] = None,
    strategy: Annotated[str | None, typer.Option(
        help="The strategy (library) or label (demo set) to draw; SOURCE/NAME (e.g. experts/expert-0) names a "
             "library's strategy whose label several demo sets share.")] = None,
    policy: Annotated[int | None, typer.Option(help="With --library: play this policy id instead.")] = None,
    episodes: Annotated[int, typer.Option(help="Episodes to draw.")] = 3,
    length: Annotated[int, typer.Option(help="Steps (shots) per drawn episode.")] = 8,
    seed: Annotated[int, typer.Option(help="Seed of the sampled episodes.")] = 0,
    store: StoreOpt = None,
) -> None:
    """Draw the model (mini-golf: walls, holes, tee) and sampled plays, each shot with its bounces."""
    from irlx.render import render
    from irlx.sampling import sample_mixture

    target = _store(store)
    model = target.load_model(mdp)
    if library is not None and demos is not None:
        raise IrlxError("give --library or --demos, not both")
    if policy is not None and library is None:
        raise IrlxError("--policy is a policy id of a library: give --library too")
    if strategy is not None and library is None and demos is None:
        raise IrlxError("--strategy names a strategy of a library or a demo set: give --library or --demos")
    if episodes < 1 or length < 1:
        raise IrlxError(f"--episodes and --length must be at least 1, got {episodes} and {length}")
    rng = np.random.default_rng(seed)
    trajectories: list[np.ndarray] = []
    title = f"{mdp}"
    if demos is not None:
        demo_set = api.load_demos(target, mdp, model, demos)
        label = strategy or demo_set.labels[0]
        if label not in demo_set.labels:
            raise IrlxError(f"demo set {demos!r} has no strategy {label!r} (it has {', '.join(demo_set.labels)})")
        trajectories = [t[:length + 1] for t in demo_set.strategy_trajectories(label)[:episodes]]
        title += f": demonstrations of {label}"
    elif library is not None:
        lib = target.load_library(mdp, library, mdp=model)
        if policy is not None:
            if not 0 <= policy < len(lib):
                raise IrlxError(f"library {library!r} has policies 0..{len(lib) - 1}, not {policy}")
            ids, mixture, title = np.array([policy]), np.ones(1), title + f": policy {policy} of {library}"
        else:
            learned = lib.strategy(strategy) if strategy else (lib.strategies[0] if lib.strategies else None)
            if learned is None:
                raise IrlxError(f"library {library!r} has no learned strategy {strategy or ''!r}".replace(" ''", ""))
            ids, mixture, title = learned.policy_ids, learned.mixture, title + f": {learned.name} from {library}"
        trajectories = list(sample_mixture(model, lib.policies[ids], mixture, episodes, length + 1, rng)[0])
    path = render(model, out_file, trajectories, title=title)
    out.print(f"wrote {path}")


# ---- experiments and reports ---------------------------------------------------------------
@experiment_app.command("run")
@handled
def experiment_run(
    file: Annotated[Path, typer.Argument(help="Experiment file, e.g. experiments/minigolf.toml.")],
    fast: Annotated[bool, typer.Option("--fast", help="Use the file's small [fast] preset.")] = False,
    jobs: Annotated[int, typer.Option(help="Parallel processes.")] = 1,
    force: Annotated[bool, typer.Option("--force", help="Rerun runs already logged.")] = False,
    results: Annotated[Path, typer.Option(help="Results folder; records go to RESULTS/<name>/runs.jsonl.")] = Path(
        "results"),
) -> None:
    """Run every (setting, repetition) of an experiment not yet logged, one JSON record per run."""
    from irlx.experiments import load_experiment, pending, run_experiment

    config = load_experiment(file, fast=fast)
    if jobs < 1:
        raise IrlxError(f"--jobs must be at least 1, got {jobs}")
    total = pending(config, results, force=force)
    bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
                   TimeElapsedColumn(), console=err, disable=not err.is_terminal)
    with bar:
        task = bar.add_task(f"{config['name']} ({config['preset']})", total=total)
        records = run_experiment(config, root=results, jobs=jobs, force=force,
                                 on_record=lambda record: bar.advance(task))
    out.print(f"{config['name']}: {total} runs done, {len(records)} records in "
              f"{results / config['name'] / 'runs.jsonl'}")


@app.command()
@handled
def report(
    which: Annotated[str, typer.Argument(help="table1, fig3, fig5, surface or all.")],
    results: Annotated[Path, typer.Argument(help="Results folder holding <experiment>/runs.jsonl.")],
    out_dir: Annotated[Path | None, typer.Option("--out", help="Where to write (default: RESULTS).")] = None,
) -> None:
    """Render tables and figures from logged records alone, never recomputing."""
    from irlx.report import render

    for path in render(which, results, out_dir):
        out.print(f"wrote {path}")


def main() -> None:
    """Console entry point."""
    app()
