"""``irlx learn --learner mce``: the soft library kind (format 3), the fit from scratch and with the warm start,
checked against a dense soft value iteration and brute force over every deterministic policy of tiny MDPs,
and through the CLI with bad input refused in one line, exit 2, the store unchanged."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import irlx.store.codec as codec_module
import irlx.store.files as files_module
from irlx.cli import app
from irlx.errors import StoreError
from irlx.hull import closest_point
from irlx.learners.mce import dual as mce_dual
from irlx.learners.mce import fit
from irlx.learners.soft import best_start, learn_soft, start_duals
from irlx.library import Expert, Library, SoftStrategy, StrategyKey
from irlx.planning.soft import soft_solve
from irlx.store import Store
from tests.conftest import dense_transitions, random_mdp
from tests.learners.test_mce import dense_soft
from tests.learners_reference import all_mus

runner = CliRunner()


def _expert(name: str, mu: np.ndarray) -> Expert:
    return Expert(StrategyKey("demo", name), mu)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_from_scratch_the_stored_soft_policy_is_the_soft_experts(seed: int) -> None:
    """A soft expert's exact mu (dense soft value iteration): the stored theta, mu and entropy are its own."""
    mdp = random_mdp(seed, n_states=5, n_actions=3, n_features=3, gamma=0.8)
    truth = np.random.default_rng(seed).uniform(-2.0, 2.0, size=3)
    _, _, mu_expert, entropy = dense_soft(mdp, truth)
    outcome = learn_soft(mdp, [_expert("e", mu_expert)], Library.empty("lib", mdp), transfer=False)
    (stored,) = outcome.library.soft
    assert stored.status == "matched" and stored.error <= 1e-8 * np.sqrt(3)
    np.testing.assert_allclose(stored.theta, truth, atol=1e-5)
    assert stored.entropy == pytest.approx(entropy, abs=1e-6)
    assert len(outcome.library) == 0  # no deterministic policy is stored for a soft strategy
    assert outcome.strategies[0].start == "zero"


def test_with_transfer_a_strategy_starts_from_the_nearest_stored_theta() -> None:
    mdp = random_mdp(3, n_states=5, n_actions=3, n_features=3, gamma=0.8)
    first, second = np.array([1.5, -1.0, 0.5]), np.array([1.51, -0.99, 0.5])
    far = np.array([-2.0, 2.0, -1.0])
    experts = [_expert(name, soft_solve(mdp, theta).mu) for name, theta in (("a", first), ("z", far), ("b", second))]
    warm = learn_soft(mdp, experts, Library.empty("lib", mdp), transfer=True)
    cold = learn_soft(mdp, experts, Library.empty("lib", mdp), transfer=False)
    by_name = {r.strategy.key.name: r for r in warm.strategies}
    assert by_name["b"].start == "demo/a"  # a's mu is nearer b's than z's
    assert by_name["b"].evaluations < cold.strategies[2].evaluations
    for w, c in zip(warm.strategies, cold.strategies, strict=True):  # the same answers either way
        np.testing.assert_allclose(w.strategy.theta, c.strategy.theta, atol=1e-5)
    # learned again: the stored theta matches, one evaluation, and the record is replaced, not added
    again = learn_soft(mdp, experts[:1], warm.library, transfer=True)
    assert again.strategies[0].evaluations == 1 and len(again.library.soft) == 3


def test_the_start_duals_are_the_duals_a_dense_soft_solve_gives() -> None:
    """The free duals of the transfer's starts against a dense soft value iteration of each theta."""
    mdp = random_mdp(6, n_states=6, n_actions=3, n_features=3, gamma=0.85)
    thetas = [np.array([1.0, -0.5, 0.2]), np.array([-20.0, 15.0, 3.0])]
    library = learn_soft(mdp, [_expert(f"s{i}", dense_soft(mdp, t)[2]) for i, t in enumerate(thetas)],
                         Library.empty("lib", mdp), transfer=False).library
    mu_expert = dense_soft(mdp, np.array([0.3, 0.3, -2.0]))[2]
    expected = []
    for theta in [np.zeros(3)] + [s.theta for s in library.soft]:
        values = dense_soft(mdp, theta)[0]
        expected.append(float(mdp.alpha @ values) - float(theta @ mu_expert))
    np.testing.assert_allclose(start_duals(mdp, library, mu_expert), expected, rtol=1e-9, atol=1e-9)


