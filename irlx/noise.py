"""The sampling noise of an estimated feature expectation, the reference each reported error is read against.

``sampling_noise`` is the one-sided noise ``E||mu_hat - mu||`` of the mean of ``n``
episodes of a strategy against its exact ``mu``: with ``n = m`` demonstrations it is the
demonstrations' own noise, the reference of the exact error ``||mu_E - mu_A||`` (a learner
fitted to ``mu_hat_E`` inherits that noise); with ``n = R`` rollouts of the learned
mixture it is the learner's rollout noise, the part of the empirical error
``||mu_hat_E - mu_hat_A|| = ||(mu_hat_E - mu_A) + (mu_A - mu_hat_A)||`` that the
evaluation's sampling adds to the fit. See docs/experiments.md.

``noise_floor`` is the two-sided figure ``irlx match --rollouts`` prints: the mean
distance between ``m`` and ``R`` independent episodes of one strategy, the empirical error
of a learner that returns the expert's *true* ``mu`` (not one fitted to the demonstrations).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from irlx.model import MDP
from irlx.sampling import episode_features, sample_mixture

#: ``sample(episodes, length, rng) -> (episodes, length)`` trajectories of one strategy
Sampler = Callable[[int, int, np.random.Generator], np.ndarray]


def sampling_noise(mdp: MDP, sample: Sampler, mu: np.ndarray, *, episodes: int, length: int, draws: int,
                   rng: np.random.Generator,
                   estimate: Callable[[np.ndarray], np.ndarray] | None = None) -> float | None:
    """Mean ``||mean of episodes sampled - mu||`` over ``draws`` independent sets (None for no draws or episodes).

    ``mu`` is the strategy's exact (infinite-horizon) feature expectation, so the figure
    includes the truncation of ``length``-step episodes. ``estimate`` maps each set's mean
    to what a learner takes from it (MCE's target: :func:`irlx.learners.mce.target`), whose
    noise is then the figure. All ``draws * episodes`` episodes are sampled in one batch and grouped.
    """
    return sampling_noises(mdp, sample, mu, episodes=episodes, length=length, draws=draws, rng=rng,
                           estimates=(estimate,))[0]


def sampling_noises(mdp: MDP, sample: Sampler, mu: np.ndarray, *, episodes: int, length: int, draws: int,
                    rng: np.random.Generator,
                    estimates: Sequence[Callable[[np.ndarray], np.ndarray] | None]) -> list[float | None]:
    """:func:`sampling_noise` of each of ``estimates`` (None: the mean itself), all from one batch of episodes:
    the nulls of learners fitted to different estimates of the same demonstrations, paired."""
    if draws < 1 or episodes < 1:
        return [None] * len(estimates)
    features = episode_features(mdp, sample(draws * episodes, length, rng))
    means = features.reshape(draws, episodes, -1).mean(axis=1)
    exact = np.asarray(mu, dtype=np.float64)
    return [float(np.linalg.norm((means if estimate is None else np.array([estimate(m) for m in means])) - exact,
                                 axis=1).mean()) for estimate in estimates]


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
