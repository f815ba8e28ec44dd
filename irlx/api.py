"""The Python API over the store: learn strategies into a library, match strategies from it, cluster demos.

These are what the CLI calls, one function per command, for notebook users as well::

    from irlx.api import learn, match
    from irlx.store import Store
    store = Store.open("store")
    outcome = learn(store, "grid", demos="experts", epsilon=0.1)

``learn`` holds its model (a shared lock: nobody removes or replaces it meanwhile), reads
the library once, learns without holding the library's lock (the long part), then merges
what it added into the library as it is *now*, under the library's lock, so two processes
learning into one library at once both keep every policy they add.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from irlx.cluster_api import DEFAULT_CLUSTER_ITER, DEFAULT_CLUSTER_TOL, cluster, fitted_strategies  # noqa: F401
from irlx.demos import DemoSet, format_demo_csv, generate_demos, read_demo_csv
from irlx.errors import IrlxError, NotFoundError, UsageError
from irlx.hull import HullPoint
from irlx.learners import DEFAULT_LEARNER, learner_for
from irlx.library import DEFAULT_LIBRARY, MU_SOURCE, Expert, Library, StrategyKey
from irlx.limits import MAX_FEATURES, check_count, check_mu, check_seed, check_weights, require_memory, require_samples
from irlx.model import MDP
from irlx.noise import bootstrap_sampler, noise_floor
from irlx.planning import Solution, optimal_policy
from irlx.projection import Progress
from irlx.sampling import empirical_feature_expectations, sample_mixture
from irlx.store import (
    Store,
    output_path,
    read_model_file,
    read_policy_file,
    write_library_npz,
    write_model_npz,
    write_output,
    write_policy_file,
)
from irlx.streams import EVALUATION, NOISE_FLOOR, RENDER, Seed, stream
from irlx.transfer import (
    DEFAULT_EPSILON,
    DEFAULT_MAX_ITER,
    DEFAULT_TOL,
    LearnOutcome,
    StrategyResult,
    learn_strategies,
    record_strategies,
    rematched,
)

if TYPE_CHECKING:
    from irlx.experiments import Executor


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


def mu_strategy_name(mu: np.ndarray) -> str:
    """The name of a strategy given as ``--mu``: from its values, so the same ``mu`` always gets the same name.

    A library records strategies by source and name, and a name learned again from the same
    source replaces its entry; a positional name (``mu-0`` for the first ``--mu`` of every
    run) made a later run, or a concurrent one, overwrite the record of a different strategy.
    """
    digest = hashlib.sha256(np.ascontiguousarray(mu, dtype=np.float64).tobytes()).hexdigest()
    return f"mu-{digest[:10]}"


def strategies_from(
    store: Store, mdp_name: str, mdp: MDP, *, demos: str | None = None, mus: Sequence[Sequence[float]] = ()
) -> list[Expert]:
    """The expert strategies to learn or match: one per demo label (its empirical mu), one per ``--mu``."""
    strategies: list[Expert] = []
    if demos is not None:
        demo_set = load_demos(store, mdp_name, mdp, demos)
        source = demos_source(store, demos)
        strategies += [Expert(StrategyKey(source, label), mu)
                       for label, mu in demo_set.feature_expectations(mdp).items()]
    for mu in mus:
        arr = np.asarray(mu, dtype=np.float64)
        if arr.shape != (mdp.n_features,) or not np.all(np.isfinite(arr)):
            raise IrlxError(f"--mu must have {mdp.n_features} finite numbers (one per feature), got {arr.size}")
        strategies.append(Expert(StrategyKey(MU_SOURCE, mu_strategy_name(arr)), check_mu(arr, mdp.gamma)))
    if not strategies:
        raise IrlxError("give a demo set (name or .csv path) or at least one --mu")
    labels = {s.key.name for s in strategies if s.key.source != MU_SOURCE}
    clash = next((s.key.name for s in strategies if s.key.source == MU_SOURCE and s.key.name in labels), None)
    if clash is not None:
        raise IrlxError(f"demo label {clash!r} of {demos!r} is also the name of a --mu strategy; rename the label")
    return strategies


def learn(
    store: Store,
    mdp_name: str,
    *,
    demos: str | None = None,
    mus: Sequence[Sequence[float]] = (),
    library: str = DEFAULT_LIBRARY,
    epsilon: float = DEFAULT_EPSILON,
    transfer: bool = True,
    max_iter: int = DEFAULT_MAX_ITER,
    tol: float = DEFAULT_TOL,
    seed: int = 0,
    relearn: bool = False,
    step: str = "segment",
    progress: Progress | None = None,
    learner: str = DEFAULT_LEARNER,
) -> LearnOutcome:
    """Learn the strategies of ``demos`` and ``mus`` into the stored library (created if absent).

    The model is held (a shared lock) for the whole run: nobody removes or replaces it under the learner.
    """
    store.library_path(mdp_name, library)  # refuse a bad library name before the long work
    check_seed(seed)
    with store.using_model(mdp_name) as mdp:
        experts = strategies_from(store, mdp_name, mdp, demos=demos, mus=mus)
        store.check_writable(store.library_path(mdp_name, library))  # refuse a read-only store before computing
        return _learn(store, mdp_name, mdp, experts, library=library, epsilon=epsilon, transfer=transfer,
                      max_iter=max_iter, tol=tol, seed=seed, relearn=relearn, step=step, progress=progress,
                      learner=learner)


def _learn(store: Store, mdp_name: str, mdp: MDP, experts: list[Expert], *, library: str, epsilon: float,
           transfer: bool, max_iter: int, tol: float, seed: int, relearn: bool, step: str,
           progress: Progress | None, learner: str) -> LearnOutcome:
    snapshot = store.load_or_empty_library(mdp_name, mdp, library)
    result = learn_strategies(mdp, experts, snapshot, epsilon=epsilon, transfer=transfer, max_iter=max_iter,
                              tol=tol, seed=seed, relearn=relearn, step=step, progress=progress, learner=learner,
                              mu_tol=store.mu_tol)
    added = result.library.tail(len(snapshot))
    final, first, reports = snapshot, len(snapshot), list(result.strategies)

    def merge(current: Library) -> Library:
        nonlocal first, reports
        merged = current.with_policies(added)
        # each strategy's mixture over the library as stored (others may have added policies meanwhile)
        first, reports = len(current), rematched(result.strategies, merged, len(snapshot), len(current) - len(snapshot),
                                                 transfer=transfer)
        return record_strategies(merged, reports, epsilon if transfer else float("nan"))

    if len(added) or any(r.counters is not None and r.counters.status != "reused" for r in result.strategies):
        final = store.update_library(mdp_name, mdp, library, merge)
    return replace(result, library=final, added_ids=list(range(first, first + len(added))), strategies=reports,
                   mdp_name=mdp_name)


def match(
    store: Store,
    mdp_name: str,
    *,
    demos: str | None = None,
    mus: Sequence[Sequence[float]] = (),
    library: str = DEFAULT_LIBRARY,
    rollouts: int = 0,
    length: int = 50,
    seed: int = 0,
    learner: str | None = None,
) -> tuple[Library, list[StrategyResult]]:
    """Match each strategy from the stored library; with ``rollouts`` also execute the mixture.

    The mixture is found in ``learner``'s norm (None: that of the learner that learned the strategy, else L2).
    """
    mdp = store.load_model(mdp_name)
    experts = strategies_from(store, mdp_name, mdp, demos=demos, mus=mus)
    lib = store.load_library(mdp_name, library, mdp=mdp)
    if not len(lib):
        raise IrlxError(f"library {library!r} of model {mdp_name!r} holds no policy yet; run `irlx learn` first")
    results = match_strategies(mdp, lib, experts, rollouts=rollouts, length=length, seed=seed, learner=learner)
    if not rollouts or demos is None:
        return lib, results
    # a demo set's strategy is known by its demonstrations alone: they stand in for the expert's own
    # strategy, resampled (irlx.noise); a --mu strategy has no samples and no floor
    demo_set = load_demos(store, mdp_name, mdp, demos)
    floors: list[float | None] = []
    for index, expert in enumerate(experts):
        floor = None
        if expert.key.source != MU_SOURCE:
            recorded = demo_set.strategy_trajectories(expert.key.name)
            floor = noise_floor(mdp, bootstrap_sampler(mdp, recorded), demos=recorded.shape[0],
                                demo_length=recorded.shape[1], rollouts=rollouts, rollout_length=length,
                                draws=MATCH_NOISE_DRAWS, rng=stream(seed, NOISE_FLOOR, index))
        floors.append(floor)
    return lib, [replace(r, noise_floor=f) for r, f in zip(results, floors, strict=True)]


#: sample pairs behind the noise floor ``irlx match --rollouts`` prints
MATCH_NOISE_DRAWS = 20


def match_strategies(
    mdp: MDP,
    library: Library,
    experts: Sequence[Expert],
    *,
    rollouts: int = 0,
    length: int = 50,
    seed: Seed = 0,
    points: Sequence[HullPoint] | None = None,
    learner: str | None = None,
) -> list[StrategyResult]:
    """Eq. (2) for each strategy in ``learner``'s norm (None: the one that learned it); the empirical error is
    ``||mu_E - mu_hat_A||`` over ``rollouts`` episodes.

    ``points`` gives each strategy's mixture instead (the baseline's, over its own policies).
    The episodes come from ``seed``'s evaluation stream (:mod:`irlx.streams`), never a demonstration's.
    """
    library.check_model(mdp)
    if rollouts < 0 or length < 1:
        raise UsageError(f"rollouts must be >= 0 and length >= 1, got {rollouts} and {length}")
    require_samples(rollouts, length, 16.0, f"--rollouts {rollouts} of {length} steps")
    rng = stream(check_seed(seed), EVALUATION)
    results = []
    for index, (key, mu_expert) in enumerate(experts):
        mu_expert = library.check_mu(mu_expert, f"expert mu of {key.name!r}")
        chosen = learner_for(learner, library, Expert(key, mu_expert))
        point = chosen.match(library.mu, mu_expert) if points is None else points[index]
        empirical_error = empirical_mu = None
        if rollouts:
            trajectories, _ = sample_mixture(mdp, library.policies[point.policy_ids], point.mixture, rollouts,
                                             length, rng)
            empirical_mu = empirical_feature_expectations(mdp, trajectories)
            empirical_error = float(np.linalg.norm(mu_expert - empirical_mu))
        results.append(StrategyResult(key, mu_expert, point, empirical_mu=empirical_mu,
                                      empirical_error=empirical_error, learner=chosen.name))
    return results


# ---- models ------------------------------------------------------------------------------
#: Bytes a grid world needs per state while it is built: 81 (action, move) entries of value
#: and index, with the assembly's temporaries (peak memory measured at 2.3 KB per state for sizes 100 and
#: 300), rounded up.
GRID_BYTES_PER_STATE = 4096


def _quiet(message: str) -> AbstractContextManager[object]:
    return nullcontext()


#: What a long step is announced through: called with a sentence, used as a context manager
#: around the step (the CLI shows a spinner on stderr).
Announce = Callable[[str], AbstractContextManager[object]]


def create_gridworld(store: Store, name: str, *, size: int = 100, features: int = 5, success: float = 0.7,
                     gamma: float = 0.9, seed: int = 0, force: bool = False) -> tuple[MDP, Path]:
    """Build the paper's grid world (Sec. IV-A) into the store as ``name``; returns it and its file."""
    from irlx.envs.gridworld import gridworld

    store.model_path(name)  # the name first: a bad one is the first thing to hear about
    require_memory(GRID_BYTES_PER_STATE * float(size) ** 2, f"--size {size} ({float(size) ** 2:.3g} states)")
    check_count(features, "--features", MAX_FEATURES, "features of a grid world")
    check_seed(seed)
    store.check_writable(store.model_path(name))
    mdp = gridworld(size, n_features=features, success=success, gamma=gamma, seed=seed)
    return mdp, store.save_model(name, mdp, overwrite=force)


