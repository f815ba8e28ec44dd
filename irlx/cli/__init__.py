"""The ``irlx`` command line (docs/cli.md is the reference).

The commands are in :mod:`irlx.cli.commands`, one module per command group; this module is
the entry point and imports nothing heavy, so that :func:`main` can install the Ctrl-C
handler (irlx/interrupts.py) before numpy, scipy, h5py, typer and rich load.
"""

from __future__ import annotations

import sys
from typing import Any

from irlx import interrupts


def main() -> None:
    """Console entry point: Ctrl-C handled from the first instruction on, then the commands run."""
    interrupts.install()
    try:
        from irlx.cli.commands import app

        app()
    except KeyboardInterrupt:  # raised outside a command's own handler
        interrupts.end()
        sys.stderr.write(interrupts.message() + "\n")
        sys.exit(130)
    finally:
        interrupts.end()


def __getattr__(name: str) -> Any:
    if name == "app":  # ``from irlx.cli import app``: the typer application
        from irlx.cli.commands import app

        return app
    raise AttributeError(f"module 'irlx.cli' has no attribute {name!r}")


__all__ = ["app", "main"]
