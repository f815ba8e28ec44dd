"""Peak resident memory of whole processes, read from the kernel when each child exits.

``irlx learn`` on mini-golf is run as a user runs it (model and demos made by the CLI
first, only the learn measured), and grid worlds of growing size are built, solved once
and evaluated once in fresh interpreters, against an interpreter that imports the same
modules and builds nothing, with each stage's time and peak on its own.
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

#: A child script's helpers: a line of ``/proc/self/status`` in MB, and a reset of the peak RSS (``VmHWM``)
#: through ``clear_refs`` where the kernel allows it.
PROC_HELPERS = """
def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
    return 0.0

def reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False
"""

#: Builds a grid world, solves it once and evaluates the policy once, stage by stage: each stage's
#: seconds and its own peak RSS (``VmHWM`` is reset through ``clear_refs`` before each stage where
#: the kernel allows it), then the process's peak, the largest of them. The sparse LU
#: factorisations in each stage (SuperLU's ``splu``, the fill order's of the union included)
#: are counted and timed.
GRID_SCRIPT = PROC_HELPERS + """
import json, sys, time
import numpy as np
from scipy.sparse import linalg as spla
from irlx import planning
from irlx.envs.gridworld import gridworld


factorisations = [0, 0.0]
splu = spla.splu
def counted(*args, **kwargs):
    began = time.perf_counter()
    try:
        return splu(*args, **kwargs)
    finally:
        factorisations[0] += 1
        factorisations[1] += time.perf_counter() - began
spla.splu = counted

peaks = [status("VmHWM")]
stages = {}
def stage(name, run):
    resettable = reset_peak()
    start = status("VmRSS")
    factorisations[:] = [0, 0.0]
    began = time.perf_counter()
    result = run()
    seconds = time.perf_counter() - began
    peak = status("VmHWM")
    peaks.append(peak)
    stages[name] = {"seconds": seconds, "start_rss_mb": start, "end_rss_mb": status("VmRSS"),
                    "peak_rss_mb": peak if resettable else None, "lu_factorisations": factorisations[0],
                    "lu_seconds": factorisations[1]}
    return result

size = int(sys.argv[1])
out = {"size": size}
if size:
    mdp = stage("build", lambda: gridworld(size, seed=0))
    w = np.random.default_rng(0).uniform(-1, 1, mdp.n_features)
    w = w / np.abs(w).sum()
    stage("operator", lambda: planning.bellman_operator(mdp))
    # the fill order only where the solve factorises (above that size it sweeps, certified, and never orders)
    order = stage("fill_order", lambda: None if planning.certified.sweeps_first(mdp) else planning.fill_order(mdp))
    solution = stage("solve", lambda: planning.optimal_policy(mdp, w))
    stage("evaluate", lambda: planning.evaluate(mdp, solution.policy))
    out.update(states=mdp.n_states, actions=mdp.n_actions, nnz=mdp.nnz, iterations=solution.iterations,
               sweeps=solution.sweeps, mu_bound=solution.mu_bound, certificate=solution.certificate.method,
               stages=stages, build_seconds=stages["build"]["seconds"],
               solve_seconds=sum(stages[k]["seconds"] for k in ("operator", "fill_order", "solve")),
               evaluate_seconds=stages["evaluate"]["seconds"])
sys.stderr.write("\\nVmHWM " + str(int(max(peaks) * 1024)) + "\\n")
if size:
    # after the peak is read: the size of the optimal policy's LU (its L and U as CSC copies)
    lu = planning.PolicyFactor(mdp, solution.policy).lu
    out["lu_nnz_per_state"] = (lu.L.nnz + lu.U.nnz) / mdp.n_states
print(json.dumps(out))
"""


def _spawn(command: list[str], env: dict[str, str]) -> tuple[str, float, float]:
    """Run ``command``; its stdout, wall seconds and peak resident set in MB (this child's own ``ru_maxrss``)."""
    stdout, seconds, peak, _ = spawn_with_cpu(command, env)
    return stdout, seconds, peak


def spawn_with_cpu(command: list[str], env: dict[str, str]) -> tuple[str, float, float, float]:
    """:func:`_spawn` and the child's CPU seconds (user + system), the fairer time on a shared machine."""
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
    peak = (int(peaks[-1]) if peaks else usage.ru_maxrss) / 1024.0
    return stdout, time.perf_counter() - began, peak, usage.ru_utime + usage.ru_stime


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


#: The stages of GRID_SCRIPT, in order; "solve" is the search itself, with the operator and fill order cached.
GRID_STAGES = ("build", "operator", "fill_order", "solve", "evaluate")


def grid_scaling(sizes: tuple[int, ...] = (100, 200, 300)) -> dict[str, Any]:
    """Build + one solve + one evaluation per grid size, each in a fresh interpreter: time and peak RSS, by stage.

    ``solve_seconds`` is the first solve as a user meets it: the operator, the fill order and
    the search. Memory is the peak RSS above an interpreter that imports the same modules; the
    growth figures compare the last size with the first, per stored transition (1.0 is linear).
    """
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
        # the search apart from its LU factorisations: a full backup reads every transition, a sweep one action's
        search = row["stages"]["solve"]
        passes = row["iterations"] + row["sweeps"] / row["actions"]
        row["search_ns_per_transition_pass"] = (search["seconds"] - search["lu_seconds"]) / (row["nnz"] * passes) * 1e9
        timed = [row["stages"][name] for name in ("solve", "evaluate")]
        lu_seconds, lus = sum(v["lu_seconds"] for v in timed), sum(v["lu_factorisations"] for v in timed)
        row["lu_us_per_state"] = lu_seconds / max(lus, 1) / row["states"] * 1e6
        for values in row["stages"].values():
            values["ns_per_transition"] = values["seconds"] / row["nnz"] * 1e9
            if values["peak_rss_mb"] is not None:
                values["peak_above_baseline_mb"] = values["peak_rss_mb"] - baseline["peak_rss_mb"]
    first, last = grown[0], grown[-1]
    return {
        "baseline_peak_rss_mb": baseline["peak_rss_mb"],
        "sizes": grown,
        "memory_per_transition_growth": (last["bytes_per_transition"] / first["bytes_per_transition"]
                                         if first["bytes_per_transition"] > 0 else None),
        "solve_time_per_transition_growth": last["solve_ns_per_transition"] / first["solve_ns_per_transition"],
        "stage_time_per_transition_growth": {
            name: last["stages"][name]["ns_per_transition"] / first["stages"][name]["ns_per_transition"]
            for name in GRID_STAGES},
        "lu_nnz_per_state_growth": last["lu_nnz_per_state"] / first["lu_nnz_per_state"],
        "search_time_per_transition_pass_growth": (last["search_ns_per_transition_pass"]
                                                   / first["search_ns_per_transition_pass"]),
        "lu_time_per_state_growth": last["lu_us_per_state"] / first["lu_us_per_state"],
    }
