"""``python -m bench [--quick] [--size N]``: side-by-side benchmarks, printed and written to JSON.

Targets, each printed beside its measured median:

- irlx ``optimal_policy`` >= 100x faster than pymdptoolbox ``ValueIteration`` as a user
  calls it (constructor + run) and >= 5x faster than its ``run`` alone, on the 100 x 100
  grid world and on mini-golf;
- one full Bellman backup within 1.5x of streaming the transition arrays once;
- a solve warm-started from the optimum of a nearby weight at least as fast as a cold one (median
  over the weights, and no weight's more than 1.1x slower), the cold solve within 1.5x of its own
  certified evaluation (and, as an extra, the learner's warm Lemma 1 decision against a cold solve);
- Table I on mini-golf (4 settings x 5 repetitions): learning in <= 20 s on 2 cores, and
  no transfer / epsilon 0.5 at least the paper's 4.3x;
- each learner (projection, MWAL, LPAL; docs/algorithm.md, section 9) on a 25 x 25 grid's 10
  strategies: no transfer / transfer in solves, stored policies and CPU, each >= 1;
- EM clustering (docs/clustering.md) with the library's transfer >= 2x faster than with
  cold solves, side by side;
- peak resident memory of ``irlx learn`` on mini-golf <= 500 MB, and time and memory per
  stored transition on 100 x 100, 200 x 200 and 300 x 300 grid worlds, by stage (build,
  operator, fill order, solve, evaluate), the growth from the smallest to the largest
  held against 1.5x (1.0 is linear).

``--quick`` runs only the grid-world solver figures without the peer: a smoke run.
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

from bench import hardware, sampling, solver
from bench.memory import GRID_STAGES
from irlx.envs.gridworld import gridworld
from irlx.model import MDP

#: (kind, sense, target); a ratio named "<model>.<kind>" is held against its kind's target.
TARGETS: dict[str, tuple[str, float]] = {
    "peer_as_called": (">=", 100.0),
    "peer_run": (">=", 5.0),
    "textbook_vi": (">=", 10.0),
    "mu_bound": ("<=", 1e-10),
    "sweep_vs_stream": ("<=", 1.5),
    "warm_vs_cold": (">=", 1.0),
    "warm_vs_cold_least": (">=", 0.909),  # no weight more than 10% slower: warm <= 1.1 cold
    "cold_vs_exact_evaluation": ("<=", 1.5),
    "warm_decision_vs_cold": (">=", 3.0),
    "rollout_msteps": (">=", 5.0),
    "learning_seconds_on_2_cores": ("<=", 20.0),
    "no_transfer_vs_eps_0.5": (">=", 4.3),
    "learn_peak_rss_mb": ("<=", 500.0),
    "grid_memory_per_transition_growth": ("<=", 1.5),
    "grid_time_per_transition_growth": ("<=", 1.5),
    "scale_1000_solve_seconds": ("<=", 30.0),
    "scale_1000_solve_peak_gb": ("<=", 4.0),
    "scale_2000_build_seconds": ("<=", 300.0),
    "scale_2000_build_peak_gb": ("<=", 16.0),
    "scale_2000_solve_seconds": ("<=", 300.0),
    "scale_2000_solve_peak_gb": ("<=", 16.0),
    "scale_1000_create_vs_build_cpu": ("<=", 2.0),
    "scale_1000_create_vs_build_peak": ("<=", 2.0),
    "scale_1000_cli_solve_peak_gb": ("<=", 4.0),
    "scale_learn_500_seconds": ("<=", 300.0),
    "scale_learn_500_peak_gb": ("<=", 4.0),
    "scale_mu_bound": ("<=", 1e-10),
    "clustering_cold_vs_transfer": (">=", 2.0),
    **{f"learners_{name}_{what}": (">=", 1.0)
       for name in ("projection", "mwal", "lpal") for what in ("solves", "stored", "cpu")},
}
NAMES = {
    "peer_as_called": "peer as called (constructor + run) / irlx",
    "peer_run": "peer run() / irlx",
    "textbook_vi": "textbook VI (M @ V, no mu) / irlx with mu",
    "mu_bound": "largest certified relative error of mu",
    "sweep_vs_stream": "full backup / stream transition arrays",
    "warm_vs_cold": "cold / warm (start = Evaluation), median",
    "warm_vs_cold_least": "cold / warm, least over the weights",
    "cold_vs_exact_evaluation": "cold solve / its certified evaluation alone",
    "warm_decision_vs_cold": "cold / warm Lemma 1 decision (discard)",
    "rollout_msteps": "rollouts, M steps/s on one core",
    "learning_seconds_on_2_cores": "Table I learning CPU s / 2 cores",
    "no_transfer_vs_eps_0.5": "learning CPU no transfer / eps 0.5",
    "learn_peak_rss_mb": "irlx learn mini-golf peak RSS (MB)",
    "grid_memory_per_transition_growth": "grid RSS per transition 300 / 100",
    "grid_time_per_transition_growth": "grid first-solve time per transition 300 / 100",
    "scale_1000_solve_seconds": "grid 1000x1000 solve with mu, s",
    "scale_1000_solve_peak_gb": "grid 1000x1000 solve peak RSS, GB",
    "scale_2000_build_seconds": "grid 2000x2000 build, s",
    "scale_2000_build_peak_gb": "grid 2000x2000 build peak RSS, GB",
    "scale_2000_solve_seconds": "grid 2000x2000 solve with mu, s",
    "scale_2000_solve_peak_gb": "grid 2000x2000 solve peak RSS, GB",
    "scale_1000_create_vs_build_cpu": "irlx mdp create 1000x1000 / in-process build, CPU",
    "scale_1000_create_vs_build_peak": "irlx mdp create 1000x1000 / in-process build, peak RSS",
    "scale_1000_cli_solve_peak_gb": "irlx solve 1000x1000 peak RSS, GB",
    "scale_learn_500_seconds": "learn 5 strategies 500x500 hull, s",
    "scale_learn_500_peak_gb": "learn 5 strategies 500x500 peak RSS, GB",
    "scale_mu_bound": "scale runs: largest relative error of mu",
    "clustering_cold_vs_transfer": "EM clustering cold solves / transfer",
    **{f"learners_{name}_{what}": f"{name} on 25 x 25, {what} no transfer / transfer"
       for name in ("projection", "mwal", "lpal") for what in ("solves", "stored", "cpu")},
}


#: Figures that are not ratios: printed without an "x".
UNITLESS = ("learning_seconds_on_2_cores", "learn_peak_rss_mb", "mu_bound", "rollout_msteps",
            *(key for key in TARGETS if key.startswith("scale_")))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="grid-world solver figures only, without the peer, mini-golf, learner or memory")
    parser.add_argument("--size", type=int, default=100, help="grid world side (default 100: the paper's 10^4 states)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the grid world and the reward")
    parser.add_argument("--tol", type=float, default=1e-8, help="solver tolerance, also the peer's epsilon")
    parser.add_argument("--repeats", type=int, default=9, help="repetitions for each median (at least 7 for figures)")
    parser.add_argument("--peer-runs", type=int, default=9,
                        help="timed runs of the peer's run(), alternating with irlx solves")
    parser.add_argument("--noise", type=float, default=0.02, help="std of the noise making the nearby weight")
    parser.add_argument("--epsilon", type=float, default=0.1, help="epsilon of the warm Lemma 1 decision")
    parser.add_argument("--no-peer", action="store_true", help="skip pymdptoolbox (its constructor takes minutes)")
    parser.add_argument("--no-golf", action="store_true", help="skip the mini-golf solver figures")
    parser.add_argument("--no-learner", action="store_true", help="skip Table I")
    parser.add_argument("--no-memory", action="store_true", help="skip the memory figures")
    parser.add_argument("--no-clustering", action="store_true", help="skip EM clustering, transfer against cold")
    parser.add_argument("--no-learners", action="store_true", help="skip every learner with transfer against without")
    parser.add_argument("--repetitions", type=int, default=5, help="Table I repetitions")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes for Table I")
    parser.add_argument("--scale", action="store_true",
                        help="only the scale figures: 1000x1000 and 2000x2000 grids, a learn on 500x500 (slow, 16 GB)")
    parser.add_argument("--scale-sizes", type=int, nargs="+", default=[1000, 2000], help="grid sides for --scale")
    parser.add_argument("--out", type=Path, default=Path("results") / "bench.json", help="where to write the JSON")
    return parser.parse_args(argv)


def _models(args: argparse.Namespace) -> list[tuple[str, Any]]:
    models: list[tuple[str, Any]] = [("grid", lambda: gridworld(args.size, seed=args.seed))]
    if not (args.quick or args.no_golf):
        from irlx.envs.minigolf import PAPER_FIELD, build_minigolf, load_field

        models.append(("golf", lambda: build_minigolf(load_field(PAPER_FIELD))))
    return models


def solver_figures(mdp: MDP, args: argparse.Namespace, *, peer: bool) -> tuple[dict[str, Any], dict[str, float]]:
    """Cold solves, the peer, the hardware bound, warm starts and a profile, on one model."""
    rng = np.random.default_rng(args.seed)
    w = solver.random_weight(rng, mdp.n_features)
    out: dict[str, Any] = {"weight": w.tolist()}
    cold = solver.irlx_cold(mdp, w, tol=args.tol, repeats=args.repeats)
    solution = cold.pop("_solution")
    out["irlx_cold"] = cold
    ratios: dict[str, float] = {}
    if peer:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the peer's own SparseEfficiencyWarning
            result = solver.peer_value_iteration(mdp, w, tol=args.tol, runs=args.peer_runs)
        out["peer"] = {k: v for k, v in result.items() if not k.startswith("_")}
        out["peer"]["comparison"] = solver.compare_policies(mdp, w, solution, result["_policy"])
        ours = result["irlx_interleaved_median_seconds"]
        ratios["peer_as_called"] = (result["constructor_seconds"] + result["run_median_seconds"]) / ours
        ratios["peer_run"] = result["run_median_seconds"] / ours
    out["textbook"] = solver.textbook_against_irlx(mdp, w, tol=args.tol, repeats=args.repeats)
    ratios["textbook_vi"] = out["textbook"]["ratio"]
    out["hardware"] = hardware.sweep_against_stream(mdp, w, repeats=args.repeats)
    ratios["sweep_vs_stream"] = out["hardware"]["ratio"]
    out["sampling"] = sampling.rollouts_against_stream(mdp, w, repeats=args.repeats, seed=args.seed)
    ratios["rollout_msteps"] = out["sampling"]["steps_per_second"] / 1e6
    out["warm_vs_cold"] = solver.warm_against_cold(mdp, w, tol=args.tol, repeats=args.repeats, noise=args.noise,
                                                   rng=rng)
    ratios["warm_vs_cold"] = out["warm_vs_cold"]["ratio"]
    ratios["warm_vs_cold_least"] = out["warm_vs_cold"]["least_ratio"]
    ratios["cold_vs_exact_evaluation"] = out["warm_vs_cold"]["bound_cold_vs_exact_evaluation"]
    out["warm_decision"] = solver.warm_decision_against_cold(mdp, w, tol=args.tol, repeats=args.repeats,
                                                             noise=args.noise, epsilon=args.epsilon, rng=rng)
    ratios["warm_decision_vs_cold"] = out["warm_decision"]["ratio"]
    ratios["mu_bound"] = max(out["textbook"]["mu_bound_max"], out["warm_vs_cold"]["mu_bound_max"], solution.mu_bound)
    near = solver.nearby_weight(w, rng, args.noise)
    start = solver.evaluate(mdp, solver.optimal_policy(mdp, near, tol=args.tol).policy)
    out["profile"] = {"cold": solver.profile_solve(mdp, w, tol=args.tol),
                      "warm": solver.profile_solve(mdp, w, tol=args.tol, start=start)}
    return out, ratios


def run(args: argparse.Namespace) -> dict[str, Any]:
    """All benchmarks of one invocation, as JSON-ready data (private ``_`` keys dropped)."""
    result: dict[str, Any] = {
        "settings": {"tol": args.tol, "repeats": args.repeats, "peer_runs": args.peer_runs, "noise": args.noise,
                     "epsilon": args.epsilon, "seed": args.seed, "quick": args.quick},
        "machine": {"python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count(),
                    "platform": platform.platform()},
        "models": {},
    }
    ratios: dict[str, float | None] = {}
    if args.scale:
        return _with_targets(result, _scale(args, result))
    for label, build in _models(args):
        began = time.perf_counter()
        mdp = build()
        built = time.perf_counter() - began
        figures, found = solver_figures(mdp, args, peer=not (args.quick or args.no_peer))
        figures["model"] = {"states": mdp.n_states, "actions": mdp.n_actions, "nnz": mdp.nnz, "gamma": mdp.gamma,
                            "build_seconds": built} | ({"size": args.size} if label == "grid" else {})
        result["models"][label] = figures
        for kind in ("peer_as_called", "peer_run", "textbook_vi", "sweep_vs_stream", "warm_vs_cold",
                     "warm_vs_cold_least", "cold_vs_exact_evaluation", "warm_decision_vs_cold", "rollout_msteps",
                     "mu_bound"):
            ratios[f"{label}.{kind}"] = found.get(kind)
    if not (args.quick or args.no_learner):
        from bench.learner import table_one

        table = table_one(repetitions=args.repetitions, jobs=args.jobs)
        result["learner"] = table
        ratios["learning_seconds_on_2_cores"] = table["learning_cpu_seconds"] / 2.0
        rows = table["rows"]
        if "no-transfer" in rows and "eps-0.5" in rows:
            ratios["no_transfer_vs_eps_0.5"] = rows["no-transfer"]["cpu_median_seconds"] / rows["eps-0.5"][
                "cpu_median_seconds"]
    if not (args.quick or args.no_clustering):
        from bench.clustering import transfer_against_cold

        result["clustering"] = transfer_against_cold()
        ratios["clustering_cold_vs_transfer"] = result["clustering"]["ratio"]
    if not (args.quick or args.no_learners):
        from bench.learners import transfer_against_cold as learners_against_cold

        result["learners"] = learners_against_cold()
        ratios |= {f"learners_{key}": value for key, value in result["learners"]["ratios"].items()}
    if not (args.quick or args.no_memory):
        from bench import memory

        result["memory"] = {"learn": memory.learn_memory(), "grid": memory.grid_scaling()}
        ratios["learn_peak_rss_mb"] = result["memory"]["learn"]["peak_rss_mb"]
        ratios["grid_memory_per_transition_growth"] = result["memory"]["grid"]["memory_per_transition_growth"]
        ratios["grid_time_per_transition_growth"] = result["memory"]["grid"]["solve_time_per_transition_growth"]
    return _with_targets(result, ratios)


def _scale(args: argparse.Namespace, result: dict[str, Any]) -> dict[str, float | None]:
    """The scale figures, one fresh process at a time, into ``result["scale"]``; their ratios."""
    from bench import scale

    figures = scale.scale_figures(tuple(args.scale_sizes))
    result["scale"] = figures
    ratios: dict[str, float | None] = {}
    for row in figures["grids"]:
        if "failed" in row:
            continue
        for stage in ("build", "solve"):
            key = f"scale_{row['size']}_{stage}"
            if f"{key}_seconds" in TARGETS:
                ratios[f"{key}_seconds"] = row["stages"][stage]["seconds"]
                peak = row["stages"][stage]["peak_rss_mb"]
                ratios[f"{key}_peak_gb"] = None if peak is None else peak / 1024.0
        cli = row.get("cli")
        if cli is not None and "failed" not in cli:
            key, build = f"scale_{row['size']}", row["stages"]["build"]
            if f"{key}_create_vs_build_cpu" in TARGETS:
                ratios[f"{key}_create_vs_build_cpu"] = cli["create"]["cpu_seconds"] / build["cpu_seconds"]
                # the build's peak where the kernel reset it, else the process's after building
                built_peak = build["peak_rss_mb"] or build["end_rss_mb"]
                ratios[f"{key}_create_vs_build_peak"] = cli["create"]["peak_rss_mb"] / built_peak
                ratios[f"{key}_cli_solve_peak_gb"] = cli["solve"]["peak_rss_mb"] / 1024.0
    learn = figures["learn"]
    if "failed" not in learn:
        ratios["scale_learn_500_seconds"] = learn["seconds"]
        ratios["scale_learn_500_peak_gb"] = learn["peak_rss_mb"] / 1024.0
    bounds = [row["mu_bound"] for row in [*figures["grids"], learn] if "mu_bound" in row]
    ratios["scale_mu_bound"] = max(bounds) if bounds else None
    return ratios


def _with_targets(result: dict[str, Any], ratios: dict[str, float | None]) -> dict[str, Any]:
    result["ratios"] = ratios
    result["targets"] = {key: {"sense": TARGETS[_kind(key)][0], "target": TARGETS[_kind(key)][1]} for key in ratios}
    result["met"] = {key: _met(key, value) for key, value in ratios.items()}
    return result


def _kind(key: str) -> str:
    return key.split(".", 1)[1] if key.split(".", 1)[0] in ("grid", "golf") else key


def _met(key: str, value: float | None) -> bool | None:
    if value is None:
        return None
    sense, target = TARGETS[_kind(key)]
    return bool(value >= target) if sense == ">=" else bool(value <= target)


def format_table(result: dict[str, Any]) -> str:
    """A plain-text table of every figure beside its target, and the figures behind them."""
    lines = [f"irlx bench (tol {result['settings']['tol']:g}, medians of {result['settings']['repeats']})", ""]
    for label, figures in result["models"].items():
        lines += _model_lines(label, figures)
    if "learner" in result:
        lines += _learner_lines(result["learner"])
    if "memory" in result:
        lines += _memory_lines(result["memory"])
    if "clustering" in result:
        lines += _clustering_lines(result["clustering"])
    header = f"{'figure':<50}{'measured':>11}{'target':>10}  met"
    lines += [header, "-" * len(header)]
    for key, value in result["ratios"].items():
        sense, target = TARGETS[_kind(key)]
        unit = "" if _kind(key) in UNITLESS else "x"
        if value is None:
            measured = "skipped"
        else:
            measured = f"{value:.1e}" if _kind(key).endswith("mu_bound") else f"{value:.2f}{unit}"
        met = result["met"][key]
        name = (key.split(".")[0] + ": " if key != _kind(key) else "") + NAMES[_kind(key)]
        lines.append(f"{name:<50}{measured:>11}{sense + ' ' + format(target, 'g') + unit:>10}  "
                     f"{'-' if met is None else ('yes' if met else 'NO')}")
    return "\n".join(lines)


def _model_lines(label: str, figures: dict[str, Any]) -> list[str]:
    model, cold = figures["model"], figures["irlx_cold"]
    lines = [f"[{label}] {model['states']} states, {model['actions']} actions, {model['nnz']} transitions",
             f"irlx optimal_policy cold: {cold['median_seconds'] * 1e3:9.1f} ms  ({cold['iterations']} improvements, "
             f"{cold['sweeps']} sweeps; first call {cold['first_call_seconds'] * 1e3:.1f} ms)"]
    if "peer" in figures:
        peer, comparison = figures["peer"], figures["peer"]["comparison"]
        lines.append(f"pymdptoolbox constructor: {peer['constructor_seconds'] * 1e3:9.1f} ms  (once)")
        lines.append(f"pymdptoolbox run():       {peer['run_median_seconds'] * 1e3:9.1f} ms  ({peer['iterations']} "
                     f"iterations); irlx alternating with it {peer['irlx_interleaved_median_seconds'] * 1e3:.1f} ms")
        lines.append(f"same optimum: value gap {comparison['value_gap']:.2e}, worst state gap "
                     f"{comparison['max_state_gap']:.2e}, {comparison['differing_states']} states act differently")
    hw = figures["hardware"]
    lines.append(f"full backup {hw['sweep_median_seconds'] * 1e3:.2f} ms"
                 + (f" (factored, {hw['factored_nnz']:,} of {hw['nnz']:,} entries; plain stacked CSR "
                    f"{hw['plain_sweep_median_seconds'] * 1e3:.2f} ms, {hw['plain_ratio']:.2f}x the bound)"
                    if hw["factored"] else "")
                 + f" vs copying {hw['bytes'] / 2**20:.1f} MB "
                 f"{hw['stream_median_seconds'] * 1e3:.2f} ms ({hw['copy_bandwidth_gb_s']:.1f} GB/s)")
    roll = figures["sampling"]
    lines.append(f"rollouts ({roll['episodes']} x {roll['length']}): {roll['steps_per_second'] / 1e6:.1f} M steps/s, "
                 f"whole-array search {roll['whole_array_search_steps_per_second'] / 1e6:.1f} M "
                 f"({roll['speedup_over_whole_array_search']:.1f}x slower, the same draws); copying the "
                 f"{roll['bytes_per_step']:.0f} B a step reads ({roll['mean_row_entries']:.1f} entries a row) "
                 f"{roll['copy_bound_steps_per_second'] / 1e6:.0f} M steps/s: {roll['fraction_of_copy_bound']:.2f} "
                 "of the bound")
    warm = figures["warm_vs_cold"]
    lines.append(f"warm start (Evaluation):  {warm['warm_median_seconds'] * 1e3:9.1f} ms  vs cold "
                 f"{warm['cold_median_seconds'] * 1e3:.1f} ms; from a bare policy "
                 f"{warm['warm_from_policy_median_seconds'] * 1e3:.1f} ms; same optimum: {warm['same_optimum']}; "
                 f"cold / warm per weight {', '.join(f'{r:.2f}' for r in warm['ratios'])} (started from: "
                 f"{warm['started_from'].count('start')} start, {warm['started_from'].count('far-start')} cold)")
    lines.append(f"exact evaluation alone:   {warm['exact_evaluation_median_seconds'] * 1e3:9.1f} ms  "
                 f"({warm['exact_evaluation_route']}, this model's route; a solve whose optimum is not its start "
                 f"ends with one: no such start makes it more than {warm['bound_cold_vs_exact_evaluation']:.2f}x "
                 "faster)")
    decision = figures["warm_decision"]
    lines.append(f"warm Lemma 1 decision:    {decision['decision_median_seconds'] * 1e3:9.1f} ms  vs cold "
                 f"{decision['cold_median_seconds'] * 1e3:.1f} ms ({decision['discarded']}/{decision['repeats']} "
                 f"discarded at epsilon {decision['epsilon']:g})")
    for phase in ("cold", "warm"):
        p = figures["profile"][phase]
        lines.append(f"profile {phase}: {p['seconds'] * 1e3:.1f} ms = exact evaluations "
                     f"{p['exact_evaluations']['calls']} x = {p['exact_evaluations']['seconds'] * 1e3:.1f} ms, full "
                     f"backups {p['full_backups']['calls']} x = {p['full_backups']['seconds'] * 1e3:.1f} ms, row "
                     f"extraction {p['row_extraction']['seconds'] * 1e3:.1f} ms, greedy "
                     f"{p['greedy']['seconds'] * 1e3:.1f} ms, sweeps and rest {p['sweeps_and_rest_seconds'] * 1e3:.1f}"
                     f" ms ({p['sweeps']} sweeps)")
    return [*lines, ""]


def _learner_lines(table: dict[str, Any]) -> list[str]:
    lines = [f"[Table I] mini-golf, {table['repetitions']} repetitions over {table['jobs']} processes: learning CPU "
             f"per repetition (median) against the paper's", f"{'setting':<14}{'irlx s':>9}{'paper s':>9}"
             f"{'faster':>9}{'stored':>8}{'solves':>8}{'fit err':>9}"]
    for setting, row in table["rows"].items():
        paper = row["paper_cpu_seconds"]
        lines.append(f"{setting:<14}{row['cpu_median_seconds']:>9.2f}{paper or float('nan'):>9.1f}"
                     f"{(paper or float('nan')) / row['cpu_median_seconds']:>8.0f}x{row['stored_mean']:>8.1f}"
                     f"{row['solves_mean']:>8.0f}{row['error_fit_mean']:>9.3f}")
    runs = table["repetitions"] * len(table["rows"])
    lines.append(f"all {runs} runs: learning CPU {table['learning_cpu_seconds']:.1f} s; apart: the units' inputs "
                 f"(model, experts, demos, noise floors) {table['inputs_cpu_seconds']:.1f} s; "
                 f"wall {table['wall_seconds_all']:.1f} s")
    return [*lines, ""]


def _clustering_lines(figures: dict[str, Any]) -> list[str]:
    size = figures["size"]
    lines = [f"[clustering] EM, 4 strategies, grid {size} x {size}, {figures['demos_per_expert']} trajectories of "
             f"{figures['length']} steps per expert; medians of {figures['repeats']}"]
    for setting in ("transfer", "cold"):
        row = figures[setting]
        lines.append(f"{setting:<9} {row['seconds']:8.2f} s  ARI {row['ari']:.3f}  {row['solves']:.0f} solves, "
                     f"{row['policies']:.0f} policies stored, {row['iterations']:.0f} iterations")
    return [*lines, ""]


def _memory_lines(memory: dict[str, Any]) -> list[str]:
    learn, grid = memory["learn"], memory["grid"]
    lines = [f"[memory] irlx learn mini-golf peak RSS: eps 0.1 {learn['eps-0.1']['peak_rss_mb']:.0f} MB "
             f"({learn['eps-0.1']['seconds']:.1f} s), no transfer {learn['no-transfer']['peak_rss_mb']:.0f} MB "
             f"({learn['no-transfer']['seconds']:.1f} s); irlx --help {learn['cli_help_peak_rss_mb']:.0f} MB",
             f"grid worlds (fresh interpreter {grid['baseline_peak_rss_mb']:.0f} MB): build + one solve + one evaluate"]
    for row in grid["sizes"]:
        lines.append(f"  {row['size']}x{row['size']}: {row['states']} states, {row['nnz']} transitions, build "
                     f"{row['build_seconds'] * 1e3:.0f} ms, solve {row['solve_seconds'] * 1e3:.0f} ms, evaluate "
                     f"{row['evaluate_seconds'] * 1e3:.0f} ms, RSS +{row['rss_above_baseline_mb']:.0f} MB "
                     f"({row['bytes_per_transition']:.0f} B and {row['solve_ns_per_transition']:.0f} ns of solve per "
                     f"transition; L+U {row['lu_nnz_per_state']:.1f} per state)")
    lines.append("  by stage, seconds / peak RSS above the fresh interpreter (MB) / LU factorisations in it:")
    lines.append("  " + f"{'side':>6}" + "".join(f"{name:>22}" for name in GRID_STAGES))
    for row in grid["sizes"]:
        cells = []
        for name in GRID_STAGES:
            stage = row["stages"][name]
            peak = stage.get("peak_above_baseline_mb")
            cells.append(f"{stage['seconds']:.2f} s / {'-' if peak is None else format(peak, '.0f')}"
                         f" / {stage['lu_factorisations']} LU")
        lines.append("  " + f"{row['size']:>6}" + "".join(f"{cell:>22}" for cell in cells))
    first, last = grid["sizes"][0]["size"], grid["sizes"][-1]["size"]
    growth = grid["stage_time_per_transition_growth"]
    memory_growth = grid["memory_per_transition_growth"]
    memory_text = "-" if memory_growth is None else f"{memory_growth:.2f}x"
    lines.append(f"  {last} / {first} per transition: RSS {memory_text}, solve time "
                 f"{grid['solve_time_per_transition_growth']:.2f}x ("
                 + ", ".join(f"{name} {growth[name]:.2f}x" for name in GRID_STAGES)
                 + f"); L+U per state {grid['lu_nnz_per_state_growth']:.2f}x")
    lines.append("  the search without its LU factorisations, per transition read: "
                 + ", ".join(f"{row['search_ns_per_transition_pass']:.2f}" for row in grid["sizes"])
                 + f" ns ({grid['search_time_per_transition_pass_growth']:.2f}x); one LU per state: "
                 + ", ".join(f"{row['lu_us_per_state']:.1f}" for row in grid["sizes"])
                 + f" us ({grid['lu_time_per_state_growth']:.2f}x)")
    return [*lines, ""]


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
