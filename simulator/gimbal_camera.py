"""Gimbal manager (protocol v2, MNT_MODE_IN=4) and camera trigger as PX4 SITL runs them.

Gimbal (``src/modules/gimbal``): DO_GIMBAL_MANAGER_PITCHYAW is obeyed only from the component
that holds primary control, taken with DO_GIMBAL_MANAGER_CONFIGURE (-2 = the autopilot itself,
-3 = release, -1 = leave); DO_MOUNT_CONTROL always applies. HOLD and RTL release control and put
the gimbal back to neutral (in the air 250 ms later: simulator.vehicle, GIMBAL_NEUTRAL_DELAY_S). The gimbal slews towards its setpoint at a finite rate.

Camera (``src/drivers/camera_trigger``, TRIG_INTERFACE=3 MAVLink): each shot increments the image
index and is reported by CAMERA_TRIGGER and CAMERA_IMAGE_CAPTURED with the true pose at the moment
of the shot; distance triggering (DO_SET_CAM_TRIGG_DIST) and interval capture are supported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["Camera", "Gimbal", "GimbalCommandResult", "euler_to_quaternion"]

GIMBAL_SLEW_DEG_S = 180.0
PITCH_MIN_DEG, PITCH_MAX_DEG = -90.0, 45.0
FLAG_ROLL_LOCK, FLAG_PITCH_LOCK, FLAG_YAW_LOCK, FLAG_YAW_IN_VEHICLE_FRAME = 4, 8, 16, 32
NEUTRAL_FLAGS = FLAG_YAW_IN_VEHICLE_FRAME
DEFAULT_FLAGS = FLAG_ROLL_LOCK | FLAG_PITCH_LOCK | FLAG_YAW_IN_VEHICLE_FRAME  # 44, as in the capture


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """[w, x, y, z] of a ZYX (yaw-pitch-roll) rotation in radians, MAVLink's convention."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


@dataclass
class GimbalCommandResult:
    """Outcome of a gimbal command: whether it applied."""

    accepted: bool
    reason: str = ""


@dataclass
class Gimbal:
    """Pitch/yaw setpoint and actual angle (degrees); yaw relative to the vehicle unless yaw-locked."""

    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    target_pitch_deg: float = 0.0
    target_yaw_deg: float = 0.0
    yaw_locked: bool = False
    flags: int = DEFAULT_FLAGS
    primary: tuple[int, int] = (0, 0)
    slew_deg_s: float = GIMBAL_SLEW_DEG_S
    roi: tuple[float, float, float] | None = None  # north, east, down of a region of interest

    def configure(self, sender: tuple[int, int], p1: float, p2: float) -> GimbalCommandResult:
        """DO_GIMBAL_MANAGER_CONFIGURE: take (-2 for the autopilot, or a sysid/compid), release (-3)."""
        if not (math.isfinite(p1) and math.isfinite(p2)):
            return GimbalCommandResult(True)
        sysid, compid = int(p1), int(p2)
        if sysid == -1:
            return GimbalCommandResult(True)
        if sysid == -2:
            self.primary = (1, 1)
        elif sysid == -3:
            if self.primary == sender or sender == (1, 1):
                self.primary = (0, 0)
        elif sysid >= 0 and compid >= 0:
            self.primary = (sysid, compid)
        return GimbalCommandResult(True)

    def pitch_yaw(
        self, sender: tuple[int, int], pitch: float, yaw: float, flags: float
    ) -> GimbalCommandResult:
        """DO_GIMBAL_MANAGER_PITCHYAW: denied unless the sender holds primary control (PX4 quirk)."""
        if sender != self.primary:
            return GimbalCommandResult(False, f"PITCHYAW from {sender[0]}/{sender[1]} denied")
        flag_bits = int(flags) if math.isfinite(flags) else 0
        self.yaw_locked = bool(flag_bits & FLAG_YAW_LOCK)
        self.flags = flag_bits if self.yaw_locked else (flag_bits | FLAG_YAW_IN_VEHICLE_FRAME)
        self._set(pitch, yaw)
        self.roi = None
        return GimbalCommandResult(True)

    def mount_control(self, pitch: float, yaw: float) -> GimbalCommandResult:
        """DO_MOUNT_CONTROL: always applies (legacy input), yaw in the vehicle frame."""
        self.yaw_locked = False
        self.flags = DEFAULT_FLAGS
        self._set(pitch, yaw)
        self.roi = None
        return GimbalCommandResult(True)

    def neutral(self) -> None:
        """HOLD/RTL: release control and point straight ahead (PX4 does this on pause and return)."""
        self.primary = (0, 0)
        self.flags = NEUTRAL_FLAGS
        self.yaw_locked = False
        self.roi = None
        self._set(0.0, 0.0)

    def _set(self, pitch: float, yaw: float) -> None:
        if math.isfinite(pitch):
            self.target_pitch_deg = max(PITCH_MIN_DEG, min(PITCH_MAX_DEG, float(pitch)))
        if math.isfinite(yaw):
            self.target_yaw_deg = (float(yaw) + 180.0) % 360.0 - 180.0

    def step(self, dt: float, vehicle_ned: tuple[float, float, float], vehicle_yaw_deg: float) -> None:
        """Slew towards the setpoint (or the ROI) at ``slew_deg_s``."""
        if self.roi is not None:
            dn = self.roi[0] - vehicle_ned[0]
            de = self.roi[1] - vehicle_ned[1]
            dd = self.roi[2] - vehicle_ned[2]
            horiz = math.hypot(dn, de)
            self.target_pitch_deg = max(
                PITCH_MIN_DEG, min(PITCH_MAX_DEG, -math.degrees(math.atan2(dd, horiz)))
            )
            self.target_yaw_deg = (math.degrees(math.atan2(de, dn)) - vehicle_yaw_deg + 180.0) % 360.0 - 180.0
        step = self.slew_deg_s * dt
        self.pitch_deg += max(-step, min(step, self.target_pitch_deg - self.pitch_deg))
        dyaw = (self.target_yaw_deg - self.yaw_deg + 180.0) % 360.0 - 180.0
        self.yaw_deg += max(-step, min(step, dyaw))

    def absolute_yaw_deg(self, vehicle_yaw_deg: float) -> float:
        """Camera heading over ground (degrees from north)."""
        yaw = self.yaw_deg if self.yaw_locked else vehicle_yaw_deg + self.yaw_deg
        return (yaw + 180.0) % 360.0 - 180.0

    def device_quaternion(self) -> list[float]:
        """GIMBAL_DEVICE_ATTITUDE_STATUS q: yaw in the vehicle frame unless yaw-locked."""
        return euler_to_quaternion(0.0, math.radians(self.pitch_deg), math.radians(self.yaw_deg))


