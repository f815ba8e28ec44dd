"""Experiment units on a Dask cluster: ``irlx experiment run FILE --scheduler ADDRESS``.

The client submits each unit, a picklable function and the arguments that carry its whole
configuration, to the ``dask.distributed`` scheduler at ``ADDRESS``; workers need only irlx
installed (the function travels by reference, the arguments by value). Results come back
to the client as units finish, and only the client writes them, so a record is written
once whatever happens on the cluster: a unit whose worker dies mid-run is rerun by the
scheduler on another worker (up to Dask's ``distributed.scheduler.allowed-failures``), and
only its one finished result reaches the client. Dask is an optional extra
(``pip install 'irlx[dask]'``); nothing else in irlx imports it. See docs/ecosystem.md.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from irlx.errors import IrlxError, UnreachableError

#: seconds to wait for the scheduler before giving up
CONNECT_TIMEOUT = 30.0


def check_address(address: str) -> None:
    """Refuse what is no scheduler address before connecting (Dask's own refusal prints a traceback at exit)."""
    try:
        from distributed.comm import parse_address, parse_host_port
    except ImportError:
        raise IrlxError("{scheduler} needs Dask's distributed scheduler: pip install 'irlx[dask]'",
                        parameter="scheduler") from None
    try:
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except ValueError as exc:
        raise IrlxError(f"{{scheduler}} {address!r} is not a scheduler address such as tcp://HOST:8786 ({exc})",
                        parameter="scheduler") from None


@contextlib.contextmanager
def connect(address: str, *, timeout: float | None = None) -> Iterator[Any]:
    """A ``distributed.Client`` of the scheduler at ``address``, closed after the block.

    Raises :class:`~irlx.errors.UnreachableError` (exit 3) when no scheduler answers there
    within ``timeout`` (``CONNECT_TIMEOUT``), so a caller connects before it writes anything.
    """
    try:
        from distributed import Client
    except ImportError:
        raise IrlxError("{scheduler} needs Dask's distributed scheduler: pip install 'irlx[dask]'",
                        parameter="scheduler") from None
    check_address(address)
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT if timeout is None else timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise UnreachableError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    try:
        yield client
    finally:
        client.close()


def run_on_cluster(
    client: Any,
    function: Callable[..., Any],
    units: Sequence[tuple[str, tuple[Any, ...]]],
    *,
    address: str,
) -> Iterator[Any]:
    """``function(*args)`` of every ``(name, args)`` unit on the connected ``client``'s cluster, as each finishes.

    ``name`` identifies the unit in Dask's dashboard and in errors. Leaving the iterator
    early (an error, Ctrl-C) cancels the units not yet finished.
    """
    from distributed import as_completed
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    run = uuid.uuid4().hex[:8]  # unique keys: another client's run of the same units is not ours
    futures = {client.submit(function, *args, key=f"irlx-{name}-{run}", pure=False): name for name, args in units}
    try:
        for future in as_completed(list(futures), loop=client.loop):
            name = futures.pop(future)
            try:
                result = future.result()
            except KilledWorker as exc:
                raise IrlxError(f"unit {name} killed its workers too often on {address}; giving up ({exc})") from None
            except FutureCancelledError:
                raise IrlxError(f"unit {name} was cancelled on the cluster at {address}") from None
            # let the cluster forget the result: held, it would be recomputed if its worker died
            future.release()
            yield result
    finally:
        client.cancel(list(futures))  # the units not yet finished, when the caller stops early
