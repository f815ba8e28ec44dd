"""The benchmark runs end to end in quick mode on a tiny grid (no timing is asserted)."""

from __future__ import annotations

import json
import statistics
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
    # each ratio is the one of the medians it reports (times cannot be asserted; their arithmetic can)
    grid = written["models"]["grid"]
    warm, hardware = grid["warm_vs_cold"], grid["hardware"]
    assert written["ratios"]["grid.warm_vs_cold"] == statistics.median(warm["ratios"])
    assert written["ratios"]["grid.warm_vs_cold_least"] == min(warm["ratios"]) <= statistics.median(warm["ratios"])
    assert written["ratios"]["grid.sweep_vs_stream"] == (hardware["sweep_median_seconds"]
                                                          / hardware["stream_median_seconds"])
    # the streamed operator is the grid's transitions without self-loops: on a 5 x 5 grid every
    # action reaches each on-grid neighbour (success 0.7 < 1), so 9 actions x (neighbours per cell)
    neighbours = sum(1 for r in range(5) for c in range(5) for dr in (-1, 0, 1) for dc in (-1, 0, 1)
                     if (dr, dc) != (0, 0) and 0 <= r + dr < 5 and 0 <= c + dc < 5)
    assert hardware["nnz"] == 9 * neighbours == 9 * 144
    assert hardware["bytes"] in (12 * hardware["nnz"], 16 * hardware["nnz"])  # float64 data + int32/int64 indices
    assert written["models"]["grid"]["warm_vs_cold"]["same_optimum"] is True
    rollouts = grid["sampling"]
    assert written["ratios"]["grid.rollout_msteps"] == rollouts["steps_per_second"] / 1e6
    assert rollouts["bit_identical"] is True and 1.0 < rollouts["mean_row_entries"] <= 9.0
    assert {key.split(".")[-1] for key in written["targets"]} <= set(TARGETS)
    printed = capsys.readouterr().out
    assert "cold / warm" in printed and "skipped" in printed and "stream" in printed and "M steps/s" in printed


def test_peer_comparison_on_a_tiny_grid(tmp_path: Path) -> None:
    pytest.importorskip("mdptoolbox")
    # the full-size clustering and learners parts assert nothing here: each has its own tiny-grid test
    result = main(["--size", "4", "--repeats", "1", "--peer-runs", "1", "--no-golf", "--no-learner", "--no-memory",
                   "--no-clustering", "--no-learners", "--out", str(tmp_path / "b.json")])
    comparison = result["models"]["grid"]["peer"]["comparison"]
    assert abs(comparison["value_gap"]) <= 1e-6
    assert result["ratios"]["grid.peer_run"] is not None


@pytest.mark.parametrize("model", ["grid", "golf"])
def test_the_timed_evaluation_takes_the_route_the_solver_ends_on(model: str, request: pytest.FixtureRequest) -> None:
    """"exact evaluation alone" times what a warm solve ends with: mini-golf by BiCGSTAB, the grid world by LU."""
    import numpy as np

    from bench.solver import ending_evaluation, nearby_weight
    from irlx.envs.gridworld import gridworld
    from irlx.planning import evaluate, optimal_policy

    mdp = gridworld(30, n_features=4, seed=1) if model == "grid" else request.getfixturevalue("paper_golf")
    rng = np.random.default_rng(3)
    w = rng.uniform(-1, 1, mdp.n_features)
    routes = []
    for _ in range(3):  # each model's record of BiCGSTAB's successes settles as in the bench's earlier parts
        start = evaluate(mdp, optimal_policy(mdp, nearby_weight(w, rng, 0.02)).policy)
        solved = optimal_policy(mdp, w, start=start)
        if not np.array_equal(solved.policy, start.policy):
            routes.append(ending_evaluation(mdp, w, solved.policy, start)[1])
            assert routes[-1].endswith(f"occupancy-{solved.certificate.method}")
    assert routes and routes[-1].startswith("values-lu" if model == "grid" else "values-krylov"), routes


def test_the_cli_path_at_scale_stores_and_solves_in_processes_of_its_own() -> None:
    """bench --scale's CLI figures on a tiny grid: mdp create and solve run, measured, and certify mu."""
    from bench.scale import cli_at_scale

    row = cli_at_scale(6, [0.2, -0.2, 0.2, -0.2, 0.2])
    for stage in ("create", "solve"):
        assert row[stage]["cpu_seconds"] > 0 and row[stage]["peak_rss_mb"] > 0 and row[stage]["seconds"] > 0
    assert row["mu_bound"] <= 1e-10


def test_the_learners_bench_on_a_tiny_grid() -> None:
    from bench.learners import transfer_against_cold
    from irlx.library import LEARNER_NAMES

    figures = transfer_against_cold(size=6, strategies=3, repetitions=1)
    rows, ratios = figures["rows"], figures["ratios"]
    for learner in LEARNER_NAMES:
        warm, cold = rows[f"{learner}-transfer"], rows[f"{learner}-cold"]
        assert ratios[f"{learner}_solves"] == cold["solves"] / max(warm["solves"], 1)
        assert ratios[f"{learner}_stored"] == cold["stored"] / max(warm["stored"], 1)
    for learner in ("projection", "mwal"):  # their baselines store every policy they solve for
        assert rows[f"{learner}-cold"]["stored"] == rows[f"{learner}-cold"]["solves"]

