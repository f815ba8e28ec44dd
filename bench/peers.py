"""``make bench-peers``: irlx's maximum causal entropy IRL against HumanCompatibleAI ``imitation`` (1.0.1).

``imitation`` pins Gymnasium 0.29 and irlx needs 1.0, so the peer runs in an environment of
its own (``.venv-peers``) and the two exchange arrays through ``.npz`` files: this module
(irlx's environment) builds the model, writes it densely, runs ``bench/peers_imitation.py``
with the peers' interpreter and compares (docs/algorithm.md, section 9):

- **cross-check**: ``imitation``'s tabular building blocks (``mce_partition_fh``,
  ``mce_occupancy_measures``) at a long horizon with the discount against irlx's stationary
  soft values, policy and feature expectations on a small grid (``gamma^H`` below 1e-16);
- **speed**: MCE IRL on a 25 x 25 grid from a soft expert's exact discounted occupancy:
  ``imitation``'s ``MCEIRL`` (Adam) for ``--iterations`` steps, then irlx's L-BFGS-B fit to
  the feature error Adam reached, CPU seconds side by side (and to 1e-8);
- **scale**: irlx's fit on 100 x 100 in a fresh interpreter, CPU seconds and peak memory;
- **transfer** (irlx alone): MCE's transfer (the warm start from the nearest stored ``theta``
  and the soft epsilon-better tests), the warm start alone, and fits from 0, on 10 soft experts
  of a 25 x 25 grid, side by side.

``imitation``'s ``MCEIRL._train_step`` takes its occupancy under the *undiscounted* soft policy
(``mce_occupancy_measures`` calls ``mce_partition_fh`` without the discount) while ``train()``
sets the discounted one as its policy, so the cross-check is at the building blocks, and
Adam's error is the one its own steps compute.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench.memory import RUN_MODULE
from irlx.envs.gridworld import gridworld
from irlx.learners.mce import fit
from irlx.model import MDP
from irlx.planning.soft import soft_solve

PEER_SCRIPT = Path(__file__).with_name("peers_imitation.py")
#: A soft expert's reward weight (its size the inverse temperature), as in docs/algorithm.md, section 9.
THETA = np.array([3.0, -2.0, 1.0, 0.5, -1.0])
TARGETS = {"speed_ratio_same_error": (">=", 100.0), "scale_100_cpu_seconds": ("<=", 30.0),
           "scale_100_peak_mb": ("<=", 1024.0), "crosscheck_max_difference": ("<=", 1e-10)}


def dense(mdp: MDP) -> np.ndarray:
    """``T[s, a, s']`` as ``imitation`` takes it."""
    n, m = mdp.n_states, mdp.n_actions
    return np.asarray(mdp.transitions.toarray()).reshape(m, n, n).transpose(1, 0, 2).copy()


def run_peer(python: str, mode: str, **arrays: Any) -> dict[str, np.ndarray]:
    with tempfile.TemporaryDirectory() as folder:
        source, target = Path(folder) / "in.npz", Path(folder) / "out.npz"
        np.savez(source, mode=np.array(mode), **arrays)
        subprocess.run([python, str(PEER_SCRIPT), str(source), str(target)], check=True)
        with np.load(target) as handle:
            return {key: handle[key] for key in handle.files}


def horizon_for(gamma: float, below: float = 1e-16) -> int:
    """The least ``H`` with ``gamma^H < below``: the finite-horizon truncation is then below double precision."""
    return int(np.ceil(np.log(below) / np.log(gamma)))


def crosscheck(python: str, size: int = 5) -> dict[str, Any]:
    mdp = gridworld(size, seed=0)
    horizon = horizon_for(mdp.gamma)
    ours = soft_solve(mdp, THETA)
    peer = run_peer(python, "crosscheck", T=dense(mdp), phi=mdp.features, alpha=mdp.alpha, gamma=mdp.gamma,
                    horizon=horizon, theta=THETA)
    return {"grid": f"{size} x {size}", "horizon": horizon, "theta": THETA.tolist(),
            "values_max_difference": float(np.abs(peer["values"] - ours.values).max()),
            "policy_max_difference": float(np.abs(peer["policy"] - ours.policy).max()),
            "mu_max_difference": float(np.abs(peer["mu"] - ours.mu).max()),
            "occupancy_max_difference": float(np.abs(peer["occupancy"] - ours.occupancy).max())}


def _timed_fit(mdp: MDP, mu_expert: np.ndarray, tol: float, repetitions: int) -> dict[str, Any]:
    seconds = []
    for _ in range(repetitions):
        began = time.process_time()
        result = fit(mdp, mu_expert, tol=tol)
        seconds.append(time.process_time() - began)
    return {"tol_sup": tol, "cpu_seconds": float(np.median(seconds)), "iterations": result.iterations,
            "evaluations": result.evaluations, "error_l2": result.error,
            "error_sup": float(np.abs(result.solution.mu - mu_expert).max()), "status": result.status,
            "theta_error": float(np.abs(result.theta - THETA).max())}


def speed(python: str, size: int = 25, iterations: int = 60, lr: float = 1e-2, repetitions: int = 3
          ) -> dict[str, Any]:
    mdp = gridworld(size, seed=0)
    horizon = horizon_for(mdp.gamma)
    expert = soft_solve(mdp, THETA)
    peer = run_peer(python, "train", T=dense(mdp), phi=mdp.features, alpha=mdp.alpha, gamma=mdp.gamma,
                    horizon=horizon, demo=expert.occupancy, iterations=iterations, lr=lr, seed=0)
    reached = float(peer["sup_errors"][-1])
    same = _timed_fit(mdp, expert.mu, reached, repetitions)
    tight = _timed_fit(mdp, expert.mu, 1e-8, repetitions)
    peer_seconds = float(peer["cpu_seconds"][-1])
    per_iteration = peer_seconds / iterations
    adam_theta = peer["weights"][-1][:mdp.n_features]
    return {
        "grid": f"{size} x {size}", "horizon": horizon, "theta": THETA.tolist(),
        "imitation": {"optimizer": f"Adam lr {lr}", "iterations": iterations, "cpu_seconds": peer_seconds,
                      "cpu_seconds_per_iteration": per_iteration, "error_sup": reached,
                      "error_l2": float(peer["errors"][-1]),
                      "errors_l2_by_iteration": peer["errors"].tolist(),
                      "its_theta_exact_discounted_error_l2": float(np.linalg.norm(
                          soft_solve(mdp, adam_theta).mu - expert.mu)),
                      "scaled_300_iterations_cpu_seconds": 300 * per_iteration},
        "irlx_same_error": same, "irlx_tol_1e-8": tight,
        "ratio_same_error": peer_seconds / same["cpu_seconds"],
        "ratio_scaled_300_vs_irlx_1e-8": 300 * per_iteration / tight["cpu_seconds"],
    }


def transfer(size: int = 25, strategies: int = 10, epsilon: float = 0.1) -> dict[str, Any]:
    """10 soft experts (``||theta||_1 = 5``, random directions, exact ``mu_E``): the transfer (warm start and the
    soft epsilon-better tests at ``epsilon``), the warm start alone, and fits from 0, side by side."""
    from irlx.learners.soft import learn_soft
    from irlx.library import Expert, Library, StrategyKey
    from irlx.streams import EXPERTS, stream

    mdp = gridworld(size, seed=0)
    rng = stream(0, EXPERTS)
    experts = []
    for index in range(strategies):
        w = rng.uniform(-1.0, 1.0, size=mdp.n_features)
        experts.append(Expert(StrategyKey("bench", f"expert-{index}"), soft_solve(mdp, 5.0 * w / np.abs(w).sum()).mu))
    rows: dict[str, Any] = {"epsilon": epsilon}
    for name, warm, tested in (("transfer", True, epsilon), ("warm_start", True, None), ("cold", False, None)):
        began = time.process_time()
        outcome = learn_soft(mdp, experts, Library.empty("bench", mdp), transfer=warm, epsilon=tested)
        rows[name] = {
            "cpu_seconds": time.process_time() - began,
            "evaluations": sum(r.evaluations for r in outcome.strategies),
            "iterations": sum(r.iterations for r in outcome.strategies),
            "stored": len(outcome.library.soft),
            "max_error_l2": max(r.point.error for r in outcome.strategies),
            "statuses": sorted(r.counters.status for r in outcome.strategies)}
    for name in ("transfer", "warm_start"):
        rows[f"cold_over_{name}_evaluations"] = rows["cold"]["evaluations"] / max(rows[name]["evaluations"], 1)
    return rows


def large(size: int = 100) -> dict[str, Any]:
    """irlx's fit on ``size x size`` from a soft expert's exact ``mu_E``, in this interpreter."""
    began = time.process_time()
    mdp = gridworld(size, seed=0)
    build = time.process_time() - began
    expert = soft_solve(mdp, THETA)
    began = time.process_time()
    result = fit(mdp, expert.mu)
    return {"grid": f"{size} x {size}", "build_cpu_seconds": build, "fit_cpu_seconds": time.process_time() - began,
            "iterations": result.iterations, "error_l2": result.error, "status": result.status,
            "theta_error": float(np.abs(result.theta - THETA).max())}


def large_in_child(size: int) -> dict[str, Any]:
    child = subprocess.run([sys.executable, "-c", RUN_MODULE, "bench.peers", "--large-only", str(size)],
                           check=True, capture_output=True, text=True)
    peak_kb = [line.split()[1] for line in child.stderr.splitlines() if line.startswith("VmHWM")]
    return {**json.loads(child.stdout), "peak_mb": int(peak_kb[-1]) / 1024.0 if peak_kb else None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.peers", description=__doc__.splitlines()[0])
    parser.add_argument("--peers-python", default=".venv-peers/bin/python")
    parser.add_argument("--iterations", type=int, default=60, help="imitation's MCEIRL Adam steps")
    parser.add_argument("--out", default="results/bench-peers.json")
    parser.add_argument("--large-only", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.large_only is not None:
        print(json.dumps(large(args.large_only)))
        return 0
    document: dict[str, Any] = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                                            "peer": "imitation 1.0.1"}}
    document["crosscheck"] = crosscheck(args.peers_python)
    print(json.dumps(document["crosscheck"], indent=1), flush=True)
    document["speed"] = speed(args.peers_python, iterations=args.iterations)
    print(json.dumps({k: v for k, v in document["speed"].items() if k != "imitation"}, indent=1), flush=True)
    document["scale"] = large_in_child(100)
    print(json.dumps(document["scale"], indent=1), flush=True)
    document["transfer"] = transfer()
    print(json.dumps(document["transfer"], indent=1), flush=True)
    check = document["crosscheck"]
    measured = {"crosscheck_max_difference": max(check[key] for key in check if key.endswith("_difference")),
                "speed_ratio_same_error": document["speed"]["ratio_same_error"],
                "scale_100_cpu_seconds": document["scale"]["fit_cpu_seconds"],
                "scale_100_peak_mb": document["scale"]["peak_mb"]}
    document["targets"] = {name: {"measured": value, "sense": TARGETS[name][0], "target": TARGETS[name][1],
                                  "met": value <= TARGETS[name][1] if TARGETS[name][0] == "<=" else
                                  value >= TARGETS[name][1]} for name, value in measured.items()}
    for name, row in document["targets"].items():
        print(f"{name}: {row['measured']:.3g} (target {row['sense']} {row['target']:g}) "
              f"{'met' if row['met'] else 'NOT met'}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(document, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
