"""What every command shares: the consoles, the store option, the error handler and JSON printing.

Only the ``irlx.cli`` package imports typer and prints. Every :class:`IrlxError` becomes one
line on stderr and exit status 2; ``--json`` prints one JSON document on stdout instead of
the tables; progress bars and spinners go to stderr so that stdout stays clean for scripts.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar, get_args

import numpy as np
import typer
from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from typer.core import TyperArgument, TyperCommand, TyperGroup

from irlx.errors import IrlxError, UsageError
from irlx.store import Store

out = Console(soft_wrap=True)
err = Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])

StoreOpt = Annotated[
    Path | None,
    typer.Option("--store", envvar="IRLX_STORE", help="Store folder (default ./store).", show_default=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON document instead of tables.")]
LibraryOpt = Annotated[str, typer.Option("--library", "-l", help="Library name.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace an existing one of that name.")]


def handled(command: F) -> F:
    """Turn library errors into one clear line on stderr and exit status 2."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except IrlxError as exc:
            err.print(f"irlx: error: {exc}", markup=False, highlight=False, soft_wrap=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            err.print("irlx: interrupted; the store is unchanged by the unfinished command", markup=False)
            raise typer.Exit(130) from None

    return wrapper  # type: ignore[return-value]


def open_store(store: Path | None) -> Store:
    return Store.open(store)


def vector(text: str, what: str) -> list[float]:
    """A comma-separated option value as finite floats (``--mu 0.1,0.2``)."""
    try:
        values = [float(x) for x in text.replace(" ", "").split(",") if x != ""]
    except ValueError:
        raise UsageError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise UsageError(f"{what} must be finite comma-separated numbers, got {text!r}")
    return values


def print_json(document: Any) -> None:
    sys.stdout.write(json.dumps(document, default=_json_default) + "\n")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def fmt(vector: Any, digits: int = 4) -> str:
    """A vector in a table cell: ``[0.1, 0.25]``."""
    return "[" + ", ".join(f"{x:.{digits}g}" for x in np.asarray(vector)) + "]"


#: Kinds of table column: a name folds onto further lines rather than lose characters; a word
#: (a status) and a number never wrap; text wraps at its spaces.
NAME, WORD, NUMBER, TEXT = "name", "word", "number", "text"


def table(*columns: tuple[str, str], title: str | None = None, show_header: bool = True) -> Table:
    """A result table that reads in an 80-column terminal: no borders between columns, nothing cut short."""
    result = Table(box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True, show_edge=False, title=title,
                   show_header=show_header)
    for header, kind in columns:
        if kind == NAME:
            result.add_column(header, overflow="fold", min_width=max(map(len, header.splitlines() or [""])))
        elif kind in (WORD, NUMBER):
            result.add_column(header, no_wrap=True, justify="right" if kind == NUMBER else "left")
        else:
            result.add_column(header)
    return result


def print_rows(rows: Sequence[dict[str, Any]], *, as_json: bool, columns: Sequence[tuple[str, str]],
               cells: Callable[[dict[str, Any]], Sequence[str]], empty: str, title: str | None = None) -> None:
    """A listing: the rows as one JSON array, or a table of ``columns`` (``empty`` when there are none)."""
    if as_json:
        print_json(list(rows))
        return
    listing = table(*columns, title=title)
    for row in rows:
        listing.add_row(*cells(row))
    out.print(listing if rows else empty)


# ---- help text in click's words --------------------------------------------------------
_TYPE_NAMES = {int: "INTEGER", float: "FLOAT", str: "TEXT", bool: "BOOLEAN"}


def _click_style(params: list[Any]) -> list[Any]:
    """Show parameter types as click does: no type on flags, ``INTEGER``/``FLOAT``/``TEXT``/``PATH`` on values.

    Recent typer prints ``<bool>`` beside every flag and ``<int>`` beside values; older
    typer, built on click, already prints click's names and has no ``type_descriptor``.
    """
    for param in params:
        descriptor = getattr(param, "type_descriptor", None)
        if descriptor is None:
            continue
        if getattr(param, "is_flag", False):
            label = ""
        elif descriptor.is_path:
            label = "PATH"
        else:
            annotation = get_args(descriptor.annotation)[0] if descriptor.is_list else descriptor.annotation
            label = _TYPE_NAMES.get(annotation, "TEXT")
        if isinstance(param, TyperArgument):
            param.metavar = param.metavar or param.name.upper()
        else:
            # an option's own metavar (``--step [segment|hull]``) is kept
            label = param.metavar = label if param.metavar is None else param.metavar
        param.display_type_rich = lambda ctx, label=label: label
    return params


def _literal_help(command: Any) -> None:
    """Help text shown as written: typer's rich markup would take ``[fast]`` or ``irlx[dask]`` for styles."""
    if getattr(command, "rich_markup_mode", None) != "rich":
        return
    if command.help:
        command.help = escape(command.help)
    for param in command.params:
        if getattr(param, "help", None):
            param.help = escape(param.help)


class _ClickHelp:
    """Mixed into typer's command and group classes: help as written, types in click's words."""

    def __init__(self, *args: Any, **settings: Any) -> None:
        super().__init__(*args, **settings)
        _literal_help(self)

    def get_params(self, ctx: Any) -> list[Any]:
        return _click_style(super().get_params(ctx))  # type: ignore[misc]


class _Command(_ClickHelp, TyperCommand):
    pass


class _Group(_ClickHelp, TyperGroup):
    pass


class Typer(typer.Typer):
    """``typer.Typer`` whose commands print their help in click's words (see ``_click_style``)."""

    def __init__(self, **settings: Any) -> None:
        super().__init__(cls=_Group, no_args_is_help=True, **settings)

    def command(self, *args: Any, **settings: Any) -> Any:
        return super().command(*args, cls=_Command, **settings)
