"""The paper's field and its model under the names the mini-golf tests use (built once, in tests/conftest.py)."""

from __future__ import annotations

import pytest

from irlx.envs.minigolf import Field
from irlx.model import MDP


@pytest.fixture(scope="module")
def field(paper_field: Field) -> Field:
    return paper_field


@pytest.fixture(scope="module")
def mdp(paper_golf: MDP) -> MDP:
    return paper_golf
