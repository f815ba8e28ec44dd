"""The mini-golf field file: the shipped field loads, malformed files give one clear error."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from irlx.envs.minigolf import PAPER_FIELD, features, load_field, parse_field
from irlx.envs.minigolf.field import DEFAULT_DIRECTION_NOISE_DEG, DEFAULT_NOISE_SAMPLES, DEFAULT_SPEED_NOISE
from irlx.errors import FieldError, IrlxError

PAPER = PAPER_FIELD


def test_shipped_field_loads() -> None:
    field = load_field(PAPER)
    assert (field.width, field.height) == (81, 56)
    assert len(field.walls) == 8 and len(field.holes) == 5
    assert len(field.physics.speeds) == 6
    assert field.source == "paper.toml"
    assert re.fullmatch(r"[0-9a-f]{64}", field.sha256)
    assert len({h.name for h in field.holes}) == 5
    # the paper's plain distances, its experts planning as if a sunk ball stayed sunk; the earlier design kept
    assert field.hole_scale is None and field.sunk_ball == "absorbing"
    earlier = load_field(PAPER.with_name("paper-hole-scale.toml"))
    assert earlier.hole_scale == 0.7 and earlier.sunk_ball == "reset"
    assert load_field(PAPER.with_name("terraces.toml")).sunk_ball == "reset"  # no [experts]: the model itself


def _write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = PAPER.read_text()
    assert old in text, old
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


MALFORMED = [
    pytest.param(
        "center = [58.5, 28.5]", "center = [25.3, 28.5]", "inside or overlaps wall west barrier", id="in-wall"
    ),
    pytest.param("center = [58.5, 28.5]", "center = [90.5, 28.5]", "outside the field", id="hole-outside"),
    pytest.param(
        "center = [58.5, 28.5]", "center = [14.5, 29.0]", "holes[1] (bank) overlaps holes[0] (straight)", id="overlap"
    ),
    pytest.param("start = [40.5, 22.0]", "start = [-3.0, 22.0]", "tee", id="tee-outside"),
    pytest.param("start = [40.5, 22.0]", "start = [40.5, 12.02]", "tee touches wall bottom shelf", id="tee-on-wall"),
    pytest.param("speeds = [2.0, 4.0, 6.0, 8.0, 11.0, 15.0]", "speeds = [2.0, 4.0]", "exactly 6 speeds", id="speeds"),
    pytest.param("speeds = [2.0, 4.0,", "speeds = [4.0, 2.0,", "increasing", id="speeds-order"),
    pytest.param("friction = 1.0", "friction = 0.0", "physics.friction must be positive", id="friction-zero"),
    pytest.param("friction = 1.0", "friction = -2", "physics.friction must be positive", id="friction-negative"),
    pytest.param("friction = 1.0", 'friction = "high"', "finite number", id="friction-type"),
    pytest.param("noise_samples = 16", "noise_samples = 1.5", "positive integer", id="samples-type"),
    pytest.param("sink_speed = 2.5", "sink_speed = 2.5\nspin = 3", "unknown key(s) in [physics]: spin", id="unknown"),
    pytest.param("[grid]", "colour = 'green'\n[grid]", "unknown key(s) in the top level: colour", id="unknown-top"),
    pytest.param("radius = 0.9", "radius = 0.9\ndepth = 1", "unknown key(s) in holes[0]: depth", id="unknown-hole"),
    pytest.param("radius = 0.9", "radius = 0.3", "sqrt(1/2)", id="hole-too-small"),
    pytest.param("width = 81", "width = 81 81", "TOML syntax error", id="syntax"),
    pytest.param("height = 56", "", "missing key(s) in [grid]: height", id="missing"),
    pytest.param('name = "top shelf"', 'name = "top shelf"\nstart = [1.0, 1.0]', "TOML syntax error", id="dup-key"),
    pytest.param("end = [81.0, 44.0]", "end = [50.0, 44.0]", "zero length", id="zero-wall"),
    pytest.param("end = [81.0, 44.0]", "end = [90.0, 44.0]", "leaves the 81 x 56 field", id="wall-outside"),
    pytest.param('sunk_ball = "absorbing"', 'sunk_ball = "sticky"', "[experts] sunk_ball must be one of 'reset',",
                 id="sunk-ball"),
    pytest.param('sunk_ball = "absorbing"', 'sunk_ball = "absorbing"\nplan = 1', "unknown key(s) in [experts]: plan",
                 id="unknown-expert-key"),
]


@pytest.mark.parametrize(("old", "new", "message"), MALFORMED)
def test_malformed_field_is_one_clear_error(tmp_path: Path, old: str, new: str, message: str) -> None:
    path = _write_variant(tmp_path, old, new)
    with pytest.raises(FieldError) as info:
        load_field(path)
    text = str(info.value)
    assert text.startswith("bad.toml: "), text
    assert message in text, text
    assert "\n" not in text.split(" at line")[0]


def _without_block(text: str, header: str) -> str:
    """``text`` without the TOML block that starts with ``header`` (up to the next blank line)."""
    head, found, tail = text.partition(header)
    assert found, header
    return head + tail.split("\n\n", 1)[1]


def test_any_number_of_walls_and_holes_one_feature_each(tmp_path: Path) -> None:
    text = _without_block(PAPER.read_text(), '[[walls]]\nname = "top shelf"')
    text = _without_block(text, '[[holes]]\nname = "pocket"')
    path = tmp_path / "fewer.toml"
    path.write_text(text)
    field = load_field(path)
    assert [w.name for w in field.walls][-1] == "bottom shelf" and len(field.walls) == 7
    assert [h.name for h in field.holes] == ["straight", "bank", "under", "corner"]
    assert features(field).shape == (81 * 56, 7 + 4)


def test_a_field_without_holes_is_one_clear_error(tmp_path: Path) -> None:
    text = PAPER.read_text()
    for name in ("straight", "bank", "under", "pocket", "corner"):
        text = _without_block(text + "\n", f'[[holes]]\nname = "{name}"')
    path = tmp_path / "holeless.toml"
    path.write_text(text)
    with pytest.raises(FieldError, match=r"^holeless.toml: missing key\(s\) in the top level: holes$"):
        load_field(path)
    path.write_text("holes = []\n" + text)
    with pytest.raises(FieldError, match=r"^holeless.toml: the field must have at least one of holes$"):
        load_field(path)


def test_shot_noise_defaults_when_left_out(tmp_path: Path) -> None:
    text = PAPER.read_text()
    for key in ("speed_noise", "direction_noise_deg", "noise_samples"):
        text = re.sub(rf"^{key} = .*\n", "", text, flags=re.MULTILINE)
    path = tmp_path / "quiet.toml"
    path.write_text(text)
    physics = load_field(path).physics
    assert (physics.speed_noise, physics.direction_noise_deg, physics.noise_samples) == (
        DEFAULT_SPEED_NOISE, DEFAULT_DIRECTION_NOISE_DEG, DEFAULT_NOISE_SAMPLES)
    assert (physics.speed_noise, physics.direction_noise_deg, physics.noise_samples) == (0.04, 1.5, 16)
    louder = load_field(_write_variant(tmp_path, "speed_noise = 0.04", "speed_noise = 0.1")).physics
    assert louder.speed_noise == 0.1


def test_missing_file_names_it(tmp_path: Path) -> None:
    with pytest.raises(IrlxError, match=r"nowhere\.toml: cannot read field file"):
        load_field(tmp_path / "nowhere.toml")


def test_field_error_is_an_irlx_error() -> None:
    assert issubclass(FieldError, IrlxError)


_number = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.integers(-(10**6), 10**6),
    st.booleans(),
    st.text(max_size=3),
)


@settings(max_examples=60, deadline=None)
@given(x=_number, y=_number, radius=_number, friction=_number)
def test_any_hole_or_friction_loads_or_is_a_field_error(x: object, y: object, radius: object, friction: object) -> None:
    def toml_value(value: object) -> str:
        if isinstance(value, bool):
            return str(value).lower()
        if isinstance(value, float) and not math.isfinite(value):
            return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
        if isinstance(value, str):
            return '"' + value.encode("unicode_escape").decode().replace('"', '\\"') + '"'
        return repr(value)

    text = PAPER.read_text().replace("center = [58.5, 28.5]\nradius = 0.9", "center = [X, Y]\nradius = R", 1)
    text = text.replace("friction = 1.0", "friction = F", 1)
    text = (
        text.replace("[X, Y]", f"[{toml_value(x)}, {toml_value(y)}]")
        .replace("radius = R", f"radius = {toml_value(radius)}")
        .replace("friction = F", f"friction = {toml_value(friction)}")
    )
    try:
        field = parse_field(text, source="generated.toml")
    except FieldError as exc:
        assert str(exc).startswith("generated.toml: ")
    else:
        assert field.physics.friction > 0 and field.holes[0].radius >= math.sqrt(0.5)


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=200))
def test_arbitrary_bytes_are_a_field_error(content: bytes) -> None:
    with pytest.raises(FieldError, match=r"^junk\.toml: "):
        parse_field(content, source="junk.toml")
