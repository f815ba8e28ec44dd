"""Typed experiment settings: an experiment file (``experiments/*.toml``) read into frozen dataclasses.

Every table of the file is one dataclass whose field defaults are the only statement of
that default; ``[model]`` and ``[experts]`` are the environment's own
(:mod:`irlx.envs.registry`). A key no dataclass declares is refused, naming the key and
the file, as is a value of the wrong type; the ``[fast]`` table overrides any key (nested
tables merge) and is checked the same way. docs/experiments.md lists every key.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import tomllib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from irlx.clustering.em import DEFAULT_MAX_STRATEGIES, DEFAULT_RESTARTS
from irlx.envs.registry import Environment, GridModel, environment
from irlx.errors import IrlxError, UsageError, require_regular, unreadable
from irlx.transfer import DEFAULT_EPSILON

NO_TRANSFER = "no-transfer"
HULL_PREFIX = "hull:"

#: How a repetition's model seed is derived where the model has no seed of its own: 2, the keyed
#: ``irlx.streams.model_seed`` (1 was ``seed + repetition``, which two experiments' seeds could share).
MODEL_SEEDS = 2
#: What a record holds and how the learners compute its figures; part of every paper-kind config hash, so
#: records made under another version are stale and rerun. 4: the Lemma 1 searches' upper bounds are kept
#: across a run's weights (docs/algorithm.md), which changes the solves a transfer setting counts. 5: MCE
#: matches ``mu_E`` at the model's discounted mass (:func:`irlx.learners.mce.target`), its noise that target's.
RECORD_VERSION = 5


@dataclass(frozen=True)
class DemoSettings:
    counts: tuple[int, ...] = (100,)  # demonstrations per expert (and per test mixture): Fig. 3's x-axis
    length: int = 125  # steps (shots) per demonstration; mini-golf's expert selection plays as long


@dataclass(frozen=True)
class LearningSettings:
    max_iter: int = 50  # projection iterations per strategy
    tol: float = 1e-3  # match tolerance ||mu_E - mu_bar||_2


@dataclass(frozen=True)
class EvaluationSettings:
    rollouts: int = 100  # episodes of the learner's mixture for the empirical error
    rollout_length: int = 0  # steps per rollout; 0: demos.length
    test_mixtures: int = 0  # random (Dirichlet(1)) mixtures of the experts, learned by matching alone
    noise_draws: int = 20  # independent demonstration sets of each strategy behind its demo noise; 0: none
    rollout_noise_draws: int = 5  # independent rollout sets of each learned mixture behind its rollout noise
    goal_strategies: int = 15  # strategies whose goals (mini-golf: sinks per hole, Fig. 5) are counted
    store_library: bool = False  # keep the library's weights and mu in the record (Fig. 2's surface)

    def length(self, demos: DemoSettings) -> int:
        return self.rollout_length or demos.length


@dataclass(frozen=True)
class ExperimentSettings:
    """One experiment file, one preset of it: what a unit of runs needs, and nothing else."""

    name: str
    environment: str
    settings: tuple[str, ...]  # setting names: "no-transfer", "eps-0.1", "eps-0.1-hull"
    repetitions: int
    seed: int
    model: Any  # the environment's model settings
    experts: Any  # the environment's expert settings
    demos: DemoSettings = DemoSettings()
    learning: LearningSettings = LearningSettings()
    evaluation: EvaluationSettings = EvaluationSettings()
    preset: str = "full"
    source: str = ""
    base_dir: str = "."
    #: the input files read in, ``(path, text)``, for a worker that has none of them (see ``portable``)
    files: tuple[tuple[str, str], ...] = ()
    #: the file's ``learners`` list; empty when it has none: the projection alone, its records without a learner
    learners: tuple[str, ...] = ()
    #: the folder of the costly inputs kept between processes (:mod:`irlx.envs.cache`); "": none. Set by the runner
    cache: str = ""

    def runs(self) -> tuple[str, ...]:
        """The runs of a unit: each setting, or with ``learners`` each ``LEARNER:SETTING`` (see :func:`split_run`)."""
        if not self.learners:
            return self.settings
        return tuple(f"{learner}{LEARNER_SEPARATOR}{setting}" for learner in self.learners for setting in self.settings)

    @property
    def env(self) -> Environment:
        return environment(self.environment, self.source)

    def inputs(self) -> list[Path]:
        """The files the environment reads beyond these settings (a mini-golf field)."""
        return self.env.inputs(self.model, Path(self.base_dir))

    def input_text(self, path: Path) -> str:
        """An input file's text: the copy carried in (``portable``), else the file itself."""
        carried = dict(self.files)
        if str(path) in carried:
            return carried[str(path)]
        try:
            return path.read_bytes().decode("utf-8")  # no newline translation: hashes are of the file's bytes
        except (OSError, UnicodeDecodeError) as exc:
            raise IrlxError(f"{path}: cannot read an input file of {self.source}: {exc}") from None

    def portable(self) -> ExperimentSettings:
        """These settings with every input file read in, for a worker that has none of them (nor this machine's
        cache folder)."""
        return dataclasses.replace(self, files=tuple((str(p), self.input_text(p)) for p in self.inputs()), cache="")

    def config_hash(self) -> str:
        """A hash of what a run's record depends on: every setting but the lists of runs, and the input files.

        Adding a setting, a repetition or a demonstration count leaves the records already
        made valid; changing anything else (a seed, a size, max_iter, the field) makes them stale.
        """
        relevant = dataclasses.asdict(self)
        for key in ("settings", "repetitions", "source", "base_dir", "files", "learners", "cache"):
            relevant.pop(key)
        relevant["demos"].pop("counts")
        if not hasattr(self.model, "seed"):
            relevant["model_seeds"] = MODEL_SEEDS  # records of models seeded another way are stale
        relevant["record_version"] = RECORD_VERSION
        if relevant["experts"].get("temperature") == 0.0:  # deterministic experts hash as a file without the key
            relevant["experts"].pop("temperature")
        carried = dict(self.files)
        relevant["inputs"] = {
            path.name: hashlib.sha256(carried[str(path)].encode("utf-8") if str(path) in carried
                                      else path.read_bytes()).hexdigest() if str(path) in carried or path.exists()
            else None for path in self.inputs()}
        return hashlib.sha256(json.dumps(relevant, sort_keys=True, default=str).encode()).hexdigest()[:16]


