"""``irlx mdp``: create, import, export, inspect and remove models."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from irlx import api
from irlx.cli.common import (
    NAME,
    NUMBER,
    TEXT,
    WORD,
    JsonOpt,
    ModelArg,
    StoreOpt,
    Typer,
    WaitOpt,
    err,
    handled,
    open_store,
    out,
    print_json,
    print_rows,
    say,
    table,
)
from irlx.defaults import MU_TOL

if TYPE_CHECKING:
    from irlx.model import MDP

app = Typer(help="Create, import, inspect and remove models.")
create_app = Typer(help="Build a built-in environment into the store.")
app.add_typer(create_app, name="create")

NewNameArg = Annotated[str, typer.Argument(help="Name of the new model.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace a model of that name.")]
GammaOpt = Annotated[float, typer.Option(help="Discount factor in (0, 1); near 1, solves need a looser --mu-tol.")]


def _tolerance_notice(mdp: MDP) -> None:
    """Say on stderr when this gamma leaves double precision too little room to certify mu to the default."""
    from irlx.planning import mu_rounding_floor
    from irlx.planning.certified import looser_mu_tol

    floor = mu_rounding_floor(mdp)
    if not (math.isfinite(floor) and floor > 0.5 * MU_TOL):
        return
    # the floor grows as 1 / (1 - gamma): the default holds up to the gamma whose floor is half of it
    limit = 1.0 - (1.0 - mdp.gamma) * floor / (0.5 * MU_TOL)
    what = (f"give solve, learn, demo generate and demo cluster --mu-tol {looser_mu_tol(floor)} (or set IRLX_MU_TOL)"
            if floor < 1e-3 else "no useful tolerance can be certified, so a smaller gamma is needed")
    say(f"irlx: warning: at gamma {mdp.gamma:.15g} double precision certifies mu to a relative error of about "
        f"{floor:.2g} at best, which leaves solves no room to reach the default {MU_TOL:g} (it holds up to gamma about "
        f"{limit:.6g}): {what}")


def _summary(mdp: MDP, *, transitions: bool = False) -> str:
    counted = f", {mdp.nnz} transitions" if transitions else ""
    return (f"{mdp.n_states} states, {mdp.n_actions} actions, {mdp.n_features} features{counted}, "
            f"fingerprint {mdp.fingerprint}")


@create_app.command("gridworld")
@handled
def create_gridworld(
    name: NewNameArg,
    size: Annotated[int, typer.Option(help="Cells per side.")] = 100,
    features: Annotated[int, typer.Option(help="Number of RBF features.")] = 5,
    success: Annotated[float, typer.Option(help="Probability of the intended move.")] = 0.7,
    gamma: GammaOpt = 0.9,
    seed: Annotated[int, typer.Option(help="Seed of the feature centres and widths.")] = 0,
    force: ForceOpt = False,
    store: StoreOpt = None,
    wait: WaitOpt = None,
) -> None:
    """The paper's grid world (Sec. IV-A): SIZE x SIZE cells, 9 actions, RBF features."""
    mdp, path = api.create_gridworld(open_store(store, wait), name, size=size, features=features, success=success,
                                     gamma=gamma, seed=seed, force=force)
    out.print(f"created model [bold]{name}[/]: {_summary(mdp)} ({path})")
    _tolerance_notice(mdp)


@create_app.command("minigolf")
@handled
def create_minigolf(
    name: NewNameArg,
    field: Annotated[Path | None, typer.Option(
        help="Field file (TOML); by default the paper's field, shipped with irlx.", show_default=False)] = None,
    gamma: GammaOpt = 0.9,
    seed: Annotated[int, typer.Option(help="Seed of the shot-noise draws.")] = 0,
    force: ForceOpt = False,
    store: StoreOpt = None,
    wait: WaitOpt = None,
) -> None:
    """The mini-golf field (Sec. IV-B): ball cells as states, 4 directions x 6 speeds, a feature per wall and hole."""
    mdp, path = api.create_minigolf(open_store(store, wait), name, field=field, gamma=gamma, seed=seed, force=force,
                                    announce=err.status)
    out.print(f"created model [bold]{name}[/]: {_summary(mdp, transitions=True)} ({path})")
    _tolerance_notice(mdp)