def create_minigolf(store: Store, name: str, *, field: str | Path | None = None, gamma: float = 0.9, seed: int = 0,
                    force: bool = False, announce: Announce = _quiet) -> tuple[MDP, Path]:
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
    from irlx.envs.gymnasium import DEFAULT_RESETS, gymnasium_model, parse_env_kwargs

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


# ---- demonstrations ----------------------------------------------------------------------
def generate_demo_set(store: Store, mdp_name: str, name: str, *, experts: int | None = None, demos: int = 100,
                      length: int | None = None, hole_experts: bool = False, candidates: int | None = None,
                      seed: int = 0, force: bool = False, announce: Announce = _quiet, min_sinks: float | None = None,
                      min_share: float | None = None, max_candidates: int | None = None,
                      temperature: float | None = None) -> DemoSet:
    """Random experts' demonstrations (soft at ``temperature``; or mini-golf's hole experts) stored as ``name``.

    ``experts`` random experts (10), or with ``hole_experts`` one per hole of ``candidates`` (100) weights; ``length``
    125 steps (50 with ``hole_experts``), as in the paper; ``min_sinks``, ``min_share``, ``max_candidates``: the hole
    experts' minimum (:func:`irlx.envs.minigolf.experts.hole_experts`), None for its default. Others' are refused."""
    store.demos_path(name)
    hole_only = {"--candidates": candidates, "--min-sinks": min_sinks, "--min-share": min_share,
                 "--max-candidates": max_candidates}
    given = [option for option, value in hole_only.items() if value is not None]
    if hole_experts and (experts is not None or temperature is not None):
        raise UsageError("--experts and --temperature shape random experts; --hole-experts, one per hole: give one")
    if not hole_experts and given:
        raise UsageError(f"{', '.join(given)}: only for mini-golf's hole experts; give --hole-experts too")
    experts, candidates = (10 if experts is None else experts), (100 if candidates is None else candidates)
    check_seed(seed)
    episodes = (candidates if hole_experts else experts) * demos
    require_samples(episodes, length or 125, 24.0, f"{episodes} demonstrations of {length or 125} steps")
    model = store.load_model(mdp_name)
    store.check_writable(store.demos_path(name))
    if hole_experts:
        from irlx.envs.minigolf.experts import generate_hole_demos

        length = 50 if length is None else length
        with announce(f"solving {candidates} candidate experts (more while a hole has none) and playing each"):
            minimum = {"min_sinks": min_sinks, "min_share": min_share, "max_candidates": max_candidates}
            demo_set = generate_hole_demos(model, candidates=candidates, demos=demos, length=length, seed=seed,
                                           mu_tol=store.mu_tol,
                                           **{key: value for key, value in minimum.items() if value is not None})
    else:
        length = 125 if length is None else length
        with announce(f"solving {experts} experts and sampling {experts * demos} trajectories"):
            demo_set = generate_demos(model, experts=experts, demos=demos, length=length, seed=seed,
                                      temperature=temperature, mu_tol=store.mu_tol)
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