def test_the_transfer_starts_from_the_lowest_dual_which_is_zero_past_a_large_theta_near_in_mu() -> None:
    """A capped fit stored (a large theta) whose mu is the nearest: its dual at another strategy is far above 0's,
    so that strategy's fit starts from 0; a strategy near a moderate stored theta starts from it."""
    mdp = random_mdp(4, n_states=4, n_actions=3, n_features=3, gamma=0.9)
    mus = all_mus(mdp)
    hard = mus[np.argmax(mus @ np.array([0.5, -0.3, 0.2]))]
    moderate = np.array([0.5, 0.8, -0.4])
    library = learn_soft(mdp, [_expert("hard", hard), _expert("soft", soft_solve(mdp, moderate).mu)],
                         Library.empty("lib", mdp), transfer=False, cap=20.0).library
    assert library.soft[0].status == "capped"
    uniform = soft_solve(mdp, np.zeros(3)).mu
    near_hard = 0.7 * hard + 0.3 * uniform  # nearer the capped fit's mu than the other's, yet 0 starts lower
    assert np.linalg.norm(near_hard - library.soft[0].mu) < np.linalg.norm(near_hard - library.soft[1].mu)
    cases = ((near_hard, "zero"), (0.9 * hard + 0.1 * uniform, "demo/hard"),
             (soft_solve(mdp, moderate * 1.05).mu, "demo/soft"))
    for mu_expert, label in cases:
        duals = [mce_dual(mdp, t, mu_expert)[0] for t in [np.zeros(3)] + [s.theta for s in library.soft]]
        theta, origin = best_start(mdp, library, mu_expert)
        assert origin == label and (theta is None) == (label == "zero")
        assert ["zero", "demo/hard", "demo/soft"][int(np.argmin(duals))] == label  # brute force: the lowest of three
    outcome = learn_soft(mdp, [_expert("next", near_hard)], library, transfer=True)
    assert outcome.strategies[0].start == "zero"


def test_progress_hears_each_fits_iterations_and_the_answers_are_unchanged() -> None:
    """learn_strategies(learner='mce', progress=...) (irlx learn's bar): iterations 1..n of each fit, n its count,
    each error the L2 feature error of a soft solve of the iterate; the same fits as without a listener."""
    from irlx.transfer import learn_strategies

    mdp = random_mdp(8, n_states=6, n_actions=3, n_features=3, gamma=0.85)
    experts = [_expert(f"e{i}", soft_solve(mdp, theta).mu)
               for i, theta in enumerate((np.array([1.0, -2.0, 0.5]), np.array([-1.5, 0.5, 2.0])))]
    heard: dict[str, list[tuple[int, float]]] = {}
    listened = learn_strategies(mdp, experts, Library.empty("lib", mdp), transfer=False, learner="mce", tol=1e-8,
                                max_iter=200, progress=lambda key, i, error: heard.setdefault(key.name, []).append(
                                    (i, error)))
    quiet = learn_strategies(mdp, experts, Library.empty("lib", mdp), transfer=False, learner="mce", tol=1e-8,
                             max_iter=200)
    for loud, plain in zip(listened.strategies, quiet.strategies, strict=True):
        calls = heard[loud.key.name]
        assert [i for i, _ in calls] == list(range(1, loud.fit.iterations + 1))
        assert calls[-1][1] == pytest.approx(loud.fit.strategy.error, rel=1e-6, abs=1e-12)
        assert all(np.isfinite(error) and error >= 0 for _, error in calls)
        np.testing.assert_array_equal(loud.fit.strategy.theta, plain.fit.strategy.theta)


def test_a_deterministic_experts_fit_stops_at_the_cap_pointing_at_a_weight_that_makes_it_optimal() -> None:
    mdp = random_mdp(4, n_states=4, n_actions=3, n_features=3, gamma=0.9)
    mus = all_mus(mdp)
    expert = mus[np.argmax(mus @ np.array([0.5, -0.3, 0.2]))]
    outcome = learn_soft(mdp, [_expert("hard", expert)], Library.empty("lib", mdp), transfer=False, cap=20.0)
    (stored,) = outcome.library.soft
    assert stored.status == "capped" and np.abs(stored.theta).max() == pytest.approx(20.0)
    direction = stored.theta / np.abs(stored.theta).sum()
    assert expert @ direction >= (mus @ direction).max() - 1e-9  # brute force: the expert is optimal for it
    # the soft bound: no deterministic policy beats the stored soft one at its weight by more than H / ||theta||_1
    assert (mus @ direction).max() - stored.mu @ direction <= stored.slack + 1e-12


