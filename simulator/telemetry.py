"""Telemetry messages built from the vehicle state, and the per-message stream rates.

Rates are in WALL time so MAVSDK sees a normal stream at any speed-up; they are lower than PX4's
Onboard link (50 Hz position) to spare the shared CPU, and each can be changed with
MAV_CMD_SET_MESSAGE_INTERVAL like PX4's streams. Field values follow the capture (SYS_STATUS
sensor bits of a healthy SIH vehicle, ESTIMATOR_STATUS flags 1023, GPS fix 3 with 10 satellites,
BATTERY_STATUS voltages/current as SIH reports them).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import development as mavlink

from simulator.battery import ChargeState
from simulator.px4 import FlightMode, base_mode_for, custom_mode_for
from simulator.vehicle import Vehicle

__all__ = ["DEFAULT_RATES_HZ", "Telemetry"]

# Healthy PX4 SITL (from the capture, after "ready").
SENSORS_PRESENT = 50348079
SENSORS_ENABLED = 50413615
SENSORS_HEALTH = 320915519
GPS_BIT = 32  # MAV_SYS_STATUS_SENSOR_GPS
MAV_STATE_UNINIT, MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 0, 3, 4, 5

DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "SYSTEM_TIME": 1.0,
    "GPS_RAW_INT": 5.0,
    "ATTITUDE": 10.0,
    "ATTITUDE_QUATERNION": 10.0,
    "LOCAL_POSITION_NED": 10.0,
    "GLOBAL_POSITION_INT": 10.0,
    "VFR_HUD": 4.0,
    "MISSION_CURRENT": 1.0,
    "MISSION_ITEM_REACHED": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "HOME_POSITION": 0.5,
    "BATTERY_STATUS": 0.5,
    "ESTIMATOR_STATUS": 1.0,
    "GIMBAL_DEVICE_ATTITUDE_STATUS": 5.0,
    "GIMBAL_MANAGER_STATUS": 0.5,
    "ALTITUDE": 2.0,
}


@dataclass
class _Stream:
    name: str
    interval_s: float
    next_due: float = 0.0


class Telemetry:
    """Builds PX4-shaped messages; ``due(now)`` yields the streams to send now."""

    def __init__(self, vehicle: Vehicle, sysid: int, unix0_us: int, rate_scale: float = 1.0) -> None:
        self.v = vehicle
        self.sysid = sysid
        self.armed_lag_s = 0.0  # wall seconds from arming to the first heartbeat that shows it
        self._held_current: tuple[int, float] | None = None  # (seq shown, until monotonic): late_current
        self.armed_at: float | None = None  # wall time of the last arming
        self.unix0_us = unix0_us
        self.streams: dict[str, _Stream] = {
            name: _Stream(name, 1.0 / (hz * rate_scale) if hz > 0 else 0.0)
            for name, hz in DEFAULT_RATES_HZ.items()
        }
        self.builders: dict[str, Callable[[], mavlink.MAVLink_message | None]] = {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "SYSTEM_TIME": self.system_time,
            "GPS_RAW_INT": self.gps_raw_int,
            "ATTITUDE": self.attitude,
            "ATTITUDE_QUATERNION": self.attitude_quaternion,
            "LOCAL_POSITION_NED": self.local_position_ned,
            "GLOBAL_POSITION_INT": self.global_position_int,
            "VFR_HUD": self.vfr_hud,
            "MISSION_CURRENT": self.mission_current,
            "MISSION_ITEM_REACHED": self.mission_item_reached,
            "EXTENDED_SYS_STATE": self.extended_sys_state,
            "HOME_POSITION": self.home_position,
            "BATTERY_STATUS": self.battery_status,
            "ESTIMATOR_STATUS": self.estimator_status,
            "GIMBAL_DEVICE_ATTITUDE_STATUS": self.gimbal_device_attitude_status,
            "GIMBAL_MANAGER_STATUS": self.gimbal_manager_status,
            "ALTITUDE": self.altitude,
            "GIMBAL_MANAGER_INFORMATION": self.gimbal_manager_information,
            "AUTOPILOT_VERSION": self.autopilot_version,
            "STORAGE_INFORMATION": self.storage_information,
        }

    # -- scheduling -----------------------------------------------------------------------------
    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default; False for unknown messages."""
        name = mavlink.mavlink_map[msg_id].msgname if msg_id in mavlink.mavlink_map else None
        if name is None or name not in self.builders:
            return False
        if interval_us < 0:
            interval = 0.0
        elif interval_us == 0:
            hz = DEFAULT_RATES_HZ.get(name, 0.0)
            interval = 1.0 / hz if hz > 0 else 0.0
        else:
            interval = max(interval_us / 1e6, 0.01)
        self.streams.setdefault(name, _Stream(name, interval)).interval_s = interval
        return True

    def due(
        self, now_wall: float, on_error: Callable[[str], None] | None = None
    ) -> list[mavlink.MAVLink_message]:
        """Messages whose stream is due at this wall time (a builder that fails is reported, skipped)."""
        out: list[mavlink.MAVLink_message] = []
        for stream in self.streams.values():
            if stream.interval_s <= 0 or now_wall < stream.next_due:
                continue
            stream.next_due += stream.interval_s
            if stream.next_due <= now_wall:  # late (or forced): restart the cadence from now
                stream.next_due = now_wall + stream.interval_s
            try:
                msg = self.builders[stream.name]()
            except (ValueError, OverflowError, TypeError):
                if on_error is not None:
                    on_error(stream.name)
                continue
            if msg is not None:
                out.append(msg)
        return out

    def build(self, name: str) -> mavlink.MAVLink_message | None:
        """One message by name (REQUEST_MESSAGE), None if we cannot produce it."""
        builder = self.builders.get(name)
        return builder() if builder is not None else None

    # -- messages -------------------------------------------------------------------------------
    @property
    def boot_ms(self) -> int:
        return int(self.v.t * 1000) & 0xFFFFFFFF

    def system_status(self) -> int:
        v = self.v
        if not v.ready:
            return MAV_STATE_UNINIT
        armed = self.reported_armed()
        if armed and (v.failsafe_active or v.battery.state >= ChargeState.CRITICAL):
            return MAV_STATE_CRITICAL
        return MAV_STATE_ACTIVE if armed else MAV_STATE_STANDBY

    def reported_armed(self, now: float | None = None) -> bool:
        """The armed flag as PX4's HEARTBEAT carries it: arming shows only ``armed_lag_s`` (wall)
        after it happened, so the 1 Hz heartbeats in between still say disarmed (PX4 run 3: the
        flag reached the client with a later heartbeat than the arm ack; in MISSION mode left over
        from the last flight such a heartbeat looks like a mission running, disarmed, on the ground)."""
        if not self.v.armed:
            return False
        now = time.monotonic() if now is None else now
        return self.armed_at is None or now - self.armed_at >= self.armed_lag_s

    def heartbeat(self) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR,
            mavlink.MAV_AUTOPILOT_PX4,
            base_mode_for(self.reported_armed()),
            custom_mode_for(self.v.mode),
            self.system_status(),
            3,
        )

    def sys_status(self) -> mavlink.MAVLink_message:
        v = self.v
        health = SENSORS_HEALTH if v.ready else SENSORS_HEALTH & ~GPS_BIT
        return mavlink.MAVLink_sys_status_message(
            SENSORS_PRESENT,
            SENSORS_ENABLED,
            health,
            150,
            int(v.battery.voltage_v() * 1000),
            v.battery.current_ca(v.armed),
            int(round(v.battery.remaining * 100)),
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            1,
        )

    def system_time(self) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_system_time_message(self.unix0_us + int(self.v.t * 1e6), self.boot_ms)

    def gps_raw_int(self) -> mavlink.MAVLink_message:
        v = self.v
        lat, lon = v.reported_latlon()
        speed = math.hypot(v.vn, v.ve)
        cog = int((math.degrees(math.atan2(v.ve, v.vn)) % 360) * 100) if speed > 0.2 else 65535
        fix = 3 if v.ready else 0
        alt_mm = int(v.alt_amsl * 1000)
        return mavlink.MAVLink_gps_raw_int_message(
            int(v.t * 1e6),
            fix,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            alt_mm,
            70,
            110,
            int(speed * 100),
            cog,
            10 if v.ready else 0,
            alt_mm,
            900,
            1780,
            400,
            0,
            0,
        )

    def attitude(self) -> mavlink.MAVLink_message:
        roll, pitch, yaw = self.v.attitude()
        return mavlink.MAVLink_attitude_message(
            self.boot_ms, roll, pitch, yaw, 0.0, 0.0, math.radians(self.v.yaw_rate_deg)
        )

    def attitude_quaternion(self) -> mavlink.MAVLink_message:
        from simulator.gimbal_camera import euler_to_quaternion

        roll, pitch, yaw = self.v.attitude()
        q = euler_to_quaternion(roll, pitch, yaw)
        return mavlink.MAVLink_attitude_quaternion_message(
            self.boot_ms, q[0], q[1], q[2], q[3], 0.0, 0.0, math.radians(self.v.yaw_rate_deg), [0.0] * 4
        )

    def local_position_ned(self) -> mavlink.MAVLink_message:
        v = self.v
        return mavlink.MAVLink_local_position_ned_message(self.boot_ms, v.n, v.e, v.d, v.vn, v.ve, v.vd)

    def global_position_int(self) -> mavlink.MAVLink_message:
        v = self.v
        lat, lon = v.reported_latlon()
        hdg = int((v.yaw_deg % 360.0) * 100) % 36000
        return mavlink.MAVLink_global_position_int_message(
            self.boot_ms,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(v.reported_alt_amsl * 1000),
            int(v.reported_rel_alt * 1000),
            int(v.vn * 100),
            int(v.ve * 100),
            int(v.vd * 100),
            hdg,
        )

    def vfr_hud(self) -> mavlink.MAVLink_message:
        v = self.v
        throttle = 0 if not v.armed else (52 if not v.landed else 10)
        return mavlink.MAVLink_vfr_hud_message(
            float("nan"), math.hypot(v.vn, v.ve), int(v.yaw_deg % 360), throttle, v.alt_amsl, -v.vd
        )

    def hold_current(self, seq: int, until_wall_s: float) -> None:
        """MISSION_CURRENT names ``seq`` until the monotonic ``until_wall_s`` (the late_current fault)."""
        self._held_current = (seq, until_wall_s)

    def mission_current(self) -> mavlink.MAVLink_message:
        store = self.v.store
        held = self._held_current
        shown = store.current
        if held is not None and time.monotonic() < held[1]:
            shown = held[0]
        total = len(store.items)
        if total == 0:
            state, total_field = 1, 65535
        elif store.finished:
            state, total_field = 5, total
        elif self.v.mode == FlightMode.MISSION and self.v.armed:
            state, total_field = 3, total
        elif store.started:
            state, total_field = 4, total
        else:
            state, total_field = 2, total
        mode = 1 if self.v.mode == FlightMode.MISSION else 2
        return mavlink.MAVLink_mission_current_message(min(shown, 65535), total_field, state, mode)

    def mission_item_reached(self) -> mavlink.MAVLink_message | None:
        if self.v.seq_reached < 0:
            return None
        return mavlink.MAVLink_mission_item_reached_message(self.v.seq_reached)

    def extended_sys_state(self) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_extended_sys_state_message(0, self.v.landed_state())

    def home_position(self) -> mavlink.MAVLink_message | None:
        v = self.v
        if not v.ready:
            return None
        return mavlink.MAVLink_home_position_message(
            int(round(v.home[0] * 1e7)),
            int(round(v.home[1] * 1e7)),
            int(v.home_amsl_est * 1000),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(v.t * 1e6),
        )

    def battery_status(self) -> mavlink.MAVLink_message:
        b = self.v.battery
        voltages = [int(b.voltage_v() * 1000)] + [65535] * 9
        consumed = -int(b.consumed_mah / 100) if b.sih else int(b.consumed_mah)
        return mavlink.MAVLink_battery_status_message(
            0,
            1,
            1,
            32767,
            voltages,
            b.current_ca(self.v.armed),
            consumed,
            -1,
            int(round(b.remaining * 100)),
            b.time_remaining_s(),
            int(b.state),
            [0, 0, 0, 0],
            0,
            0,
        )

    def estimator_status(self) -> mavlink.MAVLink_message:
        flags = 1023 if self.v.ready else 0
        return mavlink.MAVLink_estimator_status_message(
            int(self.v.t * 1e6), flags, 0.02, 0.04, 0.01, 0.08, 0.01, float("nan"), 0.12, 0.07
        )

    def gimbal_device_attitude_status(self) -> mavlink.MAVLink_message:
        g = self.v.gimbal
        q = g.device_quaternion()
        return mavlink.MAVLink_gimbal_device_attitude_status_message(
            0, 0, self.boot_ms, g.flags, q, 0.0, 0.0, 0.0, 0, 0.0, 0.0, 1
        )

    def gimbal_manager_status(self) -> mavlink.MAVLink_message:
        g = self.v.gimbal
        return mavlink.MAVLink_gimbal_manager_status_message(
            self.boot_ms, g.flags, 1, g.primary[0], g.primary[1], 0, 0
        )

    def altitude(self) -> mavlink.MAVLink_message:
        v = self.v
        return mavlink.MAVLink_altitude_message(
            int(v.t * 1e6), v.alt_amsl, v.alt_amsl, -v.d, v.rel_alt, float("nan"), float("nan")
        )

    def gimbal_manager_information(self) -> mavlink.MAVLink_message:
        quarter = math.pi / 4
        return mavlink.MAVLink_gimbal_manager_information_message(
            self.boot_ms, 132530, 1, -quarter, quarter, -quarter, quarter, -math.pi, math.pi
        )

    def autopilot_version(self) -> mavlink.MAVLink_message:
        custom = [0, 0, 0, 111, 59, 62, 231, 2]
        return mavlink.MAVLink_autopilot_version_message(
            321791,
            17891392,
            17891392,
            101854463,
            1,
            custom,
            custom,
            [0] * 8,
            0,
            0,
            5283920058631409231 + self.sysid,
            [0] * 18,
        )

    def storage_information(self) -> mavlink.MAVLink_message:
        return mavlink.MAVLink_storage_information_message(
            self.boot_ms, 1, 1, 2, 258019.6, 179457.3, 78562.3, 0.0, 0.0, 0, b"", 0
        )
