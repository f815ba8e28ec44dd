"""Strategies from unlabelled demonstrations (docs/clustering.md).

- :mod:`~irlx.clustering.em`: EM over trajectories, and the choice of ``K``;
- :mod:`~irlx.clustering.candidates`: the library as EM's hypothesis space;
- :mod:`~irlx.clustering.boltzmann`: the soft policies and their likelihoods;
- :mod:`~irlx.clustering.model`: a fitted mixture and the labelled set it makes;
- :mod:`~irlx.clustering.partitions`: k-means starts, canonical numbering, the adjusted Rand index.
"""

from irlx.clustering.em import (
    DEFAULT_MAX_ITER,
    DEFAULT_MAX_STRATEGIES,
    DEFAULT_RESTARTS,
    DEFAULT_TOL,
    ClusterProgress,
    EMSettings,
    check_steps,
    choose_strategies,
    cluster_demonstrations,
)
from irlx.clustering.model import Clustering, ClusterModel, StrategyChoice, labelled_set
from irlx.clustering.partitions import adjusted_rand_index

__all__ = [
    "DEFAULT_MAX_ITER", "DEFAULT_MAX_STRATEGIES", "DEFAULT_RESTARTS", "DEFAULT_TOL", "ClusterModel",
    "ClusterProgress", "Clustering", "EMSettings", "StrategyChoice", "adjusted_rand_index", "check_steps",
    "choose_strategies", "cluster_demonstrations", "labelled_set",
]
