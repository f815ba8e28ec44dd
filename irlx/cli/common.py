"""What every command shares: the consoles, the store option, the error handler and JSON printing.

Only the ``irlx.cli`` package imports typer and prints. Every :class:`IrlxError` becomes one
line on stderr and its exit status (2 for bad input, 3 when the surroundings refuse, 4 when
``--wait`` runs out; docs/store-format.md, "Failures"); ``--json`` prints one JSON document
on stdout instead of the tables (non-finite numbers as ``null``: JSON has no Infinity);
progress bars and spinners go to stderr so that stdout stays clean for scripts.
"""

from __future__ import annotations

import functools
import inspect
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar, get_args, get_type_hints

import typer
from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from typer.core import TyperArgument, TyperCommand, TyperGroup
from typer.models import OptionInfo

from irlx import interrupts
from irlx.defaults import MU_TOL
from irlx.errors import IrlxError, UsageError

if TYPE_CHECKING:
    from irlx.store import Store

#: The status when the reader of stdout went away (``irlx library show g | head -1``): 128 + SIGPIPE, what a
#: shell reports for a program that signal ends (docs/cli.md, "Exit statuses").
BROKEN_PIPE = 141


class _Console(Console):
    """rich's console, whose closed-pipe exit is irlx's (rich's own exits 1, the status of a bug)."""

    def on_broken_pipe(self) -> None:
        raise BrokenPipeError


out = _Console(soft_wrap=True)
err = _Console(stderr=True)

F = TypeVar("F", bound=Callable[..., Any])

StoreOpt = Annotated[
    Path | None,
    typer.Option("--store", envvar="IRLX_STORE", help="Store folder (default ./store).", show_default=False),
]
ModelArg = Annotated[str, typer.Argument(help="Model name.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON document instead of tables.")]
LibraryOpt = Annotated[str, typer.Option("--library", "-l", help="Library name.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Replace an existing one of that name.")]
WaitOpt = Annotated[float | None, typer.Option(
    "--wait", metavar="SECONDS", show_default=False,
    help="Give up after SECONDS waiting for another irlx process to release the model or library "
         "(default: wait as long as it takes).")]

MuTolOpt = Annotated[float | None, typer.Option(
    "--mu-tol", envvar="IRLX_MU_TOL", metavar="REL", show_default=False,
    help=f"The relative error every solve certifies mu to [{MU_TOL:g}]; gamma near 1 needs a looser one "
         "(`irlx mdp create` says when).")]


#: Library parameters a command's option sets under another name: the library's name, the command's parameter.
RENAMED = {"cap": "theta_cap", "out": "out_file"}


def flags(command: Callable[..., Any]) -> dict[str, str]:
    """Each parameter of a command that is an option, with the flag it is given by (``mu_tol``: ``--mu-tol``)."""
    hints = get_type_hints(command, include_extras=True)
    found = {}
    for name in inspect.signature(command).parameters:
        info = next((m for m in getattr(hints.get(name), "__metadata__", ()) if isinstance(m, OptionInfo)), None)
        if info is not None:
            # in Annotated, typer reads the first argument of typer.Option as a flag, not a default
            decls = ((info.default,) if isinstance(info.default, str) else ()) + tuple(info.param_decls or ())
            declared = [d for d in decls if d.startswith("--")]
            found[name] = declared[0].split("/")[0] if declared else "--" + name.replace("_", "-")
    found.update({library: found[option] for library, option in RENAMED.items() if option in found})
    return found


def handled(command: F) -> F:
    """Turn library errors into one clear line on stderr and the error's exit status.

    An error about a parameter's value names the command's flag for it (:meth:`IrlxError.worded`):
    ``--rollouts must be >= 0, got -1`` where Python reads ``rollouts must be >= 0, got -1``.
    Ctrl-C becomes the line of :func:`irlx.interrupts.message`: whether the command wrote
    anything before it was stopped, and what is on disk if it did.
    """
    options = flags(command)

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        interrupts.begin()
        try:
            return command(*args, **kwargs)
        except IrlxError as exc:
            interrupts.end()
            say(f"irlx: error: {exc.worded(options)}")
            raise typer.Exit(exc.exit_status) from None
        except KeyboardInterrupt:
            interrupts.end()
            say(interrupts.message())
            raise typer.Exit(130) from None
        except BrokenPipeError:
            # nothing more can reach the reader; stdout goes to /dev/null so the exit's own flush stays quiet
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise typer.Exit(BROKEN_PIPE) from None
        finally:
            interrupts.end()

    return wrapper  # type: ignore[return-value]


def say(line: str) -> None:
    """One line on stderr, whatever newlines the message held.

    Written directly, not through rich: an interrupt arriving while rich still buffers a line
    would print that line again with the next message.
    """
    sys.stderr.write(" ".join(line.split()) + "\n")
    sys.stderr.flush()


def open_store(store: Path | None, wait: float | None = None) -> Store:
    """The store, telling stderr when a lock has been waited on for a second."""
    from irlx.store import Store

    return Store.open(store, wait=wait, on_wait=lambda message: say(f"irlx: {message}"))


def vector(text: str, what: str) -> list[float]:
    """A comma-separated option value as finite floats (``--mu 0.1,0.2``)."""
    parts = [x.strip() for x in text.split(",")]
    if parts and parts[-1] == "":
        parts.pop()  # a trailing comma
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise UsageError(f"{what} must be comma-separated numbers (e.g. 0.5,1,2), got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise UsageError(f"{what} must be finite comma-separated numbers, got {text!r}")
    return values


def print_json(document: Any) -> None:
    """One JSON document on stdout; NaN and infinities (which JSON cannot hold) become ``null``."""
    sys.stdout.write(json.dumps(_finite(document), default=_json_default, allow_nan=False) + "\n")


def _finite(value: Any) -> Any:
    import numpy as np

    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return _finite(value.tolist())
    return value


def _json_default(value: Any) -> Any:
    import numpy as np

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def fmt(vector: Any, digits: int = 4) -> str:
    """A vector in a table cell: ``[0.1, 0.25]``."""
    import numpy as np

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
    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True, windows_expand_args: bool = True,
             **extra: Any) -> Any:
        """Usage errors as one line, ``irlx: error: ...`` with the ``--help`` hint; Ctrl-C as one line, exit 130."""
        from typer._click.exceptions import ClickException, NoArgsIsHelpError
        from typer.exceptions import Abort

        prog_name = prog_name or "irlx"
        try:
            status = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                                  standalone_mode=False, windows_expand_args=windows_expand_args, **extra)
        except NoArgsIsHelpError:
            return super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                                standalone_mode=standalone_mode, windows_expand_args=windows_expand_args,
                                **extra)  # shows the help, as usual
        except ClickException as exc:
            ctx = getattr(exc, "ctx", None)
            where = ctx.command_path if ctx is not None else "irlx"
            say(f"irlx: error: {exc.format_message()} (see `{where} --help`)")
            sys.exit(exc.exit_code)
        except (Abort, KeyboardInterrupt):
            interrupts.end()
            say(interrupts.message())
            sys.exit(130)
        if not standalone_mode:
            return status
        sys.exit(status if isinstance(status, int) else 0)


class Typer(typer.Typer):
    """``typer.Typer`` whose commands print their help in click's words (see ``_click_style``)."""

    def __init__(self, **settings: Any) -> None:
        super().__init__(cls=_Group, no_args_is_help=True, **settings)

    def command(self, *args: Any, **settings: Any) -> Any:
        return super().command(*args, cls=_Command, **settings)