# ---- one reward --------------------------------------------------------------------------
def solve(store: Store, mdp_name: str, weights: Sequence[float], *, start: str | Path | None = None,
          out: str | Path | None = None, tol: float = 1e-8) -> Solution:
    """The optimal policy for ``R = Phi w``, warm-started from a saved policy; ``out`` saves the policy (.npy).

    The policy is solved for ``w / ||w||_1``, the same optimal policy, so that ``tol`` (and
    the solver's stopping rule) is relative to the reward's scale: ``--weights 1e-300,...``
    stops as quickly as ``--weights 1,...``; the value is scaled back.
    """
    if out is not None:
        output_path(out, (".npy",), "the policy")
    model = store.load_model(mdp_name)
    start_policy = None if start is None else read_policy_file(start, model)
    if not tol > 0:
        raise UsageError(f"--tol must be positive, got {tol}")
    w = np.asarray(weights, dtype=np.float64)
    scale = check_weights(w, model.gamma) if w.shape == (model.n_features,) else 1.0
    solution = optimal_policy(model, w / scale if scale > 0 else w, start=start_policy, tol=tol, mu_tol=store.mu_tol)
    if scale > 0:
        solution = replace(solution, value=float(w @ solution.mu))
    if out is not None:
        write_policy_file(out, solution.policy)
    return solution


