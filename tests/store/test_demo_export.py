"""Demo CSV export: the file `demo import` reads, byte-identical after a round trip."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irlx.demos import CSV_COLUMNS, DemoSet, format_demo_csv, generate_demos, parse_demo_csv, read_demo_csv
from irlx.errors import DemoError
from tests.conftest import random_mdp

MDP5 = random_mdp(1, n_states=5)

labels_strategy = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), min_size=1, max_size=8
).filter(lambda s: s == s.strip() and s != "")


@st.composite
def demo_sets(draw) -> DemoSet:
    labels = draw(st.lists(labels_strategy, min_size=1, max_size=4, unique=True))
    m = draw(st.integers(len(labels), 8))
    strategy = np.array([*range(len(labels)), *draw(st.lists(st.integers(0, len(labels) - 1),
                                                             min_size=m - len(labels), max_size=m - len(labels)))])
    strategy = np.array(draw(st.permutations(strategy.tolist())))
    length = draw(st.integers(1, 6))
    trajectories = np.full((m, length), -1, dtype=np.int64)
    for i in range(m):
        steps = draw(st.integers(1, length))
        trajectories[i, :steps] = draw(st.lists(st.integers(0, 4), min_size=steps, max_size=steps))
    return DemoSet(trajectories, strategy, tuple(labels), MDP5.fingerprint)


def _same_episodes(a: DemoSet, b: DemoSet) -> None:
    """The same episodes in the same order (padding columns that no episode reaches aside)."""
    width = int(a.lengths().max())
    np.testing.assert_array_equal(a.trajectories[:, :width], b.trajectories)
    assert [a.labels[i] for i in a.strategy] == [b.labels[i] for i in b.strategy]


@settings(max_examples=150, deadline=None)
@given(demo_sets())
def test_export_import_export_gives_the_same_bytes_and_episodes(demos: DemoSet) -> None:
    text = format_demo_csv(demos)
    back = parse_demo_csv(text, MDP5)
    _same_episodes(demos, back)
    assert format_demo_csv(back) == text


def test_a_canonical_user_file_comes_back_byte_for_byte(tmp_path) -> None:
    text = 'strategy,episode,t,state\nleft,0,0,1\nleft,0,1,2\n"a, b",1,0,4\n"say ""hi""",2,0,0\nleft,3,0,3\n'
    path = tmp_path / "demos.csv"
    path.write_bytes(text.encode())
    assert format_demo_csv(read_demo_csv(path, MDP5)) == text


@pytest.mark.parametrize("label", ["two\r\nlines", "lone\rreturn", "new\nline"])
def test_a_label_with_a_line_break_survives_the_file(tmp_path, label) -> None:
    demos = DemoSet(np.array([[1, 2], [3, -1]]), np.array([0, 1]), (label, "b"), MDP5.fingerprint)
    path = tmp_path / "demos.csv"
    path.write_bytes(format_demo_csv(demos).encode())
    back = read_demo_csv(path, MDP5)
    assert back.labels == demos.labels
    _same_episodes(demos, back)


def test_import_keeps_episodes_in_the_order_their_ids_first_appear() -> None:
    text = "strategy,episode,t,state\nb,9,1,2\na,x,0,3\nb,9,0,1\na,1,0,4\nb,0,0,0\n"
    demos = parse_demo_csv(text, MDP5)
    assert demos.labels == ("b", "a")
    np.testing.assert_array_equal(demos.trajectories, [[1, 2], [3, -1], [4, -1], [0, -1]])
    assert format_demo_csv(demos).splitlines()[1:] == ["b,0,0,1", "b,0,1,2", "a,1,0,3", "a,2,0,4", "b,3,0,0"]


def test_a_generated_set_round_trips() -> None:
    demos = generate_demos(MDP5, experts=3, demos=4, length=7, seed=2)
    text = format_demo_csv(demos)
    assert text.splitlines()[0] == ",".join(CSV_COLUMNS)
    assert len(text.splitlines()) == 1 + 3 * 4 * 7
    _same_episodes(demos, parse_demo_csv(text, MDP5))


@pytest.mark.parametrize("label", [" padded", "tail ", "\t"])
def test_labels_that_import_would_change_are_refused(label) -> None:
    demos = DemoSet(np.array([[0]]), np.array([0]), (label,), MDP5.fingerprint)
    with pytest.raises(DemoError, match="cannot be written"):
        format_demo_csv(demos)
