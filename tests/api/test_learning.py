"""The Python API over a store: learn and match (eq. 2), with the empirical error of executing the mixture."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from irlx import api
from irlx.envs.gridworld import gridworld
from irlx.errors import FingerprintError, IrlxError, NotFoundError
from irlx.hull import closest_point
from irlx.library import Library
from irlx.planning import optimal_policy
from irlx.sampling import discounts, sample_mixture
from irlx.store import Store
from tests.helpers_learn import mu_arg, run_cli

ROLLOUTS, LENGTH = 3000, 200  # gamma^200 ~ 7e-10: truncation is negligible beside the sampling noise


@pytest.fixture
def learned(tmp_path: Path):
    store = Store.open(tmp_path / "store")
    mdp = gridworld(8, seed=2)
    store.save_model("g", mdp)
    rng = np.random.default_rng(0)
    vertices = np.array([optimal_policy(mdp, w / np.abs(w).sum()).mu for w in rng.uniform(-1, 1, size=(5, 5))])
    mus = list(rng.dirichlet(np.ones(5), size=2) @ vertices)
    outcome = api.learn(store, "g", mus=mus, max_iter=30)
    return store, mdp, mus, outcome


def test_learn_outcome_is_what_the_store_holds(learned) -> None:
    store, mdp, mus, outcome = learned
    library = store.load_library("g", mdp=mdp)
    assert len(library) == len(outcome.library) == len(outcome.added_ids)
    doc = json.loads(json.dumps(outcome.as_json()))
    assert doc["policies"] == len(library) and doc["epsilon"] == 0.1
    for report, mu in zip(outcome.strategies, mus, strict=True):
        point = closest_point(library.mu, mu)
        assert report.point.error == pytest.approx(point.error, abs=1e-9)
        assert report.key.name == api.mu_strategy_name(mu)


def test_match_exact_error_is_the_hull_distance(learned) -> None:
    store, _mdp, mus, _ = learned
    library, results = api.match(store, "g", mus=mus)
    for result, mu in zip(results, mus, strict=True):
        point = result.point
        np.testing.assert_allclose(point.mixture @ library.mu[point.policy_ids], point.mu, atol=1e-12)
        assert result.point.error == pytest.approx(np.linalg.norm(result.point.mu - mu), abs=1e-12)
        assert result.empirical_error is None


def independent_estimate(mdp, library, policy_ids, mixture) -> tuple[np.ndarray, float]:
    """A ROLLOUTS-episode estimate of the mixture's mu from its own stream, and its ``sqrt(E ||mu_hat - mu||^2)``."""
    trajectories, _ = sample_mixture(mdp, library.policies[np.asarray(policy_ids)], np.asarray(mixture), ROLLOUTS,
                                     LENGTH, np.random.default_rng(99))
    per_episode = np.einsum("t,itk->ik", discounts(mdp.gamma, LENGTH), mdp.features[trajectories])
    return per_episode.mean(axis=0), float(np.sqrt((per_episode.var(axis=0) / ROLLOUTS).sum()))


def test_match_rollouts_agree_with_the_exact_mu_within_sampling_noise(learned) -> None:
    store, mdp, mus, _ = learned
    library, results = api.match(store, "g", mus=mus, rollouts=ROLLOUTS, length=LENGTH, seed=7)
    for result, mu in zip(results, mus, strict=True):
        reference, standard_error = independent_estimate(mdp, library, result.point.policy_ids, result.point.mixture)
        assert np.linalg.norm(result.empirical_mu - result.point.mu) <= 5 * standard_error + 1e-8
        # against an estimate from another stream: two independent estimates differ by sqrt(2) standard errors
        assert np.linalg.norm(result.empirical_mu - reference) <= 5 * np.sqrt(2) * standard_error
        assert result.empirical_error == pytest.approx(np.linalg.norm(result.empirical_mu - mu), abs=1e-12)


def test_match_rollouts_through_the_cli(learned) -> None:
    store, mdp, mus, _ = learned
    exact = json.loads(run_cli(["match", "g", "--mu", mu_arg(mus[0]), "--json"], store.root).stdout)
    sampled = json.loads(run_cli(["match", "g", "--mu", mu_arg(mus[0]), "--rollouts", str(ROLLOUTS), "--length",
                                  str(LENGTH), "--json"], store.root).stdout)
    e, s = exact["strategies"][0], sampled["strategies"][0]
    assert e["empirical_error"] is None and s["error"] == pytest.approx(e["error"], abs=1e-12)
    reference, noise = independent_estimate(mdp, store.load_library("g"), s["policy_ids"], s["lambda"])
    assert abs(s["empirical_error"] - s["error"]) <= 5 * noise + 1e-8
    # the error of an estimate from another stream, within the noise of two independent estimates
    assert abs(s["empirical_error"] - np.linalg.norm(reference - np.asarray(mus[0]))) <= 5 * np.sqrt(2) * noise


def test_api_errors_are_irlx_errors(learned, tmp_path: Path) -> None:
    store, _mdp, mus, _ = learned
    with pytest.raises(NotFoundError):
        api.match(store, "g", mus=mus, library="other")
    with pytest.raises(NotFoundError):
        api.learn(store, "missing", mus=mus)
    with pytest.raises(IrlxError):
        api.learn(store, "g", mus=[[1.0, 2.0]])
    with pytest.raises(IrlxError):
        api.match(store, "g", mus=mus, rollouts=-1)
    with pytest.raises(IrlxError):
        api.learn(store, "g")
    with pytest.raises(IrlxError, match="orphan"):
        store.save_model("g", gridworld(8, seed=3), overwrite=True)
    # a library file of another model under g's name (copied from another store) is refused
    other = gridworld(8, seed=3)
    store.save_model("h", other)
    api.learn(store, "h", mus=mus)
    shutil.copyfile(store.library_path("h", "default"), store.library_path("g", "default"))
    with pytest.raises(FingerprintError):
        api.match(store, "g", mus=mus)
    with pytest.raises(FingerprintError):
        api.learn(store, "g", mus=mus)


def test_match_on_an_empty_library_is_refused(tmp_path: Path) -> None:
    store = Store.open(tmp_path / "store")
    mdp = gridworld(4, seed=0)
    store.save_model("g", mdp)
    store.save_library("g", Library.empty("default", mdp))
    with pytest.raises(IrlxError, match="no policy"):
        api.match(store, "g", mus=[np.ones(5)])
