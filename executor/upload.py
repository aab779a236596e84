"""Mission upload through mission_raw: convert, upload, download, compare, retry with backoff.

Why compare: an upload that MAVSDK reports as a success is only trusted once the vehicle's own
copy, downloaded again, matches item by item (command, frame, params, position to 1e-7 deg).
Rejections that a retry cannot fix (unsupported item, too many items) stop at once with the
reason; busy links and time-outs are retried with exponential backoff.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Sequence
from typing import Any

from mavsdk.plugins.mission_raw import MissionItem as MavItem

from executor.link import Link
from missions.errors import FlightError
from missions.mavlink_items import Frame, RawItem

__all__ = ["items_match", "to_mavsdk", "upload_verified"]

log = logging.getLogger("executor.upload")

_FATAL = {
    "UNSUPPORTED",
    "TOO_MANY_MISSION_ITEMS",
    "INVALID_ARGUMENT",
    "INVALID_SEQUENCE",
    "MISSION_TYPE_NOT_CONSISTENT",
    "CURRENT_INVALID",
    "DENIED",
}


def _param(value: float | None) -> float:
    return math.nan if value is None else float(value)


_INT_FRAME: dict[int, int] = {
    Frame.GLOBAL_RELATIVE_ALT: Frame.GLOBAL_RELATIVE_ALT_INT,
    Frame.GLOBAL_RELATIVE_ALT_INT: Frame.GLOBAL_RELATIVE_ALT_INT,
    Frame.GLOBAL: Frame.GLOBAL_INT,
    Frame.GLOBAL_INT: Frame.GLOBAL_INT,
}


def to_mavsdk(items: Sequence[RawItem]) -> list[MavItem]:
    """RawItems as mavsdk MissionItems: positions in degE7 with frame 6 (relative) or 5 (AMSL, the
    integer frames PX4 keeps and downloads), None params as NaN."""
    out = []
    for seq, item in enumerate(items):
        frame = _INT_FRAME.get(item.frame, item.frame)
        position = frame in _INT_FRAME.values()
        out.append(
            MavItem(
                seq=seq,
                frame=int(frame),
                command=int(item.command),
                current=1 if seq == 0 else 0,
                autocontinue=int(item.autocontinue),
                param1=_param(item.param1),
                param2=_param(item.param2),
                param3=_param(item.param3),
                param4=_param(item.param4),
                x=round(item.x * 1e7) if position else round(item.x),
                y=round(item.y * 1e7) if position else round(item.y),
                z=float(item.z),
                mission_type=0,
            )
        )
    return out


def _same_float(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= tol


def items_match(sent: Sequence[MavItem], got: Sequence[Any]) -> str | None:
    """None when the downloaded mission equals the uploaded one, else what differs."""
    if len(sent) != len(got):
        return f"the vehicle holds {len(got)} items, {len(sent)} were sent"
    for a, b in zip(sent, got, strict=True):
        if (a.command, a.frame) != (int(b.command), int(b.frame)):
            return f"item {a.seq}: command/frame {b.command}/{b.frame}, expected {a.command}/{a.frame}"
        for name in ("param1", "param2", "param3", "param4", "z"):
            if not _same_float(float(getattr(a, name)), float(getattr(b, name)), 1e-3):
                return f"item {a.seq}: {name} = {getattr(b, name)}, expected {getattr(a, name)}"
        if abs(int(a.x) - int(b.x)) > 1 or abs(int(a.y) - int(b.y)) > 1:
            return f"item {a.seq}: position differs"
    return None


async def upload_verified(
    link: Link, items: Sequence[RawItem], *, attempts: int = 4, backoff_s: float = 0.5, verify: bool = True
) -> float:
    """Upload ``items`` and check the vehicle's copy; the seconds it took. FlightError when refused."""
    mav_items = to_mavsdk(items)
    last_error = "no attempt"
    started = time.monotonic()
    for attempt in range(1, attempts + 1):
        try:
            await link.call("mission upload", lambda: link.mission.upload_mission(mav_items), timeout_s=60.0)
            if verify:
                got = await link.call("mission download", link.mission.download_mission, timeout_s=60.0)
                mismatch = items_match(mav_items, got)
                if mismatch is not None:
                    raise FlightError(f"uploaded mission does not match: {mismatch}")
            return time.monotonic() - started
        except FlightError as exc:
            last_error = exc.message
            cause = exc.__cause__
            reason = getattr(getattr(cause, "result", None), "name", "")
            if reason in _FATAL:
                raise FlightError(f"the vehicle refused the mission ({reason}): {last_error}") from exc
            log.warning("upload attempt %d/%d failed: %s", attempt, attempts, last_error)
            await asyncio.sleep(backoff_s * 2 ** (attempt - 1))
    raise FlightError(f"mission upload failed after {attempts} attempts: {last_error}")
