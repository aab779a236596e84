"""The stalled-mission watchdog: a mission that stops advancing is not left to fly on its own.

Why (PX4 SITL, run 3): with a small acceptance radius PX4 overshot a waypoint, never came within
the radius again and crept away along the previous->target line (PositionSmoothing aiming 5 m
ahead), hundreds of metres, while the mission item never advanced. Two signs give it away, and
either is enough: the current target gets further away than it ever came (by ``growth_m``), or no
item is done for much longer than the leg should take (twice the time model's leg time, at least
``min_s``). The flight then pauses and flies the safe way home.

>>> watch = StallWatch(growth_m=5.0, min_s=30.0)
>>> watch.update(now=0.0, target_seq=5, distance_m=20.0, leg_time_s=8.0) is None   # new target
True
>>> watch.update(now=4.0, target_seq=5, distance_m=1.0, leg_time_s=8.0) is None    # closing in
True
>>> watch.update(now=9.0, target_seq=5, distance_m=7.5, leg_time_s=8.0)            # moving away
'moving away from item 5: 7.5 m off, it came within 1.0 m'
>>> watch.update(now=9.0, target_seq=6, distance_m=9.0, leg_time_s=8.0) is None    # next item: fresh start
True
>>> watch.update(now=45.0, target_seq=6, distance_m=9.0, leg_time_s=8.0)           # no progress for long
'no progress towards item 6 for 36 s'
"""

from __future__ import annotations

import math

__all__ = ["StallWatch"]


class StallWatch:
    """Follows the distance to the mission's current target; ``update`` says why it stalled, or None."""

    def __init__(self, *, growth_m: float, min_s: float) -> None:
        if growth_m <= 0 or min_s <= 0:
            raise ValueError("growth_m and min_s must be positive")
        self.growth_m = growth_m
        self.min_s = min_s
        self.reset()

    def reset(self) -> None:
        """Forget the target (a new upload, a pause)."""
        self.target_seq = -1
        self.since = 0.0
        self.closest_m = math.inf

    def progress(self, now: float) -> None:
        """Something was done (an item reached, a capture): the clock starts again."""
        self.since = now

    def update(self, *, now: float, target_seq: int, distance_m: float, leg_time_s: float) -> str | None:
        """One look at the target; the reason it stalled, or None."""
        if target_seq != self.target_seq:
            self.target_seq = target_seq
            self.since = now
            self.closest_m = distance_m
            return None
        self.closest_m = min(self.closest_m, distance_m)
        if distance_m > self.closest_m + self.growth_m:
            return (
                f"moving away from item {target_seq}: {distance_m:.1f} m off, "
                f"it came within {self.closest_m:.1f} m"
            )
        waited = now - self.since
        if waited > max(self.min_s, 2.0 * leg_time_s):
            return f"no progress towards item {target_seq} for {waited:.0f} s"
        return None
