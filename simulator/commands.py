"""COMMAND_LONG / COMMAND_INT handling with PX4's acknowledgements.

Result codes follow the capture where it covers a command (e.g. DO_SET_MODE is acked twice, the
second ack TEMPORARILY_REJECTED when the mode is not available, as in run0; CONDITION_YAW is
UNSUPPORTED; REQUEST_MESSAGE for camera information is DENIED on the autopilot; IMAGE_START_CAPTURE
to the autopilot is UNSUPPORTED; REQUEST_CAMERA_INFORMATION and SET_CAMERA_MODE get no ack) and
PX4's commander/navigator otherwise. ``execute`` returns the acks to send; the application adds
the fault injection (deny/delay) around it.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import development as mavlink

from simulator.events import SEV_CRITICAL
from simulator.px4 import AUTOPILOT_COMPID, CAMERA_COMPID, FlightMode, mode_from_custom
from simulator.telemetry import Telemetry
from simulator.vehicle import Vehicle

__all__ = ["NO_ACK", "Command", "CommandHandler"]

log = logging.getLogger("simulator.commands")

NO_ACK = -1
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMP_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED
FORCE_MAGIC = 21196
# Messages PX4's REQUEST_MESSAGE answers on the autopilot (others: DENIED, as in the capture).
REQUESTABLE = {
    148: "AUTOPILOT_VERSION",
    242: "HOME_POSITION",
    280: "GIMBAL_MANAGER_INFORMATION",
    147: "BATTERY_STATUS",
    245: "EXTENDED_SYS_STATE",
    1: "SYS_STATUS",
    2: "SYSTEM_TIME",
    24: "GPS_RAW_INT",
    30: "ATTITUDE",
    31: "ATTITUDE_QUATERNION",
    32: "LOCAL_POSITION_NED",
    33: "GLOBAL_POSITION_INT",
    74: "VFR_HUD",
    42: "MISSION_CURRENT",
    230: "ESTIMATOR_STATUS",
    285: "GIMBAL_DEVICE_ATTITUDE_STATUS",
    281: "GIMBAL_MANAGER_STATUS",
    0: "HEARTBEAT",
    141: "ALTITUDE",
}
UPLOAD_START_WINDOW_S = 0.5
# PX4 1.17's mavlink_receiver takes COMMAND_INT in MAV_FRAME_GLOBAL_INT only (param7 AMSL); any other
# frame (0 GLOBAL, 3/6 relative, ...) is acked MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME (9, newer than
# this pymavlink's enum; MAVSDK reports it as ERROR) with "frame invalid for command N" on the console.
FRAME_GLOBAL_INT = 5
UNSUPPORTED_MAV_FRAME = 9
NAN_AS_INT = 0x7FF80000  # a float NaN sent as an int32 x/y: PX4 denies the command


@dataclass
class Command:
    """A command as received (COMMAND_INT x/y are converted to degrees in param5/param6)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    sender: tuple[int, int]
    target_component: int
    is_int: bool = False
    frame: int = 0  # COMMAND_INT frame (PX4 takes 5, MAV_FRAME_GLOBAL_INT, only)
    nan_as_int: bool = False  # COMMAND_INT whose x and y are a float NaN's bits

    @property
    def p(self) -> tuple[float, float, float, float, float, float, float]:
        return self.params


def command_from_message(msg: mavlink.MAVLink_message) -> Command:
    """Normalise COMMAND_LONG and COMMAND_INT."""
    sender = (msg.get_srcSystem(), msg.get_srcComponent())
    if msg.get_type() == "COMMAND_INT":
        lat = msg.x / 1e7 if msg.x not in (0, 0x7FFFFFFF) else (float("nan") if msg.x == 0x7FFFFFFF else 0.0)
        lon = msg.y / 1e7 if msg.y not in (0, 0x7FFFFFFF) else (float("nan") if msg.y == 0x7FFFFFFF else 0.0)
        params = (msg.param1, msg.param2, msg.param3, msg.param4, lat, lon, msg.z)
        return Command(
            int(msg.command),
            tuple(float(x) for x in params),
            sender,  # type: ignore[arg-type]
            int(msg.target_component),
            True,
            int(msg.frame),
            msg.x == NAN_AS_INT and msg.y == NAN_AS_INT,
        )
    params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
    return Command(
        int(msg.command),
        tuple(float(x) for x in params),
        sender,  # type: ignore[arg-type]
        int(msg.target_component),
    )