TOP_KEYS = ("name", "environment", "settings", "repetitions", "seed")
REQUIRED_KEYS = (*TOP_KEYS, "model")
LEARNER_SEPARATOR = ":"


def split_run(run: str) -> tuple[str | None, str]:
    """``(learner, setting)`` of a unit's run: ``(None, setting)`` for a file without ``learners``."""
    learner, separator, setting = run.rpartition(LEARNER_SEPARATOR)
    return (learner if separator else None), setting
TABLES = {"demos": DemoSettings, "learning": LearningSettings, "evaluation": EvaluationSettings}


def setting_name(setting: str | float) -> str:
    """``no-transfer``, ``eps-0.1`` (Algorithm 1) or ``eps-0.1-hull`` (written ``"hull:0.1"``: the hull step)."""
    if setting == NO_TRANSFER:
        return NO_TRANSFER
    if isinstance(setting, str) and setting.startswith(HULL_PREFIX):
        return f"eps-{float(setting.removeprefix(HULL_PREFIX)):g}-hull"
    return f"eps-{float(setting):g}"


def parse_setting(name: str) -> tuple[bool, float, str]:
    """``(transfer, epsilon, step)`` of a setting name made by :func:`setting_name`."""
    if name == NO_TRANSFER:
        return False, float("nan"), "segment"
    step = "hull" if name.endswith("-hull") else "segment"
    return True, float(name.removeprefix("eps-").removesuffix("-hull")), step


def read_experiment_file(path: Path, *, fast: bool) -> dict[str, Any]:
    """An experiment file's TOML; one line for a file unreadable, not TOML, or without the ``[fast]`` --fast needs."""
    require_regular(path, "an experiment file")
    try:
        config = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise unreadable(exc, path, "an experiment file") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{path}: not valid TOML: {exc}") from None
    if fast and "fast" not in config:  # else --fast would run the whole experiment, labelled fast
        raise UsageError(f"{path}: no [fast] table, which {{fast=True}} would use", parameter="fast")
    return config


