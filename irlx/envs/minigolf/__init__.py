"""The mini-golf task of Tanwani & Billard (Sec. IV-B): field files, ball physics, the tabular MDP."""

from irlx.envs.minigolf.field import PAPER_FIELD, Field, Hole, Physics, Wall, load_field, parse_field
from irlx.envs.minigolf.model import (
    DIRECTIONS,
    action_index,
    action_path,
    build_minigolf,
    cell_centers,
    features,
    field_of,
    hole_cells,
    snap_to_cells,
    tee_cells,
    transition_matrix,
)
from irlx.envs.minigolf.physics import ShotOutcome, ShotPath, shot_path, simulate_shots

__all__ = [
    "DIRECTIONS",
    "PAPER_FIELD",
    "Field",
    "Hole",
    "Physics",
    "ShotOutcome",
    "ShotPath",
    "Wall",
    "action_index",
    "action_path",
    "build_minigolf",
    "cell_centers",
    "features",
    "field_of",
    "hole_cells",
    "load_field",
    "parse_field",
    "shot_path",
    "simulate_shots",
    "snap_to_cells",
    "tee_cells",
    "transition_matrix",
]
