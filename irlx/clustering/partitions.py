"""Partitions of trajectories: the k-means that starts EM, canonical cluster numbers, the adjusted Rand index."""

from __future__ import annotations

import warnings

import numpy as np
from scipy.cluster.vq import kmeans2, vq

from irlx.errors import IrlxError
from irlx.streams import Seed, stream

#: Lloyd iterations of each k-means run, and k-means++ seedings per start asked of :func:`kmeans_starts`.
KMEANS_ITERATIONS, KMEANS_SEEDINGS = 20, 10


def kmeans_starts(points: np.ndarray, k: int, count: int, seed: Seed, purpose: str, *path: int) -> list[np.ndarray]:
    """Up to ``count`` distinct k-means partitions of ``points``, lowest within-cluster sum of squares first.

    Run ``j`` draws from ``stream(seed, purpose, *path, j)`` alone, so the runs behind fewer
    starts are the first runs behind more: a run's draws never depend on how many came before.

    ``KMEANS_SEEDINGS * count`` runs of scipy's ``kmeans2``: k-means++ seeding (Arthur and
    Vassilvitskii 2007), then Lloyd's iterations; runs that end in a partition already found
    (whatever its cluster numbers) count once, as the run of the lowest sum of squares, whose
    cluster numbers EM's per-cluster draws then follow (docs/clustering.md, "Restarts"). A
    single run puts two seeds in one group often enough (about one run in five on the grid
    world of docs/clustering.md) that EM restarts from single runs all inherit a merged pair
    on some seeds; the best of many runs alone would give every restart the same start, which
    with few trajectories per strategy is often not the strategies' partition. Distinct local
    optima, best first, give both.
    """
    found: dict[tuple[int, ...], tuple[float, np.ndarray]] = {}
    for run in range(KMEANS_SEEDINGS * count):
        labels, inertia = _kmeans_run(points, k, stream(seed, purpose, *path, run))
        key = partition_key(labels)
        if key not in found or inertia < found[key][0]:
            found[key] = (inertia, labels)
    return [labels for _, labels in sorted(found.values(), key=lambda run: run[0])[:count]]


def partition_key(labels: np.ndarray) -> tuple[int, ...]:
    """The partition ``labels`` makes, whatever its cluster numbers: each label renumbered by first appearance."""
    numbers: dict[int, int] = {}
    return tuple(numbers.setdefault(int(label), len(numbers)) for label in labels)


def _kmeans_run(points: np.ndarray, k: int, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """One run of scipy's ``kmeans2`` (k-means++ seeding, ``KMEANS_ITERATIONS`` Lloyd iterations).

    The labels are those of the final centres and the score is the sum of squared distances to
    them (``kmeans2``'s own labels are those of the centres one update before).
    """
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        # fewer distinct points than k: the seeding's distances all vanish and a cluster stays empty (it keeps
        # its centre), which the partition then simply does not use
        warnings.filterwarnings("ignore", "One of the clusters is empty", UserWarning)
        centres, _ = kmeans2(points, k, iter=KMEANS_ITERATIONS, minit="++", rng=rng)
    labels, distances = vq(points, centres)
    return labels.astype(np.int64), float((distances ** 2).sum())


def canonical_order(posterior: np.ndarray) -> np.ndarray:
    """A column order that makes the labels a function of the partition alone, not of EM's numbering.

    Clusters are numbered by the first trajectory (in the source set's order) assigned to
    them; clusters assigned no trajectory follow, by decreasing total posterior.
    """
    assignment = np.argmax(posterior, axis=1)
    m, k = posterior.shape
    first = np.full(k, m + 1, dtype=np.int64)
    for c in range(k):
        members = np.flatnonzero(assignment == c)
        if members.size:
            first[c] = members[0]
    return np.lexsort((-posterior.sum(axis=0), first))


def adjusted_rand_index(truth: np.ndarray, labels: np.ndarray) -> float:
    """Hubert and Arabie's adjusted Rand index of two partitions of the same items (1: identical)."""
    truth, labels = np.asarray(truth), np.asarray(labels)
    if truth.shape != labels.shape or truth.ndim != 1:
        raise IrlxError(f"two labellings of the same items are needed, got shapes {truth.shape} and {labels.shape}")
    _, t = np.unique(truth, return_inverse=True)
    _, c = np.unique(labels, return_inverse=True)
    table = np.zeros((t.max() + 1, c.max() + 1))
    np.add.at(table, (t, c), 1)

    def pairs(x: np.ndarray) -> float:
        return float((x * (x - 1) / 2).sum())

    index, rows, cols = pairs(table), pairs(table.sum(axis=1)), pairs(table.sum(axis=0))
    expected = rows * cols / max(pairs(np.array([truth.size])), 1.0)
    top = (rows + cols) / 2
    if top == expected:
        return 1.0  # both partitions trivial (one cluster, or all singletons) and equal
    return (index - expected) / (top - expected)