def load_experiment(path: str | Path, *, fast: bool = False) -> Experiment:
    """Read an experiment file; ``fast`` applies its ``[fast]`` overrides. Both presets are checked either way.

    A file that names a ``kind`` is that kind's (``clustering``: :class:`ClusteringSettings`); the paper's name none.
    """
    path = Path(path)
    config = read_experiment_file(path, fast=fast)
    overrides = config.pop("fast", {})
    clustering = "kind" in config  # a kind of its own (docs/clustering.md, "The experiment")
    for key in CLUSTERING_REQUIRED_KEYS if clustering else REQUIRED_KEYS:
        if key not in config:  # the full experiment is complete on its own; [fast] only overrides
            raise UsageError(f"{path}: missing required key {key!r}")
    if not isinstance(overrides, dict):
        raise UsageError(f"{path}: [fast] must be a table of overrides, got {overrides!r}")
    parse = _parse_clustering if clustering else _parse
    full = parse(config, path, "full")
    quick = parse(_merge(config, overrides), path, "fast")
    return quick if fast else full


def _parse(config: dict[str, Any], path: Path, preset: str) -> ExperimentSettings:
    where = f"{path}" + (" [fast]" if preset == "fast" else "")
    unknown = sorted(set(config) - set(TOP_KEYS) - {"learners", "model", "experts", *TABLES})
    if unknown:
        raise UsageError(f"{where}: unknown key {unknown[0]!r}")
    top = {key: _typed(config[key], hint, f"{key}", where)
           for key, hint in (("name", str), ("environment", str), ("repetitions", int), ("seed", int))}
    env = environment(top["environment"], where)
    _check_top(top, where)
    tables = {"model": env.model_settings, "experts": env.expert_settings, **TABLES}
    parsed = {table: _table(cls, config.get(table, {}), table, where) for table, cls in tables.items()}
    demos, evaluation = parsed["demos"], parsed["evaluation"]
    if not demos.counts or any(m < 1 for m in demos.counts) or len(set(demos.counts)) != len(demos.counts):
        raise UsageError(f"{where}: demos.counts must be a non-empty list of distinct positive integers, got"
                         f" {list(demos.counts)!r}")
    if demos.length < 1 or evaluation.rollout_length < 0 or parsed["learning"].max_iter < 1:
        raise UsageError(f"{where}: demos.length and learning.max_iter must be positive, rollout_length >= 0")
    if min(evaluation.rollouts, evaluation.test_mixtures, evaluation.noise_draws, evaluation.rollout_noise_draws,
           evaluation.goal_strategies) < 0:
        raise UsageError(f"{where}: evaluation counts must be non-negative")
    if parsed["learning"].tol < 0:
        raise UsageError(f"{where}: learning.tol must be non-negative, got {parsed['learning'].tol!r}")
    env.check(parsed["model"], parsed["experts"], path.parent, where)
    settings = _settings(config["settings"], where)
    return ExperimentSettings(name=top["name"], environment=top["environment"], settings=settings,
                              repetitions=top["repetitions"], seed=top["seed"], **parsed, preset=preset,
                              source=str(path), base_dir=str(path.parent),
                              learners=_learners(config["learners"], settings, evaluation, where)
                              if "learners" in config else ())


def _check_top(top: dict[str, Any], where: str) -> None:
    """The top keys every experiment file has: a plain folder name, repetitions and a seed."""
    if not top["name"] or "/" in top["name"] or top["name"].startswith("."):
        raise UsageError(f"{where}: name must be a plain folder name, got {top['name']!r}")
    if top["repetitions"] < 1:
        raise UsageError(f"{where}: repetitions must be a positive integer, got {top['repetitions']!r}")
    if top["seed"] < 0:
        raise UsageError(f"{where}: seed must be a non-negative integer, got {top['seed']!r}")


def _settings(values: Any, where: str) -> tuple[str, ...]:
    if not isinstance(values, list) or not values:
        raise UsageError(f"{where}: settings must be a non-empty list of {NO_TRANSFER!r} and epsilons, got {values!r}")
    for setting in values:
        if not _valid_setting(setting):
            raise UsageError(f"{where}: a setting is {NO_TRANSFER!r}, a positive finite epsilon, or {HULL_PREFIX!r}"
                             f" and one (the hull step), got {setting!r}")
    names = tuple(setting_name(s) for s in values)
    if len(set(names)) != len(names):
        raise UsageError(f"{where}: a setting appears more than once in {values!r}")
    return names


