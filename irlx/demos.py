"""Demonstrations: trajectories of state indices, each labelled with the strategy it shows.

A :class:`DemoSet` belongs to one model (its fingerprint). ``generate_demos`` makes the
paper's random experts (weights uniform in [-1, 1]^k, Sec. IV-A); ``read_demo_csv``
imports a user's file with columns ``strategy,episode,t,state``.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from irlx.errors import DemoError, FingerprintError, ParameterError, require_regular, unreadable
from irlx.model import MDP
from irlx.planning import optimal_policy
from irlx.planning.soft import soft_solve
from irlx.sampling import empirical_feature_expectations, sample_stochastic, sample_trajectories
from irlx.streams import DEMOS, EXPERTS, Seed, stream

CSV_COLUMNS = ("strategy", "episode", "t", "state")


@dataclass(frozen=True, eq=False)
class DemoSet:
    """Labelled trajectories of one model.

    Attributes:
        trajectories: ``(m, L)`` state indices, ``-1`` padding after a shorter episode ends.
        strategy: ``(m,)`` index into ``labels`` of each trajectory's strategy.
        labels: the strategy names, in order.
        fingerprint: the model's fingerprint.
        expert_weights: ``(len(labels), k)`` true reward weights when known (generated sets).
        params: how the set was made (for ``demo show``).
        posterior: ``(m, len(labels))`` each trajectory's posterior over the strategies when the
            labels were inferred (``irlx demo cluster``); rows sum to 1. None for given labels.
    """

    trajectories: np.ndarray
    strategy: np.ndarray
    labels: tuple[str, ...]
    fingerprint: str
    expert_weights: np.ndarray | None = None
    params: dict[str, Any] = field(default_factory=dict)
    posterior: np.ndarray | None = None

    def __post_init__(self) -> None:
        traj, strat = self.trajectories, self.strategy
        if traj.ndim != 2 or traj.shape[0] == 0 or traj.shape[1] == 0:
            raise DemoError(f"a demo set needs at least one trajectory of one step, got shape {traj.shape}")
        if strat.shape != (traj.shape[0],):
            raise DemoError(f"one strategy label per trajectory expected, got {strat.shape} for {traj.shape[0]}")
        if not self.labels or len(set(self.labels)) != len(self.labels):
            raise DemoError("strategy labels must be distinct and non-empty")
        if any("\x00" in label for label in self.labels):
            raise DemoError("strategy labels must not contain NUL characters (the store cannot hold them)")
        for label in self.labels:
            try:
                label.encode("utf-8")
            except UnicodeEncodeError:
                raise DemoError(f"strategy label {label!r} is not valid Unicode text (a lone surrogate)") from None
        if strat.min() < 0 or strat.max() >= len(self.labels) or np.unique(strat).size != len(self.labels):
            raise DemoError("every strategy label must have at least one trajectory")
        if np.any(traj[:, 0] < 0):
            raise DemoError("every trajectory must have at least one state")
        if self.expert_weights is not None and self.expert_weights.shape[0] != len(self.labels):
            raise DemoError("expert weights must have one row per strategy")
        if self.posterior is not None:
            post = self.posterior
            if post.shape != (traj.shape[0], len(self.labels)):
                raise DemoError(
                    f"a posterior needs one row per trajectory and one column per strategy, got {post.shape}")
            if not np.all(np.isfinite(post)) or post.min() < 0 or not np.allclose(post.sum(axis=1), 1.0, atol=1e-6):
                raise DemoError("each trajectory's posterior must be a distribution over the strategies")

    @property
    def n_trajectories(self) -> int:
        return int(self.trajectories.shape[0])

    def lengths(self) -> np.ndarray:
        """Steps of each trajectory (before its ``-1`` padding)."""
        valid = self.trajectories >= 0
        return np.where(valid.all(axis=1), valid.shape[1], np.argmin(valid, axis=1))

    def check_model(self, mdp: MDP, where: str = "demo set") -> None:
        """Refuse a model this set was not recorded on, and states out of its range."""
        if self.fingerprint and self.fingerprint != mdp.fingerprint:
            raise FingerprintError(
                f"{where} was recorded on model {self.fingerprint}, not on this model ({mdp.fingerprint})"
            )
        if self.trajectories.max() >= mdp.n_states:
            raise DemoError(f"{where} has state {self.trajectories.max()} outside the model's {mdp.n_states} states")

    def strategy_trajectories(self, label: str) -> np.ndarray:
        return self.trajectories[self.strategy == self.labels.index(label)]

    def feature_expectations(self, mdp: MDP) -> dict[str, np.ndarray]:
        """Empirical ``mu_hat`` of every strategy, by label."""
        self.check_model(mdp)
        return {label: empirical_feature_expectations(mdp, self.strategy_trajectories(label)) for label in self.labels}


def check_temperature(temperature: float | None) -> None:
    """A soft experts' temperature: a positive number, or None (deterministic experts)."""
    if temperature is not None and not (math.isfinite(temperature) and temperature > 0):
        raise ParameterError("temperature", f"must be a positive number, got {temperature}")