# ---- libraries ---------------------------------------------------------------------------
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


# ---- pictures ----------------------------------------------------------------------------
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
        raise UsageError("give --library or --demos, not both")
    if policy is not None and library is None:
        raise UsageError("--policy is a policy id of a library: give --library too")
    if strategy is not None and library is None and demos is None:
        raise UsageError("--strategy names a strategy of a library or a demo set: give --library or --demos")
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
        require_memory(16.0 * episodes * (length + 2), f"--episodes {episodes} of {length} steps")
        rng = stream(seed, RENDER)
        trajectories = list(sample_mixture(model, lib.policies[ids], mixture, episodes, length + 1, rng)[0])
    return render(model, out, trajectories, title=title)


# ---- experiments and reports -------------------------------------------------------------
@dataclass(frozen=True)
class ExperimentRun:
    """What ``experiment run`` did: the experiment's name, the runs it computed, every record and the log."""

    name: str
    computed: int
    records: list[dict[str, Any]]
    log: Path


def run_experiment(file: str | Path, *, fast: bool = False, jobs: int = 1, force: bool = False,
                   results: str | Path = "results", on_start: Callable[[str, int], None] | None = None,
                   on_record: Callable[[dict[str, Any]], None] | None = None,
                   scheduler: str | None = None, executor: Executor | None = None) -> ExperimentRun:
    """Run every (setting, repetition) of an experiment file not yet logged under ``results``.

    Runs go to ``jobs`` local processes, or with ``scheduler`` (``tcp://HOST:PORT``) to that
    Dask cluster, or to any ``executor`` (see ``irlx.experiments.Executor``).
    ``on_start(description, total)`` is called once the runs to do are counted, ``on_record``
    after each run (for a progress bar).
    """
    from irlx import cluster_experiment
    from irlx.experiments import load_experiment, pending, results_dir
    from irlx.experiments import run_experiment as run

    if jobs < 1 or (scheduler is not None and jobs != 1):
        raise UsageError(f"--jobs must be at least 1, got {jobs}" if jobs < 1 else "give --jobs or --scheduler")
    if cluster_experiment.is_clustering(file):
        if jobs != 1 or scheduler is not None:  # its EM runs share one library: one process
            raise UsageError(f"{file}: the clustering experiment runs in this process; --jobs and --scheduler do not"
                             " apply to it")
        return ExperimentRun(*cluster_experiment.run_file(file, fast=fast, force=force, results=results,
                                                          on_start=on_start, on_record=on_record))
    settings = load_experiment(file, fast=fast)
    total = pending(settings, results, force=force)
    if on_start is not None:
        on_start(f"{settings.name} ({settings.preset})", total)
    records = run(settings, root=results, jobs=jobs, force=force, on_record=on_record, scheduler=scheduler,
                  executor=executor)
    return ExperimentRun(settings.name, total, records, results_dir(settings, results) / "runs.jsonl")


def report(which: str, results: str | Path, out_dir: str | Path | None = None,
           readme: str | Path | None = None) -> list[Path]:
    """Render a report (``table1``, ``fig3``, ``fig5``, ``surface``, ``clustering`` or ``all``) from logged records;
    with ``readme``, fill that file's ``<!-- irlx report: NAME -->`` blocks from the reports."""
    from irlx.report import render

    return render(which, results, out_dir, readme)