def _learners(values: Any, settings: tuple[str, ...], evaluation: EvaluationSettings, where: str) -> tuple[str, ...]:
    """The ``learners`` list: known, distinct, each able to run every setting (the hull step is the projection's).

    ``mce`` (maximum causal entropy IRL, whose answers are soft policies) has no hull step and
    no rollouts here: its errors are exact, so a file listing it sets ``evaluation.rollouts = 0``.
    """
    from irlx.learners import LEARNER_NAMES, learner_for
    from irlx.transfer import MCE

    known = (*LEARNER_NAMES, MCE)
    if not isinstance(values, list) or not values or not all(isinstance(v, str) for v in values):
        raise UsageError(f"{where}: learners must be a non-empty list of {', '.join(map(repr, known))},"
                         f" got {values!r}")
    for name in values:
        if name not in known:
            raise UsageError(f"{where}: unknown learner {name!r} in learners: give {', '.join(known)}")
    if len(set(values)) != len(values):
        raise UsageError(f"{where}: a learner appears more than once in {values!r}")
    for name in values:
        hull = next((s for s in settings if parse_setting(s)[2] == "hull"), None)
        if hull is not None and (name == MCE or "step" not in learner_for(name).options):
            raise UsageError(f"{where}: setting {hull!r} is the projection's hull step, which learner {name!r}"
                             " has not")
    if MCE in values and evaluation.rollouts:
        raise UsageError(f"{where}: learner 'mce' is evaluated exactly, without rollouts: set evaluation.rollouts"
                         f" = 0 (got {evaluation.rollouts})")
    return tuple(values)


def _valid_setting(setting: Any) -> bool:
    if setting == NO_TRANSFER:
        return True
    if isinstance(setting, str) and setting.startswith(HULL_PREFIX):
        try:
            return _positive_finite(float(setting.removeprefix(HULL_PREFIX)))
        except ValueError:
            return False
    return isinstance(setting, (int, float)) and not isinstance(setting, bool) and _positive_finite(setting)


def _positive_finite(epsilon: float) -> bool:
    """An epsilon a run can use and its record can carry (JSON has no infinity)."""
    return math.isfinite(epsilon) and epsilon > 0


def _table(cls: type, values: Any, table: str, where: str) -> Any:
    """``cls`` from a TOML table: unknown keys and wrong types refused, naming ``table.key`` and the file."""
    if not isinstance(values, dict):
        raise UsageError(f"{where}: [{table}] must be a table, got {values!r}")
    hints = typing.get_type_hints(cls)
    unknown = sorted(set(values) - set(hints))
    if unknown:
        raise UsageError(f"{where}: unknown key {table}.{unknown[0]} (known: {', '.join(hints)})")
    return cls(**{key: _typed(value, hints[key], f"{table}.{key}", where) for key, value in values.items()})


def _typed(value: Any, hint: Any, key: str, where: str) -> Any:
    """``value`` as the field type ``hint`` (int, float, bool, str or tuple[int, ...]), or one clear error."""
    origin = typing.get_origin(hint)
    if origin is tuple:
        if isinstance(value, list):
            return tuple(_typed(v, typing.get_args(hint)[0], key, where) for v in value)
    elif origin in (typing.Union, types.UnionType):
        for option in typing.get_args(hint):
            try:
                return _typed(value, option, key, where)
            except UsageError:
                continue
    elif hint is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):  # TOML's nan and inf: no setting means either
            raise UsageError(f"{where}: {key} must be a finite number, got {value!r}")
        return float(value)
    elif ((hint is int and not isinstance(value, bool)) or hint in (bool, str)) and isinstance(value, hint):
        return value
    kind = "a list of integers" if origin is tuple else KINDS.get(hint, str(hint))
    raise UsageError(f"{where}: {key} must be {kind}, got {value!r}")


KINDS = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}


