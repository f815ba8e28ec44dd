"""``python -m bench.checked_load``: the cost of parsing an unverified store file in a child first.

For the paper's models (the 100 x 100 grid world and mini-golf) and a library learned on the
grid, side by side: loading a trusted file in-process (the fast path, every file this irlx
wrote) and loading it through the child-process check (a format-1 file or a store copied from
elsewhere, once). Medians of ``--repeat`` loads, wall-clock and the child's CPU seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from irlx import api
from irlx.envs.gridworld import gridworld
from irlx.envs.minigolf import PAPER_FIELD, build_minigolf, load_field
from irlx.store import Store, probe, trust


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _measure(load: Any, path: Path, kind: str, repeat: int) -> dict[str, float]:
    fast, checked, cpu = [], [], []
    data = path.read_bytes()
    for _ in range(repeat):
        started = time.perf_counter()
        load()
        fast.append(time.perf_counter() - started)
        before, started = _children_cpu(), time.perf_counter()
        probe.check(data, path, kind)
        load()
        checked.append(time.perf_counter() - started)
        cpu.append(_children_cpu() - before)
    return {"file_mb": len(data) / 1e6, "trusted_s": statistics.median(fast),
            "checked_s": statistics.median(checked), "child_cpu_s": statistics.median(cpu)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--out", type=Path)
    options = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        os.environ[trust.TRUST_ENV] = str(Path(tmp) / "trusted-digests")
        store = Store.open(Path(tmp) / "store")
        grid = gridworld(100, n_features=5, seed=0)
        store.save_model("grid", grid)
        store.save_model("golf", build_minigolf(load_field(PAPER_FIELD), gamma=0.9, seed=0))
        api.learn(store, "grid", mus=[[1.0, 2.0, 0.5, 1.5, 1.0]], max_iter=10)
        results = {
            "grid 100 x 100 model": _measure(lambda: store.load_model("grid"), store.model_path("grid"), "mdp",
                                             options.repeat),
            "mini-golf model": _measure(lambda: store.load_model("golf"), store.model_path("golf"), "mdp",
                                        options.repeat),
            "grid library": _measure(lambda: store.load_library("grid"), store.library_path("grid", "default"),
                                     "library", options.repeat),
        }
    for name, figures in results.items():
        print(f"{name:22s} {figures['file_mb']:6.2f} MB  trusted {figures['trusted_s']:.3f} s  checked"
              f" {figures['checked_s']:.3f} s  (child CPU {figures['child_cpu_s']:.2f} s)")
    if options.out:
        options.out.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
