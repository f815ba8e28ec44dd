"""Demonstration sets in the store: generate, import, export, list, show, and read one for a command."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from irlx.api.models import Announce, quiet
from irlx.demos import DemoSet, check_temperature, format_demo_csv, generate_demos, read_demo_csv
from irlx.errors import UsageError
from irlx.limits import check_seed, require_samples
from irlx.model import MDP
from irlx.planning import resolve_mu_tol
from irlx.store import Store, output_path, write_output


def _is_demo_file(store: Store, demos: str) -> bool:
    """A path to a demo CSV rather than a stored set's name (which may end in .csv too); both at once is refused."""
    stored = demos in store.demo_names()
    if stored and Path(demos).is_file():
        raise UsageError(f"{demos!r} is a stored demo set and a file here: give ./{demos} for the file")
    return not stored and (demos.lower().endswith(".csv") or Path(demos).is_file())


def demos_source(store: Store, demos: str) -> str:
    """The source recorded for the strategies of ``demos``: the stored set's name, or the CSV's absolute path."""
    return str(Path(demos).resolve()) if _is_demo_file(store, demos) else demos


def load_demos(store: Store, mdp_name: str, mdp: MDP, demos: str) -> DemoSet:
    """A stored demo set by name, or a demo CSV by path, checked against the model."""
    path = Path(demos)
    if _is_demo_file(store, demos):
        return read_demo_csv(path, mdp)
    demo_set, recorded_on = store.load_demos(demos)
    demo_set.check_model(mdp, where=f"demo set {demos!r} (recorded on model {recorded_on!r})")
    return demo_set


def generate_demo_set(store: Store, mdp_name: str, name: str, *, experts: int | None = None, demos: int = 100,
                      length: int | None = None, hole_experts: bool = False, candidates: int | None = None,
                      seed: int = 0, force: bool = False, announce: Announce = quiet, min_sinks: float | None = None,
                      min_share: float | None = None, max_candidates: int | None = None,
                      temperature: float | None = None, mu_tol: float | None = None) -> DemoSet:
    """Random experts' demonstrations, or mini-golf's hole experts', stored as ``name``; soft at ``temperature``.

    ``experts`` random experts (10), or with ``hole_experts`` one per hole of ``candidates`` (100) weights; ``length``
    125 steps (50 with ``hole_experts``), as in the paper; ``min_sinks``, ``min_share``, ``max_candidates``: the hole
    experts' minimum (:func:`irlx.envs.minigolf.experts.hole_experts`), None for its default. Others' are refused."""
    store.demos_path(name)
    hole_only = {"candidates": candidates, "min_sinks": min_sinks, "min_share": min_share,
                 "max_candidates": max_candidates}
    given = [option for option, value in hole_only.items() if value is not None]
    if hole_experts and experts is not None:
        raise UsageError("{experts} counts random experts; {hole_experts=True} makes one per hole: give one",
                         parameter=("experts", "hole_experts"))
    check_temperature(temperature)
    if not hole_experts and given:
        raise UsageError(", ".join("{" + option + "}" for option in given) + ": only for mini-golf's hole experts;"
                         " give {hole_experts=True} too", parameter=(*given, "hole_experts"))
    experts, candidates = (10 if experts is None else experts), (100 if candidates is None else candidates)
    check_seed(seed)
    resolve_mu_tol(mu_tol)
    episodes = (candidates if hole_experts else experts) * demos
    require_samples(episodes, length or 125, 24.0, f"{episodes} demonstrations of {length or 125} steps")
    model = store.load_model(mdp_name)
    store.check_writable(store.demos_path(name))
    if hole_experts:
        from irlx.envs.minigolf.experts import (
            DEFAULT_MAX_CANDIDATES,
            DEFAULT_MIN_SHARE,
            DEFAULT_MIN_SINKS,
            generate_hole_demos,
        )

        length = 50 if length is None else length
        with announce(f"solving {candidates} candidate experts (more while a hole has none) and playing each"):
            demo_set = generate_hole_demos(
                model, candidates=candidates, demos=demos, length=length, seed=seed,
                min_sinks=DEFAULT_MIN_SINKS if min_sinks is None else min_sinks,
                min_share=DEFAULT_MIN_SHARE if min_share is None else min_share,
                max_candidates=DEFAULT_MAX_CANDIDATES if max_candidates is None else max_candidates,
                mu_tol=mu_tol, temperature=temperature)
    else:
        length = 125 if length is None else length
        with announce(f"solving {experts} experts and sampling {experts * demos} trajectories"):
            demo_set = generate_demos(model, experts=experts, demos=demos, length=length, seed=seed,
                                      temperature=temperature, mu_tol=mu_tol)
    store.save_demos(name, demo_set, mdp_name=mdp_name, overwrite=force)
    return demo_set


def import_demo_set(store: Store, mdp_name: str, name: str, file: str | Path, *, force: bool = False) -> DemoSet:
    """Import a ``strategy,episode,t,state`` CSV of demonstrations on model ``mdp_name`` as ``name``."""
    store.demos_path(name)
    model = store.load_model(mdp_name)
    demo_set = read_demo_csv(file, model)
    store.save_demos(name, demo_set, mdp_name=mdp_name, overwrite=force)
    return demo_set


def export_demo_set(store: Store, name: str, file: str | Path) -> DemoSet:
    """Write a stored demo set as the ``strategy,episode,t,state`` CSV that :func:`import_demo_set` reads.

    Importing the file and exporting it again gives the same bytes; the file is written atomically.
    """
    output_path(file, (".csv",), "the demo export")
    demo_set, _ = store.load_demos(name)
    text = format_demo_csv(demo_set).encode("utf-8")
    write_output(file, lambda tmp: tmp.write_bytes(text), suffixes=(".csv",), what="the demo export")
    return demo_set


def list_demo_sets(store: Store) -> list[dict[str, Any]]:
    """Each stored demo set: its model, strategies, trajectories and padded length."""
    rows = []
    for name in store.demo_names():
        demo_set, mdp = store.load_demos(name)
        rows.append({"name": name, "mdp": mdp, "strategies": len(demo_set.labels),
                     "trajectories": demo_set.n_trajectories, "length": int(demo_set.trajectories.shape[1])})
    return rows


def show_demo_set(store: Store, name: str) -> dict[str, Any]:
    """A demo set per strategy: trajectories, mean length, empirical ``mu`` (and the expert's weights)."""
    demo_set, mdp_name = store.load_demos(name)
    model = store.load_model(mdp_name)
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
    return {"name": name, "mdp": mdp_name, "params": demo_set.params, "strategies": rows}


def remove_demo_set(store: Store, name: str) -> None:
    store.remove_demos(name)