def _merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    merged = copy.deepcopy(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


# ---- the clustering experiment (docs/clustering.md, "The experiment") --------------------------------------------
CLUSTERING_KIND = "clustering"
#: The one run of a clustering unit: EM on the pooled demonstrations, then both sets learned.
CLUSTERING_RUN = "em"
#: Which random draws a clustering record was made with: 4, the purpose streams of :mod:`irlx.streams` with EM's
#: starts, restarts and moves keyed by name and place and each repetition's model seed keyed too (3: the model of
#: seed + r; 2: the purpose streams with EM's spawned children; docs/clustering.md).
CLUSTERING_STREAMS = 4


@dataclass(frozen=True)
class ClusteringTable:
    """The ``[clustering]`` table: EM's choices, each default that of the module that owns it."""

    strategies: int | str = "auto"  # a number of clusters, or "auto": BIC over 1..max_strategies
    restarts: int = DEFAULT_RESTARTS  # EM restarts per K (irlx.clustering.em)
    epsilon: float = DEFAULT_EPSILON  # of the epsilon-better search, in EM and in both learners (irlx.transfer)
    max_strategies: int = DEFAULT_MAX_STRATEGIES  # the largest K "auto" tries (irlx.clustering.em)


@dataclass(frozen=True)
class ClusteringSettings:
    """A clustering experiment file (``kind = "clustering"``), one preset of it: feature experts of a grid world
    pooled without labels, clustered, then learned (:mod:`irlx.experiments.clustering`)."""

    name: str
    repetitions: int
    seed: int
    model: GridModel
    demos: DemoSettings = DemoSettings()
    clustering: ClusteringTable = ClusteringTable()
    preset: str = "full"
    source: str = ""
    kind: ClassVar[str] = CLUSTERING_KIND

    def runs(self) -> tuple[str, ...]:
        return (CLUSTERING_RUN,)

    def portable(self) -> ClusteringSettings:
        """These settings for a worker: they read no file."""
        return self

    def config(self) -> str:
        """What a record depends on, as JSON: every setting but the repetitions and the demonstration counts,
        and the version of the random draws (records of other settings, or of other draws, are stale)."""
        relevant = dataclasses.asdict(self)
        for key in ("repetitions", "source", "demos"):
            relevant.pop(key)
        relevant.update(kind=self.kind, length=self.demos.length, streams=CLUSTERING_STREAMS)
        return json.dumps(relevant, sort_keys=True)

    def config_hash(self) -> str:
        return hashlib.sha256(self.config().encode()).hexdigest()[:16]


#: An experiment file's settings, of either kind; :func:`load_experiment` reads both.
Experiment = ExperimentSettings | ClusteringSettings

CLUSTERING_TOP_KEYS = ("name", "kind", "repetitions", "seed")
CLUSTERING_REQUIRED_KEYS = ("name", "repetitions", "seed", "model", "demos")
CLUSTERING_TABLES = {"model": GridModel, "demos": DemoSettings, "clustering": ClusteringTable}


def _parse_clustering(config: dict[str, Any], path: Path, preset: str) -> ClusteringSettings:
    where = f"{path}" + (" [fast]" if preset == "fast" else "")
    unknown = sorted(set(config) - set(CLUSTERING_TOP_KEYS) - set(CLUSTERING_TABLES))
    if unknown:
        raise UsageError(f"{where}: unknown key {unknown[0]!r}")
    top = {key: _typed(config[key], hint, key, where)
           for key, hint in (("name", str), ("kind", str), ("repetitions", int), ("seed", int))}
    if top["kind"] != CLUSTERING_KIND:
        raise UsageError(f"{where}: kind must be {CLUSTERING_KIND!r} (the paper's experiments name none), got"
                         f" {top['kind']!r}")
    _check_top(top, where)
    cluster = config.get("clustering", {})
    strategies = cluster.get("strategies", "auto") if isinstance(cluster, dict) else "auto"
    if strategies != "auto" and (isinstance(strategies, bool) or not isinstance(strategies, int) or strategies < 1):
        raise UsageError(f"{where}: clustering.strategies must be a positive integer or 'auto', got {strategies!r}")
    parsed = {table: _table(cls, config.get(table, {}), table, where) for table, cls in CLUSTERING_TABLES.items()}
    model, demos, em = parsed["model"], parsed["demos"], parsed["clustering"]
    problems = [
        (min(model.size, model.features) >= 1, "model.size and model.features must be positive"),
        (0 <= model.success <= 1 and 0 < model.gamma < 1, "model.success must lie in [0, 1] and model.gamma in (0, 1)"),
        (bool(demos.counts) and min(demos.counts) >= 1 and len(set(demos.counts)) == len(demos.counts),
         f"demos.counts must be a non-empty list of distinct positive integers, got {list(demos.counts)!r}"),
        (demos.length >= 1, "demos.length must be positive"),
        (min(em.restarts, em.max_strategies) >= 1,
         "clustering.restarts and clustering.max_strategies must be positive"),
        (em.epsilon > 0, "clustering.epsilon must be positive and finite"),
    ]
    for holds, message in problems:
        if not holds:
            raise UsageError(f"{where}: {message}")
    return ClusteringSettings(name=top["name"], repetitions=top["repetitions"], seed=top["seed"], **parsed,
                              preset=preset, source=str(path))
