"""Inputs refused before any work: sizes against what they would allocate, seeds and mu in range.

A size a user gives (a grid's side, a number of demonstrations or rollouts, a CSV's time
index, an npz member) is refused with one line when the arrays it implies would not fit in
the memory this machine has available, instead of failing (or thrashing) mid-allocation.
Weights are checked by the model they weigh (:func:`irlx.model.check_weights`).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from irlx.errors import IrlxError, ParameterError, UsageError


def available_memory() -> int:
    """Bytes of memory available now (``MemAvailable`` on Linux, else the physical memory)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return 1 << 62


def require_memory(nbytes: float, what: str, parameter: str | tuple[str, ...] = ()) -> None:
    """Refuse ``what`` when it would allocate more than the available memory.

    ``what`` may name the ``parameter`` that sized it as ``{name}`` (:class:`irlx.errors.IrlxError`).
    """
    available = available_memory()
    if not nbytes <= available:
        raise IrlxError(f"{what} would need {_size(nbytes)} of memory, more than the {_size(available)} available",
                        parameter=parameter)


def _size(nbytes: float) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if nbytes < 1024 or unit == "TB":
            return f"{nbytes:.3g} {unit}" if unit != "bytes" else f"{int(nbytes)} bytes"
        nbytes /= 1024
    return f"{nbytes:.3g} PB"  # pragma: no cover


#: The most steps of one demonstration or rollout (``demo generate --length``, ``match --length``): each step
#: is one pass of the sampler, about 10 µs, so a million is a few seconds; gamma near 1 needs long ones
#: (docs/cli.md, "Tolerance of mu").
MAX_LENGTH = 1_000_000


#: The most features a built grid world may have: each is a column of phi and a coordinate of every mu, and
#: eq. (2)'s QP works in that many dimensions (the paper uses 5).
MAX_FEATURES = 1000
#: The most resets that estimate a Gymnasium model's start distribution (each runs the environment once).
MAX_RESETS = 100_000


def check_count(value: int, parameter: str | tuple[str, ...], maximum: int, why: str) -> int:
    """Refuse a count past its stated limit (docs/cli.md, "Limits") in one line.

    ``parameter`` names the count (``length``), or the counts it is the product of (``("episodes", "length")``).
    """
    names = (parameter,) if isinstance(parameter, str) else parameter
    if value > maximum:
        count = " x ".join("{" + name + "}" for name in names)
        raise UsageError(f"{count} {value} is past its limit of {maximum:,} ({why}); see docs/cli.md, \"Limits\"",
                         parameter=names)
    return value


def require_samples(episodes: float, length: int, bytes_per_step: float, what: str,
                    parameter: str | tuple[str, ...] = ()) -> None:
    """Refuse sampling ``episodes`` of ``length`` steps: a length past :data:`MAX_LENGTH`, or too little memory."""
    check_count(length, "length", MAX_LENGTH, "steps of one demonstration or rollout, one sampler pass each")
    require_memory(bytes_per_step * episodes * (length + 1), what, parameter)


def check_rollouts(rollouts: int, length: int) -> None:
    """Refuse ``rollouts`` episodes of ``length`` steps to estimate a mixture's mu: too few, too long, too large."""
    if rollouts < 0 or length < 1:
        raise UsageError(f"{{rollouts}} must be >= 0 and {{length}} >= 1, got {rollouts} and {length}",
                         parameter=("rollouts", "length"))
    require_samples(rollouts, length, 16.0, f"{{rollouts}} {rollouts} of {length} steps", "rollouts")


def check_seed(seed: Any, parameter: str = "seed") -> Any:
    """A seed is a non-negative integer (numpy's SeedSequence takes no other), or a SeedSequence itself."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(parameter, f"must be a non-negative integer, got {seed!r}")
    return int(seed)


def check_mu(mu: np.ndarray, gamma: float, parameter: str = "mu") -> np.ndarray:
    """An expert feature expectation lies in ``[0, 1/(1 - gamma)]^k``: features lie in [0, 1] (eq. 1)."""
    bound = 1.0 / (1.0 - gamma)
    outside = np.flatnonzero(~((mu >= 0) & (mu <= bound * (1 + 1e-12))))
    if outside.size:
        i = int(outside[0])
        raise ParameterError(parameter, f"entries must lie in [0, 1/(1 - gamma)] = [0, {bound:g}] (features lie in"
                                        f" [0, 1]), got {mu[i]:g} at entry {i + 1}")
    return mu
