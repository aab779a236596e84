"""The simulator process: links, the simulation loop, message dispatch, faults and the control port.

One asyncio loop runs everything: a 50 Hz wall-clock tick advances the vehicle to the simulated
time (``SimClock``), drains its events into MAVLink and the truth log, and sends the telemetry
streams that are due; incoming datagrams are dispatched as they arrive. Nothing here blocks, so
several clients (the executor on the API link, a ground station on the GCS link) are served at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import signal
import time
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import development as mavlink

from simulator.battery import Battery
from simulator.clock import SimClock
from simulator.commands import NO_ACK, CommandHandler, command_from_message
from simulator.events import Capture, EventQueue, StatusText, Truth
from simulator.faults import FaultError, FaultSpec, fault_from_json
from simulator.link import Address, Link
from simulator.mission import MissionProtocol, MissionStore
from simulator.params import ParamTable
from simulator.px4 import AUTOPILOT_COMPID, CAMERA_COMPID, FlightMode
from simulator.telemetry import Telemetry
from simulator.truth import TruthLog
from simulator.vehicle import Vehicle

__all__ = ["SimOptions", "Simulator"]

log = logging.getLogger("simulator")

TICK_S = 0.02
DEFAULT_HOME = (47.397743, 8.545594, 489.6)


@dataclass
class SimOptions:
    """Everything ``python -m simulator`` can set."""

    host: str = "127.0.0.1"
    api_port: int = 14540
    gcs_port: int = 14550
    no_gcs: bool = False
    api_bind_port: int = 0
    gcs_bind_port: int = 0
    sysid: int = 1
    speed: float = 1.0
    home: tuple[float, float, float] = DEFAULT_HOME
    battery_s: float = 1200.0
    swap_s: float = 1.0
    sih_battery: bool = False
    sih_noise: bool = False  # the estimator errors of PX4 SITL's SIH (simulator.estimator)
    camera: str = "autopilot"
    truth_log: str | None = None
    control_port: int | None = None
    seed: int = 0
    faults: list[FaultSpec] = field(default_factory=list)
    ready_s: float = 3.0
    gps_noise_m: float = 0.0
    wind_ne: tuple[float, float] = (0.0, 0.0)
    upload_window_s: float = 0.5
    armed_lag_s: float = 0.3  # wall seconds from arming to the heartbeat that shows it
    rate_scale: float = 1.0
    params: dict[str, float] = field(default_factory=dict)


class Simulator:
    """A running simulated vehicle; ``await run()`` until ``stop()``."""

    def __init__(self, options: SimOptions) -> None:
        self.o = options
        self.clock = SimClock(options.speed)
        self.events = EventQueue()
        self.params = ParamTable(options.params)
        self.store = MissionStore()
        battery = Battery(self.params, options.battery_s, options.swap_s, options.sih_battery)
        self.vehicle = Vehicle(
            params=self.params,
            battery=battery,
            store=self.store,
            events=self.events,
            home=options.home,
            ready_s=options.ready_s,
            gps_noise_m=options.gps_noise_m,
            sih_noise=options.sih_noise,
            seed=options.seed,
            wind_ne=options.wind_ne,
        )
        self.unix0_us = self.clock.unix_us() - self.clock.boot_us()
        self.telemetry = Telemetry(self.vehicle, options.sysid, self.unix0_us, options.rate_scale)
        self.mission = MissionProtocol(self.store, self.events, options.sysid)
        self.mission.on_uploaded = self._on_uploaded
        self.mission.on_set_current = self._on_set_current
        self.commands = CommandHandler(
            self.vehicle,
            self.telemetry,
            options.camera,
            options.upload_window_s,
            send_message=self._broadcast,
            on_set_current=self._on_set_current,
        )
        self.truth = TruthLog(options.truth_log)
        self.links: list[Link] = []
        self.deny: dict[int, int] = {}
        self.delay: dict[int, tuple[float, int]] = {}
        self._delayed: set[tuple[int, tuple[int, int]]] = set()
        self.scheduled: list[FaultSpec] = []
        self.late_current: list[float] = []  # late_current faults waiting for the next MISSION_SET_CURRENT
        self.upload_drops: list[float] = []  # upload_link_drop faults waiting for the next upload
        self._stop = asyncio.Event()
        self._last_reached = -1
        self._last_mode_key: tuple[object, bool] | None = None
        self._last_current: tuple[int, int, int, int] | None = None
        self._status_id = 0
        self._ready_announced = False
        self._control_server: asyncio.AbstractServer | None = None
        for fault in options.faults:
            if "at" in fault.args:
                self.scheduled.append(fault)
            else:
                self.apply_fault(fault)

    # -- lifecycle ------------------------------------------------------------------------------
    async def run(self) -> None:
        """Open the links and the control port, then tick until stopped."""
        o = self.o
        self.links.append(
            Link("api", o.sysid, (o.host, o.api_port), ("0.0.0.0", o.api_bind_port), self._on_message)
        )
        if not o.no_gcs:
            self.links.append(
                Link("gcs", o.sysid, (o.host, o.gcs_port), ("0.0.0.0", o.gcs_bind_port), self._on_message)
            )
        for link in self.links:
            await link.open()
        if o.control_port is not None:
            self._control_server = await asyncio.start_server(
                self._control_client, "127.0.0.1", o.control_port
            )
        self._truth(
            "start",
            speed=o.speed,
            home=list(o.home),
            camera=o.camera,
            sih_battery=o.sih_battery,
            sih_noise=o.sih_noise,
            battery_s=o.battery_s,
        )
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, self.stop)
        try:
            while not self._stop.is_set():
                try:
                    self.tick()
                except Exception:  # a bug must not take the vehicle off the air: log, keep ticking
                    log.exception("simulation tick failed")
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._stop.wait(), TICK_S)
        finally:
            await self.close()

    def stop(self) -> None:
        """Ask the loop to end (signal handler)."""
        self._stop.set()

    async def close(self) -> None:
        """Close sockets, the control port and the truth log."""
        self._truth("stop")
        for link in self.links:
            link.close()
        if self._control_server is not None:
            self._control_server.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._control_server.wait_closed(), 0.3)
        self.truth.close()

    # -- the tick -------------------------------------------------------------------------------
    def tick(self) -> None:
        """Advance the simulation to now and send what is due."""
        v = self.vehicle
        target = self.clock.now()
        if target > v.t:
            v.step(target - v.t)
        self._run_scheduled_faults()
        self._drain_events()
        self._progress_messages()
        now = time.monotonic()
        mode_key = (v.mode, v.armed)
        if mode_key != self._last_mode_key:
            # An extra HEARTBEAT on a mode change (PX4 waits for the 1 Hz one): at a 30x speed-up one
            # wall second is half a minute of flight, too late for a client that waits on the mode.
            # Arming shows only --armed-lag-s later: PX4's armed flag reaches a client with a
            # later heartbeat than the ack, the lag behind run 3's phantom flights ("started" and
            # "landed" in the same second); the lag stays inside PX4's preflight auto-disarm window.
            # The 1 Hz heartbeats in between go on, saying disarmed (Telemetry.reported_armed).
            stream = self.telemetry.streams["HEARTBEAT"]
            only_armed = self._last_mode_key is not None and mode_key[0] == self._last_mode_key[0]
            arming = v.armed and (self._last_mode_key is None or not self._last_mode_key[1])
            if arming:
                self.telemetry.armed_at = now
            self.telemetry.armed_lag_s = self.o.armed_lag_s
            lagged = only_armed or arming
            stream.next_due = min(stream.next_due, now + self.o.armed_lag_s) if lagged else 0.0
            self._last_mode_key = mode_key
        for msg in self.telemetry.due(now, on_error=lambda name: log.exception("building %s failed", name)):
            self._broadcast(msg, AUTOPILOT_COMPID)
            if msg.get_type() == "HEARTBEAT" and self.o.camera == "mavlink":
                self._broadcast(
                    mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_CAMERA,
                        mavlink.MAV_AUTOPILOT_INVALID,
                        0,
                        0,
                        mavlink.MAV_STATE_ACTIVE,
                        3,
                    ),
                    CAMERA_COMPID,
                )
            if msg.get_type() == "HEARTBEAT" and not self._ready_announced:
                self._ready_announced = True
                api = self.links[0]
                print(
                    f"simulator ready api={self.o.host}:{self.o.api_port} local={api.local_port}", flush=True
                )
        self.mission.tick()

    def _progress_messages(self) -> None:
        """MISSION_ITEM_REACHED and MISSION_CURRENT are sent at once when they change."""
        v = self.vehicle
        if v.seq_reached != self._last_reached and v.seq_reached >= 0:
            self._last_reached = v.seq_reached
            self._broadcast(mavlink.MAVLink_mission_item_reached_message(v.seq_reached), AUTOPILOT_COMPID)
        current = self.telemetry.mission_current()
        key = (current.seq, current.total, current.mission_state, current.mission_mode)
        if key != self._last_current:
            # MISSION_SET_CURRENT is reflected only by the periodic message (PX4 answers nothing else).
            only_seq_changed = self._last_current is not None and key[1:] == self._last_current[1:]
            self._last_current = key
            if not only_seq_changed or v.mode == FlightMode.MISSION:
                self._broadcast(current, AUTOPILOT_COMPID)

    def _drain_events(self) -> None:
        for event in self.events.drain():
            if isinstance(event, StatusText):
                self._send_statustext(event.severity, event.text)
                self._truth("statustext", event.t, severity=event.severity, text=event.text)
            elif isinstance(event, Truth):
                self._truth(event.event, event.t, **event.fields)
            elif isinstance(event, Capture):
                self._send_capture(event)

    def _truth(self, event: str, t: float | None = None, **fields: Any) -> None:
        t_s = self.vehicle.t if t is None else t
        self.truth.write(t_s, (self.unix0_us + t_s * 1e6) / 1e6, event, **fields)

    # -- sending --------------------------------------------------------------------------------
    def _broadcast(self, msg: mavlink.MAVLink_message, compid: int = AUTOPILOT_COMPID) -> None:
        for link in self.links:
            link.send(msg, compid)

    def _send_statustext(self, severity: int, text: str) -> None:
        data = text.encode("utf-8", "replace")
        chunks = [data[i : i + 50] for i in range(0, len(data), 50)] or [b""]
        msg_id = 0
        if len(chunks) > 1:
            self._status_id = self._status_id % 65535 + 1
            msg_id = self._status_id
        for seq, chunk in enumerate(chunks):
            self._broadcast(
                mavlink.MAVLink_statustext_message(severity, chunk, msg_id, seq), AUTOPILOT_COMPID
            )

    def _send_capture(self, cap: Capture) -> None:
        """CAMERA_TRIGGER + CAMERA_IMAGE_CAPTURED from the autopilot, or from camera component 100."""
        utc_us = self.unix0_us + int(cap.t_s * 1e6)
        reported = math.isfinite(cap.reported_lat_deg) and math.isfinite(cap.reported_lon_deg)
        lat, lon = (cap.reported_lat_deg, cap.reported_lon_deg) if reported else (cap.lat_deg, cap.lon_deg)
        alt_amsl = cap.reported_alt_amsl_m if math.isfinite(cap.reported_alt_amsl_m) else cap.alt_amsl_m
        rel_alt = cap.reported_rel_alt_m if math.isfinite(cap.reported_rel_alt_m) else cap.rel_alt_m
        mavlink_camera = self.o.camera == "mavlink"
        if not mavlink_camera and math.isfinite(cap.ground_distance_m):
            # PX4's CAMERA_IMAGE_CAPTURED.relative_alt is gpos.alt - terrain_alt (CameraFeedback.cpp),
            # the range finder's height, not the height above home that GLOBAL_POSITION_INT gives: on
            # PX4 SITL the roof photos came 2.0-2.3 m below the plan's 24 m that way, AMSL 0.8 m.
            rel_alt = cap.ground_distance_m
        fields = dict(
            index=cap.index,
            file=cap.file_name,
            time_utc_us=utc_us,
            time_boot_ms=cap.boot_ms,
            lat=cap.lat_deg,
            lon=cap.lon_deg,
            alt_amsl=cap.alt_amsl_m,
            rel_alt=cap.rel_alt_m,
            yaw=cap.yaw_deg,
            gimbal_pitch=cap.gimbal_pitch_deg,
            gimbal_yaw=cap.gimbal_yaw_deg,
            camera_yaw=cap.camera_yaw_deg,
            reported_lat=lat,
            reported_lon=lon,
            reported_alt_amsl=alt_amsl,  # the message's `alt`: EKF2's AMSL, what the executor geotags
            reported_rel_alt=rel_alt,  # the message's `relative_alt`: the height over the ground
            source=cap.source,
        )
        self.truth.write(cap.t_s, utc_us / 1e6, "capture_missed" if cap.missed else "capture", **fields)
        if cap.missed and not mavlink_camera:
            return
        image = mavlink.MAVLink_camera_image_captured_message(
            cap.boot_ms,
            utc_us,
            0 if mavlink_camera else 1,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(alt_amsl * 1000),
            int(rel_alt * 1000),
            list(cap.q),
            cap.index,
            0 if cap.missed else 1,
            cap.file_name.encode() if mavlink_camera else b"",
        )
        self.commands.captures[cap.index] = (image, CAMERA_COMPID if mavlink_camera else AUTOPILOT_COMPID)
        if mavlink_camera:
            self._broadcast(image, CAMERA_COMPID)
        else:
            self._broadcast(
                mavlink.MAVLink_camera_trigger_message(int(cap.t_s * 1e6), cap.index), AUTOPILOT_COMPID
            )
            self._broadcast(image, AUTOPILOT_COMPID)

    # -- receiving ------------------------------------------------------------------------------
    def _on_message(self, link: Link, addr: Address, msg: mavlink.MAVLink_message) -> None:
        kind = msg.get_type()
        target_sys = getattr(msg, "target_system", None)
        if target_sys is not None and target_sys not in (0, self.o.sysid):
            return
        target_comp = getattr(msg, "target_component", 0)

        def reply(out: mavlink.MAVLink_message, compid: int = AUTOPILOT_COMPID) -> None:
            link.send(out, compid, to=addr)

        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(msg, reply)
        elif kind.startswith("MISSION_"):
            if target_comp in (0, AUTOPILOT_COMPID):
                self.mission.handle(msg, reply)
                if kind == "MISSION_COUNT" and int(msg.count) > 0 and self.upload_drops:
                    seconds = self.upload_drops.pop(0)
                    self._truth("fault", kind="upload_link_drop", seconds=seconds)
                    self.apply_fault(FaultSpec("link_drop", {"seconds": seconds}))
        elif kind == "PARAM_REQUEST_READ" and target_comp in (0, AUTOPILOT_COMPID):
            self._param_read(msg, reply)
        elif kind == "PARAM_REQUEST_LIST" and target_comp in (0, AUTOPILOT_COMPID):
            for param in self.params.all():
                reply(self._param_value(param))
        elif kind == "PARAM_SET" and target_comp in (0, AUTOPILOT_COMPID):
            self._param_set(msg, reply)
        elif kind == "PING" and msg.target_system == 0:
            reply(
                mavlink.MAVLink_ping_message(
                    msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                )
            )
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            reply(mavlink.MAVLink_timesync_message(int(time.time() * 1e9), msg.ts1))

    def _on_command(self, msg: mavlink.MAVLink_message, reply: Any) -> None:
        cmd = command_from_message(msg)
        compid = CAMERA_COMPID if cmd.target_component == CAMERA_COMPID else AUTOPILOT_COMPID

        def send_acks(results: list[int]) -> None:
            for result in results:
                if result != NO_ACK:
                    reply(
                        mavlink.MAVLink_command_ack_message(
                            cmd.command, result, 0, 0, cmd.sender[0], cmd.sender[1]
                        ),
                        compid,
                    )

        if self.deny.get(cmd.command, 0) > 0 and (compid == AUTOPILOT_COMPID or self.o.camera == "mavlink"):
            self.deny[cmd.command] -= 1
            self._truth("fault", kind="deny", command=cmd.command)
            send_acks([mavlink.MAV_RESULT_DENIED])
            return
        key = (cmd.command, cmd.sender)
        if key in self._delayed:
            return  # a retransmission of a command being held
        if cmd.command in self.delay:
            seconds, count = self.delay[cmd.command]
            if count > 0:
                self.delay[cmd.command] = (seconds, count - 1)
                self._delayed.add(key)
                self._truth("fault", kind="delay", command=cmd.command, seconds=seconds)

                def later() -> None:
                    self._delayed.discard(key)
                    send_acks(self.commands.execute(cmd))

                asyncio.get_running_loop().call_later(seconds, later)
                return
        send_acks(self.commands.execute(cmd))

    def _param_value(self, param: Any) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_param_value_message(
            param.name.encode(), param.wire_value(), param.mav_type, len(self.params), param.index
        )

    def _param_read(self, msg: mavlink.MAVLink_message, reply: Any) -> None:
        name = msg.param_id.rstrip("\0") if isinstance(msg.param_id, str) else ""
        param = self.params.by_index(msg.param_index) if msg.param_index >= 0 else self.params.get(name)
        if param is not None:
            reply(self._param_value(param))

    def _param_set(self, msg: mavlink.MAVLink_message, reply: Any) -> None:
        name = msg.param_id.rstrip("\0") if isinstance(msg.param_id, str) else ""
        param = self.params.get(name)
        if param is None:
            return  # PX4 ignores unknown parameters (no PARAM_VALUE)
        param.set_from_wire(float(msg.param_value), int(msg.param_type))
        self._truth("param_set", name=name, value=param.value)
        self._broadcast(self._param_value(param), AUTOPILOT_COMPID)

    # -- mission callbacks ----------------------------------------------------------------------
    def _on_uploaded(self, mission_type: int) -> None:
        if mission_type == 0:
            self._truth("mission_upload", count=len(self.store.items))
            self.vehicle.runner.mission_changed(self.vehicle)

    def _on_set_current(self, seq: int) -> bool:
        if self.late_current:
            seconds = self.late_current.pop(0)
            self.telemetry.hold_current(self.vehicle.store.current, time.monotonic() + seconds)
            self._truth("fault", kind="late_current", seq=seq, seconds=seconds)
        self.vehicle.runner.set_current(self.vehicle, seq)
        self._truth("set_current", seq=seq)
        return True

    # -- faults and control -----------------------------------------------------------------------
    def _run_scheduled_faults(self) -> None:
        due = [f for f in self.scheduled if self.vehicle.t >= f.args["at"]]
        for fault in due:
            self.scheduled.remove(fault)
            self.apply_fault(fault)

    def apply_fault(self, fault: FaultSpec) -> None:
        """Inject one fault now."""
        name = fault.name
        if name == "link_drop":
            until = time.monotonic() + fault.get("seconds", 10.0)
            for link in self.links:
                link.down_until = until
        elif name == "deny":
            self.deny[fault.command] = self.deny.get(fault.command, 0) + int(fault.get("count", 1))
        elif name == "delay":
            self.delay[fault.command] = (fault.get("seconds", 2.0), int(fault.get("count", 1)))
        elif name == "fail_upload":
            self.mission.fail_uploads += int(fault.get("count", 1))
        elif name == "battery_drop":
            self.vehicle.battery.drop_to(fault.get("to", 0.2))
        elif name == "late_current":
            self.late_current.extend([fault.get("seconds", 2.0)] * int(fault.get("count", 1)))
        elif name == "home_shift":
            self.vehicle.shift_home_altitude(fault.get("by", 0.0))
        elif name == "reboot":
            until = time.monotonic() + fault.get("seconds", 3.0)
            for link in self.links:
                link.down_until = until
            self.vehicle.reboot()
        elif name == "upload_link_drop":
            self.upload_drops.append(fault.get("seconds", 3.0))
            self.upload_drops.extend([fault.get("seconds", 3.0)] * (int(fault.get("count", 1)) - 1))
        elif name == "miss_capture":
            if "index" in fault.args:
                self.vehicle.camera.miss_indices.add(int(fault.args["index"]))
            else:
                self.vehicle.camera.miss_next += int(fault.get("count", 1))
        self._truth("fault_injected", fault=name, **fault.args)

    def state(self) -> dict[str, Any]:
        """What ``{"query": "state"}`` answers."""
        v = self.vehicle
        lat, lon = v.latlon()
        return {
            "time_s": round(v.t, 3),
            "mode": v.mode.label,
            "armed": v.armed,
            "landed": v.landed,
            "lat": lat,
            "lon": lon,
            "alt_amsl": v.alt_amsl,
            "rel_alt": v.rel_alt,
            "yaw": v.yaw_deg,
            "speed": math.hypot(v.vn, v.ve),
            "battery": v.battery.remaining,
            "battery_state": v.battery.state.name,
            "battery_swaps": v.battery.swaps,
            "mission_current": self.store.current,
            "mission_count": len(self.store.items),
            "mission_finished": self.store.finished,
            "captures": v.camera.image_index,
            "gimbal_pitch": v.gimbal.pitch_deg,
            "gimbal_yaw": v.gimbal.yaw_deg,
            "gimbal_primary": list(v.gimbal.primary),
            "link_down": any(link.is_down for link in self.links),
            "peers": sum(len(link.peers) for link in self.links),
        }

    def control(self, obj: Any) -> dict[str, Any]:
        """One control-port request -> its answer."""
        if not isinstance(obj, dict):
            return {"ok": False, "error": "request must be a JSON object"}
        if obj.get("query") == "state":
            return {"ok": True, "state": self.state()}
        if "param" in obj:
            name, value = obj.get("param"), obj.get("value")
            if not isinstance(name, str) or self.params.get(name) is None:
                return {"ok": False, "error": f"unknown parameter {name!r}"}
            if not isinstance(value, int | float):
                return {"ok": False, "error": "field 'value' must be a number"}
            self.params.set(name, float(value))
            return {"ok": True}
        if "fault" in obj:
            try:
                fault = fault_from_json(obj)
            except FaultError as exc:
                return {"ok": False, "error": str(exc)}
            self.apply_fault(fault)
            return {"ok": True}
        return {"ok": False, "error": "expected 'query', 'fault' or 'param'"}

    async def _control_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            while not reader.at_eof():
                line = await reader.readline()
                if not line:
                    break
                try:
                    answer = self.control(json.loads(line))
                except json.JSONDecodeError as exc:
                    answer = {"ok": False, "error": f"bad JSON: {exc}"}
                writer.write((json.dumps(answer) + "\n").encode())
                await writer.drain()
        except (ConnectionError, asyncio.IncompleteReadError):
            pass
        finally:
            writer.close()
            with contextlib.suppress(Exception):
                await writer.wait_closed()
