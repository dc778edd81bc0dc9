"""``--scheduler ADDRESS``: make sure a Dask scheduler answers there before the sweep relies on it.

``Client(address, timeout=...)`` bounds the TCP connect, not the handshake that follows, so a
peer that accepts and then stays silent (any TCP server) or speaks another protocol (an HTTP
server) kept a sweep waiting without end. :func:`check_scheduler` connects with Dask's own comm
layer, asks for the scheduler's identity and waits at most ``timeout`` seconds for all of it.
"""

from __future__ import annotations

import asyncio
import logging

log = logging.getLogger(__name__)

DEFAULT_SCHEDULER_TIMEOUT = 15.0
"""Seconds a scheduler has to accept, shake hands and say who it is (``--scheduler-timeout``)."""


class SchedulerError(RuntimeError):
    """The address given with ``--scheduler`` is not a Dask scheduler that answers in time."""


def check_scheduler(address: str, timeout: float = DEFAULT_SCHEDULER_TIMEOUT) -> dict:
    """The identity the Dask scheduler at ``address`` reports, or SchedulerError within ``timeout`` s."""
    import math

    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not math.isfinite(timeout) or timeout <= 0:
        raise ValueError(f"--scheduler-timeout must be a positive number of seconds, got {timeout!r}")
    try:
        identity = asyncio.run(asyncio.wait_for(_identity(address, timeout), timeout))
    except TimeoutError as exc:
        raise SchedulerError(f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s (the port is "
                             "silent or speaks another protocol); check the address, or raise "
                             "--scheduler-timeout for a slow link") from exc  # fmt: skip
    except (OSError, ValueError, TypeError, EOFError) as exc:
        raise SchedulerError(f"--scheduler {address}: not a Dask scheduler ({type(exc).__name__}: {exc}); check the "
                             "address (tcp://host:port of `dask scheduler`)") from exc  # fmt: skip
    except Exception as exc:
        raise SchedulerError(f"--scheduler {address}: not a Dask scheduler ({type(exc).__name__}: {exc}); check the "
                             "address (tcp://host:port of `dask scheduler`)") from exc  # fmt: skip
    if not isinstance(identity, dict) or identity.get("type") != "Scheduler":
        raise SchedulerError(f"--scheduler {address}: the peer answered but is not a Dask scheduler "
                             f"({str(identity)[:80]!r}); check the address")  # fmt: skip
    log.info("scheduler %s answered: %s workers", address, len(identity.get("workers", {})))
    return identity


async def _identity(address: str, timeout: float) -> object:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()
