"""One reward's optimal policy, the libraries of a model, and pictures of plays from them."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from irlx.api.demos import load_demos
from irlx.errors import NotFoundError, ParameterError, UsageError
from irlx.library import DEFAULT_LIBRARY, Library
from irlx.limits import check_seed, require_memory
from irlx.model import check_weights
from irlx.planning import Solution, optimal_policy, resolve_mu_tol
from irlx.sampling import sample_mixture
from irlx.store import Store, output_path, read_policy_file, write_library_npz, write_policy_file
from irlx.streams import RENDER, stream


def solve(store: Store, mdp_name: str, weights: Sequence[float], *, start: str | Path | None = None,
          out: str | Path | None = None, tol: float = 1e-8, mu_tol: float | None = None) -> Solution:
    """The optimal policy for ``R = Phi w``, warm-started from a saved policy; ``out`` saves the policy (.npy).

    The policy is solved for ``w / ||w||_1``, the same optimal policy, so that ``tol`` (and
    the solver's stopping rule) is relative to the reward's scale: ``--weights 1e-300,...``
    stops as quickly as ``--weights 1,...``; the value is scaled back.
    """
    resolve_mu_tol(mu_tol)
    if out is not None:
        output_path(out, (".npy",), "the policy")
    model = store.load_model(mdp_name)
    start_policy = None if start is None else read_policy_file(start, model)
    if not tol > 0:
        raise ParameterError("tol", f"must be positive, got {tol}")
    w = check_weights(model, weights)
    scale = float(np.abs(w).sum())
    solution = optimal_policy(model, w / scale if scale > 0 else w, start=start_policy, tol=tol, mu_tol=mu_tol)
    if scale > 0:
        solution = replace(solution, value=float(w @ solution.mu))
    if out is not None:
        write_policy_file(out, solution.policy)
    return solution


def list_libraries(store: Store, mdp_name: str) -> list[dict[str, Any]]:
    """The libraries of a model: policies and strategies each holds."""
    store.model_info(mdp_name)
    rows = []
    for name in store.library_names(mdp_name):
        lib = store.load_library(mdp_name, name)
        rows.append({"name": name, "policies": len(lib), "strategies": len(lib.strategies)})
    return rows


def show_library(store: Store, mdp_name: str, library: str = DEFAULT_LIBRARY) -> dict[str, Any]:
    """A library's policies and learned strategies, as ``library show --json`` prints them."""
    return {"mdp": mdp_name, **store.load_library(mdp_name, library).as_json()}


def export_library(store: Store, mdp_name: str, file: str | Path, library: str = DEFAULT_LIBRARY) -> Library:
    """Write a library's ``policies`` (T x N), ``weights``, ``mu`` (T x k) and ``values`` to an ``.npz``."""
    output_path(file, (".npz",), "the export")
    lib = store.load_library(mdp_name, library)
    write_library_npz(file, lib)
    return lib


def remove_library(store: Store, mdp_name: str, name: str) -> None:
    store.remove_library(mdp_name, name)


def render_play(store: Store, mdp_name: str, out: str | Path, *, library: str | None = None,
                demos: str | None = None, strategy: str | None = None, policy: int | None = None,
                episodes: int = 3, length: int = 8, seed: int = 0) -> Path:
    """Draw a model and plays on it to ``out``: a demo set's trajectories or a library strategy's sampled episodes.

    ``strategy`` is a demo label (with ``demos``) or a learned strategy's ``NAME`` or
    ``SOURCE/NAME`` (with ``library``); ``policy`` plays one library policy instead.
    """
    from irlx.render import PICTURE_SUFFIXES, check_play_size, render

    output_path(out, PICTURE_SUFFIXES, "the picture")
    check_seed(seed)
    model = store.load_model(mdp_name)
    if library is not None and demos is not None:
        raise UsageError("give {library} or {demos}, not both", parameter=("library", "demos"))
    if policy is not None and library is None:
        raise UsageError("{policy} is a policy id of a library: give {library} too", parameter=("policy", "library"))
    if strategy is not None and library is None and demos is None:
        raise UsageError("{strategy} names a strategy of a library or a demo set: give {library} or {demos}",
                         parameter=("strategy", "library", "demos"))
    check_play_size(model, episodes, length)
    trajectories: list[np.ndarray] = []
    title = mdp_name
    if demos is not None:
        demo_set = load_demos(store, mdp_name, model, demos)
        label = strategy or demo_set.labels[0]
        if label not in demo_set.labels:
            raise NotFoundError(f"demo set {demos!r} has no strategy {label!r} (it has {', '.join(demo_set.labels)})")
        trajectories = [t[:length + 1] for t in demo_set.strategy_trajectories(label)[:episodes]]
        title += f": demonstrations of {label}"
    elif library is not None:
        lib = store.load_library(mdp_name, library, mdp=model)
        if policy is not None:
            if not 0 <= policy < len(lib):
                raise NotFoundError(f"library {library!r} has policies 0..{len(lib) - 1}, not {policy}")
            ids, mixture, title = np.array([policy]), np.ones(1), title + f": policy {policy} of {library}"
        else:
            learned = lib.strategy(strategy) if strategy else (lib.strategies[0] if lib.strategies else None)
            if learned is None:
                wanted = f" {strategy!r}" if strategy else ""
                raise NotFoundError(f"library {library!r} has no learned strategy{wanted}")
            ids, mixture, title = learned.policy_ids, learned.mixture, title + f": {learned.key.name} from {library}"
        require_memory(16.0 * episodes * (length + 2), f"{{episodes}} {episodes} of {length} steps", "episodes")
        rng = stream(seed, RENDER)
        trajectories = list(sample_mixture(model, lib.policies[ids], mixture, episodes, length + 1, rng)[0])
    return render(model, out, trajectories, title=title)
