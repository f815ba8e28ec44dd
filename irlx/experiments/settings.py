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
from typing import Any

from irlx.envs.registry import Environment, environment
from irlx.errors import IrlxError, UsageError, require_regular, unreadable

NO_TRANSFER = "no-transfer"
HULL_PREFIX = "hull:"

#: How a repetition's model seed is derived where the model has no seed of its own: 2, the keyed
#: ``irlx.streams.model_seed`` (1 was ``seed + repetition``, which two experiments' seeds could share).
MODEL_SEEDS = 2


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
        """These settings with every input file read in, for a worker that has none of them."""
        return dataclasses.replace(self, files=tuple((str(p), self.input_text(p)) for p in self.inputs()))

    def config_hash(self) -> str:
        """A hash of what a run's record depends on: every setting but the lists of runs, and the input files.

        Adding a setting, a repetition or a demonstration count leaves the records already
        made valid; changing anything else (a seed, a size, max_iter, the field) makes them stale.
        """
        relevant = dataclasses.asdict(self)
        for key in ("settings", "repetitions", "source", "base_dir", "files", "learners"):
            relevant.pop(key)
        relevant["demos"].pop("counts")
        if not hasattr(self.model, "seed"):
            relevant["model_seeds"] = MODEL_SEEDS  # records of models seeded the earlier way are stale
        if relevant["experts"].get("temperature") == 0.0:  # deterministic experts, as before the key existed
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
        raise UsageError(f"{path}: no [fast] table, which --fast would use")
    return config


def load_experiment(path: str | Path, *, fast: bool = False) -> ExperimentSettings:
    """Read an experiment file; ``fast`` applies its ``[fast]`` overrides. Both presets are checked either way."""
    path = Path(path)
    config = read_experiment_file(path, fast=fast)
    overrides = config.pop("fast", {})
    for key in REQUIRED_KEYS:  # the full experiment is complete on its own; [fast] only overrides
        if key not in config:
            raise UsageError(f"{path}: missing required key {key!r}")
    if not isinstance(overrides, dict):
        raise UsageError(f"{path}: [fast] must be a table of overrides, got {overrides!r}")
    full = _parse(config, path, "full")
    quick = _parse(_merge(config, overrides), path, "fast")
    return quick if fast else full


def _parse(config: dict[str, Any], path: Path, preset: str) -> ExperimentSettings:
    where = f"{path}" + (" [fast]" if preset == "fast" else "")
    unknown = sorted(set(config) - set(TOP_KEYS) - {"learners", "model", "experts", *TABLES})
    if unknown:
        raise UsageError(f"{where}: unknown key {unknown[0]!r}")
    top = {key: _typed(config[key], hint, f"{key}", where)
           for key, hint in (("name", str), ("environment", str), ("repetitions", int), ("seed", int))}
    env = environment(top["environment"], where)
    if not top["name"] or "/" in top["name"] or top["name"].startswith("."):
        raise UsageError(f"{where}: name must be a plain folder name, got {top['name']!r}")
    if top["repetitions"] < 1:
        raise UsageError(f"{where}: repetitions must be a positive integer, got {top['repetitions']!r}")
    if top["seed"] < 0:
        raise UsageError(f"{where}: seed must be a non-negative integer, got {top['seed']!r}")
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
