"""``--mu-tol``: a gamma near 1 is named at create time, and the commands that solve can loosen the tolerance.

The reference is a dense solve of the occupancy system refined with residuals in extended
precision (``np.longdouble``), which shares nothing with the certified routes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from irlx.cli import app
from irlx.envs.gridworld import gridworld
from irlx.planning import MU_TOL, evaluate, mu_rounding_floor, resolve_mu_tol
from irlx.planning.certified import union_pattern
from irlx.store import Store
from tests.conftest import dense_policy_matrix, random_mdp

runner = CliRunner()
NEAR_ONE = 0.99999  # double precision certifies mu to about 5e-10 here, above MU_TOL = 1e-10


def invoke(store: Path, *args: str, env: dict[str, str] | None = None):
    return runner.invoke(app, [*args, "--store", str(store)], env=env)


def exact_mu(mdp, policy: np.ndarray) -> np.ndarray:
    """mu by a dense solve in double, refined with residuals in extended precision (classic mixed refinement)."""
    A = np.eye(mdp.n_states) - mdp.gamma * dense_policy_matrix(mdp, policy).T
    wide = A.astype(np.longdouble)
    d = np.linalg.solve(A, mdp.alpha).astype(np.longdouble)
    for _ in range(5):
        residual = mdp.alpha.astype(np.longdouble) - wide @ d
        d = d + np.linalg.solve(A, residual.astype(np.float64))
    return np.asarray(mdp.features.T.astype(np.longdouble) @ d, dtype=np.float64)


def test_create_names_the_limit_and_the_suggested_tolerance_certifies(tmp_path: Path) -> None:
    created = invoke(tmp_path, "mdp", "create", "gridworld", "g", "--size", "6", "--features", "3",
                     "--gamma", str(NEAR_ONE))
    assert created.exit_code == 0, created.output
    warning = created.stderr.strip().splitlines()
    assert len(warning) == 1 and "--mu-tol 1e-8" in warning[0] and "0.99999" in warning[0], created.stderr
    limit = float(warning[0].split("holds up to gamma about ")[1].split(")")[0])
    assert 0.999 < limit < NEAR_ONE
    assert mu_rounding_floor(gridworld(6, n_features=3, gamma=limit)) == pytest.approx(0.5 * MU_TOL, rel=0.05)
    refused = invoke(tmp_path, "solve", "g", "-w", "1,0,0")
    lines = refused.stderr.strip().splitlines()
    assert refused.exit_code == 2 and len(lines) == 1 and "--mu-tol 1e-8" in lines[0], refused.stderr
    for args, env in ((["--mu-tol", "1e-8"], None), ([], {"IRLX_MU_TOL": "1e-8"})):
        solved = invoke(tmp_path, "solve", "g", "-w", "1,0,0", "--json", *args, env=env)
        assert solved.exit_code == 0, solved.output
        document = json.loads(solved.stdout)
        assert document["mu_bound"] <= 1e-8
        mu = np.asarray(document["mu"])
        reference = exact_mu(Store.open(tmp_path).load_model("g"), np.asarray(document["policy"]))
        assert np.abs(mu - reference).sum() <= 1e-8 * np.abs(reference).sum()


def test_the_tolerance_reaches_every_learner_and_the_generated_experts(tmp_path: Path) -> None:
    # each command's --mu-tol is passed to its solves as an argument: at this gamma any solve left at MU_TOL fails
    assert invoke(tmp_path, "mdp", "create", "gridworld", "g", "--size", "6", "--features", "3",
                  "--gamma", str(NEAR_ONE)).exit_code == 0
    assert invoke(tmp_path, "demo", "generate", "g", "d", "--experts", "2", "--demos", "5").exit_code == 2
    generated = invoke(tmp_path, "demo", "generate", "g", "d", "--experts", "2", "--demos", "5", "--mu-tol", "1e-8")
    assert generated.exit_code == 0, generated.output
    for learner, extra in (("projection", []), ("projection", ["--no-transfer"]), ("mwal", []), ("lpal", [])):
        args = ["learn", "g", "d", "--learner", learner, "--library", f"{learner}{len(extra)}", *extra]
        refused = invoke(tmp_path, *args)
        assert refused.exit_code == 2 and "--mu-tol 1e-8" in refused.stderr, (learner, refused.output)
        learned = invoke(tmp_path, *args, "--mu-tol", "1e-8", "--json")
        assert learned.exit_code == 0, (learner, learned.output)
        assert 0.0 < json.loads(learned.stdout)["mu_bound"] <= 1e-8


def test_a_usual_gamma_creates_without_a_word_and_bad_tolerances_are_refused(tmp_path: Path) -> None:
    created = invoke(tmp_path, "mdp", "create", "gridworld", "g", "--size", "6", "--features", "3")
    assert created.exit_code == 0 and created.stderr == "", created.stderr
    for value in ("0", "1", "nan", "-1e-8"):
        refused = invoke(tmp_path, "solve", "g", "-w", "1,0,0", "--mu-tol", value)
        assert refused.exit_code == 2 and "--mu-tol" in refused.stderr, (value, refused.output)


def test_the_estimate_is_what_a_policy_meets_and_a_tolerance_is_an_argument(tmp_path: Path) -> None:
    mdp = gridworld(6, n_features=3, gamma=NEAR_ONE)
    floor = mu_rounding_floor(mdp)
    assert 0.5 * MU_TOL < floor < 1e-8
    assert mu_rounding_floor(gridworld(6, n_features=3, gamma=0.9)) < 1e-12
    policy = np.zeros(mdp.n_states, dtype=np.int64)
    with pytest.raises(Exception, match="cannot be certified"):
        evaluate(mdp, policy)
    evaluation = evaluate(mdp, policy, mu_tol=1e-8)
    assert floor / 3 < evaluation.mu_bound <= 1e-8  # what the policy met is of the estimate's order
    # nothing is left on the model, nor on one stored and loaded again: a solve without a tolerance certifies to
    # MU_TOL
    store = Store.open(tmp_path)
    store.save_model("g", mdp)
    for model in (mdp, store.load_model("g")):
        with pytest.raises(Exception, match="cannot be certified"):
            evaluate(model, policy)
    assert resolve_mu_tol(None) == MU_TOL and resolve_mu_tol(1e-8) == 1e-8


def test_the_union_of_the_patterns_is_the_sum_of_the_blocks() -> None:
    # blocks of the same pattern are skipped: the union is still every (s, s') some action reaches, each once
    for mdp in (gridworld(6, n_features=3), random_mdp(3, n_states=20, n_actions=4, gamma=0.9)):
        n = mdp.n_states
        dense = sum((dense_policy_matrix(mdp, np.full(n, a)) != 0).astype(int) for a in range(mdp.n_actions))
        union = union_pattern(mdp)
        np.testing.assert_array_equal(union.toarray() > 0, dense > 0)
        assert union.nnz == np.count_nonzero(dense)


def test_a_gamma_no_tolerance_serves_is_said_so(tmp_path: Path) -> None:
    created = invoke(tmp_path, "mdp", "create", "gridworld", "g", "--size", "6", "--features", "3",
                     "--gamma", "0.9999999999999")
    assert created.exit_code == 0 and "0.9999999999999 " in created.stderr, created.stderr
    assert "a smaller gamma is needed" in created.stderr and "--mu-tol" not in created.stderr.split("):")[-1]
