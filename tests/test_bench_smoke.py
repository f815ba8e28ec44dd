"""The benchmark runs end to end in quick mode on a tiny grid (no timing is asserted)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.__main__ import TARGETS, main


def test_quick_bench_on_a_tiny_grid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "results" / "bench.json"
    result = main(["--quick", "--size", "5", "--repeats", "2", "--out", str(out)])
    written = json.loads(out.read_text())
    assert written["ratios"] == result["ratios"]
    assert written["model"]["states"] == 25
    assert written["ratios"]["peer_as_called"] is None and written["ratios"]["peer_run"] is None
    assert written["ratios"]["warm_vs_cold"] > 0
    assert written["warm_vs_cold"]["same_optimum"] is True
    assert set(written["targets"]) == set(TARGETS)
    printed = capsys.readouterr().out
    assert "cold / warm" in printed and "skipped" in printed


def test_peer_comparison_on_a_tiny_grid(tmp_path: Path) -> None:
    pytest.importorskip("mdptoolbox")
    result = main(["--size", "4", "--repeats", "1", "--peer-runs", "1", "--out", str(tmp_path / "b.json")])
    comparison = result["peer"]["comparison"]
    assert abs(comparison["value_gap"]) <= 1e-6
    assert result["ratios"]["peer_run"] is not None
