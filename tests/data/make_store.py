"""Write the small store of the current format under ``tests/data/store-vN`` that ``test_format_stability`` loads.

Run from the repository root: ``python -m tests.data.make_store``. Everything is seeded,
so the content is the same on every run (the HDF5 bytes also hold ``written_at`` and
``added_at`` times, which the test does not compare). Run it only when adding a *new*
format version's store beside the older ones, which are kept so that they stay readable:
``store-v1`` (written by irlx before files carried a checksum) and ``store-v2``.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from irlx.api import learn
from irlx.demos import generate_demos
from irlx.envs.gridworld import gridworld
from irlx.store import FORMAT_VERSION, Store

TARGET = Path(__file__).resolve().parent / f"store-v{FORMAT_VERSION}"
MU = (1.5, 2.0, 0.5)


def main() -> None:
    if TARGET.exists():
        shutil.rmtree(TARGET)
    store = Store.open(TARGET)
    mdp = gridworld(3, n_features=3, seed=5)
    store.save_model("grid", mdp)
    demos = generate_demos(mdp, experts=2, demos=3, length=6, seed=2)
    store.save_demos("experts", demos, mdp_name="grid")
    learn(store, "grid", demos="experts", seed=0)
    learn(store, "grid", mus=[np.array(MU)], transfer=False, max_iter=4, seed=1)
    for lock in TARGET.rglob("*.lock"):
        lock.unlink()
    print(f"wrote {sorted(p.relative_to(TARGET).as_posix() for p in TARGET.rglob('*.h5'))}", file=sys.stderr)


if __name__ == "__main__":
    main()
