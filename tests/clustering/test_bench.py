"""The clustering benchmark runs end to end on a tiny grid and prints its figure (no timing is asserted)."""

from __future__ import annotations

from bench.__main__ import TARGETS, _clustering_lines
from bench.clustering import transfer_against_cold


def test_transfer_against_cold_on_a_tiny_grid() -> None:
    figures = transfer_against_cold(size=6, demos=3, length=12, repeats=1)
    assert figures["ratio"] > 0 and "clustering_cold_vs_transfer" in TARGETS
    assert figures["cold"]["policies"] == figures["cold"]["solves"]  # the baseline stores every solve
    assert figures["transfer"]["policies"] <= figures["transfer"]["solves"] + 1
    assert any(line.startswith("cold") for line in _clustering_lines(figures))
