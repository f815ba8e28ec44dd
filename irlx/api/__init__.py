"""The Python API over the store: one function per CLI command, for notebook users as well::

    from irlx.api import learn, match
    from irlx.store import Store
    store = Store.open("store")
    outcome = learn(store, "grid", demos="experts", epsilon=0.1)

By what each serves: :mod:`~irlx.api.models`, :mod:`~irlx.api.demos`,
:mod:`~irlx.api.libraries` (one reward's solve, libraries, pictures),
:mod:`~irlx.api.learning` (learn, match), :mod:`~irlx.api.clustering` and
:mod:`~irlx.api.experiments`. Below the API, nothing imports it.

Each name is imported from its module on first use (PEP 562), so that a command imports only
the modules it calls into: ``irlx mdp create`` never loads EM or the learners (docs/cli.md,
"Start-up").
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from irlx.api.clustering import (
        DEFAULT_CLUSTER_ITER,
        DEFAULT_CLUSTER_TOL,
        ClusteredSet,
        cluster,
        fitted_strategies,
    )
    from irlx.api.demos import (
        demos_source,
        export_demo_set,
        generate_demo_set,
        import_demo_set,
        list_demo_sets,
        load_demos,
        remove_demo_set,
        show_demo_set,
    )
    from irlx.api.experiments import ExperimentRun, report, run_experiment
    from irlx.api.learning import (
        MATCH_NOISE_DRAWS,
        learn,
        match,
        mu_strategy_name,
        strategies_from,
        write_stationary_policies,
    )
    from irlx.api.libraries import export_library, list_libraries, remove_library, render_play, show_library, solve
    from irlx.api.models import (
        GRID_BYTES_PER_STATE,
        Announce,
        create_gridworld,
        create_gymnasium,
        create_minigolf,
        export_model,
        import_model,
        list_models,
        remove_model,
        show_model,
    )

#: The module of :mod:`irlx.api` that defines each public name.
_HOMES = {
    "clustering": ("DEFAULT_CLUSTER_ITER", "DEFAULT_CLUSTER_TOL", "ClusteredSet", "cluster", "fitted_strategies"),
    "demos": ("demos_source", "export_demo_set", "generate_demo_set", "import_demo_set", "list_demo_sets",
              "load_demos", "remove_demo_set", "show_demo_set"),
    "experiments": ("ExperimentRun", "report", "run_experiment"),
    "learning": ("MATCH_NOISE_DRAWS", "learn", "match", "mu_strategy_name", "strategies_from",
                 "write_stationary_policies"),
    "libraries": ("export_library", "list_libraries", "remove_library", "render_play", "show_library", "solve"),
    "models": ("GRID_BYTES_PER_STATE", "Announce", "create_gridworld", "create_gymnasium", "create_minigolf",
               "export_model", "import_model", "list_models", "remove_model", "show_model"),
}
_HOME = {name: module for module, names in _HOMES.items() for name in names}

__all__ = [
    "DEFAULT_CLUSTER_ITER", "DEFAULT_CLUSTER_TOL", "GRID_BYTES_PER_STATE", "MATCH_NOISE_DRAWS", "Announce",
    "ClusteredSet", "ExperimentRun", "cluster", "create_gridworld", "create_gymnasium", "create_minigolf",
    "demos_source", "export_demo_set", "export_library", "export_model", "fitted_strategies",
    "generate_demo_set", "import_demo_set", "import_model", "learn", "list_demo_sets", "list_libraries",
    "list_models", "load_demos", "match", "mu_strategy_name", "remove_demo_set", "remove_library",
    "remove_model", "render_play", "report", "run_experiment", "show_demo_set", "show_library", "show_model",
    "solve", "strategies_from", "write_stationary_policies",
]


def __getattr__(name: str) -> Any:
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module 'irlx.api' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"irlx.api.{module}"), name)
    globals()[name] = value  # later uses find it without this call, as an eager import would leave it
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
