"""``irlx render``: a picture of a model and of plays on it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from irlx import api
from irlx.cli.common import ModelArg, StoreOpt, handled, open_store, out


@handled
def render(
    mdp: ModelArg,
    out_file: Annotated[Path, typer.Argument(help="Output picture (.png).")],
    library: Annotated[str | None, typer.Option(help="Play a library's learned strategy or policy.")] = None,
    demos: Annotated[str | None, typer.Option(help="Draw trajectories of a demo set.")] = None,
    strategy: Annotated[str | None, typer.Option(
        help="The strategy (library) or label (demo set) to draw; SOURCE/NAME (e.g. experts/expert-0) names a "
             "library's strategy whose label several demo sets share.")] = None,
    policy: Annotated[int | None, typer.Option(help="With --library: play this policy id instead.")] = None,
    episodes: Annotated[int, typer.Option(help="Episodes to draw.")] = 3,
    length: Annotated[int, typer.Option(help="Steps (shots) per drawn episode.")] = 8,
    seed: Annotated[int, typer.Option(help="Seed of the sampled episodes.")] = 0,
    store: StoreOpt = None,
) -> None:
    """Draw the model (mini-golf: walls, holes, tee) and sampled plays, each shot with its bounces."""
    path = api.render_play(open_store(store), mdp, out_file, library=library, demos=demos, strategy=strategy,
                           policy=policy, episodes=episodes, length=length, seed=seed)
    out.print(f"wrote {path}")
