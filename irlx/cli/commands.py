"""The ``irlx`` command line's commands: each parses, makes one call into :mod:`irlx.api`, prints.

Imported by :func:`irlx.cli.main` once its Ctrl-C handler is in place. One module per command
group: :mod:`~irlx.cli.mdp`, :mod:`~irlx.cli.demo`,
:mod:`~irlx.cli.library`, :mod:`~irlx.cli.learning` (``solve``, ``learn``, ``match``),
:mod:`~irlx.cli.render` and :mod:`~irlx.cli.experiment` (``experiment run``, ``report``);
:mod:`~irlx.cli.common` holds the shared options, the error handler and JSON printing.
Only this package imports typer and prints. docs/cli.md is the reference.
"""

from __future__ import annotations

from typing import Annotated

import typer

import irlx
from irlx.cli import demo, experiment, learning, library, mdp, render
from irlx.cli.common import Typer

app = Typer(
    name="irlx",
    help="Learn many expert strategies by inverse RL, with transfer through an epsilon-better policy library.",
    pretty_exceptions_enable=False,
    add_completion=False,
)


def _print_version(wanted: bool) -> None:
    if wanted:
        typer.echo(f"irlx {irlx.__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[bool, typer.Option("--version", help="Print irlx's version and exit.", is_eager=True,
                                          callback=_print_version)] = False,
) -> None:
    pass


app.add_typer(mdp.app, name="mdp")
app.add_typer(demo.app, name="demo")
app.add_typer(library.app, name="library")
app.add_typer(experiment.app, name="experiment")
app.command()(learning.solve)
app.command()(learning.learn)
app.command()(learning.match)
app.command("render")(render.render)
app.command()(experiment.report)


__all__ = ["app"]
