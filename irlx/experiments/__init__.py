"""The paper's experiments as data (``experiments/*.toml``) and one runner for them all.

An experiment file declares the environment, the settings (the no-transfer baseline and
each epsilon), the repetitions and seed, the model, experts, demonstrations, learning and
evaluation; its ``[fast]`` table overrides any of these for the test suite. The runner
expands it into *units* (a repetition at a demonstration count) that share a model,
experts and demonstrations; each unit runs every setting (of every learner the file lists
in ``learners``) and logs one JSON record per (learner, setting, demonstrations,
repetition) to ``results/<experiment>/runs.jsonl``. Reports are
rendered from those records alone (:mod:`irlx.experiments.report`). See docs/experiments.md.
A file of ``kind = "clustering"`` (docs/clustering.md, "The experiment") is run by the same
runner: its unit's one run clusters the pooled demonstrations and learns both sets.

``settings`` reads and checks the file into typed settings, ``records`` holds the log and what
is still to do, ``runner`` logs units run by an executor (``run_unit(settings, unit)``, picklable
for workers, runs one unit of either kind), ``unit`` runs one unit of the paper's experiments,
``clustering`` one of the clustering experiment.
"""

from irlx.experiments.records import (
    Executor,
    Unit,
    experiments_under,
    pending,
    read_records,
    results_dir,
    run_id,
    todo,
    units,
)
from irlx.experiments.runner import run_experiment, run_unit
from irlx.experiments.settings import (
    HULL_PREFIX,
    NO_TRANSFER,
    RECORD_VERSION,
    ClusteringSettings,
    DemoSettings,
    EvaluationSettings,
    Experiment,
    ExperimentSettings,
    LearningSettings,
    load_experiment,
    parse_setting,
    setting_name,
    split_run,
)
from irlx.experiments.unit import (
    EXPERIMENT_SOURCE,
    UnitInputs,
    learn_setting,
    model_seed,
    seed_record,
    unit_inputs,
)

__all__ = [
    "EXPERIMENT_SOURCE",
    "HULL_PREFIX",
    "NO_TRANSFER",
    "RECORD_VERSION",
    "ClusteringSettings",
    "DemoSettings",
    "EvaluationSettings",
    "Executor",
    "Experiment",
    "ExperimentSettings",
    "LearningSettings",
    "Unit",
    "UnitInputs",
    "experiments_under",
    "learn_setting",
    "load_experiment",
    "model_seed",
    "parse_setting",
    "pending",
    "read_records",
    "results_dir",
    "run_experiment",
    "run_id",
    "run_unit",
    "seed_record",
    "setting_name",
    "split_run",
    "todo",
    "unit_inputs",
    "units",
]
