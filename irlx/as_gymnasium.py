"""Any stored model as a Gymnasium env, ``irlx/Model-v0``, and matched strategies as policies to drive it.

Importing this module registers the id (Gymnasium 1.x finds third-party envs by import;
its plugin entry points are gone), so either of these works in a fresh interpreter::

    gymnasium.make("irlx.gym_env:irlx/Model-v0", store="store", name="grid", weights=None)

    import irlx.gym_env
    gymnasium.make("irlx/Model-v0", store="store", name="grid", weights=[0.2, -0.5, ...])

Observations and actions are ``Discrete``; ``reset`` samples ``alpha``, ``step`` samples
``P(. | s, a)``; the reward of a step is ``phi(s) . w`` of the state it leaves (zero
without weights), so an episode's discounted return is ``w . mu`` of eq. (1); ``info``
carries ``features``, the observed state's row of ``phi``. The model never terminates an
episode (an infinite-horizon discounted MDP): pass ``max_episode_steps`` to ``make``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from irlx.errors import IrlxError
from irlx.library import Library
from irlx.model import MDP, check_weights
from irlx.streams import GYM_EPISODES, GYM_RESETS, Seed, stream, words

ENV_ID = "irlx/Model-v0"


class ModelEnv(gymnasium.Env[np.int64, np.int64]):
    """A stored model (``store``, ``name``) or an :class:`MDP` given as ``mdp``, as a Gymnasium env."""

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's class attribute

    def __init__(
        self,
        store: str | Path | None = None,
        name: str | None = None,
        weights: Sequence[float] | np.ndarray | None = None,
        *,
        mdp: MDP | None = None,
        render_mode: str | None = None,
    ) -> None:
        if mdp is None:
            if name is None:
                raise IrlxError("irlx/Model-v0 needs name=MODEL (and store=DIR unless the store is ./store)")
            from irlx.store import Store

            mdp = Store.open(store).load_model(name)
        elif name is not None:
            raise IrlxError("give irlx/Model-v0 either mdp= or name= (and store=), not both")
        if render_mode is not None:
            raise IrlxError(f"irlx/Model-v0 has no render modes, got render_mode={render_mode!r}")
        self.mdp = mdp
        self.name = name
        self.gamma = mdp.gamma
        self.weights = None if weights is None else check_weights(mdp, weights)
        self.rewards = np.zeros(mdp.n_states) if self.weights is None else mdp.features @ self.weights
        self.observation_space = spaces.Discrete(mdp.n_states)
        self.action_space = spaces.Discrete(mdp.n_actions)
        P = mdp.transitions
        self._indptr, self._indices, self._cumulative = P.indptr, P.indices, np.cumsum(P.data)
        self._alpha_cdf = np.cumsum(mdp.alpha)
        self._state = -1

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.int64, dict[str, Any]]:
        super().reset(seed=seed)
        u = self.np_random.random() * self._alpha_cdf[-1]
        self._state = int(min(np.searchsorted(self._alpha_cdf, u, side="right"), self.mdp.n_states - 1))
        return np.int64(self._state), self._info()

    def step(self, action: Any) -> tuple[np.int64, float, bool, bool, dict[str, Any]]:
        if self._state < 0:
            raise gymnasium.error.ResetNeeded("call reset before step")
        if not self.action_space.contains(action):
            raise gymnasium.error.InvalidAction(f"action {action!r} is not in {self.action_space}")
        row = int(action) * self.mdp.n_states + self._state
        lo, hi = self._indptr[row], self._indptr[row + 1]
        # invert the row's CDF, a slice of the running sum of all CSR entries
        before = self._cumulative[lo - 1] if lo else 0.0
        target = before + self.np_random.random() * (self._cumulative[hi - 1] - before)
        pos = int(np.clip(np.searchsorted(self._cumulative[lo:hi], target, side="right") + lo, lo, hi - 1))
        reward = float(self.rewards[self._state])
        self._state = int(self._indices[pos])
        return np.int64(self._state), reward, False, False, self._info()

    def _info(self) -> dict[str, Any]:
        return {"features": self.mdp.features[self._state].copy()}  # a view would share the model's array


def register_envs() -> None:
    """Register ``irlx/Model-v0`` with Gymnasium (done on import; again is harmless)."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=f"{__name__}:ModelEnv")


register_envs()


