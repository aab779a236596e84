"""The stalled-mission watchdog: a mission that stops advancing is not left to fly on its own.

Why (PX4 SITL, run 3): with a small acceptance radius PX4 overshot a waypoint, never came within
the radius again and crept away along the previous->target line (PositionSmoothing aiming 5 m
ahead), hundreds of metres, while the mission item never advanced. Two signs give it away, and
either is enough: the current target gets further away than it ever came (by ``growth_m``) and
stays so for ``confirm_s``, or no item is done for much longer than the leg should take (twice
the time model's leg time, at least ``min_s``). The flight then pauses and flies the safe way home.

Time counts on two clocks, the executor's and the vehicle's (its reported boot time), and a sign
must hold on both. A real vehicle keeps the wall's pace, so the two agree. A simulated one does
not: PX4 SITL in lockstep slows down on a loaded machine, where the executor's clock alone would
call ordinary legs stalled; the project's simulator runs 20x faster, where the vehicle's clock
alone would. The confirmation window is there because position and MISSION_ITEM_REACHED come on
separate streams: a position read before its item's REACHED puts the vehicle past a waypoint it
has already reached (10 m at the simulator's 20x), and one such sample would send a flight home
(likely what happened once in CI on 2 cores, in drift and gusts).

>>> watch = StallWatch(growth_m=5.0, min_s=30.0, confirm_s=2.0)
>>> watch.update(now=0.0, vehicle_s=0.0, target_seq=5, distance_m=20.0, leg_time_s=8.0) is None
True
>>> watch.update(now=4.0, vehicle_s=4.0, target_seq=5, distance_m=1.0, leg_time_s=8.0) is None
True
>>> watch.update(now=9.0, vehicle_s=9.0, target_seq=5, distance_m=7.5, leg_time_s=8.0) is None  # one sample
True
>>> watch.update(now=11.0, vehicle_s=11.0, target_seq=5, distance_m=9.0, leg_time_s=8.0)        # and still
'moving away from item 5: 9.0 m off, it came within 1.0 m'
>>> watch.update(now=11.0, vehicle_s=11.0, target_seq=6, distance_m=9.0, leg_time_s=8.0) is None
True
>>> watch.update(now=47.0, vehicle_s=47.0, target_seq=6, distance_m=9.0, leg_time_s=8.0)
'no progress towards item 6 for 36 s'
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["StallWatch"]


@dataclass(frozen=True)
class _Instant:
    """A moment on both clocks (vehicle NaN: the vehicle sends no clock)."""

    wall_s: float
    vehicle_s: float

    def elapsed_to(self, later: _Instant) -> float:
        """Seconds from here to ``later`` on the slower of the two clocks."""
        wall = later.wall_s - self.wall_s
        if math.isfinite(self.vehicle_s) and math.isfinite(later.vehicle_s):
            return min(wall, later.vehicle_s - self.vehicle_s)
        return wall


class StallWatch:
    """Follows the distance to the mission's current target; ``update`` says why it stalled, or None."""

    def __init__(self, *, growth_m: float, min_s: float, confirm_s: float = 2.0) -> None:
        if growth_m <= 0 or min_s <= 0 or confirm_s < 0:
            raise ValueError("growth_m and min_s must be positive, confirm_s not negative")
        self.growth_m = growth_m
        self.min_s = min_s
        self.confirm_s = confirm_s
        self.reset()

    def reset(self) -> None:
        """Forget the target (a new upload, a pause)."""
        self.target_seq = -1
        self.since = _Instant(0.0, math.nan)
        self.closest_m = math.inf
        self._away_since: _Instant | None = None

    def progress(self, now: float, vehicle_s: float = math.nan) -> None:
        """Something was done (an item reached, a capture): the clock starts again."""
        self.since = _Instant(now, vehicle_s)

    def update(
        self,
        *,
        now: float,
        vehicle_s: float = math.nan,
        target_seq: int,
        distance_m: float,
        leg_time_s: float,
    ) -> str | None:
        """One look at the target at ``now`` (executor s) / ``vehicle_s``; why it stalled, or None."""
        instant = _Instant(now, vehicle_s)
        if target_seq != self.target_seq:
            self.target_seq = target_seq
            self.since = instant
            self.closest_m = distance_m
            self._away_since = None
            return None
        self.closest_m = min(self.closest_m, distance_m)
        if distance_m > self.closest_m + self.growth_m:
            self._away_since = self._away_since or instant
            if self._away_since.elapsed_to(instant) >= self.confirm_s:
                return (
                    f"moving away from item {target_seq}: {distance_m:.1f} m off, "
                    f"it came within {self.closest_m:.1f} m"
                )
        else:
            self._away_since = None
        waited = self.since.elapsed_to(instant)
        if waited > max(self.min_s, 2.0 * leg_time_s):
            return f"no progress towards item {target_seq} for {waited:.0f} s"
        return None
