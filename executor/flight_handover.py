"""The safe end: failures in the air, the safe way home, the autopilot's landing, landed.

A part of :class:`executor.flight.FlightRunner` (its state: :class:`executor.flight_state.FlightState`).
"""

from __future__ import annotations

import asyncio
import contextlib
import math

from executor.abort import safe_home_items
from executor.flight_state import (
    _MISSION_COMPLETE,
    UNEXPECTED_LIMIT,
    FlightState,
    Phase,
    log,
)
from executor.link import PxMode
from missions.errors import FlightError
from missions.mavlink_items import RawItem

__all__ = ["HandOverSteps"]


class HandOverSteps(FlightState):
    """The safe end."""

    def _in_the_air(self) -> bool:
        snap = self.link.snapshot
        return snap.in_air or (snap.armed and self._left_ground)

    async def _fail_in_the_air(self, exc: FlightError) -> None:
        """Something failed with the vehicle flying: never leave it so; fly the safe way home (or,
        with ``on_failure="hold"``, hold it there for the operator's resume or abort)."""
        hold = self.options.on_failure == "hold" and self.phase is Phase.SURVEYING
        self.journal.record_event(
            "failed_in_air", {"phase": self.phase.value, "error": exc.message, "action": "hold" if hold else "return"}
        )
        action = "holding it there (resume or abort)" if hold else "flying it home"
        self.hub.event("failed_in_air", f"flight {self.number}: {exc.message}; the vehicle is in the air: {action}")
        if hold:
            self.outcome = "failed"
            self._command = "pause"
            return
        if self.phase is Phase.RETURNING:
            await asyncio.sleep(1.0)  # the return itself failed: try it again
            return
        self.outcome = "failed"
        self._previous, self.phase = self.phase, Phase.RETURNING
        self.hub.set_phase(self.phase.value)
        self._safe_home_pending = True

    async def _unexpected_error(self, exc: Exception) -> None:
        """Any other exception: on the ground it is raised as a FlightError (one line, no
        traceback on the console; the traceback goes to the log file); in the air the vehicle is
        flown home or held (``on_failure``), said on the console, in the journal and over MQTT.
        The same error again and again (a bug in the loop itself): PX4's own RTL, then give up the
        flight, handed over loudly."""
        what = f"{type(exc).__name__}: {exc}"
        log.debug("unexpected error in flight %s", self.number, exc_info=exc)
        if not self._in_the_air():
            raise FlightError(f"flight {self.number}: unexpected error ({what})") from exc
        self._unexpected += 1
        if self._unexpected >= UNEXPECTED_LIMIT:
            self.journal.record_event("failed_in_air", {"phase": self.phase.value, "error": what, "rtl": True})
            with contextlib.suppress(FlightError):
                await self.link.call("return to launch", self.link.action.return_to_launch)
            raise FlightError(
                f"flight {self.number}: unexpected error ({what}) {self._unexpected} times in a row: "
                "the autopilot was told to return (RTL)"
            ) from exc
        await self._fail_in_the_air(FlightError(f"unexpected error ({what})"))

    async def _enter_returning(self) -> None:
        snap = self.link.snapshot
        if not snap.in_air:
            self.outcome = "aborted"
            await self._disarm_quietly()
            return
        if self._autopilot_mode is PxMode.LAND:
            self.outcome = "failsafe"
            self.hub.event("failsafe", "the autopilot is landing (failsafe): waiting for touchdown")
            self._safe_home_pending = False
            return
        if self.outcome not in ("stalled", "failed"):
            self.outcome = (
                "low_battery"
                if self._low_battery
                else "failsafe"
                if self._autopilot_mode is PxMode.RTL
                else "aborted"
            )
        self._safe_home_pending = True
        await self._tick_returning()

    def _autopilot_landing(self) -> bool:
        """An autopilot LAND (emergency battery, for one) is never overridden."""
        if self.link.snapshot.mode is PxMode.LAND and self._safe_home_pending:
            self._safe_home_pending = False
            self.hub.event("failsafe", "the autopilot is landing: the safe way home is not flown")
            return True
        return False

    async def start_safe_home(self) -> bool:
        """Send the vehicle the safe way home now and return (the executor is stopping: the
        autopilot flies it alone). False if this flight has nothing to retrace."""
        if not self._in_the_air():
            return False
        self._safe_home_pending = True
        self.outcome = "stopped"
        await self._tick_returning()
        return not self._safe_home_pending

    async def _tick_returning(self) -> None:
        """Upload and start the safe way home, retrying while the link is down."""
        if not self._safe_home_pending or not self.link.snapshot.link_alive():
            return
        if self._autopilot_landing():
            return
        try:
            if self.link.snapshot.mode not in (PxMode.HOLD, PxMode.LAND, PxMode.RTL):
                await self.link.call("pause mission", self.link.mission.pause_mission)
                await self.link.wait_for(
                    lambda s: s.mode is not PxMode.MISSION, timeout_s=10.0, what="HOLD mode"
                )
            if self._autopilot_landing():
                return
            home, last = self._safe_home()
            await self._upload(home, f"safe way home from item {last}")
            if self._autopilot_landing():
                return
            if not await self._start_mission(
                "start safe way home", yield_to_failsafe=self._autopilot_mode is None
            ):
                self._safe_home_pending = False
                self.hub.event("failsafe", "the autopilot's failsafe took over the return")
                return
            self._expect = {PxMode.MISSION, PxMode.LAND}
            self._safe_home_pending = False
            self.hub.event(
                "returning",
                f"flight {self.number}: flying the safe way home ({self.outcome})",
                flight=self.number,
                reason=self.outcome,
                waypoints=len(home),
            )
        except FlightError as exc:
            log.warning("safe way home not started yet: %s", exc.message)
            self.journal.record_event("return_retry", {"error": exc.message})
            await asyncio.sleep(1.0)

    def _safe_home(self) -> tuple[list[RawItem], int]:
        """The safe way home over the whole flight flown so far (not only the current upload)."""
        flown = [
            it.seq
            for it in self._flight_raw
            if it.is_position and it.flight_item is not None and it.flight_item <= self._flown_item
        ]
        last = flown[-1] if flown else 0
        return safe_home_items(self._flight_raw, last), last

    async def _enter_landed(self) -> None:
        self._drain_events()
        self._check_watches(math.inf)
        snap = self.link.snapshot
        if self._lost_in_air and not (
            snap.mode is PxMode.MISSION and snap.mission_state == _MISSION_COMPLETE
        ):
            # Lost in the air, found disarmed on the ground with no mission finished: it did not land
            # by its mission (a restart of the autopilot, a crash, a pilot): say so, re-fly the rest.
            self.outcome = "interrupted"
            self.journal.record_event("vehicle_restarted", {"mode": snap.mode.value})
            self.hub.event(
                "warning",
                f"flight {self.number}: the link was lost in the air and the vehicle is back disarmed on "
                f"the ground in {snap.mode.value} without finishing its mission (a restart or a crash?): "
                "check it before the next flight; the photos not taken are flown again",
            )
        if self.number is not None:
            self.journal.end_flight(self.number, self.outcome)
        self.hub.event(
            "landed",
            f"flight {self.number} landed ({self.outcome})",
            flight=self.number,
            outcome=self.outcome,
            photos=self.captured_this_flight,
        )

