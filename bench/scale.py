"""Scale figures (``python -m bench --scale``): grid worlds of 10^6 and 4 x 10^6 states, and a learn at 2.5 x 10^5.

Each figure runs in a fresh interpreter, one at a time, so that its peak resident memory is its
own: the build of the grid world, then one solve with certified mu (the operator, the search and
mu's certificate), each stage's seconds and peak RSS apart (``VmHWM`` reset between them where
the kernel allows it). Beside them the same model through the CLI, as a user stores and solves it:
``irlx mdp create gridworld big --size N`` (build, validate, write and checksum the file) and ``irlx solve
big`` (read, verify and solve), each in its own process, held against the in-process build's CPU time and
peak memory (<= 2x) and the 4 GB of a solve. The learn is ``irlx learn`` of 5 strategies on the 500 x 500 grid with
``--epsilon 0.1 --step hull``, run as a user runs it; only the learn itself is measured.
"""

from __future__ import annotations

import json
import sys
import tempfile
from typing import Any

from bench.memory import PROC_HELPERS, RUN_MODULE, _env, _spawn, spawn_with_cpu

#: Builds a grid world and solves it once, stage by stage: wall and CPU seconds (the CPU time is the fairer
#: figure on a shared machine) and the stage's peak RSS.
SCALE_SCRIPT = PROC_HELPERS + """
import json, sys, time
import numpy as np
from irlx import planning
from irlx.envs.gridworld import gridworld

stages = {}
def stage(name, run):
    resettable = reset_peak()
    began, cpu = time.perf_counter(), time.process_time()
    result = run()
    stages[name] = {"seconds": time.perf_counter() - began, "cpu_seconds": time.process_time() - cpu,
                    "peak_rss_mb": status("VmHWM") if resettable else None, "end_rss_mb": status("VmRSS")}
    return result

size = int(sys.argv[1])
mdp = stage("build", lambda: gridworld(size, seed=0))
w = np.random.default_rng(0).uniform(-1, 1, mdp.n_features)
w = w / np.abs(w).sum()
solution = stage("solve", lambda: planning.optimal_policy(mdp, w))
print(json.dumps({"size": size, "states": mdp.n_states, "nnz": mdp.nnz, "stages": stages, "weights": w.tolist(),
                  "iterations": solution.iterations, "sweeps": solution.sweeps, "mu_bound": solution.mu_bound,
                  "certificate": solution.certificate.method, "certificate_sweeps": solution.certificate.sweeps,
                  "process_peak_rss_mb": status("VmHWM")}))
"""


#: Sides whose model also goes through the CLI (mdp create, then solve).
CLI_SIZES = (1000,)


def grid_at_scale(size: int) -> dict[str, Any]:
    """Build and one solve with certified mu of the ``size x size`` grid world, in a fresh interpreter."""
    stdout, seconds, peak = _spawn([sys.executable, "-c", SCALE_SCRIPT, str(size)], _env())
    row = json.loads(stdout)
    row.update(process_seconds=seconds, peak_rss_mb=peak)
    return row


def cli_at_scale(size: int, weights: list[float]) -> dict[str, Any]:
    """``irlx mdp create gridworld big --size N`` then ``irlx solve big`` with ``weights``, each in its own process."""
    irlx = [sys.executable, "-c", RUN_MODULE, "irlx"]
    with tempfile.TemporaryDirectory() as store:
        env = _env(IRLX_STORE=store)
        _, create_seconds, create_peak, create_cpu = spawn_with_cpu(
            [*irlx, "mdp", "create", "gridworld", "big", "--size", str(size)], env)
        stdout, solve_seconds, solve_peak, solve_cpu = spawn_with_cpu(
            [*irlx, "solve", "big", "--weights", ",".join(repr(float(x)) for x in weights), "--json"], env)
    solved = json.loads(stdout)
    return {"create": {"seconds": create_seconds, "cpu_seconds": create_cpu, "peak_rss_mb": create_peak},
            "solve": {"seconds": solve_seconds, "cpu_seconds": solve_cpu, "peak_rss_mb": solve_peak},
            "mu_bound": solved.get("mu_bound")}


def learn_at_scale(*, size: int = 500, strategies: int = 5, epsilon: float = 0.1) -> dict[str, Any]:
    """``irlx learn`` of ``strategies`` demo strategies on the ``size x size`` grid, ``--step hull``: time, peak RSS."""
    irlx = [sys.executable, "-c", RUN_MODULE, "irlx"]
    with tempfile.TemporaryDirectory() as store:
        env = _env(IRLX_STORE=store)
        _spawn([*irlx, "mdp", "create", "gridworld", "grid", "--size", str(size)], env)
        _spawn([*irlx, "demo", "generate", "grid", "experts", "--experts", str(strategies), "--seed", "0"], env)
        stdout, seconds, peak = _spawn([*irlx, "learn", "grid", "experts", "--epsilon", str(epsilon), "--step", "hull",
                                        "--json"], env)
    learned = json.loads(stdout)
    return {"size": size, "strategies": strategies, "epsilon": epsilon, "seconds": seconds, "peak_rss_mb": peak,
            "policies": learned["policies"], "mu_bound": learned["mu_bound"],
            "statuses": [s["status"] for s in learned["strategies"]]}


def scale_figures(sizes: tuple[int, ...] = (1000, 2000)) -> dict[str, Any]:
    """Every scale figure, one process at a time; a figure whose process fails is recorded with its error."""
    grids = []
    for size in sizes:
        try:
            grids.append(grid_at_scale(size))
        except RuntimeError as failure:  # killed (out of memory) or failed: the figure is that
            grids.append({"size": size, "failed": str(failure)[-300:]})
            continue
        if size in CLI_SIZES:
            try:
                grids[-1]["cli"] = cli_at_scale(size, grids[-1]["weights"])
            except RuntimeError as failure:
                grids[-1]["cli"] = {"failed": str(failure)[-300:]}
    try:
        learn = learn_at_scale()
    except RuntimeError as failure:
        learn = {"failed": str(failure)[-300:]}
    return {"grids": grids, "learn": learn}
