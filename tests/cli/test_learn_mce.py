"""``irlx learn --learner mce`` through the API (with and without the transfer, its soft epsilon-better tests at
``--epsilon``) and ``irlx match --learner mce`` over the library's soft policies: every figure recomputed from the
stored library, the stationary policy's occupancy by a dense solve, the rollouts by Monte-Carlo, two learners
interleaved keeping each other's soft policies, and bad input refused in one line, exit 2, the store unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import irlx.learners.soft as soft_module
from irlx import api
from irlx.cli import app
from irlx.hull import HullPoint
from irlx.learners.soft import sample_soft_mixture, soft_solutions, soft_stationary_policy
from irlx.library import Library, SoftStrategy, StrategyKey
from irlx.planning.soft import soft_solve
from irlx.store import Store
from irlx.transfer import LearnOutcome
from tests.conftest import dense_transitions, random_mdp

runner = CliRunner()


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    """A 6 x 6 grid world with two sets of three soft experts (T = 0.25), long demonstrations."""
    store = tmp_path / "store"
    for args in (["mdp", "create", "gridworld", "g", "--size", "6", "--seed", "2"],
                 *(["demo", "generate", "g", name, "--experts", "3", "--demos", "300", "--length", "150",
                    "--temperature", "0.25", "--seed", seed] for name, seed in (("d", "4"), ("d2", "5")))):
        result = runner.invoke(app, [*args, "--store", str(store)])
        assert result.exit_code == 0, result.output
    return store


def run_json(store: Path, *args: str) -> dict:
    result = runner.invoke(app, [*args, "--store", str(store), "--json"])
    assert result.exit_code == 0, (args, result.output, result.exception)
    return json.loads(result.stdout)


def expert_mus(store: Path, demos: str) -> dict[str, np.ndarray]:
    shown = run_json(store, "demo", "show", demos)
    return {s["name"]: np.array(s["mu"]) for s in shown["strategies"]}


def dense_mu(mdp, pi: np.ndarray) -> np.ndarray:
    """The exact feature expectation of the stochastic policy ``pi`` by one dense solve of its occupancy."""
    P_pi = np.einsum("sa,ast->st", pi, dense_transitions(mdp))
    d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.alpha)
    return mdp.features.T @ d


def check_closest(mus: np.ndarray, mu_expert: np.ndarray, row: dict) -> np.ndarray:
    """``row``'s mixture over ``mus`` (the stored soft policies): its mu, its L2 error, and optimality over the hull.

    The closest point ``p`` of a convex hull to ``mu_E`` is certified by ``(mu_E - p) . (mu_j - p) <= 0`` for
    every vertex ``mu_j`` (the first-order condition of the projection), checked here independently of the solver.
    """
    lam = np.array(row["lambda"])
    assert np.all(lam >= -1e-12) and abs(lam.sum() - 1.0) < 1e-9
    p = lam @ mus[row["policy_ids"]]
    np.testing.assert_allclose(row["mu"], p, atol=1e-10)
    assert row["error"] == pytest.approx(float(np.linalg.norm(mu_expert - p)), rel=1e-9, abs=1e-12)
    scale = float(np.abs(mus).max()) ** 2
    assert np.all((mus - p) @ (mu_expert - p) <= 1e-7 * scale), (mus - p) @ (mu_expert - p)
    return p


def test_learn_with_and_without_transfer_then_match_every_figure_recomputed_from_the_stored_library(
        grid: Path, tmp_path: Path) -> None:
    store = Store(grid)
    mdp = store.load_model("g")
    experts = {("d", k): v for k, v in expert_mus(grid, "d").items()} | {
        ("d2", k): v for k, v in expert_mus(grid, "d2").items()}

    cold = run_json(grid, "learn", "g", "d", "--learner", "mce", "--no-transfer", "--library", "cold")
    assert (cold["learner"], cold["transfer"], cold["epsilon"]) == ("mce", False, None)
    library = store.load_library("g", "cold", mdp=mdp)
    assert len(library) == 0 and len(library.soft) == 3 == cold["soft_policies"]
    for row in cold["strategies"]:  # each answer is its own fitted soft policy
        (i,) = row["policy_ids"]
        entry = library.soft[i]
        assert row["stored"] and row["start"] == "zero" and entry.key == StrategyKey("d", row["name"])
        np.testing.assert_allclose(soft_solve(mdp, entry.theta).mu, entry.mu, atol=1e-10)
        assert row["error"] == pytest.approx(float(np.linalg.norm(entry.mu - experts["d", row["name"]])))

    # with transfer: the first strategy is fitted from 0, then a second set at a large epsilon, where a fit that
    # cannot lead the library's best by epsilon is not run and the library's hull answers the strategy
    first = run_json(grid, "learn", "g", "d", "--learner", "mce", "--library", "warm")
    assert first["epsilon"] == 0.1 and first["strategies"][0]["start"] == "zero"
    second = run_json(grid, "learn", "g", "d2", "--learner", "mce", "--library", "warm", "--epsilon", "1.0")
    assert second["epsilon"] == 1.0
    stored = [row["stored"] for row in second["strategies"]]
    assert any(stored) and not all(stored), stored  # both outcomes occur on this model
    assert all(row["status"] == "discarded" and row["evaluations"] == 0
               for row in second["strategies"] if not row["stored"])
    library = store.load_library("g", "warm", mdp=mdp)
    assert len(library.soft) == 3 + sum(stored) == second["soft_policies"]
    mus = np.array([s.mu for s in library.soft])
    for row in second["strategies"]:
        check_closest(mus, experts["d2", row["name"]], row)

    # match: every strategy of both sets, stored or answered by the hull, over the stored soft policies
    target = tmp_path / "pi.npz"
    matched = run_json(grid, "match", "g", "d2", "--learner", "mce", "--library", "warm", "--rollouts", "1000",
                       "--length", "120", "--stationary", str(target))
    by_name = {row["name"]: row for row in second["strategies"]}
    with np.load(target) as policies:
        for row in matched["strategies"]:
            assert row["learner"] == "mce"
            p = check_closest(mus, experts["d2", row["name"]], row)
            assert row["error"] == pytest.approx(by_name[row["name"]]["error"], rel=1e-9, abs=1e-12)
            pi = policies[row["name"]]
            assert pi.shape == (mdp.n_states, mdp.n_actions) and np.allclose(pi.sum(axis=1), 1.0, atol=1e-12)
            np.testing.assert_allclose(dense_mu(mdp, pi), p, atol=1e-9)
            # 1000 episodes: the empirical mu is within a few tenths of the mixture's (the Monte-Carlo test below
            # checks the sampler itself)
            assert abs(row["empirical_error"] - row["error"]) < 0.5
            assert row["noise_floor"] is not None


def test_match_without_a_learner_takes_the_one_that_learned_each_strategy_soft_or_not(grid: Path) -> None:
    """A strategy whose last learning stored an MCE fit is matched over the soft policies, as ``--learner mce``
    would; the others by the learner that learned them; a library of soft policies alone for every strategy."""
    run_json(grid, "learn", "g", "d", "--learner", "mce", "--library", "soft")
    alone = run_json(grid, "match", "g", "d2", "--library", "soft")  # d2 never learned here: soft is all there is
    assert alone == run_json(grid, "match", "g", "d2", "--library", "soft", "--learner", "mce")
    assert {row["learner"] for row in alone["strategies"]} == {"mce"}

    run_json(grid, "learn", "g", "d", "--learner", "lpal", "--library", "mixed")
    run_json(grid, "learn", "g", "d2", "--learner", "mce", "--no-transfer", "--library", "mixed")  # every fit stored
    for demos, learner in (("d", "lpal"), ("d2", "mce")):
        by_default = run_json(grid, "match", "g", demos, "--library", "mixed")
        assert by_default == run_json(grid, "match", "g", demos, "--library", "mixed", "--learner", learner)
        assert {row["learner"] for row in by_default["strategies"]} == {learner}
    # relearning d2 by the projection makes it the projection's again
    run_json(grid, "learn", "g", "d2", "--library", "mixed", "--relearn")
    assert {row["learner"] for row in run_json(grid, "match", "g", "d2", "--library", "mixed")["strategies"]} == {
        "projection"}


def test_a_mixture_of_two_soft_policies_matched_by_mu_is_one_stationary_policy_with_its_mu(grid: Path,
                                                                                         tmp_path: Path) -> None:
    """A ``--mu`` halfway between two stored soft policies: matched exactly by the mixture of both, and its
    stationary policy (occupancy averaging) has that mu, where averaging the two policies' rows does not."""
    run_json(grid, "learn", "g", "d", "--learner", "mce", "--no-transfer")
    mdp = Store(grid).load_model("g")
    library = Store(grid).load_library("g", mdp=mdp)
    middle = 0.5 * (library.soft[0].mu + library.soft[2].mu)
    target = tmp_path / "pi.npz"
    (row,) = run_json(grid, "match", "g", "--mu", ",".join(map(repr, middle.tolist())), "--learner", "mce",
                      "--stationary", str(target))["strategies"]
    assert row["error"] < 1e-6
    weights = dict(zip(row["policy_ids"], row["lambda"], strict=True))
    assert weights.get(0, 0.0) == pytest.approx(0.5, abs=1e-4) and weights.get(2, 0.0) == pytest.approx(0.5, abs=1e-4)
    with np.load(target) as policies:
        pi = policies[row["name"]]
    np.testing.assert_allclose(dense_mu(mdp, pi), row["mu"], atol=1e-9)
    naive = 0.5 * (soft_solve(mdp, library.soft[0].theta).policy + soft_solve(mdp, library.soft[2].theta).policy)
    assert np.linalg.norm(dense_mu(mdp, naive) - middle) > 1e-3


