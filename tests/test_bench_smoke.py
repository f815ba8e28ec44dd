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
    assert written["models"]["grid"]["model"]["states"] == 25
    assert "golf" not in written["models"]
    assert written["ratios"]["grid.peer_as_called"] is None and written["ratios"]["grid.peer_run"] is None
    assert written["ratios"]["grid.warm_vs_cold"] > 0 and written["ratios"]["grid.sweep_vs_stream"] > 0
    assert written["models"]["grid"]["warm_vs_cold"]["same_optimum"] is True
    assert {key.split(".")[-1] for key in written["targets"]} <= set(TARGETS)
    printed = capsys.readouterr().out
    assert "cold / warm" in printed and "skipped" in printed and "stream" in printed


def test_peer_comparison_on_a_tiny_grid(tmp_path: Path) -> None:
    pytest.importorskip("mdptoolbox")
    result = main(["--size", "4", "--repeats", "1", "--peer-runs", "1", "--no-golf", "--no-learner", "--no-memory",
                   "--out", str(tmp_path / "b.json")])
    comparison = result["models"]["grid"]["peer"]["comparison"]
    assert abs(comparison["value_gap"]) <= 1e-6
    assert result["ratios"]["grid.peer_run"] is not None
