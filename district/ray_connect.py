"""Connecting to Ray: a local Ray, or a cluster at ``--ray-address`` that answers within a bounded time.

Ray's own connection code, given an address where nothing answers, retries with backoff for
about 35 s (``ray://``, the client) or waits on the GCS for minutes (``host:port``), and
ends in a traceback; a cluster with token authentication and no token on this machine ends in
a paragraph-long ``AuthenticationError``. Here the address is first probed with a plain TCP
connect (a refused or unreachable port fails at once, a silent host after ``PROBE_S``), then
Ray's connect runs under a watchdog so the whole attempt ends within ``CONNECT_DEADLINE_S``;
every failure is one ``InputError`` line naming the address.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
from typing import Any

from missions.errors import InputError

__all__ = ["CONNECT_DEADLINE_S", "CLIENT_PORT", "connect_ray", "host_port"]

CONNECT_DEADLINE_S = 18.0  # the whole connect, probe included (with start-up, the answer comes within 30 s)
PROBE_S = 6.0  # the TCP probe's own limit (a host that drops packets)
CLIENT_PORT = 10001  # Ray client server's default port (``ray://host`` with no port)
GCS_PORT = 6379  # Ray GCS's default port (``host`` with no port)
LOCAL = ("auto", "local")  # Ray's own words for a cluster on this machine: nothing to probe


def host_port(address: str) -> tuple[str, int]:
    """The host and TCP port an address names: ``ray://h:p``, ``ray://h``, ``h:p``, ``[v6]:p``.

    >>> host_port("ray://127.0.0.1:10002")
    ('127.0.0.1', 10002)
    >>> host_port("ray://head")
    ('head', 10001)
    >>> host_port("10.0.0.5:6380")
    ('10.0.0.5', 6380)
    >>> host_port("[::1]:10001")
    ('::1', 10001)
    """
    client = address.startswith("ray://")
    rest = address.removeprefix("ray://").split("/", 1)[0]
    default = CLIENT_PORT if client else GCS_PORT
    if rest.startswith("["):  # [IPv6]:port
        host, _, tail = rest[1:].partition("]")
        port_text = tail.removeprefix(":")
    elif rest.count(":") == 1:
        host, port_text = rest.split(":")
    else:
        host, port_text = rest, ""
    if not host:
        raise _bad(address, "no host in the address (expected ray://HOST:PORT)")
    if not port_text:
        return host, default
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise _bad(address, f"port {port_text!r} is not a number from 1 to 65535")
    return host, int(port_text)


def _bad(address: str, why: str) -> InputError:
    return InputError(f"{address}: {why}", source="command line", field="--ray-address")


def _probe(address: str) -> None:
    """A plain TCP connect to the address: refused, unreachable or silent fails here in one line."""
    host, port = host_port(address)
    try:
        with socket.create_connection((host, port), timeout=PROBE_S):
            pass
    except TimeoutError as exc:
        raise _bad(address, f"nothing answers at {host}:{port} (no reply in {PROBE_S:.0f} s)") from exc
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise _bad(address, f"nothing answers at {host}:{port} ({why.lower()})") from exc


def _init_kwargs(address: str | None) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"logging_level": "WARNING", "log_to_driver": False}
    if address is None:
        kwargs |= {"include_dashboard": False, "num_cpus": os.cpu_count() or 1}
    elif not address.startswith("ray://"):
        kwargs["include_dashboard"] = False  # the client takes no dashboard option
    return kwargs


class _NotMainThreadNote(logging.Filter):
    """Drops Ray's note that it set no SIGTERM handler (true, and expected: it connects off the main thread)."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "SIGTERM handler is not set" not in record.getMessage()


def _init_with_deadline(ray: Any, address: str, deadline_s: float) -> None:
    """``ray.init(address)`` in a daemon thread; its error, or a timeout after ``deadline_s``, as one line."""
    outcome: list[BaseException | None] = []

    def attempt() -> None:
        try:
            ray.init(address=address, **_init_kwargs(address))
            outcome.append(None)
        except BaseException as exc:  # handed to the caller's thread, which maps it
            outcome.append(exc)

    worker = threading.Thread(target=attempt, name="ray-connect", daemon=True)
    quiet = _NotMainThreadNote()
    logging.getLogger("ray._private.worker").addFilter(quiet)
    try:
        worker.start()
        worker.join(max(deadline_s, 1.0))
    finally:
        logging.getLogger("ray._private.worker").removeFilter(quiet)
    if not outcome:
        raise _bad(address, f"something answers but no Ray cluster replied within {CONNECT_DEADLINE_S:.0f} s")
    error = outcome[0]
    if error is None:
        return
    if isinstance(error, ray.exceptions.AuthenticationError):
        raise _bad(
            address,
            "the cluster uses token authentication and this machine has no (or the wrong) token: "
            "copy `ray get-auth-token` of the head to ~/.ray/auth_token or to RAY_AUTH_TOKEN_PATH",
        ) from error
    if isinstance(error, ConnectionError | TimeoutError | ray.exceptions.RayError | OSError | RuntimeError):
        first = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise _bad(address, f"Ray could not connect ({type(error).__name__}: {first})") from error
    raise error


def connect_ray(address: str | None) -> Any:
    """The ``ray`` module, initialised: a local Ray with no address, else the cluster at ``address``.

    ``address`` falls back to ``RAY_ADDRESS``; a cluster's address is probed first and the whole
    connect bounded by ``CONNECT_DEADLINE_S``, each failure an ``InputError`` naming the address.
    """
    import ray

    address = address or os.environ.get("RAY_ADDRESS") or None
    if ray.is_initialized():
        return ray
    if address is None or address in LOCAL:
        ray.init(address=address, **_init_kwargs(None if address is None else address))
        return ray
    t0 = time.perf_counter()
    _probe(address)
    _init_with_deadline(ray, address, CONNECT_DEADLINE_S - (time.perf_counter() - t0))
    return ray