@dataclass(frozen=True, eq=False)
class MixedPolicy:
    """A matched strategy as a policy: eq. (2)'s mixture over library policies.

    As the paper's mixed policy, one deterministic component is drawn per episode, at its
    start, and followed for the whole episode (its footnote 3); never one per step.

    Attributes:
        policies: ``(n, N)`` actions of the mixture's library policies.
        mixture: ``(n,)`` their probabilities (``lambda``).
        mu: ``(k,)`` the mixture's exact feature expectation ``sum_i lambda_i mu_i``.
    """

    policies: np.ndarray
    mixture: np.ndarray
    mu: np.ndarray

    @classmethod
    def of(cls, library: Library, matched: Any) -> MixedPolicy:
        """From a matched strategy: a match or learn result, a library's strategy record, or a hull point.

        Anything with ``policy_ids`` and ``mixture`` (or a ``point`` that has them) will do.
        """
        point = getattr(matched, "point", matched)
        ids = np.asarray(point.policy_ids, dtype=np.int64)
        mixture = np.asarray(point.mixture, dtype=np.float64)
        if ids.shape != mixture.shape or ids.size == 0 or ids.min() < 0 or ids.max() >= len(library):
            raise IrlxError(f"a mixture needs ids of the library's {len(library)} policies, one weight each")
        if np.any(mixture < 0) or not np.isclose(mixture.sum(), 1.0):
            raise IrlxError("mixture weights must be a distribution")
        return cls(library.policies[ids], mixture / mixture.sum(), mixture @ library.mu[ids])

    @classmethod
    def of_strategy(cls, library: Library, name: str) -> MixedPolicy:
        """The mixture the library recorded for a learned strategy (``NAME`` or ``SOURCE/NAME``)."""
        record = library.strategy(name)
        if record is None:
            known = ", ".join(s.key.qualified_name for s in library.strategies) or "none"
            raise IrlxError(f"library {library.name!r} has no strategy {name!r} (it has: {known})")
        return cls.of(library, record)

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """The deterministic ``(N,)`` policy one episode follows, drawn with probability ``lambda_i``."""
        return self.policies[rng.choice(self.mixture.size, p=self.mixture)]


def run_episodes(env: gymnasium.Env, policy: MixedPolicy, *, episodes: int, length: int,
                 seed: Seed = 0) -> np.ndarray:
    """Drive ``env`` (this module's, or the Gymnasium env a model was made from) with ``policy``.

    Returns ``(episodes, length)`` observed states. After an episode the env *terminated*
    its last state repeats, as in the model, where a ``done`` transition enters an absorbing
    state; after a truncation the rest is ``-1`` padding. The env's first reset is seeded from
    ``seed``'s ``gym-resets`` stream and each episode's component drawn from its ``gym-episodes``
    stream (:mod:`irlx.streams`): neither shares a draw with the other or with any other purpose.
    """
    if episodes < 1 or length < 1:
        raise IrlxError(f"need at least one episode of one step, got {episodes} x {length}")
    _check_spaces(env, policy)
    rng = stream(seed, GYM_EPISODES)
    states = np.full((episodes, length), -1, dtype=np.int64)
    obs, _ = env.reset(seed=int(words(seed, GYM_RESETS, 1)[0]))
    for episode in range(episodes):
        if episode:
            obs, _ = env.reset()
        actions = policy.sample(rng)
        for t in range(length):
            states[episode, t] = int(obs)
            if t + 1 == length:
                break
            obs, _, terminated, truncated, _ = env.step(int(actions[int(obs)]))
            if terminated:
                states[episode, t + 1:] = int(obs)
                break
            if truncated:
                break
    return states


def _check_spaces(env: gymnasium.Env, policy: MixedPolicy) -> None:
    """Refuse an env whose states or actions are not the policy's: indexing would fail mid-run, or pass silently."""
    n_states, used = policy.policies.shape[1], int(policy.policies.max()) + 1
    observations, actions = env.observation_space, env.action_space
    if not isinstance(observations, spaces.Discrete) or observations.n != n_states or observations.start != 0:
        raise IrlxError(f"the policy is over {n_states} states but the env observes {observations}:"
                        " drive the env the policy's model was made from")
    if not isinstance(actions, spaces.Discrete) or actions.n < used or actions.start != 0:
        raise IrlxError(f"the policy takes actions 0..{used - 1} but the env's actions are {actions}")
