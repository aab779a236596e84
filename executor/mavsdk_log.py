"""libmavsdk's own log, routed through Python ``logging`` instead of its colour-coded stdout lines.

Why: libmavsdk prints every message it logs (``[04:06:05|Debug] MAVLink: info: Armed by external
command (system_impl.cpp:390)``) straight to the terminal, interleaved with the executor's lines, so
a console became unreadable. Here each line becomes a log record: the autopilot's STATUSTEXT (the
``MAVLink: <severity>: <text>`` lines) go to ``executor.autopilot`` at INFO, libmavsdk's warnings
and errors to ``executor.mavsdk`` at INFO and WARNING, its debug and info chatter at DEBUG (seen
with ``-v`` only). Refusals PX4 is known to send and the executor retries (FINDINGS run0: "Switching
to Mission is currently not available" right after an upload) are marked as expected.

>>> parse_line("MAVLink: critical: Switching to Mission is currently not available")
('critical', 'Switching to Mission is currently not available')
>>> parse_line("Mission changed") is None
True
"""

from __future__ import annotations

import logging
import re

__all__ = ["EXPECTED_REFUSALS", "parse_line", "route_mavsdk_log"]

autopilot_log = logging.getLogger("executor.autopilot")
mavsdk_log = logging.getLogger("executor.mavsdk")

_STATUSTEXT = re.compile(r"^MAVLink:\s*(\w+):\s*(.*)$", re.DOTALL)
# What PX4 says when the executor's start comes too early; the executor waits and retries.
EXPECTED_REFUSALS = re.compile(r"currently not available", re.IGNORECASE)
_routed = False


def parse_line(message: str) -> tuple[str, str] | None:
    """(severity, text) of a relayed autopilot STATUSTEXT, or None for libmavsdk's own lines."""
    match = _STATUSTEXT.match(message.strip())
    if match is None:
        return None
    return match.group(1).lower(), match.group(2).strip()


def _handle(level_name: str, message: str, file: str | None, line: int) -> bool:
    statustext = parse_line(message)
    if statustext is not None:
        severity, text = statustext
        if EXPECTED_REFUSALS.search(text):
            autopilot_log.info("%s (expected right after an upload: the executor waits and retries)", text)
        elif severity == "debug":
            autopilot_log.debug("%s", text)
        else:
            autopilot_log.info("%s", text)
        return True
    where = f" ({file}:{line})" if file else ""
    if level_name == "ERROR":
        mavsdk_log.warning("%s%s", message, where)
    elif level_name == "WARN":
        mavsdk_log.info("%s%s", message, where)
    else:
        mavsdk_log.debug("%s%s", message, where)
    return True  # libmavsdk prints nothing itself


def route_mavsdk_log() -> None:
    """Subscribe once per process (libmavsdk has one global log callback)."""
    global _routed
    if _routed:
        return
    try:
        from mavsdk.logging import log_subscribe
    except ImportError:  # an older binding: its own printing stays
        return

    def callback(level: object, message: str, file: str | None, line: int) -> bool:
        return _handle(getattr(level, "name", str(level)), message, file, line)

    log_subscribe(callback)
    _routed = True
