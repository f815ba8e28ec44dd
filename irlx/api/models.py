"""Models in the store: build the paper's grid world and mini-golf, read a Gymnasium env, import, export."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

from irlx.limits import MAX_FEATURES, check_count, check_seed, require_memory
from irlx.model import MDP
from irlx.store import Store, output_path, read_model_file, write_model_npz

#: Bytes a grid world needs per state while it is built: 81 (action, move) entries of value
#: and index, with the assembly's temporaries (peak memory measured at 2.3 KB per state for sizes 100 and
#: 300), rounded up.
GRID_BYTES_PER_STATE = 4096


def quiet(message: str) -> AbstractContextManager[object]:
    return nullcontext()


#: What a long step is announced through: called with a sentence, used as a context manager
#: around the step (the CLI shows a spinner on stderr).
Announce = Callable[[str], AbstractContextManager[object]]


def create_gridworld(store: Store, name: str, *, size: int = 100, features: int = 5, success: float = 0.7,
                     gamma: float = 0.9, seed: int = 0, force: bool = False) -> tuple[MDP, Path]:
    """Build the paper's grid world (Sec. IV-A) into the store as ``name``; returns it and its file."""
    from irlx.envs.gridworld import gridworld

    store.model_path(name)  # the name first: a bad one is the first thing to hear about
    require_memory(GRID_BYTES_PER_STATE * float(size) ** 2, f"{{size}} {size} ({float(size) ** 2:.3g} states)",
                   "size")
    check_count(features, "features", MAX_FEATURES, "features of a grid world")
    check_seed(seed)
    store.check_writable(store.model_path(name))
    mdp = gridworld(size, n_features=features, success=success, gamma=gamma, seed=seed)
    return mdp, store.save_model(name, mdp, overwrite=force)


def create_minigolf(store: Store, name: str, *, field: str | Path | None = None, gamma: float = 0.9, seed: int = 0,
                    force: bool = False, announce: Announce = quiet) -> tuple[MDP, Path]:
    """Build the mini-golf model (Sec. IV-B) of a field file (default: the paper's) into the store as ``name``."""
    from irlx.envs.minigolf import PAPER_FIELD, build_minigolf, load_field
    from irlx.envs.minigolf.model import build_bytes

    store.model_path(name)
    check_seed(seed)
    loaded = load_field(PAPER_FIELD if field is None else field)
    require_memory(build_bytes(loaded), f"{loaded.source}: {loaded.width} x {loaded.height} cells with"
                   f" {loaded.physics.noise_samples} noise samples per shot")
    store.check_writable(store.model_path(name))
    with announce(f"simulating every shot on {loaded.width} x {loaded.height} cells"):
        mdp = build_minigolf(loaded, gamma=gamma, seed=seed)
    return mdp, store.save_model(name, mdp, overwrite=force)


def create_gymnasium(store: Store, name: str, *, env: str, features: str = "onehot", gamma: float = 0.9,
                     env_kwargs: str | dict[str, Any] | None = None, seed: int = 0, resets: int | None = None,
                     force: bool = False) -> tuple[MDP, Path]:
    """Build the model of a Gymnasium toy-text env (its ``unwrapped.P``) into the store as ``name``.

    ``env_kwargs`` is a dict or its JSON text; ``seed`` and ``resets`` are used only to
    estimate ``alpha`` for an env without ``initial_state_distrib``.
    """
    from irlx.envs.from_gymnasium import DEFAULT_RESETS, gymnasium_model, parse_env_kwargs

    check_seed(seed)
    store.check_writable(store.model_path(name))
    kwargs = env_kwargs if isinstance(env_kwargs, dict) else parse_env_kwargs(env_kwargs)
    mdp = gymnasium_model(env, features=features, gamma=gamma, env_kwargs=kwargs, seed=seed,
                          resets=DEFAULT_RESETS if resets is None else resets)
    return mdp, store.save_model(name, mdp, overwrite=force)


def import_model(store: Store, name: str, file: str | Path, *, force: bool = False) -> MDP:
    """Import a user's ``.npz`` / ``.h5`` model file (see :func:`irlx.store.read_model_file`) as ``name``."""
    store.model_path(name)
    mdp = read_model_file(file)
    store.save_model(name, mdp, overwrite=force)
    return mdp


def export_model(store: Store, name: str, file: str | Path) -> MDP:
    """Write a stored model's arrays to an ``.npz`` that :func:`import_model` reads back exactly."""
    output_path(file, (".npz",), "the export")
    mdp = store.load_model(name)
    write_model_npz(file, mdp)
    return mdp


def list_models(store: Store) -> list[dict[str, Any]]:
    """Each stored model's summary (as ``mdp show`` prints it)."""
    return [store.model_info(name) for name in store.model_names()]


def show_model(store: Store, name: str) -> dict[str, Any]:
    """A model's summary (size, discount, fingerprint, parameters) and the names of its libraries."""
    info = store.model_info(name)
    return {**info, "libraries": store.library_names(name)}


def remove_model(store: Store, name: str) -> None:
    """Remove a model; refused while it still has libraries."""
    store.remove_model(name)
