"""``irlx demo cluster`` and ``irlx.api.cluster``: the JSON shape, the stored set, learnability, bad input."""

from __future__ import annotations

import json
import zlib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from irlx import api
from irlx.clustering import EMSettings
from irlx.clustering.partitions import adjusted_rand_index
from irlx.demos import DemoSet
from irlx.library import Library
from irlx.store import Store
from tests.conftest import random_mdp

runner = CliRunner()

CLUSTER_KEYS = {"name", "strategies", "assignment", "log_likelihood", "iterations"}
CLUSTER_STRATEGY_KEYS = {"name", "episodes", "weight"}


def invoke(*args: str, store: Path):
    from irlx.cli import app

    return runner.invoke(app, [*args, "--store", str(store)])


def ok(*args: str, store: Path):
    result = invoke(*args, store=store)
    assert result.exit_code == 0, (args, result.output, result.exception)
    return result


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture
def store(tmp_path: Path) -> Path:
    root = tmp_path / "store"
    ok("mdp", "create", "gridworld", "g", "--size", "8", "--features", "3", "--seed", "1", store=root)
    ok("demo", "generate", "g", "d", "--experts", "3", "--demos", "8", "--length", "30", "--seed", "2", store=root)
    return root


def test_cluster_prints_the_documented_json_and_stores_a_learnable_set(store: Path) -> None:
    document = json.loads(ok("demo", "cluster", "g", "d", "c", "--strategies", "3", "--json", store=store).stdout)
    assert set(document) >= CLUSTER_KEYS
    assert document["name"] == "c"
    assert all(set(s) >= CLUSTER_STRATEGY_KEYS for s in document["strategies"])
    labels = [s["name"] for s in document["strategies"]]
    assert labels == [f"cluster-{i}" for i in range(len(labels))]
    assert sum(s["episodes"] for s in document["strategies"]) == 24 == len(document["assignment"])
    assert sum(s["weight"] for s in document["strategies"]) == pytest.approx(1.0)
    assert document["assignment"][0] == "cluster-0"  # clusters are numbered by their first trajectory
    source, _ = Store.open(store).load_demos("d")
    clustered, mdp_name = Store.open(store).load_demos("c")
    assert mdp_name == "g"
    np.testing.assert_array_equal(clustered.trajectories, source.trajectories)
    assert [clustered.labels[i] for i in clustered.strategy] == document["assignment"]
    assert clustered.posterior is not None and clustered.posterior.shape == (24, len(labels))
    np.testing.assert_array_equal(np.argmax(clustered.posterior, axis=1), clustered.strategy)
    assert document["source_agreement"] == adjusted_rand_index(source.strategy, clustered.strategy)
    learned = json.loads(ok("learn", "g", "c", "--json", store=store).stdout)
    assert [s["name"] for s in learned["strategies"]] == labels
    library = json.loads(ok("library", "show", "g", "--json", store=store).stdout)
    assert len(library["policies"]) >= len(document["added_ids"]) > 0


def test_cluster_auto_prints_the_criterion_per_k(store: Path) -> None:
    result = ok("demo", "cluster", "g", "d", "c", "--strategies", "auto", "--max-strategies", "4", store=store)
    assert "BIC" in result.stdout and "chosen" in result.stdout
    document = json.loads(ok("demo", "cluster", "g", "d", "c2", "-k", "auto", "--max-strategies", "4", "--json",
                             store=store).stdout)
    assert sorted(document["criterion"]) == ["1", "2", "3", "4"]
    best = min(document["criterion"], key=lambda k: (document["criterion"][k], int(k)))
    assert int(best) >= len(document["strategies"])  # a chosen cluster no trajectory prefers is dropped


def test_the_source_labels_change_nothing(store: Path) -> None:
    target = Store.open(store)
    source, _ = target.load_demos("d")
    # the same trajectories, their labels renamed and permuted
    relabelled = DemoSet(source.trajectories, (source.strategy + 1) % 3, ("z", "y", "x"), source.fingerprint)
    target.save_demos("d2", relabelled, mdp_name="g")
    one = api.cluster(target, "g", "d", "c", strategies=3, library="one", settings=EMSettings.drawing_from(4))
    two = api.cluster(target, "g", "d2", "c2", strategies=3, library="two", settings=EMSettings.drawing_from(4))
    np.testing.assert_array_equal(one.demos.strategy, two.demos.strategy)
    np.testing.assert_array_equal(one.demos.posterior, two.demos.posterior)


