"""Peak resident memory of whole processes, read from the kernel when each child exits.

``irlx learn`` on mini-golf is run as a user runs it (model and demos made by the CLI
first, only the learn measured), and grid worlds of growing size are built, solved once
and evaluated once in fresh interpreters, against an interpreter that imports the same
modules and builds nothing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: Runs a module as ``python -m`` would and, at exit, prints the process's own peak RSS (Linux
#: ``VmHWM``): ``ru_maxrss`` of a child starts from its parent's peak at the fork, and the bench
#: process itself holds the peer's dense copies by then.
RUN_MODULE = """
import atexit, runpy, sys
def report():
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                sys.stderr.write("\\nVmHWM " + line.split()[1] + "\\n")
    except OSError:
        pass
atexit.register(report)
sys.argv = sys.argv[1:]
runpy.run_module(sys.argv[0], run_name="__main__", alter_sys=True)
"""

GRID_SCRIPT = """
import json, sys, time
import numpy as np
from irlx.envs.gridworld import gridworld
from irlx.solvers import evaluate, optimal_policy
size = int(sys.argv[1])
out = {"size": size}
if size:
    began = time.perf_counter()
    mdp = gridworld(size, seed=0)
    out["build_seconds"] = time.perf_counter() - began
    w = np.random.default_rng(0).uniform(-1, 1, mdp.n_features)
    began = time.perf_counter()
    solution = optimal_policy(mdp, w / np.abs(w).sum())
    out["solve_seconds"] = time.perf_counter() - began
    began = time.perf_counter()
    evaluate(mdp, solution.policy)
    out["evaluate_seconds"] = time.perf_counter() - began
    out.update(states=mdp.n_states, nnz=mdp.nnz, iterations=solution.iterations)
print(json.dumps(out))
for line in open("/proc/self/status"):
    if line.startswith("VmHWM:"):
        sys.stderr.write("\\nVmHWM " + line.split()[1] + "\\n")
"""


def _spawn(command: list[str], env: dict[str, str]) -> tuple[str, float, float]:
    """Run ``command``; its stdout, wall seconds and peak resident set in MB (this child's own ``ru_maxrss``)."""
    began = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        child = subprocess.Popen(command, stdout=out, stderr=err, env=env, text=True)
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    if child.returncode:
        raise RuntimeError(f"{' '.join(command[:5])} exited {child.returncode}: {stderr.strip()[-300:]}")
    peaks = [line.split()[1] for line in stderr.splitlines() if line.startswith("VmHWM ")]
    return stdout, time.perf_counter() - began, (int(peaks[-1]) if peaks else usage.ru_maxrss) / 1024.0


def _env(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.update(extra)
    return env


def learn_memory(*, candidates: int = 100) -> dict[str, Any]:
    """Peak RSS of ``irlx learn`` on mini-golf, with transfer (epsilon 0.1) and without (250 policies)."""
    irlx = [sys.executable, "-c", RUN_MODULE, "irlx"]
    with tempfile.TemporaryDirectory() as store:
        env = _env(IRLX_STORE=store)
        _spawn([*irlx, "mdp", "create", "minigolf", "golf"], env)
        _spawn([*irlx, "demo", "generate", "golf", "holes", "--hole-experts", "--demos", "100",
                "--candidates", str(candidates), "--seed", "0"], env)
        result: dict[str, Any] = {}
        for label, flags in (("eps-0.1", ["--epsilon", "0.1", "-l", "transfer"]),
                             ("no-transfer", ["--no-transfer", "-l", "baseline"])):
            _, seconds, peak = _spawn([*irlx, "learn", "golf", "holes", *flags], env)
            result[label] = {"seconds": seconds, "peak_rss_mb": peak}
        _, _, idle = _spawn([*irlx, "--help"], env)
        result["cli_help_peak_rss_mb"] = idle
    result["peak_rss_mb"] = max(v["peak_rss_mb"] for v in result.values() if isinstance(v, dict))
    return result


def grid_scaling(sizes: tuple[int, ...] = (100, 150, 200)) -> dict[str, Any]:
    """Build + one solve + one evaluation per grid size, each in a fresh interpreter: time and peak RSS."""
    env = _env()
    rows = []
    for size in (0, *sizes):
        stdout, seconds, peak = _spawn([sys.executable, "-c", GRID_SCRIPT, str(size)], env)
        row = json.loads(stdout)
        row.update(process_seconds=seconds, peak_rss_mb=peak)
        rows.append(row)
    baseline, grown = rows[0], rows[1:]
    for row in grown:
        row["rss_above_baseline_mb"] = row["peak_rss_mb"] - baseline["peak_rss_mb"]
        row["bytes_per_transition"] = row["rss_above_baseline_mb"] * 2**20 / row["nnz"]
        row["solve_ns_per_transition"] = row["solve_seconds"] / row["nnz"] * 1e9
    first, last = grown[0], grown[-1]
    return {
        "baseline_peak_rss_mb": baseline["peak_rss_mb"],
        "sizes": grown,
        "memory_per_transition_growth": (last["bytes_per_transition"] / first["bytes_per_transition"]
                                         if first["bytes_per_transition"] > 0 else None),
        "solve_time_per_transition_growth": last["solve_ns_per_transition"] / first["solve_ns_per_transition"],
    }