@create_app.command("gymnasium")
@handled
def create_gymnasium(
    name: NewNameArg,
    env: Annotated[str, typer.Option(help="Gymnasium env id with a toy-text P, e.g. FrozenLake-v1, Taxi-v4, "
                                          "or my_module:MyEnv-v0.", show_default=False)],
    features: Annotated[str, typer.Option(help="onehot (one per state), tiles (one per letter of the env's map "
                                               "desc) or MODULE:FUNCTION, called with the env, returning an "
                                               "(S, k) array in [0, 1].")] = "onehot",
    gamma: GammaOpt = 0.9,
    env_kwargs: Annotated[str | None, typer.Option("--env-kwargs", help="JSON object of keyword arguments for "
                                                                         "gymnasium.make, e.g. '{\"is_slippery\": "
                                                                         "false}'.", show_default=False)] = None,
    seed: Annotated[int, typer.Option(help="Seed of the resets that estimate alpha (only for an env without "
                                           "initial_state_distrib).")] = 0,
    resets: Annotated[int, typer.Option(help="Resets that estimate alpha (same condition).")] = 1000,
    force: ForceOpt = False,
    store: StoreOpt = None,
) -> None:
    """A Gymnasium toy-text env as a model: its P summed per (s, a, next), states entered by `done` absorbing."""
    mdp, path = api.create_gymnasium(open_store(store), name, env=env, features=features, gamma=gamma,
                                     env_kwargs=env_kwargs, seed=seed, resets=resets, force=force)
    alpha = ("estimated from seeded resets" if mdp.params["alpha"] == "estimated"
             else "the env's initial_state_distrib")
    out.print(f"created model [bold]{name}[/] from {env}: {_summary(mdp, transitions=True)}, alpha {alpha} ({path})")
    _tolerance_notice(mdp)


@app.command("import")
@handled
def mdp_import(
    name: NewNameArg,
    file: Annotated[Path, typer.Argument(help=".npz or .h5 with P, phi, alpha, gamma.")],
    force: ForceOpt = False,
    store: StoreOpt = None,
    wait: WaitOpt = None,
) -> None:
    """Import a model: P dense (A, S, S) or CSR parts of the stacked (A*S, S) matrix, phi, alpha, gamma."""
    mdp = api.import_model(open_store(store, wait), name, file, force=force)
    out.print(f"imported model [bold]{name}[/]: {_summary(mdp)}")
    _tolerance_notice(mdp)


@app.command("export")
@handled
def mdp_export(
    name: ModelArg,
    file: Annotated[Path, typer.Argument(help="Output .npz (the arrays `mdp import` reads).")],
    store: StoreOpt = None,
) -> None:
    """Export a model's arrays to .npz; importing the file gives the same fingerprint."""
    api.export_model(open_store(store), name, file)
    out.print(f"exported model [bold]{name}[/] to {file}")


@app.command("list")
@handled
def mdp_list(store: StoreOpt = None, as_json: JsonOpt = False) -> None:
    """The models in the store."""
    target = open_store(store)
    print_rows(api.list_models(target), as_json=as_json, empty=f"no models in {target.root}",
               columns=(("name", NAME), ("kind", WORD), ("states", NUMBER), ("actions", NUMBER),
                        ("features", NUMBER), ("gamma", NUMBER), ("nnz", NUMBER), ("fingerprint", WORD)),
               cells=lambda m: (m["name"], m["kind"], str(m["states"]), str(m["actions"]), str(m["features"]),
                                str(m["gamma"]), str(m["nnz"]), m["fingerprint"]))


@app.command("show")
@handled
def mdp_show(name: ModelArg, store: StoreOpt = None, as_json: JsonOpt = False) -> None:
    """A model's size, discount, fingerprint, parameters and libraries."""
    info = api.show_model(open_store(store), name)
    if as_json:
        print_json(info)
        return
    shown = table(("", WORD), ("", TEXT), show_header=False)
    for key, value in info.items():
        if key == "libraries":
            shown.add_row(key, ", ".join(value) or "-")
        else:
            shown.add_row(key, json.dumps(value) if key == "params" else str(value))
    out.print(shown)


@app.command("remove")
@handled
def mdp_remove(name: ModelArg, store: StoreOpt = None, wait: WaitOpt = None) -> None:
    """Remove a model (waits for its learners; refused while it still has libraries)."""
    api.remove_model(open_store(store, wait), name)
    out.print(f"removed model {name}")
