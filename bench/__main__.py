"""``python -m bench [--quick] [--size N]``: the solver benchmarks, printed and written to JSON.

Targets (issue 2): irlx at least 100x faster than pymdptoolbox as a user calls it
(constructor + run), at least 5x faster than its ``run`` alone, and a warm start from
the optimum of a nearby weight at least 3x faster than a cold start. ``--quick`` skips
the peer (whose constructor takes minutes on the 100 x 100 grid) for a smoke run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from bench import solver
from irlx.envs.gridworld import gridworld

TARGETS = {"peer_as_called": 100.0, "peer_run": 5.0, "warm_vs_cold": 3.0}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the peer (pymdptoolbox): a fast smoke run")
    parser.add_argument("--size", type=int, default=100, help="grid world side (default 100: the paper's 10^4 states)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the grid world and the reward")
    parser.add_argument("--tol", type=float, default=1e-8, help="solver tolerance, also the peer's epsilon")
    parser.add_argument("--repeats", type=int, default=9, help="repetitions for each median (at least 7 for figures)")
    parser.add_argument("--peer-runs", type=int, default=9,
                        help="timed runs of the peer's run(), alternating with irlx solves")
    parser.add_argument("--noise", type=float, default=0.02, help="std of the noise making the nearby weight")
    parser.add_argument("--out", type=Path, default=Path("results") / "bench.json", help="where to write the JSON")
    return parser.parse_args(argv)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """All benchmarks of one invocation, as JSON-ready data (private ``_`` keys dropped)."""
    rng = np.random.default_rng(args.seed)
    began = time.perf_counter()
    mdp = gridworld(args.size, seed=args.seed)
    build_seconds = time.perf_counter() - began
    w = solver.random_weight(rng, mdp.n_features)
    result: dict[str, Any] = {
        "model": {"kind": "gridworld", "size": args.size, "states": mdp.n_states, "actions": mdp.n_actions,
                  "nnz": mdp.nnz, "gamma": mdp.gamma, "build_seconds": build_seconds},
        "settings": {"tol": args.tol, "repeats": args.repeats, "peer_runs": args.peer_runs, "noise": args.noise,
                     "seed": args.seed, "quick": args.quick},
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count(),
                    "platform": platform.platform()},
        "weight": w.tolist(),
    }
    cold = solver.irlx_cold(mdp, w, tol=args.tol, repeats=args.repeats)
    solution = cold.pop("_solution")
    result["irlx_cold"] = cold
    ratios: dict[str, float | None] = {"peer_as_called": None, "peer_run": None}
    if not args.quick:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the peer's own SparseEfficiencyWarning
            peer = solver.peer_value_iteration(mdp, w, tol=args.tol, runs=args.peer_runs)
        result["peer"] = {k: v for k, v in peer.items() if not k.startswith("_")}
        result["peer"]["comparison"] = solver.compare_policies(mdp, w, solution, peer["_policy"])
        irlx_seconds = peer["irlx_interleaved_median_seconds"]
        ratios["peer_as_called"] = (peer["constructor_seconds"] + peer["run_median_seconds"]) / irlx_seconds
        ratios["peer_run"] = peer["run_median_seconds"] / irlx_seconds
    warm = solver.warm_against_cold(mdp, w, tol=args.tol, repeats=args.repeats, noise=args.noise, rng=rng)
    result["warm_vs_cold"] = warm
    ratios["warm_vs_cold"] = warm["ratio"]
    near = solver.nearby_weight(w, rng, args.noise)
    start = solver.evaluate(mdp, solver.optimal_policy(mdp, near, tol=args.tol).policy)
    result["profile"] = {
        "cold": solver.profile_solve(mdp, w, tol=args.tol),
        "warm": solver.profile_solve(mdp, w, tol=args.tol, start=start),
    }
    result["ratios"] = ratios
    result["targets"] = TARGETS
    result["met"] = {k: (None if v is None else bool(v >= TARGETS[k])) for k, v in ratios.items()}
    return result


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of the ratios beside their targets, and the figures behind them."""
    lines = [f"irlx bench: gridworld {result['model']['size']}x{result['model']['size']} "
             f"({result['model']['states']} states, {result['model']['actions']} actions, "
             f"tol {result['settings']['tol']:g}, medians of {result['settings']['repeats']})", ""]
    cold = result["irlx_cold"]
    lines.append(f"irlx optimal_policy cold: {cold['median_seconds'] * 1e3:9.1f} ms  "
                 f"({cold['iterations']} improvements, {cold['sweeps']} sweeps; first call "
                 f"{cold['first_call_seconds'] * 1e3:.1f} ms)")
    if "peer" in result:
        peer = result["peer"]
        comparison = peer["comparison"]
        lines.append(f"pymdptoolbox constructor: {peer['constructor_seconds'] * 1e3:9.1f} ms  (once)")
        lines.append(f"pymdptoolbox run():       {peer['run_median_seconds'] * 1e3:9.1f} ms  "
                     f"({peer['iterations']} iterations, bound {peer['max_iter_bound']}); irlx alternating with it "
                     f"{peer['irlx_interleaved_median_seconds'] * 1e3:.1f} ms")
        lines.append(f"same optimum: value gap {comparison['value_gap']:.2e}, worst state gap "
                     f"{comparison['max_state_gap']:.2e}, {comparison['differing_states']} states act differently")
    warm = result["warm_vs_cold"]
    lines.append(f"warm start (Evaluation):  {warm['warm_median_seconds'] * 1e3:9.1f} ms  vs cold "
                 f"{warm['cold_median_seconds'] * 1e3:.1f} ms; from a bare policy "
                 f"{warm['warm_from_policy_median_seconds'] * 1e3:.1f} ms; same optimum: {warm['same_optimum']}")
    lines.append("")
    header = f"{'ratio':<42}{'measured':>10}{'target':>10}  met"
    lines += [header, "-" * len(header)]
    names = {"peer_as_called": "peer as called (constructor + run) / irlx", "peer_run": "peer run() / irlx",
             "warm_vs_cold": "cold / warm (start = Evaluation)"}
    for key, name in names.items():
        value = result["ratios"][key]
        measured = "skipped" if value is None else f"{value:.1f}x"
        met = "-" if value is None else ("yes" if result["met"][key] else "NO")
        lines.append(f"{name:<42}{measured:>10}{'>= ' + format(TARGETS[key], 'g') + 'x':>10}  {met}")
    lines.append("")
    for label in ("cold", "warm"):
        p = result["profile"][label]
        lines.append(
            f"profile {label}: {p['seconds'] * 1e3:.1f} ms = exact evaluations {p['exact_evaluations']['calls']} x "
            f"= {p['exact_evaluations']['seconds'] * 1e3:.1f} ms, full backups {p['full_backups']['calls']} x = "
            f"{p['full_backups']['seconds'] * 1e3:.1f} ms, row extraction {p['row_extraction']['seconds'] * 1e3:.1f}"
            f" ms, greedy {p['greedy']['seconds'] * 1e3:.1f} ms, sweeps and rest "
            f"{p['sweeps_and_rest_seconds'] * 1e3:.1f} ms ({p['sweeps']} sweeps)"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run, print the table, write the JSON; returns the result for callers (the smoke test)."""
    args = parse_args(argv)
    result = run(args)
    print(format_table(result))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(f"\nwritten to {args.out}")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
