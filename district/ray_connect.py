"""Connecting to Ray: a local Ray, or a cluster at ``--ray-address`` that answers within a bounded time.

Ray's own connection code, given an address where nothing answers, retries with backoff for
about 35 s (``ray://``, the client) or waits on the GCS for minutes (``host:port``), and
ends in a traceback; a cluster with token authentication and no token on this machine ends in
a paragraph-long ``AuthenticationError``. Here the address is first probed: a plain TCP
connect (a refused or unreachable port fails at once, a silent host after ``PROBE_S``), then
a gRPC handshake (Ray's client server and its GCS both speak gRPC; a port that accepts and
stays silent, or speaks something else, fails after ``HANDSHAKE_S``). Only an address that
passes both gets Ray's own connect, under a watchdog of ``RAY_CONNECT_S`` (a real head's
client server starts a process per driver, which takes a while on a busy head). Every failure
is one ``InputError`` line naming the address.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from typing import Any

from missions.errors import InputError

__all__ = ["CLIENT_PORT", "HANDSHAKE_S", "PROBE_S", "RAY_CONNECT_S", "connect_ray", "host_port"]

PROBE_S = 6.0  # the TCP probe's limit (a host that drops packets)
HANDSHAKE_S = 8.0  # the gRPC handshake's limit: with start-up, "nothing answers" comes within 30 s
RAY_CONNECT_S = 120.0  # Ray's own connect to an address that speaks gRPC (the head may be busy)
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


def _handshake(address: str) -> None:
    """A gRPC channel to the address must become ready (HTTP/2 settings exchanged) within ``HANDSHAKE_S``.

    Skipped when Ray is told to use TLS (``RAY_USE_TLS``): a plain channel cannot shake hands there.
    """
    if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
        return
    import grpc

    host, port = host_port(address)
    target = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    channel = grpc.insecure_channel(target)
    try:
        grpc.channel_ready_future(channel).result(timeout=HANDSHAKE_S)
    except grpc.FutureTimeoutError as exc:
        raise _bad(
            address, f"{host}:{port} accepts connections but does not speak gRPC (no Ray there?)"
        ) from exc
    finally:
        channel.close()


def _init_kwargs(address: str | None) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"logging_level": "WARNING", "log_to_driver": False}
    if address is None:
        kwargs |= {"include_dashboard": False, "num_cpus": os.cpu_count() or 1}
    elif not address.startswith("ray://"):
        kwargs["include_dashboard"] = False  # the client takes no dashboard option
    return kwargs


class _NotMainThreadNote(logging.Filter):
    """Drops Ray's note that it set no SIGTERM handler (expected: it connects off the main thread)."""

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
        raise _bad(address, f"the Ray cluster did not let this driver connect within {RAY_CONNECT_S:.0f} s")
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

    ``address`` falls back to ``RAY_ADDRESS``; a cluster's address is probed first (TCP, then a
    gRPC handshake) and Ray's connect bounded by ``RAY_CONNECT_S``, each failure an ``InputError``
    naming the address.
    """
    import ray

    address = address or os.environ.get("RAY_ADDRESS") or None
    if ray.is_initialized():
        return ray
    if address is None or address in LOCAL:
        ray.init(address=address, **_init_kwargs(None if address is None else address))
        return ray
    _probe(address)
    _handshake(address)
    _init_with_deadline(ray, address, RAY_CONNECT_S)
    return ray
