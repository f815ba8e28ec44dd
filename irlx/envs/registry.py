"""What an experiment needs of an environment, behind one interface, and the built-in adapters.

An :class:`Environment` names the typed settings of its ``[model]`` and ``[experts]``
tables, builds the model of a repetition, draws the expert strategies, and optionally
counts goals (mini-golf's sinks per hole, Fig. 5). The experiment runner
(:mod:`irlx.experiments`) knows environments only through this interface; a new one is
an adapter registered in :data:`ENVIRONMENTS`. See docs/experiments.md.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np

from irlx.demos import random_expert_weights
from irlx.envs.minigolf.experts import (
    DEFAULT_MAX_CANDIDATES,
    DEFAULT_MIN_SHARE,
    DEFAULT_MIN_SINKS,
    soft_hole_experts,
)
from irlx.errors import UsageError
from irlx.model import MDP
from irlx.planning import optimal_policy

#: The last mini-golf model built in this process, by (field text, field name, gamma, seed).
_GOLF_MODELS: dict[tuple[str, str, float, int], tuple[MDP, Any]] = {}


@dataclass(frozen=True, eq=False)
class ExpertStrategy:
    """One expert: its name, policy, exact feature expectations and reward weight.

    The policy is deterministic, ``(N,)`` actions, or with ``[experts] temperature`` soft,
    ``(N, M)`` the soft-optimal ``pi(a | s)`` of ``theta = (w / ||w||_1) / T``.
    """

    name: str
    policy: np.ndarray
    mu: np.ndarray
    weight: np.ndarray


@dataclass(frozen=True, eq=False)
class Built:
    """A model built for an experiment and what else the environment needs to keep (mini-golf: the field)."""

    mdp: MDP
    context: Any = None


class Environment(Protocol):
    """The environment-specific steps of an experiment."""

    name: ClassVar[str]
    #: frozen dataclasses of the ``[model]`` and ``[experts]`` tables (each default stated there, once)
    model_settings: ClassVar[type]
    expert_settings: ClassVar[type]

    def check(self, model: Any, experts: Any, base_dir: Path, where: str) -> None:
        """Refuse settings the environment cannot use (``where`` names the file), before any run."""

    def inputs(self, model: Any, base_dir: Path) -> list[Path]:
        """Files a record depends on beyond the settings (hashed into ``config_hash``)."""

    def build(self, model: Any, base_dir: Path, model_seed: int, read: Callable[[Path], str],
              cache: Path | None = None) -> Built:
        """The model of one repetition (``model_seed``: the experiment's seed plus the repetition).

        ``read(path)`` gives an input file's text (a worker may have only the copy the settings carry);
        ``cache`` is a folder of :mod:`irlx.envs.cache` entries an adapter may keep a costly model in.
        """

    def experts(self, built: Built, experts: Any, length: int, rng: np.random.Generator,
                cache: Path | None = None) -> list[ExpertStrategy]:
        """The expert strategies of a repetition, every draw from ``rng`` (the experts' stream; ``cache`` as in
        ``build``)."""

    def goal_counts(self, built: Built, policies: np.ndarray, mixture: np.ndarray, episodes: int, length: int,
                    rng: np.random.Generator) -> np.ndarray | None:
        """Goals reached per goal by a mixture (Fig. 5), or None where the environment has none."""


# ---- the grid world (Sec. IV-A) ------------------------------------------------------------
@dataclass(frozen=True)
class GridModel:
    size: int = 100  # cells per side
    features: int = 5  # RBF features, centres at random states, widths uniform in [1, 20]
    success: float = 0.7  # probability of the intended move
    gamma: float = 0.9


@dataclass(frozen=True)
class GridExperts:
    count: int = 10  # random experts, weights uniform in [-1, 1]^k
    temperature: float = 0.0  # 0: each the optimal policy of its weight; T > 0: the soft-optimal one of w/||w||_1/T


def random_experts(mdp: MDP, experts: GridExperts, rng: np.random.Generator) -> list[ExpertStrategy]:
    """``experts.count`` random experts: optimal for a weight uniform in [-1, 1]^k, or soft at ``temperature``."""
    weights = random_expert_weights(mdp, experts.count, rng)
    out = []
    for j, w in enumerate(weights):
        w_hat = w / np.abs(w).sum()
        if experts.temperature > 0:
            from irlx.planning.soft import soft_solve

            soft = soft_solve(mdp, w_hat / experts.temperature)
            out.append(ExpertStrategy(f"expert-{j}", soft.policy, soft.mu, w))
        else:
            solution = optimal_policy(mdp, w_hat)
            out.append(ExpertStrategy(f"expert-{j}", solution.policy, solution.mu, w))
    return out


def check_random_experts(experts: GridExperts, where: str) -> None:
    if experts.count < 1:
        raise UsageError(f"{where}: experts.count must be positive")
    check_experts_temperature(experts.temperature, where)


def check_experts_temperature(temperature: float, where: str) -> None:
    """An ``[experts] temperature``: 0 (deterministic experts) or a positive number."""
    if not temperature >= 0:
        raise UsageError(f"{where}: experts.temperature must be >= 0 (0: deterministic experts), got {temperature:g}")


class RandomExpertsEnvironment:
    """What an environment of random experts (the grid world's ``[experts]``) and no goals shares: no input files,
    the experts of :func:`random_experts`, no goal counts."""

    expert_settings: ClassVar[type] = GridExperts

    def inputs(self, model: Any, base_dir: Path) -> list[Path]:
        return []

    def experts(self, built: Built, experts: GridExperts, length: int, rng: np.random.Generator,
                cache: Path | None = None) -> list[ExpertStrategy]:
        return random_experts(built.mdp, experts, rng)

    def goal_counts(self, built: Built, policies: np.ndarray, mixture: np.ndarray, episodes: int, length: int,
                    rng: np.random.Generator) -> np.ndarray | None:
        return None


class GridWorld(RandomExpertsEnvironment):
    name: ClassVar[str] = "gridworld"
    model_settings: ClassVar[type] = GridModel

    def check(self, model: GridModel, experts: GridExperts, base_dir: Path, where: str) -> None:
        if model.size < 1 or model.features < 1:
            raise UsageError(f"{where}: model.size and model.features must be positive")
        check_random_experts(experts, where)
        if not 0.0 <= model.success <= 1.0 or not 0.0 < model.gamma < 1.0:
            raise UsageError(f"{where}: model.success must lie in [0, 1] and model.gamma in (0, 1)")

    def build(self, model: GridModel, base_dir: Path, model_seed: int, read: Callable[[Path], str],
              cache: Path | None = None) -> Built:
        from irlx.envs.gridworld import gridworld

        return Built(gridworld(model.size, n_features=model.features, success=model.success, gamma=model.gamma,
                               seed=model_seed))


# ---- mini-golf (Sec. IV-B) -----------------------------------------------------------------
@dataclass(frozen=True)
class GolfModel:
    field: str = ""  # the field file, relative to the experiment file (required)
    gamma: float = 0.9
    seed: int = 0  # the shot-noise draws of the transition model (one model for all repetitions)


@dataclass(frozen=True)
class GolfExperts:
    candidates: int = 100  # optimal policies of random weights each hole's expert is chosen from, per round
    selection_episodes: int = 100  # episodes (of demos.length shots) each candidate is played for
    # the hole experts' minimum (docs/algorithm.md), defaults those of irlx.envs.minigolf.experts
    min_sinks: float = DEFAULT_MIN_SINKS  # sinks in its hole per selection episode
    min_share: float = DEFAULT_MIN_SHARE  # share of all its sinks in its hole
    max_candidates: int = DEFAULT_MAX_CANDIDATES  # candidates drawn at most before the run is refused
    temperature: float = 0.0  # 0: the chosen policies; T > 0: each soft-optimal for its weight / ||w||_1 / T


class MiniGolf:
    name: ClassVar[str] = "minigolf"
    model_settings: ClassVar[type] = GolfModel
    expert_settings: ClassVar[type] = GolfExperts

    def check(self, model: GolfModel, experts: GolfExperts, base_dir: Path, where: str) -> None:
        if not model.field:
            raise UsageError(f"{where}: a minigolf experiment needs model.field, the field file (relative to the"
                             " experiment file)")
        if experts.candidates < 1 or experts.selection_episodes < 1 or experts.max_candidates < 1:
            raise UsageError(f"{where}: experts.candidates, selection_episodes and max_candidates must be positive")
        if not experts.min_sinks >= 0:
            raise UsageError(f"{where}: experts.min_sinks (sinks per selection episode) must be non-negative, got"
                             f" {experts.min_sinks:g}")
        check_experts_temperature(experts.temperature, where)
        if not 0 <= experts.min_share <= 1:
            raise UsageError(f"{where}: experts.min_share (share of an expert's sinks in its hole) must be in [0, 1],"
                             f" got {experts.min_share:g}")
        if not 0.0 < model.gamma < 1.0:
            raise UsageError(f"{where}: model.gamma must lie in (0, 1), got {model.gamma}")

    def inputs(self, model: GolfModel, base_dir: Path) -> list[Path]:
        return [base_dir / model.field]

    def build(self, model: GolfModel, base_dir: Path, model_seed: int, read: Callable[[Path], str],
              cache: Path | None = None) -> Built:
        from irlx.envs.minigolf import parse_field
        from irlx.envs.minigolf.cached import cached_minigolf

        path = base_dir / model.field
        text = read(path)
        key = (text, path.name, model.gamma, model.seed)
        if key not in _GOLF_MODELS:  # every repetition plays the same model: simulate its shots once a process
            field = parse_field(text, source=path.name)  # as load_field names it
            _GOLF_MODELS.clear()
            _GOLF_MODELS[key] = (cached_minigolf(field, gamma=model.gamma, seed=model.seed, cache=cache), field)
        mdp, field = _GOLF_MODELS[key]
        # a copy shares the frozen arrays but not the planning cache: each unit solves as on a fresh build
        return Built(copy.copy(mdp), field)

    def experts(self, built: Built, experts: GolfExperts, length: int, rng: np.random.Generator,
                cache: Path | None = None) -> list[ExpertStrategy]:
        from irlx.envs.minigolf.cached import cached_hole_experts

        found = cached_hole_experts(built.mdp, built.context, candidates=experts.candidates,
                                    episodes=experts.selection_episodes, length=length, rng=rng,
                                    min_sinks=experts.min_sinks, min_share=experts.min_share,
                                    max_candidates=experts.max_candidates, cache=cache)
        if experts.temperature > 0:  # the same choice, each expert soft (after the cache: its draws are the choice's)
            found = soft_hole_experts(built.mdp, built.context, found, experts.temperature)
        return [ExpertStrategy(f"hole-{e.hole + 1}", e.policy, e.mu, e.weight) for e in found]

    def goal_counts(self, built: Built, policies: np.ndarray, mixture: np.ndarray, episodes: int, length: int,
                    rng: np.random.Generator) -> np.ndarray | None:
        from irlx.envs.minigolf.experts import hole_success_counts

        return hole_success_counts(built.mdp, built.context, policies, mixture, episodes, length, rng)


# ---- a Gymnasium toy-text env (irlx.envs.from_gymnasium) ---------------------------------------
@dataclass(frozen=True)
class GymModel:
    env: str = ""  # the registered env id (required), e.g. FrozenLake8x8-v1
    features: str = "onehot"  # onehot, tiles or MODULE:FUNCTION (irlx.envs.from_gymnasium)
    env_kwargs: str = ""  # gymnasium.make's keywords as a JSON object, e.g. '{"is_slippery": false}'
    gamma: float = 0.9
    seed: int = 0  # the resets that estimate alpha for an env without initial_state_distrib (one model)


class Gymnasium(RandomExpertsEnvironment):
    """Any Gymnasium env with toy-text dynamics (``unwrapped.P``), as ``irlx mdp create gymnasium`` builds it;
    random experts as the grid world's."""

    name: ClassVar[str] = "gymnasium"
    model_settings: ClassVar[type] = GymModel

    def check(self, model: GymModel, experts: GridExperts, base_dir: Path, where: str) -> None:
        from irlx.envs.from_gymnasium import make_env, parse_env_kwargs
        from irlx.errors import ModelError

        if not model.env:
            raise UsageError(f"{where}: a gymnasium experiment needs model.env, a registered env id such as"
                             " 'FrozenLake8x8-v1'")
        if not 0.0 < model.gamma < 1.0:
            raise UsageError(f"{where}: model.gamma must lie in (0, 1), got {model.gamma}")
        try:
            make_env(model.env, parse_env_kwargs(model.env_kwargs)).close()
        except ModelError as exc:
            raise UsageError(f"{where}: model: {exc}") from None
        check_random_experts(experts, where)

    def build(self, model: GymModel, base_dir: Path, model_seed: int, read: Callable[[Path], str],
              cache: Path | None = None) -> Built:
        from irlx.envs.from_gymnasium import gymnasium_model, parse_env_kwargs

        return Built(gymnasium_model(model.env, features=model.features, gamma=model.gamma,
                                     env_kwargs=parse_env_kwargs(model.env_kwargs), seed=model.seed))


#: the environments an experiment file may name, by ``environment = "..."``
ENVIRONMENTS: dict[str, Environment] = {env.name: env for env in (GridWorld(), MiniGolf(), Gymnasium())}


def environment(name: str, where: str) -> Environment:
    """The registered environment ``name``; a UsageError naming ``where`` otherwise."""
    if name not in ENVIRONMENTS:
        raise UsageError(f"{where}: environment must be one of {', '.join(sorted(ENVIRONMENTS))}, got {name!r}")
    return ENVIRONMENTS[name]