def _fin(x: float) -> bool:
    return math.isfinite(x)


MAX_ALT_OFFSET_M = 10000.0
MAX_HOME_SHIFT_M = 100.0  # a DO_SET_HOME altitude this far from the estimate is refused


def _valid_latlon(lat: float, lon: float) -> bool:
    """Unset (NaN) or a real coordinate; anything else is refused rather than flown to."""
    if not _fin(lat) and not _fin(lon):
        return True
    return _fin(lat) and _fin(lon) and abs(lat) <= 90.0 and abs(lon) <= 180.0


@dataclass
class CommandHandler:
    """Executes commands against the vehicle; returns the MAV_RESULTs to ack (NO_ACK = none)."""

    vehicle: Vehicle
    telemetry: Telemetry
    camera_mode: str = "autopilot"
    upload_start_window_s: float = UPLOAD_START_WINDOW_S
    send_message: Callable[[mavlink.MAVLink_message, int], None] = field(default=lambda m, c: None)
    on_set_current: Callable[[int], None] = field(default=lambda seq: None)
    # Every CAMERA_IMAGE_CAPTURED sent, by image index, with its sender component (for re-requests).
    captures: dict[int, tuple[mavlink.MAVLink_message, int]] = field(default_factory=dict)

    def execute(self, cmd: Command) -> list[int]:
        """Handle one command for component ``cmd.target_component``."""
        target = cmd.target_component
        # PX4 checks a COMMAND_INT's x/y and frame before its target (mavlink_receiver.cpp).
        if cmd.is_int and cmd.nan_as_int:
            log.warning("x/y invalid of command %d", cmd.command)
            return [DENIED]
        if cmd.is_int and cmd.frame != FRAME_GLOBAL_INT:
            log.warning("frame invalid for command %d (frame %d)", cmd.command, cmd.frame)
            return [UNSUPPORTED_MAV_FRAME]
        if target == CAMERA_COMPID:
            if self.camera_mode != "mavlink":
                return [NO_ACK]  # nobody there (PX4 SITL has no camera component)
            return self._camera(cmd)
        if target not in (0, AUTOPILOT_COMPID):
            return [NO_ACK]
        handler = self._handlers().get(cmd.command)
        if handler is None:
            return [UNSUPPORTED]
        return handler(cmd)

    def _handlers(self) -> dict[int, Callable[[Command], list[int]]]:
        return {
            400: self._arm_disarm,
            176: self._set_mode,
            300: self._mission_start,
            22: self._takeoff,
            21: self._land,
            20: self._rtl,
            192: self._reposition,
            178: self._change_speed,
            115: lambda c: [UNSUPPORTED],
            1000: self._gimbal_pitchyaw,
            1001: self._gimbal_configure,
            205: self._mount_control,
            204: lambda c: [ACCEPTED],
            197: self._roi_none,
            195: self._roi_location,
            512: self._request_message,
            511: self._set_message_interval,
            520: self._autopilot_capabilities,
            203: self._digicam,
            2003: self._trigger_control,
            206: self._trigg_dist,
            214: self._trigg_interval,
            2000: self._image_start_autopilot,
            2001: lambda c: [UNSUPPORTED],
            521: lambda c: [NO_ACK],
            530: lambda c: [NO_ACK],
            522: lambda c: [UNSUPPORTED],
            527: lambda c: [UNSUPPORTED],
            2504: lambda c: [UNSUPPORTED],
            2505: lambda c: [UNSUPPORTED],
            525: self._storage_information,
            224: self._set_mission_current,
            179: self._set_home,
            246: self._reboot,
        }

    # -- arming and modes -----------------------------------------------------------------------
    def _arm_disarm(self, cmd: Command) -> list[int]:
        v = self.vehicle
        arm = cmd.p[0] >= 0.5
        force = int(cmd.p[1]) == FORCE_MAGIC if _fin(cmd.p[1]) else False
        if arm:
            if v.armed:
                return [ACCEPTED]
            reason = v.arm_denied_reason()
            if reason is not None and not force:
                v.events.text(SEV_CRITICAL, reason)
                return [DENIED]
            v.arm()
            return [ACCEPTED]
        if not v.armed:
            return [ACCEPTED]
        if not v.landed and not force:
            v.events.text(SEV_CRITICAL, "Disarming denied: not landed")
            return [DENIED]
        v.disarm("Disarmed by external command")
        return [ACCEPTED]

    def _upload_window_open(self) -> bool:
        return time.monotonic() - self.vehicle.store.uploaded_at_wall < self.upload_start_window_s

    def _switch(self, mode: FlightMode) -> list[int]:
        """PX4 acks a mode command, then acks again with the outcome."""
        v = self.vehicle
        reason = v.mode_unavailable_reason(mode)
        if reason is None and mode == FlightMode.MISSION and self._upload_window_open():
            reason = "Switching to Mission is currently not available"
        if reason is not None:
            v.events.text(SEV_CRITICAL, reason)
            return [ACCEPTED, TEMP_REJECTED]
        v.set_mode(mode)
        return [ACCEPTED, ACCEPTED]

    def _set_mode(self, cmd: Command) -> list[int]:
        base = int(cmd.p[0]) if _fin(cmd.p[0]) else 0
        if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return [UNSUPPORTED]
        main = int(cmd.p[1]) if _fin(cmd.p[1]) else 0
        sub = int(cmd.p[2]) if _fin(cmd.p[2]) else 0
        mode = mode_from_custom(main, sub)
        if mode is None:
            return [UNSUPPORTED]
        return self._switch(mode)

    def _mission_start(self, cmd: Command) -> list[int]:
        v = self.vehicle
        first = int(cmd.p[0]) if _fin(cmd.p[0]) else 0
        if 0 < first < len(v.store.items):
            v.store.current = first
        results = self._switch(FlightMode.MISSION)
        return [results[-1]]

    def _takeoff(self, cmd: Command) -> list[int]:
        v = self.vehicle
        if not v.landed:
            return [ACCEPTED]
        alt_amsl = cmd.p[6]
        if _fin(alt_amsl) and not 0 < alt_amsl - v.home[2] < 1000:
            return [DENIED]
        v.takeoff_alt = alt_amsl - v.home[2] if _fin(alt_amsl) else v.params["MIS_TAKEOFF_ALT"]
        v.takeoff_alt = max(1.0, v.takeoff_alt)
        results = self._switch(FlightMode.TAKEOFF)
        return [results[-1]]

    def _land(self, cmd: Command) -> list[int]:
        return [self._switch(FlightMode.LAND)[-1]]

    def _rtl(self, cmd: Command) -> list[int]:
        return [self._switch(FlightMode.RTL)[-1]]

    def _reposition(self, cmd: Command) -> list[int]:
        v = self.vehicle
        if not v.armed or v.landed:
            return [TEMP_REJECTED]
        p = list(cmd.p)
        if not _valid_latlon(p[4], p[5]) or (_fin(p[6]) and abs(p[6] - v.home[2]) > MAX_ALT_OFFSET_M):
            return [DENIED]
        # PX4's navigator reads DO_REPOSITION param4 as radians (MAVSDK's goto_location sends radians).
        yaw_deg = math.degrees(p[3]) if _fin(p[3]) else None
        v.reposition(
            p[4] if _fin(p[4]) else None,
            p[5] if _fin(p[5]) else None,
            p[6] if _fin(p[6]) else None,
            yaw_deg,
            p[0] if _fin(p[0]) and p[0] > 0 else None,
        )
        return [ACCEPTED]

    def _change_speed(self, cmd: Command) -> list[int]:
        if _fin(cmd.p[1]) and cmd.p[1] > 0:
            self.vehicle.cruise_m_s = min(cmd.p[1], self.vehicle.params["MPC_XY_VEL_MAX"])
        return [ACCEPTED]

    def _set_mission_current(self, cmd: Command) -> list[int]:
        seq = int(cmd.p[0]) if _fin(cmd.p[0]) else -1
        if not 0 <= seq < len(self.vehicle.store.items):
            return [DENIED]
        self.on_set_current(seq)
        return [ACCEPTED]

    def _set_home(self, cmd: Command) -> list[int]:
        """DO_SET_HOME: param1 1 = here; else the given location. PX4 keeps a home set so (a
        "manual" home) over the next arming. Only the altitude is modelled: RTL still heads for the
        point the vehicle booted at, which the executor keeps as home anyway."""
        v = self.vehicle
        if cmd.p[0] >= 0.5:
            v.set_home_altitude(v.reported_alt_amsl)
            return [ACCEPTED]
        alt = cmd.p[6]
        if not _fin(alt) or abs(alt - v.reported_alt_amsl) > MAX_HOME_SHIFT_M:
            return [DENIED]
        v.set_home_altitude(alt)
        return [ACCEPTED]

    def _reboot(self, cmd: Command) -> list[int]:
        self.vehicle.events.text(SEV_CRITICAL, "System does not support shutdown")
        return [UNSUPPORTED]

    # -- gimbal ---------------------------------------------------------------------------------
    def _gimbal_pitchyaw(self, cmd: Command) -> list[int]:
        result = self.vehicle.gimbal.pitch_yaw(cmd.sender, cmd.p[0], cmd.p[1], cmd.p[4])
        if not result.accepted:
            log.info(result.reason)
        return [ACCEPTED if result.accepted else DENIED]

    def _gimbal_configure(self, cmd: Command) -> list[int]:
        # -2 means the autopilot itself (MAVLink spec, PX4 gimbal manager), even when a client sends it.
        self.vehicle.gimbal.configure(cmd.sender, cmd.p[0], cmd.p[1])
        return [ACCEPTED]

    def _mount_control(self, cmd: Command) -> list[int]:
        self.vehicle.gimbal.mount_control(cmd.p[0], cmd.p[2])
        return [ACCEPTED]

    def _roi_none(self, cmd: Command) -> list[int]:
        self.vehicle.gimbal.roi = None
        return [ACCEPTED]

    def _roi_location(self, cmd: Command) -> list[int]:
        p = cmd.p
        if not (_fin(p[4]) and _fin(p[5])) or not _valid_latlon(p[4], p[5]):
            return [DENIED]
        v = self.vehicle
        v.gimbal.roi = v.ned_of(p[4], p[5], p[6] if _fin(p[6]) else v.alt_amsl, relative=False)
        return [ACCEPTED]

    # -- messages -------------------------------------------------------------------------------
    def _request_message(self, cmd: Command) -> list[int]:
        msg_id = int(cmd.p[0]) if _fin(cmd.p[0]) else -1
        if msg_id == mavlink.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED:
            return self._resend_capture(int(cmd.p[1]) if _fin(cmd.p[1]) else -1)
        name = REQUESTABLE.get(msg_id)
        if name is None:
            return [DENIED]
        msg = self.telemetry.build(name)
        if msg is None:
            return [DENIED]
        self.send_message(msg, AUTOPILOT_COMPID)
        return [ACCEPTED]

    def _resend_capture(self, index: int) -> list[int]:
        """REQUEST_MESSAGE(CAMERA_IMAGE_CAPTURED, index): the image's record again (MAVLink camera
        protocol: a client that missed a capture asks for it by index); DENIED for an unknown index."""
        recorded = self.captures.get(index)
        if recorded is None:
            return [DENIED]
        msg, compid = recorded
        self.send_message(msg, compid)
        return [ACCEPTED]

    def _set_message_interval(self, cmd: Command) -> list[int]:
        msg_id = int(cmd.p[0]) if _fin(cmd.p[0]) else -1
        interval = cmd.p[1] if _fin(cmd.p[1]) else 0.0
        self.telemetry.set_interval(msg_id, interval)
        return [ACCEPTED]

    def _autopilot_capabilities(self, cmd: Command) -> list[int]:
        self.send_message(self.telemetry.autopilot_version(), AUTOPILOT_COMPID)
        return [ACCEPTED]

    def _storage_information(self, cmd: Command) -> list[int]:
        self.send_message(self.telemetry.storage_information(), AUTOPILOT_COMPID)
        return [ACCEPTED]

    # -- camera on the autopilot (TRIG_INTERFACE=3) ------------------------------------------------
    def _digicam(self, cmd: Command) -> list[int]:
        if _fin(cmd.p[4]) and cmd.p[4] >= 1:
            self.vehicle.shoot("command 203")
        return [ACCEPTED]

    def _trigger_control(self, cmd: Command) -> list[int]:
        cam = self.vehicle.camera
        if _fin(cmd.p[0]) and int(cmd.p[0]) == 0:
            cam.paused = True
        elif _fin(cmd.p[0]) and int(cmd.p[0]) == 1:
            cam.paused = False
            self.vehicle.shoot("command 2003")
        if _fin(cmd.p[2]) and cmd.p[2] >= 1:
            self.vehicle.shoot("command 2003")
        return [ACCEPTED]

    def _trigg_dist(self, cmd: Command) -> list[int]:
        self.vehicle.camera.set_distance(cmd.p[0])
        self.vehicle.shoot("command 206")
        return [ACCEPTED]

    def _trigg_interval(self, cmd: Command) -> list[int]:
        if _fin(cmd.p[0]) and cmd.p[0] > 0:
            self.vehicle.camera.set_interval(cmd.p[0] / 1000.0, 0)
        else:
            self.vehicle.camera.stop()
        return [ACCEPTED]

    def _image_start_autopilot(self, cmd: Command) -> list[int]:
        return [UNSUPPORTED]

    # -- a MAVLink camera component (--camera mavlink) -------------------------------------------------
    def _camera(self, cmd: Command) -> list[int]:
        v = self.vehicle
        c = cmd.command
        if c == 2000:
            interval = cmd.p[1] if _fin(cmd.p[1]) else 0.0
            count = int(cmd.p[2]) if _fin(cmd.p[2]) else 1
            if count == 1:
                v.shoot("camera command 2000")
            elif interval > 0:
                v.camera.set_interval(interval, count)
            else:
                return [DENIED]
            return [ACCEPTED]
        if c == 2001:
            v.camera.stop()
            return [ACCEPTED]
        if c == 203:
            v.shoot("camera command 203")
            return [ACCEPTED]
        if c in (521, 522, 527, 525, 530, 512):
            msg_id = {521: 259, 522: 260, 527: 262, 525: 261, 530: -1}.get(c)
            if c == 512:
                msg_id = int(cmd.p[0]) if _fin(cmd.p[0]) else -1
                if msg_id == mavlink.MAVLINK_MSG_ID_CAMERA_IMAGE_CAPTURED:
                    return self._resend_capture(int(cmd.p[1]) if _fin(cmd.p[1]) else -1)
            if msg_id == -1 and c == 530:
                return [ACCEPTED]
            msg = self.camera_message(msg_id or -1)
            if msg is None:
                return [DENIED]
            self.send_message(msg, CAMERA_COMPID)
            return [ACCEPTED]
        return [UNSUPPORTED]

    def camera_message(self, msg_id: int) -> mavlink.MAVLink_message | None:
        """CAMERA_INFORMATION / SETTINGS / CAPTURE_STATUS / STORAGE_INFORMATION of the camera component."""
        boot_ms = int(self.vehicle.t * 1000) & 0xFFFFFFFF
        if msg_id == 259:
            flags = mavlink.CAMERA_CAP_FLAGS_CAPTURE_IMAGE
            return mavlink.MAVLink_camera_information_message(
                boot_ms,
                b"archcapture".ljust(32, b"\0"),
                b"SimCam 20MP".ljust(32, b"\0"),
                1,
                8.8,
                13.2,
                8.8,
                5472,
                3648,
                0,
                flags,
                0,
                b"",
                1,
                0,
            )
        if msg_id == 260:
            return mavlink.MAVLink_camera_settings_message(boot_ms, 0, float("nan"), float("nan"), 0)
        if msg_id == 262:
            cam = self.vehicle.camera
            status = 3 if cam.interval_s > 0 else 0
            return mavlink.MAVLink_camera_capture_status_message(
                boot_ms, status, 0, cam.interval_s, 0, 64000.0, cam.image_index, 0
            )
        if msg_id == 261:
            return self.telemetry.storage_information()
        return None