def test_the_soft_mixture_sampler_and_the_stationary_policy_against_monte_carlo_and_a_dense_solve() -> None:
    """Each episode plays one soft policy drawn from lambda: the episodes' mean discounted feature sum is the
    mixture's mu (within 4.5 standard errors per feature), not a component's; occupancy averaging keeps that mu."""
    mdp = random_mdp(3, n_states=6, n_actions=3, n_features=3, gamma=0.8)
    thetas = [np.array([4.0, -3.0, 1.0]), np.array([-3.0, 4.0, -1.0])]
    entries = tuple(SoftStrategy(StrategyKey("s", f"s{i}"), soft_solve(mdp, t).mu, t, soft_solve(mdp, t).mu,
                                 soft_solve(mdp, t).entropy, 0.0, "matched", 0.0) for i, t in enumerate(thetas))
    library = Library.empty("lib", mdp).with_soft(entries)
    lam = np.array([0.3, 0.7])
    mixed = lam @ np.array([e.mu for e in entries])
    point = HullPoint(np.array([0, 1]), lam, mixed, 0.0)
    solutions = soft_solutions(mdp, library, point)
    n, length = 20000, 120  # gamma^120 = 2.5e-12 of the discounted mass is cut off
    trajectories = sample_soft_mixture(mdp, solutions, lam, n, length, np.random.default_rng(7))
    sums = np.einsum("t,etk->ek", mdp.gamma ** np.arange(length), mdp.features[trajectories])
    standard_error = sums.std(axis=0, ddof=1) / np.sqrt(n)
    assert np.all(np.abs(sums.mean(axis=0) - mixed) < 4.5 * standard_error)
    assert all(np.any(np.abs(sums.mean(axis=0) - e.mu) > 10 * standard_error) for e in entries)
    np.testing.assert_allclose(dense_mu(mdp, soft_stationary_policy(mdp, solutions, lam)), mixed, atol=1e-10)