@pytest.mark.parametrize("args, fragment", [
    (["g", "d", "c", "-k", "0"], "1..24"),
    (["g", "d", "c", "-k", "25"], "1..24"),
    (["g", "d", "c", "-k", "two"], "number or 'auto'"),
    (["g", "nosuch", "c", "-k", "2"], "no demo set 'nosuch'"),
    (["nosuch", "d", "c", "-k", "2"], "no model 'nosuch'"),
    (["g", "d", "d", "-k", "2"], "already exists"),
    (["g", "one", "c", "-k", "1"], "at least two trajectories"),
    (["g", "d", "c", "-k", "2", "--library", "bad/name"], "library"),
    (["g", "d", "c", "-k", "auto", "--max-strategies", "0"], "--max-strategies must be at least 1"),
])
def test_bad_input_exits_2_with_one_line_and_the_store_unchanged(store: Path, args: list[str], fragment: str) -> None:
    target = Store.open(store)
    source, _ = target.load_demos("d")
    target.save_demos("one", DemoSet(source.trajectories[:1], np.zeros(1, dtype=np.int64), ("a",),
                                     source.fingerprint), mdp_name="g")
    before = snapshot(store)
    result = invoke("demo", "cluster", *args, store=store)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], result.stderr
    assert snapshot(store) == before


def two_trajectories(tmp_path: Path) -> Path:
    """A store whose two trajectories both prefer one cluster of a K = 2 fit (one of them is a single state)."""
    root = tmp_path / "store"
    ok("mdp", "create", "gridworld", "g", "--size", "3", "--features", "2", store=root)
    csv = tmp_path / "two.csv"
    csv.write_text("strategy,episode,t,state\na,0,0,0\na,0,1,1\nb,0,0,2\n")
    ok("demo", "import", "g", "two", str(csv), store=root)
    return root


def test_clusters_that_no_trajectory_prefers_are_dropped_with_the_kept_weights_summing_to_one(tmp_path: Path) -> None:
    """Two trajectories, K = 2: a dropped cluster is said on stderr, and the kept shares are a distribution."""
    root = two_trajectories(tmp_path)
    result = invoke("demo", "cluster", "g", "two", "c", "--strategies", "2", "--json", store=root)
    assert result.exit_code == 0, result.output
    document = json.loads(result.stdout)
    strategies = document["strategies"]
    assert sum(s["episodes"] for s in strategies) == 2
    assert all(s["episodes"] >= 1 for s in strategies)
    assert sum(s["weight"] for s in strategies) == pytest.approx(1.0)
    assert document["fitted_strategies"] == 2
    if len(strategies) < 2:
        assert "dropped" in result.stderr


