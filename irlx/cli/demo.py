"""``irlx demo``: generate, import, inspect and remove demonstration sets."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from irlx import api
from irlx.cli.common import (
    NAME,
    NUMBER,
    TEXT,
    JsonOpt,
    StoreOpt,
    Typer,
    err,
    fmt,
    handled,
    open_store,
    out,
    print_json,
    print_rows,
    table,
)
from irlx.envs.minigolf.experts import DEFAULT_MAX_CANDIDATES, DEFAULT_MIN_SHARE, DEFAULT_MIN_SINKS

app = Typer(help="Generate, import and inspect demonstration sets.")

ModelArg = Annotated[str, typer.Argument(help="Model name.")]
NewNameArg = Annotated[str, typer.Argument(help="Name of the new demo set.")]
NameArg = Annotated[str, typer.Argument(help="Demo set name.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace a demo set of that name.")]


@app.command("generate")
@handled
def demo_generate(
    mdp: ModelArg,
    name: NewNameArg,
    experts: Annotated[int, typer.Option(help="Number of random experts (weights uniform in [-1, 1]^k).")] = 10,
    demos: Annotated[int, typer.Option(help="Trajectories per expert.")] = 100,
    length: Annotated[int | None, typer.Option(help="Steps per trajectory [125; 50 with --hole-experts].",
                                               show_default=False)] = None,
    hole_experts: Annotated[bool, typer.Option("--hole-experts", help="Mini-golf: the best policy per hole.")] = False,
    candidates: Annotated[int, typer.Option(help="With --hole-experts: random weights to choose from.")] = 100,
    min_sinks: Annotated[float, typer.Option(
        help="With --hole-experts: an expert's least sinks in its hole per selection episode.")] = DEFAULT_MIN_SINKS,
    min_share: Annotated[float, typer.Option(
        help="With --hole-experts: the least share of an expert's sinks in its own hole.")] = DEFAULT_MIN_SHARE,
    max_candidates: Annotated[int, typer.Option(
        help="With --hole-experts: random weights tried before a hole without an expert is refused.")
    ] = DEFAULT_MAX_CANDIDATES,
    seed: Annotated[int, typer.Option(help="Seed of the weights and the sampling.")] = 0,
    force: ForceOpt = False,
    store: StoreOpt = None,
) -> None:
    """Random experts, each demonstrating trajectories from its optimal policy (or mini-golf's hole experts)."""
    demo_set = api.generate_demo_set(open_store(store), mdp, name, experts=experts, demos=demos, length=length,
                                     hole_experts=hole_experts, candidates=candidates, seed=seed, force=force,
                                     announce=err.status, min_sinks=min_sinks, min_share=min_share,
                                     max_candidates=max_candidates)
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