def test_a_library_with_soft_strategies_is_format_3_round_trips_and_a_format_2_irlx_refuses_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    mdp = random_mdp(5, n_states=4, n_actions=3, n_features=3, gamma=0.8)
    store = Store.open(tmp_path / "store")
    store.save_model("m", mdp)
    store.save_library("m", Library.empty("plain", mdp))
    outcome = learn_soft(mdp, [_expert("e", soft_solve(mdp, np.array([1.0, 0.5, -1.0])).mu)],
                         Library.empty("soft", mdp))
    store.save_library("m", outcome.library)
    path = store.library_path("m", "soft")
    assert path.read_bytes().startswith(b"IRLX-STORE-FILE\nformat 3\n")
    assert store.library_path("m", "plain").read_bytes().startswith(b"IRLX-STORE-FILE\nformat 2\n")
    (loaded,) = store.load_library("m", "soft", mdp=mdp).soft
    (written,) = outcome.library.soft
    for name in ("theta", "mu", "expert_mu"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(written, name))
    assert (loaded.key, loaded.entropy, loaded.status) == (written.key, written.entropy, written.status)
    for module in (files_module, codec_module):  # an irlx that reads only format 2
        monkeypatch.setattr(module, "FORMAT_VERSION", 2)
    with pytest.raises(StoreError, match=r"written in irlx format 3, newer than this irlx reads \(2\)"):
        store.load_library("m", "soft")
    store.load_library("m", "plain")


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    store = tmp_path / "store"
    for args in (["mdp", "create", "gridworld", "g", "--size", "5", "--seed", "2"],
                 ["demo", "generate", "g", "d", "--experts", "2", "--demos", "300", "--length", "200",
                  "--temperature", "0.25", "--seed", "4"]):
        result = runner.invoke(app, [*args, "--store", str(store)])
        assert result.exit_code == 0, result.output
    return store


def test_learn_mce_through_the_cli_with_and_without_transfer(grid: Path) -> None:
    args = ["learn", "g", "d", "--learner", "mce", "--store", str(grid), "--json"]
    cold = runner.invoke(app, [*args, "--no-transfer"])
    assert cold.exit_code == 0, cold.output
    document = json.loads(cold.stdout)
    assert [s["start"] for s in document["strategies"]] == ["zero", "zero"]
    assert all(s["status"] == "matched" and s["kind"] == "soft" for s in document["strategies"])
    warm = json.loads(runner.invoke(app, args).stdout)
    # each stored soft policy already matches its strategy: the library answers it, no fit, nothing stored
    assert [(s["start"], s["stored"], s["evaluations"]) for s in warm["strategies"]] == [("library", False, 0)] * 2
    for w, c in zip(warm["strategies"], document["strategies"], strict=True):  # the hull is no farther than its own
        assert w["error"] <= c["error"] + 1e-12
    shown = json.loads(runner.invoke(app, ["library", "show", "g", "--json", "--store", str(grid)]).stdout)
    assert "soft strategies (mce)" in runner.invoke(app, ["library", "show", "g", "--store", str(grid)]).stdout
    assert len(shown["soft"]) == 2 and shown["policies"] == []
    mdp = Store(grid).load_model("g")
    for s in shown["soft"]:  # each soft strategy's mu is its theta's soft policy's, recomputed here
        np.testing.assert_allclose(soft_solve(mdp, np.array(s["theta"])).mu, s["mu"], atol=1e-9)
        # the experts were soft at T = 0.25 (||theta||_1 = 4): the fit's inverse temperature is near it
        assert 2.0 < s["inverse_temperature"] < 8.0


@pytest.mark.parametrize("extra", [["--learner", "mce", "--relearn"], ["--learner", "mce", "--step", "hull"],
                                   ["--learner", "mce", "--theta-cap", "0"], ["--theta-cap", "5"],
                                   ["--learner", "maxent"]])
def test_bad_mce_input_is_one_line_exit_2_and_changes_nothing(grid: Path, extra: list[str]) -> None:
    before = {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()}
    result = runner.invoke(app, ["learn", "g", "d", *extra, "--store", str(grid)])
    assert result.exit_code == 2, (result.output, result.exception)
    assert len(result.stderr.strip().splitlines()) == 1
    assert {p: p.read_bytes() for p in grid.rglob("*") if p.is_file()} == before