@pytest.mark.parametrize("transfer", [True, False])
def test_a_learner_that_finishes_inside_another_keeps_its_soft_policies(grid: Path, transfer: bool,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Learner B (set d2) runs and saves during learner A's first fit (set d): both keep every soft policy."""
    store = Store.open(grid)
    real_fit = soft_module.fit
    inner: list[LearnOutcome] = []
    started: list[bool] = []

    def fit_during_a(*args, **kwargs):  # type: ignore[no-untyped-def]
        if not started:  # A's first fit: B learns (its own fits pass straight through) and saves first
            started.append(True)
            inner.append(api.learn(store, "g", demos="d2", learner="mce", transfer=transfer))
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(soft_module, "fit", fit_during_a)
    outer = api.learn(store, "g", demos="d", learner="mce", transfer=transfer)
    assert inner, "learner B never ran"
    mdp = store.load_model("g")
    library = store.load_library("g", mdp=mdp)
    keys = {s.key for s in library.soft}
    for outcome, source in ((inner[0], "d2"), (outer, "d")):
        added = {StrategyKey(source, r.key.name) for r in outcome.strategies if r.fit is not None and r.fit.stored}
        assert added and added <= keys
    assert len(library.soft) == sum(r.fit is not None and r.fit.stored for o in (inner[0], outer)
                                    for r in o.strategies)
    mus = np.array([s.mu for s in library.soft])
    for s in library.soft:
        np.testing.assert_allclose(soft_solve(mdp, s.theta).mu, s.mu, atol=1e-10)
    for r in outer.strategies:  # A's answers are over the merged library, B's policies included
        doc = r.as_json()
        if transfer:
            check_closest(mus, r.expert_mu, doc)
        else:  # a baseline's answer stays its own soft policy, renumbered
            assert doc["policy_ids"] == [next(i for i, s in enumerate(library.soft) if s.key == r.key)]


@pytest.mark.parametrize("args", [
    ["learn", "g", "d", "--theta-cap", "5"],
    ["learn", "g", "d", "--learner", "lpal", "--theta-cap", "5"],
    ["learn", "g", "d", "--learner", "mce", "--epsilon", "0.2", "--no-transfer"],
    ["learn", "g", "d", "--learner", "mce", "--theta-cap", "0"],
    ["learn", "g", "d", "--learner", "mce", "--epsilon", "0"],
    ["learn", "g", "d", "--learner", "mce", "--relearn"],
    ["learn", "g", "d", "--learner", "mce", "--step", "hull"],
    ["demo", "generate", "g", "t", "--temperature", "0"],
    ["demo", "generate", "g", "t", "--temperature", "-0.5"],
    ["match", "g", "d", "--learner", "mce", "--library", "empty"],
    ["match", "g", "d", "--learner", "lpal"],  # the default library holds soft policies alone
])
def test_bad_input_is_one_line_exit_2_and_the_store_unchanged(grid: Path, args: list[str]) -> None:
    run_json(grid, "learn", "g", "d2", "--learner", "mce")
    runner.invoke(app, ["learn", "g", "d", "--library", "empty", "--store", str(grid)])  # hard policies only
    before = {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()}
    result = runner.invoke(app, [*args, "--store", str(grid)])
    assert result.exit_code == 2, (result.output, result.exception)
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("irlx: error: ")
    assert {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()} == before


def test_learn_mce_rescales_demonstrations_of_one_hot_features_to_the_models_mass_and_says_so(tmp_path: Path) -> None:
    """One-hot features span the constant reward, and every episode of a model whose holes and goal absorb
    runs its whole length: the demonstrations' discounted mass is (1 - gamma^L) / (1 - gamma), so MCE's target is
    mu_E times 1 / (1 - gamma^L), said on stderr and in the JSON (the fits themselves are capped: cells no
    demonstration visited have mu_E 0, which no soft policy reaches)."""
    store, gamma, length = tmp_path / "store", 0.9, 40
    for args in (["mdp", "create", "gymnasium", "lake", "--env", "FrozenLake-v1", "--features", "onehot",
                  "--gamma", str(gamma)],
                 ["demo", "generate", "lake", "d", "--experts", "2", "--demos", "400", "--length", str(length),
                  "--temperature", "0.5", "--seed", "3"]):
        result = runner.invoke(app, [*args, "--store", str(store)])
        assert result.exit_code == 0, result.output
    options = ("--learner", "mce", "--no-transfer", "--max-iter", "5")
    result = runner.invoke(app, ["learn", "lake", "d", *options, "--store", str(store)])
    assert result.exit_code == 0, result.output
    assert f"rescaled by {1.0 / (1.0 - gamma ** length):.6g}" in result.stderr
    doc = run_json(store, "learn", "lake", "d", *options)
    mus = expert_mus(store, "d")
    for strategy in doc["strategies"]:
        scale = 1.0 / (1.0 - gamma ** length)
        assert strategy["target_scale"] == pytest.approx(scale, rel=1e-12)
        assert sum(mus[strategy["name"]]) * scale == pytest.approx(1.0 / (1.0 - gamma), rel=1e-12)
        # the fit's error is against the rescaled target, not mu_E as given
        error = np.linalg.norm(np.array(strategy["fit_mu"]) - scale * mus[strategy["name"]])
        assert strategy["fit_error"] == pytest.approx(error, rel=1e-9)


def test_match_with_rollouts_and_stationary_solves_each_stored_theta_once(grid: Path, tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """The strategies played mix the same stored soft policies, and --stationary needs them again: each theta is
    solved once a model, and the policies written are those of fresh solves."""
    run_json(grid, "learn", "g", "d", "--learner", "mce", "--library", "one", "--epsilon", "0.5")
    solved: list[bytes] = []
    original = soft_module.soft_solve
    soft_module._SOLUTIONS.clear()  # what other tests of this process solved on the same model

    def counting(mdp, theta, **options):
        solved.append(np.asarray(theta).tobytes())
        return original(mdp, theta, **options)

    monkeypatch.setattr(soft_module, "soft_solve", counting)
    target = tmp_path / "pi.npz"
    matched = run_json(grid, "match", "g", "d2", "--learner", "mce", "--library", "one", "--rollouts", "50",
                       "--stationary", str(target))
    used = {i for row in matched["strategies"] for i in row["policy_ids"]}
    assert len(solved) == len(set(solved)) == len(used) and len(matched["strategies"]) > len(used)
    store = Store(grid)
    mdp, library = store.load_model("g"), store.load_library("g", "one")
    with np.load(target) as policies:
        for row in matched["strategies"]:
            fresh = [original(mdp, library.soft[i].theta) for i in row["policy_ids"]]
            np.testing.assert_array_equal(policies[row["name"]],
                                          soft_stationary_policy(mdp, fresh, np.array(row["lambda"])))
