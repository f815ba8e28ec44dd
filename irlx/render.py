"""Pictures of a model and of plays on it (``irlx render``), drawn with matplotlib.

Mini-golf: the field (walls, holes with their capture circles, the tee line) and ball
paths, each shot drawn from the cell where it was played through every wall contact to
where it stopped. A trajectory holds states only, so each shot is the action most likely
to move the ball from one cell to the next, drawn without noise. Grid world: the summed
features as a heat map and trajectories as polylines.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from irlx.errors import IrlxError, UsageError
from irlx.limits import check_count
from irlx.model import MDP
from irlx.store import output_path, write_output


def likely_actions(mdp: MDP, trajectory: np.ndarray) -> np.ndarray:
    """For each step ``s_t -> s_{t+1}``, the action ``a`` maximising ``P(s_{t+1} | s_t, a)``."""
    states = trajectory[trajectory >= 0]
    n, m = mdp.n_states, mdp.n_actions
    if states.size < 2:
        return np.zeros(0, dtype=np.int64)
    rows = np.arange(m)[None, :] * n + states[:-1, None]  # (T-1, M)
    probs = np.asarray(mdp.transitions[rows.ravel(), np.repeat(states[1:], m)]).reshape(-1, m)
    return probs.argmax(axis=1)


#: A picture's limits (docs/cli.md, "Limits"): episodes, steps per episode, and steps drawn in all. A
#: mini-golf shot is simulated through every wall contact to be drawn (about 8 ms each).
MAX_EPISODES = 100
MAX_LENGTH = 1000
MAX_DRAWN_STEPS = {"minigolf": 2_000}
MAX_DRAWN_STEPS_OTHER = 100_000


def check_play_size(mdp: MDP, episodes: int, length: int) -> None:
    """Refuse ``--episodes``/``--length`` below 1 or past the picture's limits, in one line, before any work."""
    if episodes < 1 or length < 1:
        raise UsageError(f"{{episodes}} and {{length}} must be at least 1, got {episodes} and {length}",
                         parameter=("episodes", "length"))
    check_count(episodes, "episodes", MAX_EPISODES, "a picture shows no more episodes apart")
    check_count(length, "length", MAX_LENGTH, "a picture shows no more steps of one episode apart")
    most = MAX_DRAWN_STEPS.get(mdp.kind, MAX_DRAWN_STEPS_OTHER)
    check_count(episodes * length, ("episodes", "length"), most,
                f"the steps one picture of a {mdp.kind} model draws" + (
                    ", each shot simulated through its wall contacts" if mdp.kind == "minigolf" else ""))


#: The picture formats ``render`` writes, named by the output's extension (matplotlib's Agg backend).
PICTURE_SUFFIXES = (".png", ".pdf", ".svg", ".eps", ".ps")


def render(mdp: MDP, out: str | Path, trajectories: list[np.ndarray], *, title: str = "") -> Path:
    """Draw ``mdp`` and ``trajectories`` (each a 1-D array of states, ``-1`` padding) to ``out``.

    The format is ``out``'s extension, one of :data:`PICTURE_SUFFIXES`; anything else is refused.
    """
    out = output_path(out, PICTURE_SUFFIXES, "the picture")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if mdp.kind == "minigolf":
        figure = _minigolf(plt, mdp, trajectories)
    else:
        figure = _grid(plt, mdp, trajectories)
    if title:
        figure.axes[0].set_title(title)
    picture_format = out.suffix[1:].lower()
    try:
        # written beside ``out`` and renamed over it: the temporary's name has no picture extension
        write_output(out, lambda tmp: figure.savefig(tmp, format=picture_format, dpi=120, bbox_inches="tight"),
                     what="the picture")
    finally:
        plt.close(figure)
    return out


def _minigolf(plt: Any, mdp: MDP, trajectories: list[np.ndarray]) -> Any:
    from irlx.envs.minigolf import action_path, cell_centers, field_of

    field = field_of(mdp)
    figure, axis = plt.subplots(figsize=(11, 11 * field.height / field.width + 0.6))
    axis.set_facecolor("#cfe8c4")
    for wall in field.walls:
        (x0, y0), (x1, y1) = wall.start, wall.end
        axis.plot([x0, x1], [y0, y1], color="#5b3a1a", linewidth=3.5, solid_capstyle="round", zorder=3)
    for index, hole in enumerate(field.holes):
        axis.add_patch(plt.Circle(hole.center, hole.radius, color="black", alpha=0.25, zorder=2))
        axis.plot(*hole.center, "o", color="black", markersize=7, zorder=4)
        axis.annotate(f"{index + 1} {hole.name}", hole.center, xytext=(6, 6), textcoords="offset points",
                      fontsize=9, weight="bold", zorder=5)
    (tx0, ty0), (tx1, ty1) = field.tee
    axis.plot([tx0, tx1], [ty0, ty1], color="gold", linewidth=6, alpha=0.9, zorder=2, label="tee")
    centres = cell_centers(field)
    colours = plt.get_cmap("tab10").colors
    for index, trajectory in enumerate(trajectories):
        colour = colours[index % 10]
        states = trajectory[trajectory >= 0]
        for step, action in enumerate(likely_actions(mdp, trajectory)):
            if states[step] in _hole_cells(field):
                continue  # the reset from a hole onto the tee is no shot
            path = action_path(field, int(states[step]), int(action)).points
            axis.plot(path[:, 0], path[:, 1], color=colour, linewidth=1.4, alpha=0.85, zorder=6)
            axis.plot(*path[0], ".", color=colour, markersize=5, zorder=7)
        axis.plot(*centres[states[0]], "s", color=colour, markersize=6, zorder=7,
                  label=f"episode {index + 1}")
    axis.set_xlim(-0.5, field.width + 0.5)
    axis.set_ylim(-0.5, field.height + 0.5)
    axis.set_aspect("equal")
    axis.set_xticks([])
    axis.set_yticks([])
    if trajectories:
        axis.legend(loc="upper left", fontsize=8, ncol=min(len(trajectories) + 1, 6))
    return figure


def _hole_cells(field: Any) -> set[int]:
    from irlx.envs.minigolf import hole_cells

    return {int(c) for c in hole_cells(field)}


def _grid(plt: Any, mdp: MDP, trajectories: list[np.ndarray]) -> Any:
    size = int(mdp.params.get("size", round(np.sqrt(mdp.n_states))))
    if size * size != mdp.n_states:
        raise IrlxError(f"only grid worlds and mini-golf models can be drawn; this one is a {mdp.kind} model of "
                        f"{mdp.n_states} states")
    figure, axis = plt.subplots(figsize=(8, 8))
    image = axis.imshow(mdp.features.sum(axis=1).reshape(size, size), cmap="Greys", origin="upper", alpha=0.6)
    figure.colorbar(image, ax=axis, shrink=0.8, label="sum of the features")
    colours = plt.get_cmap("tab10").colors
    for index, trajectory in enumerate(trajectories):
        rows, cols = np.divmod(trajectory[trajectory >= 0], size)
        axis.plot(cols, rows, color=colours[index % 10], linewidth=1.2, alpha=0.85)
        axis.plot(cols[0], rows[0], "s", color=colours[index % 10], markersize=5)
    axis.set_xticks([])
    axis.set_yticks([])
    return figure
