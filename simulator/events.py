"""What the vehicle tells the outside world: small event records queued by the model, drained by the app.

The physics and navigator never touch sockets or files; they append events here and the
application turns them into MAVLink messages (STATUSTEXT, CAMERA_IMAGE_CAPTURED, ...) and truth-log
lines. That keeps the model testable without a network.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Capture", "EventQueue", "StatusText", "Truth"]

SEV_EMERGENCY, SEV_CRITICAL, SEV_WARNING, SEV_INFO = 0, 2, 4, 6


@dataclass(frozen=True)
class StatusText:
    """A STATUSTEXT line with its MAV_SEVERITY."""

    severity: int
    text: str
    t: float | None = None


@dataclass(frozen=True)
class Capture:
    """One camera shot with the true pose at the shot (what CAMERA_IMAGE_CAPTURED reports)."""

    t_s: float
    boot_ms: int
    utc_us: int
    index: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    rel_alt_m: float
    yaw_deg: float
    gimbal_pitch_deg: float
    gimbal_yaw_deg: float
    camera_yaw_deg: float
    q: tuple[float, float, float, float]
    file_name: str
    missed: bool = False
    source: str = ""
    # What the estimator reported at the shot (the GNSS drift included); NaN = the truth.
    reported_lat_deg: float = float("nan")
    reported_lon_deg: float = float("nan")
    reported_alt_amsl_m: float = float("nan")
    reported_rel_alt_m: float = float("nan")
    # PX4's camera_feedback reports the height above EKF2's terrain estimate (the SIH range finder
    # over flat ground), not above home: the true height over the ground here (no terrain modelled).
    ground_distance_m: float = float("nan")


@dataclass(frozen=True)
class Truth:
    """A truth-log record: event name plus fields."""

    event: str
    fields: dict[str, Any] = field(default_factory=dict)
    t: float | None = None  # simulated time it happened (stamped by the queue's clock)


@dataclass
class EventQueue:
    """FIFO of events produced during a tick."""

    items: list[object] = field(default_factory=list)
    now: Callable[[], float] | None = None

    def _stamp(self) -> float | None:
        return self.now() if self.now is not None else None

    def text(self, severity: int, text: str) -> None:
        """Queue a STATUSTEXT."""
        self.items.append(StatusText(severity, text, self._stamp()))

    def truth(self, event: str, **fields: Any) -> None:
        """Queue a truth-log record, stamped with the simulated time."""
        self.items.append(Truth(event, fields, self._stamp()))

    def push(self, item: object) -> None:
        """Queue any event record."""
        self.items.append(item)

    def drain(self) -> list[object]:
        """Take every queued event, oldest first."""
        items, self.items = self.items, []
        return items
