"""The MAVLink link to the autopilot: the mavsdk connection, a telemetry cache and raw-message streams.

Why a cache: the flight state machine decides from one consistent snapshot per tick, and every
telemetry stream keeps flowing (or stops, on a link loss) without blocking it. The HEARTBEAT
custom mode is decoded here because PX4 may acknowledge a mode switch and then reject it: the
heartbeat, not the ack, says which mode the vehicle is really in (FINDINGS.md, run0).

Captures (CAMERA_IMAGE_CAPTURED) and reached items (MISSION_ITEM_REACHED) go into queues with the
snapshot at the moment they arrived, so the executor maps each capture to the mission item that
was current then.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import re
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Coroutine
from dataclasses import dataclass, field, replace
from enum import StrEnum
from types import TracebackType
from typing import Any, TypeVar

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkError
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from executor.geotags import quaternion_to_euler_deg
from executor.mavsdk_log import route_mavsdk_log
from missions.errors import FlightError, InputError

__all__ = ["Capture", "Link", "PxMode", "Reached", "Snapshot", "decode_px4_mode"]

log = logging.getLogger("executor.link")

T = TypeVar("T")

# MAV_MODE_FLAG_SAFETY_ARMED in HEARTBEAT.base_mode.
_ARMED_FLAG = 128
# STATUSTEXT of PX4 refusing a mode switch it had acknowledged (FINDINGS.md, run0).
_REJECTION = re.compile(r"currently not available|not allowed|rejected|denied", re.IGNORECASE)
# A vehicle heartbeat older than this means the link is down.
LINK_TIMEOUT_S = 3.0


class PxMode(StrEnum):
    """PX4 modes the executor cares about, decoded from HEARTBEAT custom_mode."""

    MISSION = "mission"
    HOLD = "hold"
    RTL = "rtl"
    LAND = "land"
    TAKEOFF = "takeoff"
    READY = "ready"
    MANUAL = "manual"
    OTHER = "other"
    UNKNOWN = "unknown"


# PX4 main modes (px4_custom_mode.h) and AUTO sub-modes.
_PX4_AUTO = 4
_PX4_AUTO_SUB = {
    1: PxMode.READY,
    2: PxMode.TAKEOFF,
    3: PxMode.HOLD,
    4: PxMode.MISSION,
    5: PxMode.RTL,
    6: PxMode.LAND,
}
_PX4_MANUAL_MAINS = {1, 2, 3, 5, 7}


def decode_px4_mode(custom_mode: int) -> PxMode:
    """PX4's mode from HEARTBEAT.custom_mode (main mode in byte 2, AUTO sub-mode in byte 3).

    >>> decode_px4_mode(50593792)   # 0x03040000: AUTO.LOITER, as PX4 sent after a rejected start
    <PxMode.HOLD: 'hold'>
    >>> decode_px4_mode(0x04040000)
    <PxMode.MISSION: 'mission'>
    """
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    if main == _PX4_AUTO:
        return _PX4_AUTO_SUB.get(sub, PxMode.OTHER)
    if main in _PX4_MANUAL_MAINS:
        return PxMode.MANUAL
    return PxMode.OTHER if main else PxMode.UNKNOWN


@dataclass(frozen=True)
class Snapshot:
    """What the executor knows about the vehicle right now (NaN/None = not yet received)."""

    heartbeat_t: float = 0.0
    heartbeats: int = 0
    mode: PxMode = PxMode.UNKNOWN
    armed: bool = False
    in_air: bool = False
    latitude_deg: float = math.nan
    longitude_deg: float = math.nan
    absolute_altitude_m: float = math.nan
    relative_altitude_m: float = math.nan
    heading_deg: float = math.nan
    ground_speed_m_s: float = math.nan  # horizontal
    climb_rate_m_s: float = math.nan
    north_m_s: float = math.nan  # the estimate's velocity (predicting where the shutter will find it)
    east_m_s: float = math.nan
    position_t: float = 0.0  # when the last global position arrived (monotonic)
    # The vehicle's clock (time_boot_ms of its gimbal status): waits the vehicle must keep to (a
    # photo's hold) are measured in its time, which a fast-time simulator runs faster than ours.
    boot_s: float = math.nan
    boot_t: float = 0.0  # when boot_s arrived (monotonic)
    clock_rate: float = 1.0  # vehicle seconds per executor second, measured
    battery_remaining: float = math.nan
    gimbal_pitch_deg: float = math.nan
    gimbal_yaw_deg: float = math.nan
    gimbal_roll_deg: float = math.nan
    mission_current: int = -1
    mission_total: int = 0
    # MISSION_CURRENT's mission_state (MISSION_STATE: 2 not started, 3 active, 4 paused, 5 complete),
    # mission_id (PX4's opaque id of the stored mission; 0 = not sent) and arrival time.
    mission_state: int = 0
    mission_id: int = 0
    mission_current_t: float = 0.0
    last_reached: int = -1
    home_latitude_deg: float = math.nan
    home_longitude_deg: float = math.nan
    home_altitude_m: float = math.nan
    health_ok: bool = False
    global_position_ok: bool = False
    home_position_ok: bool = False
    armable: bool = False

    def link_alive(self, now: float | None = None) -> bool:
        """Whether a vehicle heartbeat arrived within :data:`LINK_TIMEOUT_S`."""
        now = time.monotonic() if now is None else now
        return self.heartbeat_t > 0 and now - self.heartbeat_t < LINK_TIMEOUT_S

    @property
    def has_position(self) -> bool:
        """Whether a global position has arrived."""
        return math.isfinite(self.latitude_deg) and math.isfinite(self.longitude_deg)


@dataclass(frozen=True)
class Capture:
    """A CAMERA_IMAGE_CAPTURED as it arrived, with the vehicle state at that moment."""

    t: float
    fields: dict[str, Any]
    snapshot: Snapshot


@dataclass(frozen=True)
class Reached:
    """A MISSION_ITEM_REACHED (PX4 repeats it at ~1 Hz: consumers de-duplicate by seq)."""

    t: float
    seq: int
    snapshot: Snapshot


@dataclass
class _State:
    snap: Snapshot = field(default_factory=Snapshot)


def _mavsdk_error_text(exc: BaseException) -> str:
    result = getattr(exc, "result", None)
    return f"{getattr(result, 'name', result)}" if result is not None else str(exc) or type(exc).__name__


class Link:
    """An open connection to one autopilot; use ``async with Link(url=...) as link``.

    Keyword-only, checked at once: ``url`` is a MAVSDK connection URL (``udpin://0.0.0.0:14540``,
    ``serial:///dev/ttyACM0:57600``); ``connect_timeout_s`` bounds the wait for the autopilot.
    """

    def __init__(self, *, url: str, connect_timeout_s: float = 30.0, command_timeout_s: float = 15.0) -> None:
        if "://" not in url:
            raise InputError(
                "not a MAVSDK connection URL (expected e.g. udpin://0.0.0.0:14540)",
                field="connect",
                source=url,
            )
        if connect_timeout_s <= 0 or command_timeout_s <= 0:
            raise FlightError("timeouts must be positive")
        self.url = url
        self.connect_timeout_s = connect_timeout_s
        self.command_timeout_s = command_timeout_s
        self._state = _State()
        self._mavsdk: Mavsdk | None = None
        self._tasks: asyncio.TaskGroup | None = None
        self._stop = asyncio.Event()
        # Captures and reached items in ONE queue: their order is what maps a photo to its pose.
        self.events: asyncio.Queue[Capture | Reached] = asyncio.Queue()
        self.stale_reached = -1
        self._capture_component: int | None = None  # the component that sent a capture asked for
        # The last STATUSTEXT saying a command or mode switch was refused (PX4 acks some first).
        self.last_rejection: tuple[float, str] = (0.0, "")
        self.status_texts: asyncio.Queue[str] = asyncio.Queue(maxsize=200)
        self._link_was_alive = False
        self._link_ever_lost = False
        # What the vehicle reports about its limits (read once by the preflight).
        self.vehicle_limits: Any = None
        self._clock_ref: tuple[float, float] | None = None  # (monotonic, vehicle seconds) of the first sample
        self.link_events: list[tuple[float, str]] = []

    # -- lifecycle -------------------------------------------------------------------------
    async def __aenter__(self) -> Link:
        route_mavsdk_log()  # libmavsdk's lines through logging, not its own colour-coded stdout
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self._mavsdk = Mavsdk(config)
        try:
            await self._mavsdk.add_any_connection(self.url)
        except MavsdkError as exc:
            self._mavsdk.destroy()
            raise FlightError(f"cannot open the link: {exc}", source=self.url) from exc
        system = await self._mavsdk.first_autopilot(timeout_s=self.connect_timeout_s)
        if system is None:
            self._mavsdk.destroy()
            raise FlightError(f"no autopilot answered within {self.connect_timeout_s:.0f} s", source=self.url)
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.mission = MissionRawAsync(system)
        self.action = ActionAsync(system)
        self.param = ParamAsync(system)
        self.direct = MavlinkDirectAsync(system)
        self._tasks = asyncio.TaskGroup()
        await self._tasks.__aenter__()
        self._start_streams()
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._stop.set()
        assert self._tasks is not None
        for task in list(self._running):
            task.cancel()
        with contextlib.suppress(Exception):
            await self._tasks.__aexit__(None, None, None)
        if self._mavsdk is not None:
            self._mavsdk.destroy()

    def _start_streams(self) -> None:
        assert self._tasks is not None
        streams: dict[str, Callable[[], Coroutine[Any, Any, None]]] = {
            "executor.link.heartbeat": lambda: self._direct("HEARTBEAT", self._on_heartbeat),
            "executor.link.captures": lambda: self._direct("CAMERA_IMAGE_CAPTURED", self._on_capture),
            "executor.link.reached": lambda: self._direct("MISSION_ITEM_REACHED", self._on_reached),
            "executor.link.current": lambda: self._direct("MISSION_CURRENT", self._on_current),
            "executor.link.gimbal": lambda: self._direct("GIMBAL_DEVICE_ATTITUDE_STATUS", self._on_gimbal),
            "executor.link.statustext": lambda: self._direct("STATUSTEXT", self._on_statustext),
            "executor.link.position": lambda: self._follow(
                self.telemetry.subscribe_position, self._on_position
            ),
            "executor.link.velocity": lambda: self._follow(
                self.telemetry.subscribe_velocity_ned, self._on_velocity
            ),
            "executor.link.heading": lambda: self._follow(self.telemetry.subscribe_heading, self._on_heading),
            "executor.link.battery": lambda: self._follow(self.telemetry.subscribe_battery, self._on_battery),
            "executor.link.in_air": lambda: self._follow(self.telemetry.subscribe_in_air, self._on_in_air),
            "executor.link.health": lambda: self._follow(self.telemetry.subscribe_health, self._on_health),
            "executor.link.home": lambda: self._follow(self.telemetry.subscribe_home, self._on_home),
        }
        self._running: list[asyncio.Task[None]] = [
            self._tasks.create_task(make(), name=name) for name, make in streams.items()
        ]
        self._running.append(self._tasks.create_task(self._watch_link(), name="executor.link.watchdog"))

    async def _follow(self, subscribe: Callable[[], AsyncIterator[T]], handle: Callable[[T], None]) -> None:
        """Consume a telemetry stream for the link's lifetime, resubscribing after errors."""
        while not self._stop.is_set():
            try:
                async for value in subscribe():
                    handle(value)
            except MavsdkError as exc:
                log.warning("telemetry stream failed (%s), resubscribing", _mavsdk_error_text(exc))
            except Exception:  # a bad message must not silence the stream for the rest of the flight
                log.exception("telemetry handler failed, resubscribing")
            await asyncio.sleep(0.5)

    async def _direct(self, name: str, handle: Callable[[dict[str, Any], int, int], None]) -> None:
        async def fields() -> AsyncIterator[tuple[dict[str, Any], int, int]]:
            async for message in self.direct.subscribe_message(name):
                try:
                    parsed = json.loads(message.fields_json)
                except (ValueError, TypeError):
                    continue
                yield parsed, int(message.system_id), int(message.component_id)

        def on(item: tuple[dict[str, Any], int, int]) -> None:
            handle(*item)

        await self._follow(fields, on)

    async def _watch_link(self) -> None:
        """Log link loss and recovery (the autopilot's own failsafe acts meanwhile)."""
        while not self._stop.is_set():
            alive = self.snapshot.link_alive()
            if alive != self._link_was_alive:
                kind = "link_restored" if alive else "link_lost"
                if not alive or self._link_ever_lost:
                    self.link_events.append((time.time(), kind))
                    log.warning("MAVLink %s", kind.replace("_", " "))
                self._link_ever_lost = self._link_ever_lost or not alive
                self._link_was_alive = alive
            await asyncio.sleep(0.25)

    # -- handlers ----------------------------------------------------------------------------
    def _update(self, **changes: Any) -> None:
        self._state.snap = replace(self._state.snap, **changes)

    @property
    def snapshot(self) -> Snapshot:
        """The current telemetry snapshot (immutable)."""
        return self._state.snap

    def _on_heartbeat(self, f: dict[str, Any], sysid: int, compid: int) -> None:
        if int(f.get("type", 0)) == 6 or compid != 1:  # 6 = MAV_TYPE_GCS; the autopilot is component 1
            return
        self._update(
            heartbeat_t=time.monotonic(),
            heartbeats=self.snapshot.heartbeats + 1,
            mode=decode_px4_mode(int(f.get("custom_mode", 0))),
            armed=bool(int(f.get("base_mode", 0)) & _ARMED_FLAG),
        )

    def _on_capture(self, f: dict[str, Any], sysid: int, compid: int) -> None:
        self.events.put_nowait(Capture(time.monotonic(), f, self.snapshot))

    def _on_reached(self, f: dict[str, Any], sysid: int, compid: int) -> None:
        if compid != 1:
            return
        seq = int(f.get("seq", -1))
        self._update(last_reached=seq)
        self.events.put_nowait(Reached(time.monotonic(), seq, self.snapshot))

    def _on_current(self, f: dict[str, Any], sysid: int, compid: int) -> None:
        if compid != 1:
            return
        self._update(
            mission_current=int(f.get("seq", -1)),
            mission_total=int(f.get("total", 0) or 0),
            mission_state=int(f.get("mission_state", 0) or 0),
            mission_id=int(f.get("mission_id", 0) or 0),
            mission_current_t=time.monotonic(),
        )

    def _on_gimbal(self, f: dict[str, Any], sysid: int, compid: int) -> None:
        # The vehicle's clock rides on the gimbal status (5 Hz on PX4 with a gimbal): a direct
        # subscription to GLOBAL_POSITION_INT would take that message from MAVSDK's telemetry
        # plugin (position and heading then go stale).
        self._on_clock(f, sysid, compid)
        q = f.get("q")
        if not isinstance(q, list) or len(q) != 4 or not all(isinstance(v, int | float) for v in q):
            return
        roll, pitch, yaw = quaternion_to_euler_deg(q)
        yaw_rel = (yaw + 180.0) % 360.0 - 180.0
        if int(f.get("flags", 0)) & 64 and math.isfinite(self.snapshot.heading_deg):  # YAW_IN_EARTH_FRAME
            yaw_rel = (yaw - self.snapshot.heading_deg + 180.0) % 360.0 - 180.0
        self._update(gimbal_pitch_deg=pitch, gimbal_yaw_deg=yaw_rel, gimbal_roll_deg=roll)

    def _on_statustext(self, f: dict[str, Any], sysid: int, compid: int) -> None:
        text = f.get("text")
        if not isinstance(text, str):
            return
        if _REJECTION.search(text):
            self.last_rejection = (time.monotonic(), text.strip())
        if not self.status_texts.full():
            self.status_texts.put_nowait(text.strip())

    def _on_position(self, p: Any) -> None:
        self._update(
            latitude_deg=p.latitude_deg,
            longitude_deg=p.longitude_deg,
            absolute_altitude_m=p.absolute_altitude_m,
            relative_altitude_m=p.relative_altitude_m,
            position_t=time.monotonic(),
        )

    def _on_clock(self, f: dict[str, Any], sysid: int, compid: int) -> None:
        boot = f.get("time_boot_ms")
        if not isinstance(boot, int | float):
            return
        now, boot_s = time.monotonic(), float(boot) / 1000.0
        if self._clock_ref is None or boot_s < self._clock_ref[1]:  # first sample, or a reboot
            self._clock_ref = (now, boot_s)
        t0, b0 = self._clock_ref
        rate = (boot_s - b0) / (now - t0) if now - t0 > 2.0 else self.snapshot.clock_rate
        self._update(boot_s=boot_s, boot_t=now, clock_rate=max(0.1, rate))

    def vehicle_time_s(self) -> float:
        """The vehicle's clock now (NaN before its first position)."""
        snap = self.snapshot
        return snap.boot_s + (time.monotonic() - snap.boot_t) * snap.clock_rate

    def _on_velocity(self, v: Any) -> None:
        self._update(
            ground_speed_m_s=math.hypot(float(v.north_m_s), float(v.east_m_s)),
            climb_rate_m_s=-float(v.down_m_s),
            north_m_s=float(v.north_m_s),
            east_m_s=float(v.east_m_s),
        )

    def _on_heading(self, h: Any) -> None:
        self._update(heading_deg=float(h.heading_deg) % 360.0)

    def _on_battery(self, b: Any) -> None:
        remaining = float(b.remaining_percent)  # MAVSDK >= 2: percent, 0..100
        if math.isfinite(remaining) and remaining >= 0.0:
            self._update(battery_remaining=remaining / 100.0)

    def _on_in_air(self, in_air: bool) -> None:
        self._update(in_air=bool(in_air))

    def _on_health(self, h: Any) -> None:
        self._update(
            global_position_ok=bool(h.is_global_position_ok),
            home_position_ok=bool(h.is_home_position_ok),
            armable=bool(h.is_armable),
            health_ok=bool(h.is_global_position_ok and h.is_home_position_ok),
        )

    def _on_home(self, h: Any) -> None:
        self._update(
            home_latitude_deg=h.latitude_deg,
            home_longitude_deg=h.longitude_deg,
            home_altitude_m=h.absolute_altitude_m,
        )

    # -- helpers -----------------------------------------------------------------------------
    async def wait_for(
        self, predicate: Callable[[Snapshot], bool], *, timeout_s: float, what: str, poll_s: float = 0.05
    ) -> Snapshot:
        """Wait until ``predicate(snapshot)`` holds; FlightError naming ``what`` on time-out."""
        try:
            async with asyncio.timeout(timeout_s):
                while not predicate(snap := self.snapshot):
                    await asyncio.sleep(poll_s)
        except TimeoutError as exc:
            raise FlightError(f"timed out after {timeout_s:.0f} s waiting for {what}") from exc
        return snap

    async def call(
        self, what: str, factory: Callable[[], Awaitable[T]], *, timeout_s: float | None = None
    ) -> T:
        """Run one mavsdk call with a time-out; its errors become FlightError naming ``what``."""
        try:
            async with asyncio.timeout(timeout_s or self.command_timeout_s):
                return await factory()
        except MavsdkError as exc:
            raise FlightError(f"{what} failed: {_mavsdk_error_text(exc)}") from exc
        except TimeoutError as exc:
            raise FlightError(
                f"{what}: no answer within {timeout_s or self.command_timeout_s:.0f} s"
            ) from exc

    async def send_command_long(
        self,
        command: int,
        params: list[float | None],
        target_component: int = 1,
        timeout_s: float | None = None,
    ) -> int:
        """Send a COMMAND_LONG and return its MAV_RESULT (0 = accepted)."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage

        fields: dict[str, Any] = {
            "target_system": 1,
            "target_component": target_component,
            "command": command,
            "confirmation": 0,
        }
        for i, value in enumerate((params + [None] * 7)[:7], start=1):
            fields[f"param{i}"] = value
        message = MavlinkMessage(
            message_name="COMMAND_LONG",
            system_id=0,
            component_id=0,
            target_system_id=1,
            target_component_id=target_component,
            fields_json=json.dumps(fields),
        )
        ack = await self.call(
            f"command {command}", lambda: self.direct.send_command(message), timeout_s=timeout_s
        )
        try:
            return int(json.loads(ack.fields_json).get("result", -1))
        except (ValueError, TypeError, AttributeError):
            return -1

    async def set_mission_current(self, seq: int, *, timeout_s: float) -> None:
        """MISSION_SET_CURRENT for ``seq`` through MAVSDK's mission plugin. PX4 1.17 handles only this
        message (MAV_CMD_DO_SET_MISSION_CURRENT is not implemented there, mavlink_mission.cpp). The
        mission plugin sends it to the connected system: a MavlinkDirect message addressed to system
        1 never left MAVSDK for PX4 SITL instance 1, which is system 2 ("Sending message failed").
        That plugin waits for a
        MISSION_CURRENT naming ``seq``, which may never come when PX4 is past it at once (a
        non-position item): the caller judges the jump by MISSION_CURRENT itself."""
        await self.call(
            f"set mission current {seq}",
            lambda: self.mission.set_current_mission_item(seq),
            timeout_s=timeout_s,
        )

    async def send_command_int(
        self, command: int, params: list[float], lat_deg: float, lon_deg: float, alt_m: float, frame: int = 5
    ) -> int:
        """Send a COMMAND_INT (positions as degE7, no float32 rounding) and return its MAV_RESULT; frame 5
        (MAV_FRAME_GLOBAL_INT, altitude AMSL) is the only one PX4 accepts."""
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkMessage

        fields: dict[str, Any] = {
            "target_system": 1,
            "target_component": 1,
            "frame": frame,
            "command": command,
            "current": 0,
            "autocontinue": 0,
            "x": int(round(lat_deg * 1e7)),
            "y": int(round(lon_deg * 1e7)),
            "z": alt_m,
        }
        for i, value in enumerate((params + [0.0] * 4)[:4], start=1):
            fields[f"param{i}"] = value
        message = MavlinkMessage(
            message_name="COMMAND_INT",
            system_id=0,
            component_id=0,
            target_system_id=1,
            target_component_id=1,
            fields_json=json.dumps(fields),
        )
        ack = await self.call(f"command {command}", lambda: self.direct.send_command(message))
        try:
            return int(json.loads(ack.fields_json).get("result", -1))
        except (ValueError, TypeError, AttributeError):
            return -1

    async def request_capture(self, index: int) -> bool:
        """Ask for CAMERA_IMAGE_CAPTURED of one image index again (MAV_CMD_REQUEST_MESSAGE, param2 =
        index): the autopilot's camera first, then a MAVLink camera. True if one accepted; the
        message itself arrives on :attr:`events` like a live capture."""
        # Once a component has sent a record, it is the camera: its refusal means "no such image"
        # (asking the other one would only wait out its time-out while the vehicle flies on).
        components = (self._capture_component,) if self._capture_component is not None else (1, 100)
        for component in components:
            try:
                answer = await self.send_command_long(
                    512, [263.0, float(index)], target_component=component, timeout_s=3.0
                )
                if answer == 0:
                    self._capture_component = component
                    return True
            except FlightError:
                continue
        return False

    def drain(self) -> None:
        """Forget queued captures and reached items (a new mission went up).

        PX4 keeps repeating MISSION_ITEM_REACHED of the old mission's last item at ~1 Hz until a
        new item is reached: that seq is remembered as ``stale_reached`` so it is not taken for
        progress in the new mission.
        """
        while not self.events.empty():
            self.events.get_nowait()
        self.stale_reached = self.snapshot.last_reached
        self._update(last_reached=-1)
