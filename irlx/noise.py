"""The noise floor of an empirical error: what a perfect learner would show with the same sample sizes.

The empirical error ``||mu_hat_E - mu_hat_A||`` compares two sampled estimates, the
expert's from ``m`` demonstrations and the learner's from ``R`` rollouts, so even a
learner that *is* the expert shows one. Its noise floor is the mean of that distance
over ``draws`` pairs of independent samples of the expert's own strategy, ``m`` episodes
against ``R`` episodes each time. An error near its floor is sampling noise, not a
learning error. See docs/experiments.md.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from irlx.model import MDP
from irlx.sampling import episode_features, sample_mixture

#: ``sample(episodes, length, rng) -> (episodes, length)`` trajectories of one strategy
Sampler = Callable[[int, int, np.random.Generator], np.ndarray]


def noise_floor(mdp: MDP, sample: Sampler, *, demos: int, demo_length: int, rollouts: int, rollout_length: int,
                draws: int, rng: np.random.Generator) -> float | None:
    """Mean ``||mu_hat(demos) - mu_hat(rollouts)||`` over ``draws`` independent pairs (None for no draws).

    All ``draws * (demos + rollouts)`` episodes are sampled in two batches and grouped, so a
    floor costs two vectorised rollouts.
    """
    if draws < 1 or rollouts < 1:
        return None
    expert = episode_features(mdp, sample(draws * demos, demo_length, rng))
    learner = episode_features(mdp, sample(draws * rollouts, rollout_length, rng))
    gaps = expert.reshape(draws, demos, -1).mean(axis=1) - learner.reshape(draws, rollouts, -1).mean(axis=1)
    return float(np.linalg.norm(gaps, axis=1).mean())


def mixture_sampler(mdp: MDP, policies: np.ndarray, mixture: np.ndarray) -> Sampler:
    """The sampler of a mixed policy (a single policy: a mixture of one)."""
    policies = np.atleast_2d(policies)
    mixture = np.asarray(mixture, dtype=np.float64)
    return lambda episodes, length, rng: sample_mixture(mdp, policies, mixture, episodes, length, rng)[0]


def bootstrap_sampler(mdp: MDP, trajectories: np.ndarray) -> Sampler:
    """A sampler that resamples recorded episodes (with replacement), cut to the asked length.

    For a strategy known only by its demonstrations (``irlx match`` of a demo set): the
    demonstrations stand in for the expert's own strategy. Lengths beyond the recorded
    episodes pad with ``-1`` (no further features), so a floor for longer rollouts is a lower bound.
    """
    trajectories = np.asarray(trajectories)

    def sample(episodes: int, length: int, rng: np.random.Generator) -> np.ndarray:
        picked = trajectories[rng.integers(0, trajectories.shape[0], size=episodes), :length]
        if picked.shape[1] < length:
            picked = np.pad(picked, ((0, 0), (0, length - picked.shape[1])), constant_values=-1)
        return picked

    return sample