def generate_demos(
    mdp: MDP,
    *,
    experts: int = 10,
    demos: int = 100,
    length: int = 125,
    seed: int = 0,
    temperature: float | None = None,
    mu_tol: float | None = None,
) -> DemoSet:
    """``experts`` random experts, each demonstrating ``demos`` trajectories of ``length`` steps.

    Expert ``j``'s weights are uniform in [-1, 1]^k (the paper's Sec. IV-A); its policy is
    optimal for the L1-normalised weights. The weights come from ``seed``'s experts stream,
    each expert's trajectories from its own child of the demos stream (:mod:`irlx.streams`),
    so the first experts' data do not depend on how many experts are drawn.

    With ``temperature`` ``T > 0`` the experts are soft: each samples from the maximum causal
    entropy policy of ``theta = (w / ||w||_1) / T`` (docs/algorithm.md, section 9), the
    well-posed case of MCE IRL, whose ``theta`` is finite.
    """
    if experts < 1 or demos < 1 or length < 1:
        raise DemoError(f"need at least one expert, demo and step, got {experts}, {demos}, {length}")
    check_temperature(temperature)
    weights = random_expert_weights(mdp, experts, stream(seed, EXPERTS))
    streams = [stream(seed, DEMOS, j) for j in range(experts)]
    trajectories = []
    for w, rng in zip(weights, streams, strict=True):
        unit = w / max(np.abs(w).sum(), 1e-300)
        if temperature is None:
            policy = optimal_policy(mdp, unit, mu_tol=mu_tol).policy
            trajectories.append(sample_trajectories(mdp, policy, demos, length, rng))
        else:
            soft = soft_solve(mdp, unit / temperature).policy
            trajectories.append(sample_stochastic(mdp, soft, demos, length, rng))
    params = {"experts": experts, "demos": demos, "length": length, "seed": seed, "source": "generated"}
    if temperature is not None:
        params["temperature"] = float(temperature)
    labels = tuple(f"expert-{j}" for j in range(experts))
    return DemoSet(
        trajectories=np.concatenate(trajectories),
        strategy=np.repeat(np.arange(experts), demos),
        labels=labels,
        fingerprint=mdp.fingerprint,
        expert_weights=weights,
        params=params,
    )


def feature_expert_demos(mdp: MDP, *, demos: int, length: int, seed: Seed = 0) -> DemoSet:
    """One expert per feature, each optimal for that feature alone (``w = e_i``), labelled ``feature-i``.

    Expert ``i`` samples ``demos`` trajectories of ``length`` steps from child ``i`` of ``seed``'s
    demos stream (:mod:`irlx.streams`), as :func:`generate_demos` does. The clustering targets'
    and experiment's experts (docs/clustering.md).
    """
    if demos < 1 or length < 1:
        raise DemoError(f"need at least one demo and step, got {demos} and {length}")
    k = mdp.n_features
    trajectories = [sample_trajectories(mdp, optimal_policy(mdp, np.eye(k)[i]).policy, demos, length,
                                        stream(seed, DEMOS, i)) for i in range(k)]
    labels = tuple(f"feature-{i}" for i in range(k))
    return DemoSet(np.concatenate(trajectories), np.repeat(np.arange(k), demos), labels, mdp.fingerprint,
                   expert_weights=np.eye(k),
                   params={"experts": k, "demos": demos, "length": length, "seed": _seed_record(seed),
                           "source": "feature-experts"})


def _seed_record(seed: Seed) -> int | dict[str, Any]:
    """A seed as JSON: the number, or a ``SeedSequence``'s entropy and spawn key (an experiment unit's root)."""
    if isinstance(seed, np.random.SeedSequence):
        return {"entropy": seed.entropy, "spawn_key": list(seed.spawn_key)}
    return int(seed)


def random_expert_weights(mdp: MDP, experts: int, rng: np.random.Generator) -> np.ndarray:
    """``(experts, k)`` reward weights uniform in [-1, 1]^k, the paper's random experts."""
    return rng.uniform(-1.0, 1.0, size=(experts, mdp.n_features))


def read_demo_csv(path: str | Path, mdp: MDP) -> DemoSet:
    """Import ``strategy,episode,t,state`` rows; every problem is a DemoError naming the file and line.

    Episodes are kept in the order their ``(strategy, episode)`` ids first appear in the
    file, strategies in the order their labels first appear; rows may come in any order.
    """
    path = Path(path)
    require_regular(path, "a demo CSV")
    try:
        # newline="": the csv module's own line handling, so a quoted label keeps its line breaks;
        # utf-8-sig: a byte-order mark (spreadsheet exports) is not data
        with open(path, encoding="utf-8-sig", newline="") as handle:
            text = handle.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise unreadable(exc, path, "a demo CSV", DemoError) from None
    return parse_demo_csv(text, mdp, source=str(path))


