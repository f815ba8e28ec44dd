"""The paper's field and its model under the names the mini-golf tests use (built once, in tests/conftest.py), and
its hole experts, chosen once a session."""

from __future__ import annotations

import numpy as np
import pytest

from irlx.envs.minigolf import Field
from irlx.envs.minigolf.experts import HoleExpert, hole_experts
from irlx.model import MDP


@pytest.fixture(scope="module")
def field(paper_field: Field) -> Field:
    return paper_field


@pytest.fixture(scope="module")
def mdp(paper_golf: MDP) -> MDP:
    return paper_golf


@pytest.fixture(scope="session")
def experts(paper_golf: MDP, paper_field: Field) -> list[HoleExpert]:
    """The hole experts of 100 candidates, each played for 20 episodes of 50 shots (seed 2013)."""
    return hole_experts(paper_golf, paper_field, candidates=100, episodes=20, length=50,
                        rng=np.random.default_rng(2013))
