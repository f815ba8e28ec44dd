"""The peer's side of ``make bench-peers``: HumanCompatibleAI ``imitation``'s tabular MCE IRL on arrays from a file.

Run by ``bench.peers`` with the peers environment's interpreter (``imitation`` 1.0.1 pins
Gymnasium 0.29, irlx needs 1.0, so the two never share an environment): it imports numpy,
torch, seals and imitation only, never irlx. ``python bench/peers_imitation.py IN.npz OUT.npz``
reads a dense model ``T[s, a, s']``, features ``phi``, ``alpha``, ``gamma`` and ``horizon``, and a
``mode``:

- ``crosscheck``: ``mce_partition_fh`` and ``mce_occupancy_measures`` for the reward
  ``phi theta`` with the discount: the soft values and policy at ``t = 0``, the discounted
  state occupancy and ``mu = phi^T D``.
- ``train``: ``MCEIRL`` (Adam, a linear reward on ``phi``) for ``iterations`` steps of its
  ``_train_step`` against the discounted state occupancy ``demo``, timing each step and
  recording its reward weights and the feature error of the occupancy it computed.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def _env(data: dict[str, np.ndarray]):
    from seals.base_envs import TabularModelPOMDP

    return TabularModelPOMDP(transition_matrix=data["T"], observation_matrix=data["phi"],
                             reward_matrix=np.zeros(data["phi"].shape[0]), horizon=int(data["horizon"]),
                             initial_state_dist=data["alpha"])


def crosscheck(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    from imitation.algorithms.mce_irl import mce_occupancy_measures, mce_partition_fh

    env, gamma = _env(data), float(data["gamma"])
    reward = data["phi"] @ data["theta"]
    began = time.process_time()
    V, _, pi = mce_partition_fh(env, reward=reward, discount=gamma)
    _, occupancy = mce_occupancy_measures(env, reward=reward, pi=pi, discount=gamma)
    seconds = time.process_time() - began
    return {"values": V[0], "policy": pi[0], "occupancy": occupancy, "mu": data["phi"].T @ occupancy,
            "cpu_seconds": np.float64(seconds)}


def train(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    import torch as th
    from imitation.algorithms.mce_irl import MCEIRL
    from imitation.rewards.reward_nets import BasicRewardNet

    th.manual_seed(int(data["seed"]))
    env, phi, demo = _env(data), data["phi"], data["demo"]
    net = BasicRewardNet(env.observation_space, env.action_space, use_action=False, use_next_state=False,
                         use_done=False, hid_sizes=[])
    rng = np.random.default_rng(int(data["seed"]))
    learner = MCEIRL(demo, env, net, rng, discount=float(data["gamma"]), log_interval=None,
                     optimizer_kwargs={"lr": float(data["lr"])})
    obs = th.as_tensor(env.observation_matrix, dtype=net.dtype)
    seconds, errors, sup_errors, weights = [], [], [], []
    began = time.process_time()
    for _ in range(int(data["iterations"])):
        _, visitations = learner._train_step(obs)
        seconds.append(time.process_time() - began)
        gap = phi.T @ (visitations - demo)
        errors.append(float(np.linalg.norm(gap)))
        sup_errors.append(float(np.abs(gap).max()))
        weights.append(np.concatenate([p.detach().numpy().ravel() for p in net.parameters()]))
    return {"cpu_seconds": np.array(seconds), "errors": np.array(errors), "sup_errors": np.array(sup_errors),
            "weights": np.array(weights)}


def main(argv: list[str]) -> int:
    source, target = argv
    with np.load(source) as handle:
        data = {key: handle[key] for key in handle.files}
    mode = str(data.pop("mode"))
    result = {"crosscheck": crosscheck, "train": train}[mode](data)
    np.savez(target, **result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