def parse_demo_csv(text: str, mdp: MDP, *, source: str = "<csv>") -> DemoSet:
    """Parse the text of a demo CSV (see :func:`read_demo_csv`)."""
    # newline="": lines end at \n, \r\n or a lone \r (old Mac exports), each handed to csv whole
    reader = csv.reader(io.StringIO(text.removeprefix("\ufeff"), newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise DemoError(f"{source}: empty demo file (expected a header {','.join(CSV_COLUMNS)})") from None
    except csv.Error as exc:
        raise DemoError(f"{source}: not a CSV file: {exc}") from exc
    header = [h.strip() for h in header]
    missing = [c for c in CSV_COLUMNS if c not in header]
    extra = [c for c in header if c not in CSV_COLUMNS]
    if missing or extra or len(header) != len(CSV_COLUMNS):
        raise DemoError(
            f"{source}: columns must be {','.join(CSV_COLUMNS)}"
            + (f"; missing {','.join(missing)}" if missing else "")
            + (f"; unexpected {','.join(extra)}" if extra else "")
        )
    col = {name: header.index(name) for name in CSV_COLUMNS}
    records: dict[tuple[str, str], dict[int, int]] = {}
    order: list[str] = []
    try:
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not cell.strip() for cell in row):
                continue
            if len(row) != len(CSV_COLUMNS):
                raise DemoError(f"{source}: line {line_no} has {len(row)} fields, expected {len(CSV_COLUMNS)}")
            label = row[col["strategy"]].strip()
            episode = row[col["episode"]].strip()
            if not label:
                raise DemoError(f"{source}: line {line_no} has an empty strategy")
            t = _integer(row[col["t"]], source, line_no, "t")
            state = _integer(row[col["state"]], source, line_no, "state")
            if not 0 <= state < mdp.n_states:
                raise DemoError(f"{source}: line {line_no}: state {state} outside the model's 0..{mdp.n_states - 1}")
            if t < 0:
                raise DemoError(f"{source}: line {line_no}: negative time step {t}")
            steps = records.setdefault((label, episode), {})
            if t in steps:
                raise DemoError(f"{source}: line {line_no}: step {t} of {label}/{episode} given twice")
            steps[t] = state
            if label not in order:
                order.append(label)
    except csv.Error as exc:
        raise DemoError(f"{source}: malformed CSV: {exc}") from exc
    if not records:
        raise DemoError(f"{source}: the demo file has a header but no rows")
    for (label, episode), steps in records.items():  # before allocating: the length is the rows' count
        if max(steps) != len(steps) - 1:
            raise DemoError(f"{source}: episode {label}/{episode} skips time steps (t must run 0, 1, 2, ...;"
                            f" it has {len(steps)} rows but reaches t = {max(steps)})")
    length = max(len(steps) for steps in records.values())
    trajectories = np.full((len(records), length), -1, dtype=np.int64)
    strategy = np.empty(len(records), dtype=np.int64)
    for i, ((label, _), steps) in enumerate(records.items()):
        trajectories[i, : len(steps)] = [steps[t] for t in range(len(steps))]
        strategy[i] = order.index(label)
    try:
        return DemoSet(trajectories, strategy, tuple(order), mdp.fingerprint, params={"source": source})
    except DemoError as exc:
        raise DemoError(f"{source}: {exc}") from exc


def format_demo_csv(demos: DemoSet) -> str:
    """The ``strategy,episode,t,state`` CSV of a demo set, which :func:`parse_demo_csv` reads back to the same set.

    One row per visited state, trajectories in their stored order, each with its index as
    its episode id, ``t`` from 0, ``\\n`` line ends. Importing what this writes and writing
    it again gives the same bytes.
    """
    for label in demos.labels:
        if not label or label != label.strip():
            raise DemoError(f"strategy label {label!r} cannot be written to CSV: import strips the spaces around"
                            " a label, so it would come back as another name")
    buffer = io.StringIO()
    plain = csv.writer(buffer, lineterminator="\n")
    # with "\n" line ends the writer would leave a lone "\r" unquoted, which the reader refuses
    quoted = csv.writer(buffer, lineterminator="\n", quoting=csv.QUOTE_NONNUMERIC)
    plain.writerow(CSV_COLUMNS)
    for episode, (label_index, length) in enumerate(zip(demos.strategy, demos.lengths(), strict=True)):
        label = demos.labels[int(label_index)]
        row = demos.trajectories[episode]
        writer = quoted if "\r" in label else plain
        writer.writerows((label, episode, t, int(row[t])) for t in range(int(length)))
    return buffer.getvalue()


def _integer(cell: str, source: str, line_no: int, what: str) -> int:
    try:
        return int(cell.strip())
    except ValueError:
        raise DemoError(f"{source}: line {line_no}: {what} must be an integer, got {cell.strip()!r}") from None
