"""The executor's wire payloads (MQTT and the local control socket), as pydantic models.

Topics, under ``archcapture/v1/<vehicle-id>/``: ``status`` (retained, :class:`Status`; the last
will says ``offline``), ``telemetry`` (:class:`Telemetry`, ~1 Hz), ``progress`` (:class:`Progress`),
``geotag`` (:class:`executor.geotags.Geotag`), ``event`` (:class:`Event`), ``cmd``
(:class:`Command`, from operators) and ``cmd/reply`` (:class:`CommandReply`).

>>> Command.model_validate_json('{"command": "pause", "id": "7"}').command
'pause'
>>> Command.model_validate_json('{"command": "explode"}')  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
pydantic_core._pydantic_core.ValidationError: 1 validation error for Command
...
"""

from __future__ import annotations

import time
from datetime import UTC, datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = [
    "TOPIC_ROOT",
    "Command",
    "CommandName",
    "CommandReply",
    "Event",
    "Progress",
    "Status",
    "Telemetry",
    "topic",
    "utc_now",
]

TOPIC_ROOT = "archcapture/v1"

CommandName = Literal["start", "pause", "resume", "abort", "continue", "status"]


def utc_now() -> str:
    """ISO 8601 UTC time with milliseconds and a Z."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


def topic(vehicle_id: str, leaf: str) -> str:
    """The full topic of ``leaf`` for one vehicle."""
    return f"{TOPIC_ROOT}/{vehicle_id}/{leaf}"


class _Wire(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Command(_Wire):
    """An operator command; ``token`` must match the configured command token when one is set."""

    command: CommandName
    id: str | None = Field(default=None, max_length=64, description="echoed in the reply")
    token: str | None = Field(default=None, max_length=256)
    survey: str | None = Field(
        default=None, max_length=512, description="for start: a file in the missions folder"
    )


class CommandReply(_Wire):
    """The answer to a command: accepted or why not."""

    id: str | None = None
    command: str | None = None
    accepted: bool
    error: str | None = None
    phase: str
    utc: str = Field(default_factory=utc_now)


class Status(_Wire):
    """Retained vehicle/executor status; ``offline`` is also the last will."""

    state: Literal["online", "offline"]
    vehicle_id: str
    phase: str = "idle"
    survey: str | None = None
    run_dir: str | None = None
    utc: str = Field(default_factory=utc_now)


class Telemetry(_Wire):
    """The vehicle at about 1 Hz."""

    latitude_deg: float | None
    longitude_deg: float | None
    relative_altitude_m: float | None
    heading_deg: float | None
    battery: float | None = Field(description="remaining fraction 0..1")
    mode: str
    armed: bool
    in_air: bool
    link_alive: bool
    gimbal_pitch_deg: float | None = None
    mission_item: int = -1
    utc: str = Field(default_factory=utc_now)


class Progress(_Wire):
    """Where the survey stands."""

    phase: str
    flight: int
    photos_done: int
    photos_total: int
    flight_photos_done: int = 0
    flight_photos_total: int = 0
    flights_total: int | None = None  # flights flown plus those the re-split still plans
    eta_s: float | None = None
    utc: str = Field(default_factory=utc_now)


class Event(_Wire):
    """Something an operator should know: battery swap needed, failsafe, link loss, errors."""

    kind: str
    message: str
    detail: dict[str, object] = Field(default_factory=dict)
    utc: str = Field(default_factory=utc_now)
    t_mono: float = Field(default_factory=time.monotonic, exclude=True)