def test_auto_says_what_it_dropped_and_marks_the_k_it_fitted(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A BIC choice with a cluster no trajectory prefers: said on stderr as for a fixed K, its row marked."""
    from irlx.api import clustering as cluster_api
    from irlx.clustering import StrategyChoice, cluster_demonstrations

    root = two_trajectories(tmp_path)
    target = Store.open(root)
    mdp, (source, _) = target.load_model("g"), target.load_demos("two")
    library = target.load_or_empty_library("g", mdp, "default")
    one, two = (cluster_demonstrations(mdp, source.trajectories, library, strategies=k) for k in (1, 2))
    assert len(set(two.assignment)) == 1  # the case: one of the two clusters is no trajectory's most probable
    two = replace(two, log_likelihood=one.log_likelihood + 10.0)  # BIC's choice, whatever the fits' own numbers
    monkeypatch.setattr(cluster_api, "choose_strategies", lambda *args, **kwargs: StrategyChoice((one, two)))
    result = invoke("demo", "cluster", "g", "two", "c", "-k", "auto", "--max-strategies", "2", store=root)
    assert result.exit_code == 0, result.output
    assert "1 of the 2 clusters BIC chose was no trajectory's most probable and was dropped" in result.stderr
    rows = {line.split()[0]: line.split()[2:] for line in result.stdout.splitlines() if line[:1] in ("1", "2")}
    assert rows == {"1": [], "2": ["chosen;", "1", "dropped,", "1", "written"]}
    assert Store.open(root).load_demos("c")[0].labels == ("cluster-0",)


def test_the_written_log_likelihood_is_that_of_the_clusters_kept() -> None:
    """Dropping a cluster: the kept mixture's log-likelihood from the posterior equals the sum over its clusters."""
    from irlx.api.clustering import kept_log_likelihood
    from irlx.clustering import Clustering, ClusterModel

    rng = np.random.default_rng(0)
    likelihoods = rng.uniform(0.1, 1.0, size=(6, 3))
    likelihoods[:, 2] *= 0.01  # the third cluster is no trajectory's most probable
    shares = np.array([0.5, 0.3, 0.2])
    joint = likelihoods * shares
    posterior = joint / joint.sum(axis=1, keepdims=True)
    clusters = tuple(ClusterModel(float(p), 0, np.ones(2) / 2, 1.0, np.zeros(2)) for p in shares)
    fit = Clustering(posterior, clusters, float(np.log(joint.sum(axis=1)).sum()), (), 0, (),
                     Library.empty("x", random_mdp(0, n_states=3, n_actions=2, n_features=2)))
    kept = shares[:2] / shares[:2].sum()
    assert kept_log_likelihood(fit) == pytest.approx(float(np.log(likelihoods[:, :2] @ kept).sum()), rel=1e-12)
    assert kept_log_likelihood(replace(fit, posterior=posterior[:, :2] / posterior[:, :2].sum(1, keepdims=True),
                                       clusters=clusters[:2])) == fit.log_likelihood  # nothing dropped: unchanged


@pytest.mark.parametrize("args, fragment", [
    (["-k", "2", "--no-transfer", "--epsilon", "0.2"], "--epsilon"),
    (["-k", "2", "--max-strategies", "3"], "--max-strategies"),
])
def test_options_that_do_not_apply_are_refused(store: Path, args: list[str], fragment: str) -> None:
    before = snapshot(store)
    result = invoke("demo", "cluster", "g", "d", "c", *args, store=store)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0] and "give one" in lines[0], result.stderr
    assert snapshot(store) == before


def test_em_draws_from_the_seeds_own_em_stream(store: Path) -> None:
    """``--seed S`` seeds EM with S's ``em`` purpose stream, not the seed's root that other purposes spawn from."""
    from irlx.clustering import cluster_demonstrations

    document = json.loads(ok("demo", "cluster", "g", "d", "c", "--strategies", "3", "--library", "fresh", "--seed",
                             "7", "--json", store=store).stdout)
    target = Store.open(store)
    mdp, (source, _), (clustered, _) = target.load_model("g"), target.load_demos("d"), target.load_demos("c")
    em = np.random.SeedSequence(7, spawn_key=(zlib.crc32(b"em"),))  # the purpose's key (irlx.streams), by hand
    fit = cluster_demonstrations(mdp, source.trajectories, Library.empty("x", mdp), strategies=3, source="c",
                                 settings=EMSettings(seed=em))
    np.testing.assert_array_equal(clustered.strategy, fit.assignment)
    np.testing.assert_allclose(clustered.posterior, fit.posterior, rtol=1e-12, atol=1e-15)
    assert [s["beta"] for s in document["strategies"]] == [c.beta for c in fit.clusters]
    assert clustered.params["clustered"]["seed"] == 7


def test_a_set_of_single_states_is_refused_in_one_line(tmp_path: Path) -> None:
    """No trajectory makes a step: no likelihood to fit (a traceback before), exit 2, nothing written."""
    root = tmp_path / "store"
    ok("mdp", "create", "gridworld", "g", "--size", "3", "--features", "2", store=root)
    csv = tmp_path / "ones.csv"
    csv.write_text("strategy,episode,t,state\na,0,0,0\na,1,0,5\nb,0,0,7\n")
    before = snapshot(root)
    for k in ("2", "auto"):
        result = invoke("demo", "cluster", "g", str(csv), "c", "-k", k, store=root)
        lines = result.stderr.strip().splitlines()
        assert result.exit_code == 2 and len(lines) == 1 and "single state" in lines[0], result.output
    assert snapshot(root) == before


def test_seconds_are_the_whole_em_under_auto(store: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``seconds`` (and the summary's "in X s") is EM's time in all, every K's fits, not the chosen fit's alone."""
    from types import SimpleNamespace

    from irlx.api import clustering as cluster_api

    ticks = iter([100.0, 250.0])
    monkeypatch.setattr(cluster_api, "time", SimpleNamespace(perf_counter=lambda: next(ticks)))
    outcome = api.cluster(Store.open(store), "g", "d", "c", strategies="auto", max_strategies=3)
    assert outcome.clustering.seconds == 150.0 == outcome.as_json()["seconds"]