@dataclass
class Camera:
    """Image counter and the trigger modes a mission can switch on."""

    image_index: int = 0
    trigger_distance_m: float = 0.0
    interval_s: float = 0.0
    interval_remaining: int = 0
    _distance_accum: float = 0.0
    _interval_accum: float = 0.0
    used_in_mission: bool = False
    paused: bool = False
    miss_indices: set[int] = field(default_factory=set)
    miss_next: int = 0

    def next_index(self) -> int:
        """Consume and return the next image index."""
        index = self.image_index
        self.image_index += 1
        return index

    def should_miss(self, index: int) -> bool:
        """Fault injection: this shot produces no image."""
        if index in self.miss_indices:
            self.miss_indices.discard(index)
            return True
        if self.miss_next > 0:
            self.miss_next -= 1
            return True
        return False

    def set_distance(self, distance_m: float) -> None:
        """DO_SET_CAM_TRIGG_DIST: > 0 starts distance triggering, 0 stops it."""
        self.trigger_distance_m = max(0.0, distance_m) if math.isfinite(distance_m) else 0.0
        self._distance_accum = 0.0

    def set_interval(self, interval_s: float, count: int) -> None:
        """IMAGE_START_CAPTURE with an interval: count 0 = until stopped."""
        self.interval_s = max(0.0, interval_s)
        self.interval_remaining = count if count > 0 else -1
        self._interval_accum = 0.0

    def stop(self) -> None:
        """IMAGE_STOP_CAPTURE / DO_TRIGGER_CONTROL off."""
        self.interval_s = 0.0
        self.interval_remaining = 0
        self.trigger_distance_m = 0.0

    def step(self, dt: float, moved_m: float) -> int:
        """Advance the automatic triggers; the number of shots due now."""
        if self.paused:
            return 0
        shots = 0
        if self.trigger_distance_m > 0:
            self._distance_accum += moved_m
            while self._distance_accum >= self.trigger_distance_m:
                self._distance_accum -= self.trigger_distance_m
                shots += 1
        if self.interval_s > 0 and self.interval_remaining != 0:
            self._interval_accum += dt
            while self._interval_accum >= self.interval_s and self.interval_remaining != 0:
                self._interval_accum -= self.interval_s
                shots += 1
                if self.interval_remaining > 0:
                    self.interval_remaining -= 1
        return shots