def test_match_mce_reports_each_stored_soft_policy_and_writes_it_as_one_stationary_policy(grid: Path,
                                                                                          tmp_path: Path) -> None:
    learned = runner.invoke(app, ["learn", "g", "d", "--learner", "mce", "--store", str(grid), "--json"])
    assert learned.exit_code == 0, learned.output
    errors = {s["name"]: s["error"] for s in json.loads(learned.stdout)["strategies"]}
    target = tmp_path / "soft.npz"
    matched = runner.invoke(app, ["match", "g", "d", "--learner", "mce", "--rollouts", "400", "--length", "150",
                                  "--stationary", str(target), "--store", str(grid), "--json"])
    assert matched.exit_code == 0, matched.output
    rows = json.loads(matched.stdout)["strategies"]
    assert {r["name"]: r["error"] for r in rows} == pytest.approx(errors)
    assert all(r["empirical_error"] is not None and r["empirical_error"] < 0.5 for r in rows)
    mdp = Store(grid).load_model("g")
    dense = dense_transitions(mdp)
    with np.load(target) as policies:
        for r in rows:  # the written policy's occupancy, by a dense solve, gives the stored mu
            pi = policies[r["name"]]
            np.testing.assert_allclose(pi.sum(axis=1), 1.0, atol=1e-12)
            P_pi = np.einsum("sa,ast->st", pi, dense)
            d = np.linalg.solve(np.eye(mdp.n_states) - mdp.gamma * P_pi.T, mdp.alpha)
            np.testing.assert_allclose(mdp.features.T @ d, r["mu"], atol=1e-9)
    runner.invoke(app, ["learn", "g", "d", "--library", "hard", "--store", str(grid)])
    unknown = runner.invoke(app, ["match", "g", "d", "--library", "hard", "--learner", "mce", "--store", str(grid)])
    assert unknown.exit_code == 2 and len(unknown.stderr.strip().splitlines()) == 1
    assert "no soft policy" in unknown.stderr


def _soft_library(mdp, thetas: list[np.ndarray]) -> Library:
    """A library holding the soft-optimal policy of each ``theta`` as a stored soft strategy."""
    entries = []
    for i, theta in enumerate(thetas):
        solution = soft_solve(mdp, theta)
        entries.append(SoftStrategy(StrategyKey("stored", f"s{i}"), solution.mu, theta, solution.mu,
                                    solution.entropy, 0.0, "matched", 0.0))
    return Library.empty("lib", mdp).with_soft(tuple(entries))


