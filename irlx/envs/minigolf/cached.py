"""The mini-golf model and hole experts of an experiment, kept in its results' cache (:mod:`irlx.envs.cache`).

Each is exactly what :func:`~irlx.envs.minigolf.model.build_minigolf` and
:func:`~irlx.envs.minigolf.experts.hole_experts` return for the same inputs: the model's arrays
(its fingerprint recomputed from them and compared with the one recorded), and the chosen
experts with the state the experts' generator is left in, so that a unit reading them draws
what it would have drawn after selecting them itself.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from irlx.envs import cache as entries
from irlx.envs.minigolf.experts import HoleExpert, hole_experts
from irlx.envs.minigolf.field import Field
from irlx.envs.minigolf.model import build_minigolf
from irlx.errors import ModelError
from irlx.model import MDP

MODEL_KIND = "minigolf-model"
EXPERTS_KIND = "minigolf-experts"


def cached_minigolf(field: Field, *, gamma: float, seed: int, cache: Path | None) -> MDP:
    """``build_minigolf(field, gamma=gamma, seed=seed)``, read from ``cache`` when an entry irlx wrote holds it."""
    # a Field holds tuples and numbers alone: its repr is all of it, exactly (every float round-trips)
    key = entries.entry_key(MODEL_KIND, {"field": repr(field), "gamma": gamma, "seed": seed})
    arrays = entries.load(cache, MODEL_KIND, key)
    if arrays is not None:
        mdp = _model_of(arrays)
        if mdp is not None:
            return mdp
    mdp = build_minigolf(field, gamma=gamma, seed=seed)
    P = mdp.transitions
    entries.save(cache, MODEL_KIND, key, {
        "indptr": P.indptr, "indices": P.indices, "data": P.data, "features": mdp.features, "alpha": mdp.alpha,
        "gamma": np.array(mdp.gamma, dtype=np.float64), "params": np.array(json.dumps(mdp.params)),
        "fingerprint": np.array(mdp.fingerprint)})
    return mdp


def _model_of(arrays: dict[str, np.ndarray]) -> MDP | None:
    """The model of an entry, or None if its arrays do not make a valid model of the fingerprint recorded."""
    try:
        n_states = arrays["features"].shape[0]
        transitions = sp.csr_matrix((arrays["data"], arrays["indices"], arrays["indptr"]),
                                    shape=(arrays["indptr"].size - 1, n_states))
        mdp = MDP(transitions, arrays["features"], arrays["alpha"], float(arrays["gamma"]), kind="minigolf",
                  params=json.loads(str(arrays["params"])))
    except (KeyError, ValueError, TypeError, ModelError):
        return None
    return mdp if mdp.fingerprint == str(arrays["fingerprint"]) else None


def cached_hole_experts(mdp: MDP, field: Field, *, rng: np.random.Generator, cache: Path | None,
                        **settings: Any) -> list[HoleExpert]:
    """``hole_experts(mdp, field, rng=rng, **settings)``, read from ``cache`` when an entry irlx wrote holds it.

    The key is the model's fingerprint, the settings and the generator's state; the entry keeps
    the state selection left the generator in, which a read restores.
    """
    start = rng.bit_generator.state
    key = entries.entry_key(EXPERTS_KIND, {"model": mdp.fingerprint, "field": repr(field), "settings": settings,
                                                   "rng": start})
    arrays = entries.load(cache, EXPERTS_KIND, key)
    if arrays is not None:
        found = _experts_of(arrays, mdp, len(field.holes))
        if found is not None:
            rng.bit_generator.state = json.loads(str(arrays["rng_after"]))
            return found
    experts = hole_experts(mdp, field, rng=rng, **settings)
    entries.save(cache, EXPERTS_KIND, key, {
        "hole": np.array([e.hole for e in experts]), "policy": np.array([e.policy for e in experts]),
        "weight": np.array([e.weight for e in experts]), "mu": np.array([e.mu for e in experts]),
        "value": np.array([e.value for e in experts]), "counts": np.array([e.counts for e in experts]),
        "rng_after": np.array(json.dumps(rng.bit_generator.state))})
    return experts


def _experts_of(arrays: dict[str, np.ndarray], mdp: MDP, n_holes: int) -> list[HoleExpert] | None:
    """The experts of an entry, or None where its arrays do not have the shapes and ranges of ``mdp``'s."""
    shapes = {"hole": (n_holes,), "policy": (n_holes, mdp.n_states), "weight": (n_holes, mdp.n_features),
              "mu": (n_holes, mdp.n_features), "value": (n_holes,), "counts": (n_holes, n_holes)}
    if any(name not in arrays or arrays[name].shape != shape for name, shape in shapes.items()) or \
            "rng_after" not in arrays:
        return None
    policy = arrays["policy"]
    if policy.dtype.kind not in "iu" or policy.min() < 0 or policy.max() >= mdp.n_actions or \
            not np.array_equal(arrays["hole"], np.arange(n_holes)):
        return None
    return [HoleExpert(int(h), policy[h], arrays["weight"][h], arrays["mu"][h], float(arrays["value"][h]),
                       arrays["counts"][h]) for h in range(n_holes)]
