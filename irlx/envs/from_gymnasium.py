"""Models from Gymnasium's tabular environments: any env whose ``unwrapped.P`` is the toy-text dictionary.

``P[s][a]`` lists ``(probability, next_state, reward, done)`` tuples (FrozenLake, Taxi,
CliffWalking and users' own envs written the same way). The model keeps the dynamics only
(inverse RL learns the reward): the probabilities of one ``(s, a, next)`` are summed, and a
state entered by a ``done`` transition becomes absorbing, every action looping on it, so an
episode's end is a state the discounted sums of eq. (1) stay in. ``alpha`` is the env's
``initial_state_distrib`` where it has one, otherwise the frequencies of seeded resets.
Features are the identity (``onehot``), one indicator per letter of the env's map ``desc``
(``tiles``), or a user function. See docs/ecosystem.md.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np
import scipy.sparse as sp
from gymnasium import spaces

from irlx.errors import ModelError
from irlx.limits import MAX_RESETS, check_count, require_memory
from irlx.model import MDP
from irlx.streams import MODEL, Seed, words

FEATURE_KINDS = ("onehot", "tiles")
#: resets that estimate ``alpha`` for an env without ``initial_state_distrib``
DEFAULT_RESETS = 1000


def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> gymnasium.Env:
    """``gymnasium.make(env_id, **env_kwargs)``; any failure (an unknown id, a bad keyword) is a ModelError."""
    try:
        with _importable_from_current_folder():  # an id "my_module:MyEnv-v0" imports my_module first
            return gymnasium.make(env_id, disable_env_checker=True, **dict(env_kwargs or {}))
    except Exception as exc:  # gymnasium raises its own errors, TypeError for kwargs, ImportError for modules
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ModelError(f"cannot make Gymnasium env {env_id!r}: {message}") from None


def parse_env_kwargs(text: str | None) -> dict[str, Any]:
    """The ``--env-kwargs`` JSON object (``{}`` when absent)."""
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{{env_kwargs}} must be a JSON object, got {text!r} ({exc.msg})",
                         parameter="env_kwargs") from None
    if not isinstance(value, dict):
        raise ModelError(f"{{env_kwargs}} must be a JSON object such as '{{\"is_slippery\": false}}', got {text!r}",
                         parameter="env_kwargs")
    return value


def gymnasium_model(
    env_id: str,
    *,
    features: str = "onehot",
    gamma: float = 0.9,
    env_kwargs: Mapping[str, Any] | None = None,
    seed: int = 0,
    resets: int = DEFAULT_RESETS,
) -> MDP:
    """The model of the registered env ``env_id`` (what ``irlx mdp create gymnasium`` stores)."""
    kwargs = dict(env_kwargs or {})
    env = make_env(env_id, kwargs)
    try:
        return model_from_env(env, features=features, gamma=gamma, seed=seed, resets=resets,
                              params={"env": env_id, "env_kwargs": kwargs})
    except ModelError as exc:
        raise ModelError(f"Gymnasium env {env_id!r}: {exc}") from None
    finally:
        env.close()


def model_from_env(
    env: gymnasium.Env,
    *,
    features: str | Callable[[gymnasium.Env], Any] = "onehot",
    gamma: float = 0.9,
    seed: int = 0,
    resets: int = DEFAULT_RESETS,
    params: dict[str, Any] | None = None,
) -> MDP:
    """An irlx model of a toy-text env object; ``features`` is a kind, ``MODULE:FUNCTION`` or a callable."""
    n_states, n_actions = _discrete_sizes(env)
    table = getattr(env.unwrapped, "P", None)
    if not isinstance(table, Mapping | Sequence) or isinstance(table, str | bytes):
        raise ModelError("the env has no tabular dynamics: its unwrapped.P is not the toy-text dict P[s][a]")
    transitions, absorbing = transition_matrix(table, n_states, n_actions)
    alpha, alpha_source = initial_distribution(env, n_states, seed=seed, resets=resets)
    phi, feature_info = feature_matrix(env, features, n_states)
    record = dict(params or {})
    record.update(feature_info)
    record.update({"alpha": alpha_source, "absorbing_states": len(absorbing)})
    if alpha_source == "estimated":
        record.update({"resets": resets, "seed": seed})
    return MDP.from_arrays(transitions, phi, alpha, gamma, kind="gymnasium", params=record)


def transition_matrix(table: Mapping[Any, Any] | Sequence[Any], n_states: int,
                      n_actions: int) -> tuple[sp.csr_matrix, list[int]]:
    """The stacked ``(M*N, N)`` CSR (row ``a*N + s``) of a toy-text ``P``, and the absorbing states.

    Entries of one ``(s, a, next)`` are summed by the CSR conversion; a state that some
    ``done`` transition of positive probability enters gets a self-loop for every action.
    """
    rows: list[int] = []
    cols: list[int] = []
    data: list[float] = []
    absorbing: set[int] = set()
    for s in range(n_states):
        try:
            by_action = table[s]  # a dict keyed by state, or a list indexed by it
        except (KeyError, IndexError, TypeError):
            raise ModelError(f"P has no entry for state {s} (the observation space has {n_states} states)") from None
        for a in range(n_actions):
            try:
                outcomes = by_action[a]
            except (KeyError, IndexError, TypeError):
                raise ModelError(f"P[{s}] has no entry for action {a}") from None
            for outcome in outcomes:
                try:
                    prob, nxt, _reward, done = outcome
                    prob, nxt = float(prob), int(nxt)
                except (TypeError, ValueError):
                    raise ModelError(f"P[{s}][{a}] must list (prob, next, reward, done) tuples,"
                                     f" got {outcome!r}") from None
                if not 0 <= nxt < n_states:
                    raise ModelError(f"P[{s}][{a}] moves to state {nxt}, outside 0..{n_states - 1}")
                rows.append(a * n_states + s)
                cols.append(nxt)
                data.append(prob)
                if done and prob > 0:
                    absorbing.add(nxt)
    stacked = sp.csr_matrix((data, (rows, cols)), shape=(n_actions * n_states, n_states), dtype=np.float64)
    if absorbing:
        stacked = _make_absorbing(stacked, sorted(absorbing), n_states, n_actions)
    return stacked, sorted(absorbing)


def _make_absorbing(stacked: sp.csr_matrix, states: list[int], n_states: int, n_actions: int) -> sp.csr_matrix:
    """Replace the rows of ``states`` (every action) by self-loops."""
    rows = np.array([a * n_states + s for a in range(n_actions) for s in states], dtype=np.int64)
    keep = np.ones(stacked.shape[0])
    keep[rows] = 0.0
    cleared = sp.diags(keep) @ stacked
    loops = sp.csr_matrix((np.ones(rows.size), (rows, np.tile(states, n_actions))), shape=stacked.shape)
    return sp.csr_matrix(cleared + loops)


def initial_distribution(env: gymnasium.Env, n_states: int, *, seed: Seed, resets: int) -> tuple[np.ndarray, str]:
    """``alpha`` and where it came from: ``initial_state_distrib``, or ``estimated`` from seeded resets.

    Reset ``i`` is seeded by the ``i``-th word of ``seed``'s model stream (:func:`irlx.streams.words`),
    so the estimate is the same on every machine and shares no draw with any other purpose.
    """
    given = getattr(env.unwrapped, "initial_state_distrib", None)
    if given is not None:
        alpha = np.asarray(given, dtype=np.float64).ravel()
        if alpha.shape != (n_states,):
            raise ModelError(f"initial_state_distrib has {alpha.size} entries for {n_states} states")
        return alpha, "initial_state_distrib"
    if resets < 1:
        raise ModelError(f"estimating alpha needs at least one reset, got {resets}")
    require_memory(8.0 * resets, f"{{resets}} {resets} (one seed word each)", "resets")
    check_count(resets, "resets", MAX_RESETS, "each reset runs the environment once")
    counts = np.zeros(n_states)
    for reset_seed in words(seed, MODEL, resets):
        state, _ = env.reset(seed=int(reset_seed))
        state = int(state)
        if not 0 <= state < n_states:
            raise ModelError(f"reset returned state {state}, outside 0..{n_states - 1}")
        counts[state] += 1
    return counts / resets, "estimated"


def feature_matrix(
    env: gymnasium.Env, features: str | Callable[[gymnasium.Env], Any], n_states: int
) -> tuple[np.ndarray, dict[str, Any]]:
    """``(N, k)`` features in [0, 1] and what ``mdp show`` records about them."""
    if features == "onehot":
        return np.eye(n_states), {"features": "onehot"}
    if features == "tiles":
        desc = getattr(env.unwrapped, "desc", None)
        if desc is None:
            raise ModelError("tiles features need the env's map desc, which it has not (use onehot or a function)")
        letters = np.array([c.decode() if isinstance(c, bytes) else str(c) for c in np.asarray(desc).ravel().tolist()])
        if letters.size != n_states:
            raise ModelError(f"tiles features need one map letter per state: desc has {letters.size} cells"
                             f" for {n_states} states")
        kinds = sorted(set(letters.tolist()))
        return (letters[:, None] == np.array(kinds)[None, :]).astype(np.float64), {"features": "tiles", "tiles": kinds}
    if callable(features):
        function, name = features, getattr(features, "__qualname__", repr(features))
    elif isinstance(features, str) and ":" in features:
        function, name = load_function(features), features
    else:
        raise ModelError(f"features must be onehot, tiles or MODULE:FUNCTION, got {features!r}")
    try:
        raw = function(env)
    except Exception as exc:
        raise ModelError(f"feature function {name} failed: {type(exc).__name__}: {exc}") from None
    try:
        phi = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise ModelError(f"feature function {name} must return a numeric (states, k) array") from None
    if phi.ndim != 2 or phi.shape[0] != n_states or phi.shape[1] == 0:
        raise ModelError(f"feature function {name} must return a ({n_states}, k) array, got shape {phi.shape}")
    if not np.all(np.isfinite(phi)) or phi.min() < 0 or phi.max() > 1:
        raise ModelError(f"feature function {name} must return values in [0, 1], got range"
                         f" [{np.nanmin(phi):.6g}, {np.nanmax(phi):.6g}]")
    return phi, {"features": name}


def load_function(spec: str) -> Callable[..., Any]:
    """The function of ``MODULE:FUNCTION``, importing MODULE from the Python path or the current folder."""
    module_name, _, attr = spec.partition(":")
    if not module_name or not attr:
        raise ModelError(f"a feature function is MODULE:FUNCTION, got {spec!r}")
    try:
        with _importable_from_current_folder():
            module = importlib.import_module(module_name)
    except Exception as exc:
        raise ModelError(f"cannot import {module_name!r} for features {spec!r}: {exc}") from None
    function = getattr(module, attr, None)
    if not callable(function):
        raise ModelError(f"module {module_name!r} has no function {attr!r} (features {spec!r})")
    return function


@contextlib.contextmanager
def _importable_from_current_folder() -> Iterator[None]:
    """Users' modules in the current folder import, as under ``python -m`` (a console script's path lacks it)."""
    added = "" not in sys.path
    if added:
        sys.path.insert(0, "")
    try:
        yield
    finally:
        if added:
            sys.path.remove("")


def _discrete_sizes(env: gymnasium.Env) -> tuple[int, int]:
    sizes = []
    for what, space in (("observation", env.observation_space), ("action", env.action_space)):
        if not isinstance(space, spaces.Discrete):
            raise ModelError(f"the {what} space must be Discrete (a finite set), got {space}")
        if int(space.start) != 0:
            raise ModelError(f"the {what} space must start at 0, got Discrete({space.n}, start={space.start})")
        sizes.append(int(space.n))
    return sizes[0], sizes[1]