def test_with_epsilon_mce_skips_or_drops_a_fit_only_when_brute_force_finds_nothing_epsilon_better() -> None:
    """The soft tests wired into MCE's library use (learn_soft with an epsilon), against every deterministic policy.

    For each new expert (a soft expert of a random theta, or a mixture of the stored soft
    policies): at ``w_hat = normalise(mu_E - p)``, ``p`` the stored hull's closest point, a
    strategy answered without a fit has no policy epsilon-better than the stored best (brute
    force) and its hull error is below ``epsilon sqrt(k)``; one whose ``mu_E`` leads the stored
    best by less than ``epsilon - tol`` is not fitted, and its fit (run here) would not lead by
    epsilon either; a fit not stored is not epsilon-better itself; a stored fit is. Each occurs.
    """
    outcomes: dict[str, int] = {"ruled-out": 0, "predicted": 0, "discarded": 0, "stored": 0}
    for seed in range(4):
        mdp = random_mdp(10 + seed, n_states=4, n_actions=3, n_features=3, gamma=0.8)
        every = all_mus(mdp)
        rng = np.random.default_rng(seed)
        stored = [rng.uniform(-1.0, 1.0, size=3) * scale for scale in (1.0, 4.0, 12.0, 30.0)]
        library = _soft_library(mdp, stored)
        mus = np.array([s.mu for s in library.soft])
        targets = [soft_solve(mdp, rng.uniform(-1.0, 1.0, size=3) * rng.choice([1.0, 5.0, 20.0])).mu
                   for _ in range(6)]
        targets += [rng.dirichlet(np.ones(4)) @ mus + rng.normal(scale=0.05, size=3) for _ in range(3)]
        for epsilon in (0.02, 0.2, 1.0):
            for j, mu_expert in enumerate(targets):
                outcome = learn_soft(mdp, [_expert(f"e{j}", mu_expert)], library, transfer=True, epsilon=epsilon,
                                     tol=1e-6, cap=200.0, max_iter=200)
                (result,) = outcome.strategies
                point = closest_point(mus, mu_expert)
                error = mu_expert - point.mu
                if not np.any(np.abs(error) > 1e-6):
                    continue
                w_hat = error / np.abs(error).sum()
                init = int(np.argmax(mus @ w_hat))
                lead = (every @ w_hat).max() - mus[init] @ w_hat  # the best policy's lead over pi_init
                if result.strategy is None and result.counters.status == "discarded":
                    outcomes["predicted"] += 1  # mu_E's own lead is short of epsilon: the fit, run here, is too
                    assert result.counters.solves == 0 and len(outcome.library.soft) == len(library.soft)
                    assert w_hat @ (mu_expert - mus[init]) + 1e-6 < epsilon
                    fitted = fit(mdp, mu_expert, tol=1e-6, cap=200.0, max_iterations=200)
                    if fitted.status == "matched":
                        assert w_hat @ (fitted.solution.mu - mus[init]) < epsilon
                elif result.strategy is None:
                    outcomes["ruled-out"] += 1
                    assert result.counters.status == "ruled-out" and result.counters.solves == 0
                    assert lead < epsilon
                    assert np.linalg.norm(result.point.mu - point.mu) <= 1e-6
                    if mu_expert @ w_hat <= (every @ w_hat).max():  # mu_E is some policy's: the bound applies
                        assert np.linalg.norm(error) < epsilon * np.sqrt(3)
                elif not result.stored:
                    outcomes["discarded"] += 1
                    assert w_hat @ (result.strategy.mu - mus[init]) < epsilon
                    assert len(outcome.library.soft) == len(library.soft)
                else:
                    outcomes["stored"] += 1
                    assert w_hat @ (result.strategy.mu - mus[init]) >= epsilon
                    assert len(outcome.library.soft) == len(library.soft) + 1
                    # the answer is the grown hull's closest point, no worse than the stored hull's
                    assert result.point.error <= point.error + 1e-9
    assert all(count > 0 for count in outcomes.values()), outcomes


def test_learn_strategies_runs_mce_with_the_soft_tests_and_without_transfer() -> None:
    """learn_strategies(learner='mce'): without transfer one stored soft policy per strategy, each its own answer;
    with transfer a strategy that is a mixture of earlier ones is answered by the library with no solve."""
    from irlx.transfer import learn_strategies

    mdp = random_mdp(7, n_states=5, n_actions=3, n_features=3, gamma=0.8)
    thetas = [np.array([2.0, -1.0, 0.5]), np.array([-1.5, 2.0, 1.0]), np.array([0.5, 0.5, -2.5])]
    mus = [soft_solve(mdp, theta).mu for theta in thetas]
    experts = [_expert(f"e{i}", mu) for i, mu in enumerate(mus)] + [_expert("mix", 0.5 * mus[0] + 0.5 * mus[1])]
    cold = learn_strategies(mdp, experts, Library.empty("lib", mdp), transfer=False, learner="mce", tol=1e-8,
                            max_iter=200)
    assert len(cold.library.soft) == 4 and len(cold.library) == 0
    for i, report in enumerate(cold.strategies):
        assert report.learner == "mce" and report.point.policy_ids.tolist() == [i]
        assert report.counters.solves > 0 and report.counters.policies_added == 1
    for report, theta in zip(cold.strategies[:3], thetas, strict=False):
        np.testing.assert_allclose(cold.library.soft[report.point.policy_ids[0]].theta, theta, atol=1e-4)
    warm = learn_strategies(mdp, experts, Library.empty("lib", mdp), epsilon=1e-3, learner="mce", tol=1e-6,
                            max_iter=200)
    mix = warm.strategies[3]
    assert mix.counters.solves == 0 and mix.counters.policies_added == 0 and len(warm.library.soft) == 3
    assert mix.point.error <= 1e-6
    weight = dict(zip(mix.point.policy_ids.tolist(), mix.point.mixture.tolist(), strict=True))
    assert weight.get(0, 0.0) == pytest.approx(0.5, abs=1e-5) and weight.get(1, 0.0) == pytest.approx(0.5, abs=1e-5)
