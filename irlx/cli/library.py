"""``irlx library``: inspect, export and remove policy libraries."""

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
    LibraryOpt,
    ModelArg,
    StoreOpt,
    Typer,
    WaitOpt,
    fmt,
    handled,
    open_store,
    out,
    print_json,
    print_rows,
    table,
)
from irlx.defaults import LIBRARY as DEFAULT_LIBRARY

app = Typer(help="Inspect, export and remove policy libraries.")



@app.command("list")
@handled
def library_list(mdp: ModelArg, store: StoreOpt = None, as_json: JsonOpt = False) -> None:
    """The libraries of a model."""
    rows = api.list_libraries(open_store(store), mdp)
    print_rows(rows, as_json=as_json, columns=(("library", NAME), ("policies", NUMBER), ("strategies", NUMBER)),
               cells=lambda row: (row["name"], str(row["policies"]), str(row["strategies"])),
               empty=f"model {mdp} has no library yet", title=f"libraries of {mdp}")


@app.command("show")
@handled
def library_show(mdp: ModelArg, library: LibraryOpt = DEFAULT_LIBRARY, store: StoreOpt = None,
                 as_json: JsonOpt = False) -> None:
    """A library's policies (weight, mu, value, provenance) and the strategies learned into it.

    Demo sets sharing a label keep a strategy record each, shown with its source; SOURCE/NAME names one.
    """
    shown = api.show_library(open_store(store), mdp, library)
    if as_json:
        print_json(shown)
        return
    policies = table(("id", NUMBER), ("value", NUMBER), ("epsilon", NUMBER), ("from", NAME), ("iter", NUMBER),
                     ("weight", TEXT), title=f"library {library} of {mdp}")
    for p in shown["policies"]:
        policies.add_row(str(p["id"]), f"{p['value']:.4g}", "-" if p["epsilon"] is None else f"{p['epsilon']:g}",
                      p["added_by"], str(p["iteration"]), fmt(p["weight"], 3))
    out.print(policies)
    learned = table(("strategy", NAME), ("source", NAME), ("error", NUMBER), ("policies", TEXT), ("lambda", TEXT),
                    title="strategies learned")
    for s in shown["strategies"]:
        learned.add_row(s["name"], s["source"] or "-", f"{s['error']:.4g}", ", ".join(map(str, s["policy_ids"])),
                        fmt(s["lambda"], 3))
    out.print(learned)
    if shown.get("soft"):  # maximum causal entropy IRL's strategies, each one soft policy (docs/algorithm.md, 9)
        soft = table(("strategy", NAME), ("source", NAME), ("status", NAME), ("error", NUMBER),
                     ("||theta||_1", NUMBER), ("theta", TEXT), title="soft strategies (mce)")
        for s in shown["soft"]:
            soft.add_row(s["name"], s["source"] or "-", s["status"], f"{s['error']:.4g}",
                         f"{s['inverse_temperature']:.4g}", fmt(s["theta"], 3))
        out.print(soft)


@app.command("export")
@handled
def library_export(mdp: ModelArg, file: Annotated[Path, typer.Argument(help="Output .npz: policies, weights, mu.")],
                   library: LibraryOpt = DEFAULT_LIBRARY, store: StoreOpt = None) -> None:
    """Export a library as an npz with policies (T x N), weights (T x k), mu (T x k) and values (T)."""
    lib = api.export_library(open_store(store), mdp, file, library)
    out.print(f"exported {len(lib)} policies of library {library} to {file}")


@app.command("remove")
@handled
def library_remove(mdp: ModelArg, name: Annotated[str, typer.Argument(help="Library name.")],
                   store: StoreOpt = None, wait: WaitOpt = None) -> None:
    """Remove a library (waits for its writers)."""
    api.remove_library(open_store(store, wait), mdp, name)
    out.print(f"removed library {name} of {mdp}")
