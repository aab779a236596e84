"""The simulated quadcopter: point-mass physics, PX4 flight modes, landing, arming and failsafes.

Physics: a point mass tracking a position setpoint with PX4-like limits (MPC_XY_CRUISE horizontal
speed, MPC_ACC_HOR acceleration, MPC_TKO_SPEED take-off climb, MPC_Z_V_AUTO_UP/DN, landing at
1 m/s then MPC_LAND_SPEED below 10 m, yaw at MPC_YAWRAUTO_MAX). Modes are a small state machine
(``set_mode`` -> ``_enter``; ``step`` asks the active mode for a setpoint): HOLD/POSCTL hold the
stopping point, TAKEOFF climbs to MIS_TAKEOFF_ALT and loiters, MISSION is run by
:class:`simulator.navigator.MissionRunner`, RTL climbs to RTL_RETURN_ALT, flies home and lands,
LAND descends in place; after touchdown the vehicle disarms after COM_DISARM_LAND, and an armed
vehicle that never takes off disarms after COM_DISARM_PRFLT (PX4 commander). Battery failsafes
follow COM_LOW_BAT_ACT with the COM_FAIL_ACT_T hold delay, as the capture shows.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from simulator.battery import Battery, ChargeState
from simulator.disturbances import BOB_SIGMA_M_S, BOB_TAU_S, GaussMarkov, Gusts
from simulator.estimator import Estimator
from simulator.events import SEV_CRITICAL, SEV_EMERGENCY, SEV_INFO, Capture, EventQueue
from simulator.geo import LocalProjection
from simulator.gimbal_camera import Camera, Gimbal, euler_to_quaternion
from simulator.mission import MissionStore
from simulator.navigator import MissionRunner
from simulator.params import ParamTable
from simulator.px4 import FlightMode
from simulator.trajectory import Tracker, Trajectory

__all__ = ["Setpoint", "Vehicle"]

GRAVITY = 9.81
MAX_SUBSTEP_S = 0.05
GIMBAL_NEUTRAL_DELAY_S = 0.25  # navigator_main.cpp: neutralize_gimbal_if_control_activated
POSITION_GAIN = 1.2  # 1/s, final approach
ACC_VERT = 3.0  # m/s^2
LAND_FAST_SPEED = 1.0  # m/s above LAND_SLOW_ALT (landing from 30 m takes ~34 s in the capture)
LAND_SLOW_ALT = 10.0
TAKEOFF_DETECT_ALT = 1.0
SPOOLUP_S = 1.8  # armed on the ground before lifting off ("Takeoff detected" 1.8 s after arming)
WIND_RESIDUAL = 0.1  # fraction of the mean wind the controller does not reject at once
# PX4's velocity loop integrates the remaining error (MPC_XY_VEL_I_ACC): holding at a point, a steady
# wind is rejected over a few seconds (gusts come and go faster than the integrator). Along a leg the
# setpoint moves faster than the integrator settles, so there the wind still pushes (PX4's overshoot).
VEL_INTEGRATOR_TAU_S = 4.0
HOLDING_SPEED_M_S = 0.5  # below this desired speed the vehicle is stopping at / holding a point
GUST_RESIDUAL = 0.3  # gusts are rejected less well than the steady wind


@dataclass
class Setpoint:
    """Where to go: NED target, yaw (None = face the direction of travel), speed limits; or land."""

    north: float
    east: float
    down: float
    yaw_deg: float | None = None
    speed_h: float = 5.0
    speed_up: float = 3.0
    speed_down: float = 1.5
    land: bool = False


def wrap180(deg: float) -> float:
    """An angle in [-180, 180)."""
    return (deg + 180.0) % 360.0 - 180.0


class Vehicle:
    """State and behaviour of the vehicle; advance with ``step(dt)`` in simulated seconds."""

    def __init__(
        self,
        *,
        params: ParamTable,
        battery: Battery,
        store: MissionStore,
        events: EventQueue,
        home: tuple[float, float, float],
        ready_s: float = 3.0,
        gps_noise_m: float = 0.0,
        sih_noise: bool = False,
        seed: int = 0,
        wind_ne: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.params = params
        self.battery = battery
        self.store = store
        self.events = events
        events.now = lambda: self.t
        self.gimbal = Gimbal()
        self.camera = Camera()
        self.runner = MissionRunner(store)
        self.proj = LocalProjection(home[0], home[1])
        self.home = home
        self.ready_s = ready_s
        self.gps_noise_m = gps_noise_m
        self.wind_ne = wind_ne
        self.rng = random.Random(seed)
        self.drift = Estimator(gps_noise_m, self.rng, sih=sih_noise)
        # SIH's vehicle bobs in height while it flies (simulator.disturbances.BOB_SIGMA_M_S)
        self.bob = GaussMarkov(BOB_SIGMA_M_S if sih_noise else 0.0, BOB_TAU_S, self.rng)
        self.gusts = Gusts(wind_ne, self.rng)
        self.gust_ne = (0.0, 0.0)
        self.t = 0.0
        # (n, e) is where the estimator (EKF) puts the vehicle, what PX4 navigates and reports;
        # (tn, te) is where it truly is: the estimate minus the GNSS drift.
        self.tn = self.te = 0.0
        self.n, self.e = self.drift.value[0], self.drift.value[1]
        # Vertically the same: td is the true height below home, d the estimate PX4 flies by (the
        # estimated altitude is the true one plus the drift's vertical part).
        self.td = 0.0
        self.d = -self.drift.value[2]
        # PX4 sets home from its own altitude estimate (at boot, again at arming): mission items
        # relative to home are flown relative to that estimate, not to the true ground.
        self.home_amsl_est = home[2] + self.drift.value[2]
        self.home_manual = False  # set by DO_SET_HOME: then arming keeps it
        self.wind_i = (0.0, 0.0)  # the velocity integrator's share of the steady wind push
        self.vn = self.ve = self.vd = 0.0
        self.an = self.ae = self.ad = 0.0
        self.traj = Trajectory(self.n, self.e)  # PX4's horizontal trajectory setpoint (estimator frame)
        self.tracker = Tracker()  # PX4's position/velocity loops on SIH's airframe
        self.yaw_deg = 0.0
        self.yaw_rate_deg = 0.0
        self.armed = False
        self.landed = True
        self.mode = FlightMode.HOLD
        # Navigator::neutralize_gimbal_if_control_activated: HOLD or RTL in the air put the gimbal to
        # neutral GIMBAL_NEUTRAL_DELAY_S later (sim s), whatever the mode is by then
        self.gimbal_neutral_at: float | None = None
        self.sp: Setpoint | None = None
        self.cruise_m_s: float | None = None
        self.seq_reached = -1
        self.took_off = False
        self.liftoff_at = -1e9
        self.touchdown_at: float | None = None
        self.armed_at = 0.0
        self.hold_point = (0.0, 0.0, 0.0, 0.0)
        self.takeoff_alt = 2.5
        self.takeoff_point = (0.0, 0.0)
        self.rtl_phase = ""
        self.rtl_alt = 30.0
        self._reported_battery_state = ChargeState.OK
        self.land_point = (0.0, 0.0)
        self.failsafe_pending: tuple[float, FlightMode] | None = None
        self.failsafe_active = False
        self.mode_before_failsafe = FlightMode.HOLD
        self.odometer_m = 0.0

    # -- derived state --------------------------------------------------------------------------
    @property
    def ready(self) -> bool:
        """GPS fix, home and estimator converged (PX4 SITL needs ~4.5 s after boot)."""
        return self.t >= self.ready_s

    @property
    def rel_alt(self) -> float:
        """Metres above the home ground as the estimator has it: what PX4 navigates by (targets
        are in the same frame, see :meth:`height_of`)."""
        return -self.d

    @property
    def true_rel_alt(self) -> float:
        """Metres truly above the home ground."""
        return -self.td

    @property
    def alt_amsl(self) -> float:
        """True metres above mean sea level."""
        return self.home[2] - self.td

    @property
    def home_offset_m(self) -> float:
        """How far PX4's home altitude (its estimate when it was set) is above the true ground."""
        return self.home_amsl_est - self.home[2]

    def set_home_altitude(self, alt_amsl: float) -> None:
        """DO_SET_HOME's altitude (kept over arming, as PX4 keeps a manually set home)."""
        self.home_amsl_est = alt_amsl
        self.home_manual = True
        self.truth("home_set", home_amsl=alt_amsl)

    def shift_home_altitude(self, by_m: float) -> None:
        """EKF2's height reset moves PX4's home altitude in flight (the ``home_shift`` fault): heights
        relative to home move with it, AMSL ones stay."""
        self.home_amsl_est += by_m
        self.truth("home_shift", by_m=by_m, home_amsl=self.home_amsl_est)

    def height_of(self, z: float, relative: bool) -> float:
        """A mission altitude (above PX4's home, or AMSL) as a height in the estimator's frame."""
        return z + self.home_offset_m if relative else z - self.home[2]

    def latlon(self) -> tuple[float, float]:
        """True latitude/longitude in degrees."""
        return self.proj.reproject(self.tn, self.te)

    def reported_latlon(self) -> tuple[float, float]:
        """Latitude/longitude as the estimator reports it (truth plus the slowly drifting GNSS error)."""
        return self.proj.reproject(self.n, self.e)

    @property
    def reported_rel_alt(self) -> float:
        """Height above PX4's home as reported (the estimate, against the home estimate)."""
        return self.reported_alt_amsl - self.home_amsl_est

    @property
    def reported_alt_amsl(self) -> float:
        """Altitude AMSL as reported (truth plus the vertical part of the drift)."""
        return self.home[2] - self.d

    def ned_of(self, lat: float, lon: float, alt: float, relative: bool) -> tuple[float, float, float]:
        """NED of a global position (alt above home or AMSL)."""
        n, e = self.proj.project(lat, lon)
        return n, e, -self.height_of(alt, relative)

    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in radians, tilt from acceleration and drag as a multicopter leans."""
        yaw = math.radians(self.yaw_deg)
        an = self.an + 0.15 * (self.vn - self.wind_ne[0])
        ae = self.ae + 0.15 * (self.ve - self.wind_ne[1])
        fwd = an * math.cos(yaw) + ae * math.sin(yaw)
        right = -an * math.sin(yaw) + ae * math.cos(yaw)
        return math.atan2(right, GRAVITY), -math.atan2(fwd, GRAVITY), yaw

    def landed_state(self) -> int:
        """MAV_LANDED_STATE: 1 on ground, 2 in air, 3 taking off, 4 landing."""
        if self.landed:
            return 1
        if self.sp is not None and self.sp.land:
            return 4
        if self.true_rel_alt < TAKEOFF_DETECT_ALT and self.vd < -0.1:
            return 3
        return 2

    @property
    def cruise(self) -> float:
        """Horizontal speed: DO_CHANGE_SPEED override or MPC_XY_CRUISE."""
        speed = self.cruise_m_s if self.cruise_m_s else self.params["MPC_XY_CRUISE"]
        return max(0.5, min(speed, self.params["MPC_XY_VEL_MAX"]))

    def truth(self, event: str, **fields: object) -> None:
        """A truth-log record stamped with the true pose at this instant."""
        lat, lon = self.latlon()
        self.events.truth(
            event,
            lat=lat,
            lon=lon,
            alt_amsl=self.alt_amsl,
            rel_alt=self.true_rel_alt,
            yaw=self.yaw_deg,
            **fields,
        )

    # -- arming ---------------------------------------------------------------------------------
    def arm_denied_reason(self) -> str | None:
        """Why PX4 would refuse to arm now, or None."""
        if not self.ready:
            return "Arming denied: Resolve system health failures first"
        if self.battery.state >= ChargeState.CRITICAL:
            return "Arming denied: low battery"
        if self.mode not in (FlightMode.HOLD, FlightMode.MISSION, FlightMode.TAKEOFF, FlightMode.POSCTL):
            return f"Arming denied: not possible in {self.mode.label}"
        return None

    def arm(self, reason: str = "Armed by external command") -> None:
        """Arm on the ground."""
        if self.armed:
            return
        self.armed = True
        self.took_off = False
        self.armed_at = self.t
        if not self.home_manual:
            self.home_amsl_est = self.reported_alt_amsl  # PX4 sets home at arming
        self.battery.step(0.0, True, True)
        self.events.text(SEV_INFO, reason)
        self.truth("arm", reason=reason)
        if self.mode == FlightMode.MISSION:
            self._enter(FlightMode.MISSION, FlightMode.MISSION)
        elif self.mode == FlightMode.TAKEOFF:
            self._enter(FlightMode.TAKEOFF, FlightMode.TAKEOFF)

    def disarm(self, reason: str) -> None:
        """Disarm; PX4 resets the mission position on disarm (current item back to 0)."""
        if not self.armed:
            return
        self.armed = False
        self.vn = self.ve = self.vd = 0.0
        self.touchdown_at = None
        self.failsafe_pending = None
        self.failsafe_active = False
        self.store.current = 0
        self.store.started = False
        self.camera.stop()
        self.events.text(SEV_INFO, reason)
        self.truth("disarm", reason=reason)
        # PX4 stays in Mission mode after "Mission finished, landed" / "Disarmed by landing" (run 3).
        if self.mode not in (FlightMode.HOLD, FlightMode.MISSION):
            self.set_mode(FlightMode.HOLD, reason="disarm")

    def reboot(self) -> None:
        """The autopilot restarts: back on the ground at home, disarmed, HOLD, image index 0; the
        stored mission survives (dataman), its position does not."""
        self.truth("reboot", was_armed=self.armed)
        self.armed = False
        self.landed = True
        self.tn = self.te = 0.0
        self.td = 0.0
        self.d = -self.drift.value[2]
        self.home_manual = False
        self.home_amsl_est = self.reported_alt_amsl
        self.vn = self.ve = self.vd = 0.0
        self.an = self.ae = self.ad = 0.0
        self.touchdown_at = None
        self.failsafe_pending = None
        self.failsafe_active = False
        self.store.current = 0
        self.store.started = False
        self.store.finished = False
        self.camera.stop()
        self.camera.image_index = 0
        self.gimbal.neutral()
        self.gimbal_neutral_at = None
        self.mode = FlightMode.HOLD
        self.seq_reached = -1

    # -- modes ----------------------------------------------------------------------------------
    def mode_unavailable_reason(self, mode: FlightMode) -> str | None:
        """Why PX4 would refuse a mode switch now (TEMPORARILY_REJECTED), or None."""
        if mode in (
            FlightMode.MANUAL,
            FlightMode.ALTCTL,
            FlightMode.STABILIZED,
            FlightMode.ACRO,
            FlightMode.OFFBOARD,
        ):
            return f"Switching to {mode.label.title()} is currently not available"
        if not self.ready and mode != FlightMode.HOLD:
            return f"Switching to {mode.label.split('.')[-1].title()} is currently not available"
        if mode == FlightMode.MISSION and not any(item.has_position for item in self.store.items):
            return "Switching to Mission is currently not available"
        return None

    def set_mode(self, mode: FlightMode, reason: str = "command") -> None:
        """Switch mode (already checked); re-entering the same mode is a no-op, as in PX4."""
        if mode == self.mode:
            return
        old = self.mode
        self.mode = mode
        self.truth("mode", mode=mode.label, previous=old.label, reason=reason)
        self._enter(mode, old)

    def _enter(self, mode: FlightMode, old: FlightMode) -> None:
        if mode in (FlightMode.HOLD, FlightMode.POSCTL):
            self._hold_here()
            if mode == FlightMode.HOLD:
                self._neutral_gimbal_soon()
            self.camera.paused = True
        elif mode == FlightMode.MISSION:
            if self.armed:
                self.camera.paused = False
                self.runner.activate(self)
        elif mode == FlightMode.RTL:
            self._neutral_gimbal_soon()
            self.camera.paused = True
            self._start_rtl()
        elif mode == FlightMode.LAND:
            self.camera.paused = True
            self.land_point = (self.n, self.e)
        elif mode == FlightMode.TAKEOFF:
            self.takeoff_point = (self.n, self.e)

    def _neutral_gimbal_soon(self) -> None:
        """PX4 (MissionBase::on_inactivation, RTL): in the air the gimbal goes to neutral 250 ms
        later, by a timer nothing cancels: a mission started again within it (pause, upload, start:
        116 ms on PX4 SITL) replays its gimbal first and then loses it to neutral (roof-p015 shot at
        0 deg pitch, planned -90). On the ground at once."""
        if self.landed:
            self.gimbal.neutral()
        elif self.gimbal_neutral_at is None:
            self.gimbal_neutral_at = self.t + GIMBAL_NEUTRAL_DELAY_S

    def _hold_here(self) -> None:
        """Hold at the stopping point ahead of the current velocity."""
        a = max(0.5, self.params["MPC_ACC_HOR"])
        speed = math.hypot(self.vn, self.ve)
        k = speed / (2 * a)
        self.hold_point = (self.n + self.vn * k, self.e + self.ve * k, self.d, self.yaw_deg)

    def reposition(
        self,
        lat: float | None,
        lon: float | None,
        alt_amsl: float | None,
        yaw_deg: float | None,
        speed: float | None,
    ) -> None:
        """DO_REPOSITION: hold at a new point (PX4 switches to Hold and flies there)."""
        self.set_mode(FlightMode.HOLD, reason="reposition")
        n, e, d, yaw = self.hold_point
        if lat is not None and lon is not None:
            n, e = self.proj.project(lat, lon)
        if alt_amsl is not None:
            d = -self.height_of(alt_amsl, relative=False)
        self.hold_point = (n, e, d, yaw if yaw_deg is None else yaw_deg)
        if speed is not None and speed > 0:
            self.cruise_m_s = speed

    def _start_rtl(self) -> None:
        rtl_alt = self.params["RTL_RETURN_ALT"]
        self.rtl_alt = max(rtl_alt, self.rel_alt)
        if self.landed:
            self.rtl_phase = "land"
            self.land_point = (self.n, self.e)
            return
        self.rtl_phase = "climb" if self.rel_alt < rtl_alt - 0.5 else "return"
        self.events.text(
            SEV_INFO,
            f"RTL: start return at {self.home[2] + self.rtl_alt:.0f} m "
            f"({self.rtl_alt:.0f} m above destination)",
        )

    # -- captures -------------------------------------------------------------------------------
    def shoot(self, source: str) -> None:
        """One camera shot now: the true pose goes to the truth log, the estimate to MAVLink."""
        index = self.camera.next_index()
        lat, lon = self.latlon()
        reported_lat, reported_lon = self.reported_latlon()
        missed = self.camera.should_miss(index)
        cam_yaw = self.gimbal.absolute_yaw_deg(self.yaw_deg)
        q = euler_to_quaternion(0.0, math.radians(self.gimbal.pitch_deg), math.radians(cam_yaw))
        self.events.push(
            Capture(
                t_s=self.t,
                boot_ms=int(self.t * 1000) & 0xFFFFFFFF,
                utc_us=0,
                index=index,
                lat_deg=lat,
                lon_deg=lon,
                alt_amsl_m=self.alt_amsl,
                rel_alt_m=self.true_rel_alt,
                yaw_deg=self.yaw_deg,
                gimbal_pitch_deg=self.gimbal.pitch_deg,
                gimbal_yaw_deg=self.gimbal.yaw_deg,
                camera_yaw_deg=cam_yaw,
                q=(q[0], q[1], q[2], q[3]),
                file_name=f"IMG_{index + 1:04d}.JPG",
                missed=missed,
                source=source,
                reported_lat_deg=reported_lat,
                reported_lon_deg=reported_lon,
                reported_alt_amsl_m=self.reported_alt_amsl,
                reported_rel_alt_m=self.reported_rel_alt,
                ground_distance_m=self.true_rel_alt,
            )
        )

    def item_reached(self, seq: int) -> None:
        """MISSION_ITEM_REACHED bookkeeping: the item is done (the telemetry sends the latest value)."""
        self.seq_reached = seq

    def arrived(self, seq: int) -> None:
        """A position item's position (and heading) was accepted: the truth log's record."""
        self.truth("waypoint_reached", seq=seq)

    # -- simulation -----------------------------------------------------------------------------
    def step(self, dt: float) -> None:
        """Advance dt simulated seconds in sub-steps of at most 50 ms."""
        while dt > 1e-9:
            h = min(dt, MAX_SUBSTEP_S)
            self._substep(h)
            dt -= h

    def _substep(self, dt: float) -> None:
        self.t += dt
        if self.gimbal_neutral_at is not None and self.t > self.gimbal_neutral_at:
            self.gimbal_neutral_at = None
            self.gimbal.neutral()
            self.truth("gimbal_neutral", mode=self.mode.label)
        self.drift.step(dt)
        self.gust_ne = self.gusts.step(dt)
        swapped = self.battery.step(dt, self.armed, self.landed)
        if swapped:
            self.events.truth("battery_swap", sih=self.battery.sih)
        self._battery_failsafe()
        self.sp = self._setpoint(dt)
        n0, e0 = self.n, self.e
        self._integrate(dt)
        self.n, self.e = self.tn + self.drift.value[0], self.te + self.drift.value[1]
        self.d = self.td - self.drift.value[2]
        moved = math.hypot(self.n - n0, self.e - e0)
        self.odometer_m += moved
        self.gimbal.step(dt, (self.n, self.e, self.d), self.yaw_deg)
        if self.armed and self.mode == FlightMode.MISSION:
            for _ in range(self.camera.step(dt, moved)):
                self.shoot("auto")
        self._ground_logic()

    def _setpoint(self, dt: float) -> Setpoint | None:
        if not self.armed:
            return None
        p = self.params
        if self.mode == FlightMode.MISSION:
            return self.runner.tick(self, dt)
        if self.mode == FlightMode.TAKEOFF:
            alt = max(self.takeoff_alt, 1.0)
            tn, te = self.takeoff_point
            if not self.landed and abs(self.rel_alt - alt) < p["NAV_MC_ALT_RAD"]:
                self.set_mode(FlightMode.HOLD, reason="takeoff complete")
                self.hold_point = (tn, te, -alt, self.yaw_deg)  # loiter at the take-off altitude
                return self._setpoint(0.0)
            return Setpoint(tn, te, -alt, None, self.cruise, p["MPC_TKO_SPEED"], p["MPC_Z_V_AUTO_DN"])
        if self.mode in (FlightMode.HOLD, FlightMode.POSCTL):
            if self.landed:
                return None
            n, e, d, yaw = self.hold_point
            return Setpoint(n, e, d, yaw, self.cruise, p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"])
        if self.mode == FlightMode.LAND:
            return Setpoint(self.land_point[0], self.land_point[1], 0.0, self.yaw_deg, self.cruise, land=True)
        if self.mode == FlightMode.RTL:
            return self._rtl_setpoint()
        return None

    def _rtl_setpoint(self) -> Setpoint:
        p = self.params
        if self.rtl_phase == "climb":
            if self.rel_alt >= self.rtl_alt - 0.5:
                self.rtl_phase = "return"
            else:
                return Setpoint(
                    self.n, self.e, -self.rtl_alt, self.yaw_deg, self.cruise, p["MPC_Z_V_AUTO_UP"]
                )
        if self.rtl_phase == "return":
            if math.hypot(self.n, self.e) <= p["NAV_ACC_RAD"] and abs(self.rel_alt - self.rtl_alt) < 1.0:
                self.rtl_phase = "land"
                self.land_point = (0.0, 0.0)
                self.events.text(SEV_INFO, "RTL: land at destination")
            else:
                yaw = None if math.hypot(self.n, self.e) > 2.0 else self.yaw_deg
                return Setpoint(
                    0.0, 0.0, -self.rtl_alt, yaw, self.cruise, p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"]
                )
        return Setpoint(self.land_point[0], self.land_point[1], 0.0, self.yaw_deg, self.cruise, land=True)

    def _integrate(self, dt: float) -> None:
        sp = self.sp
        if not self.armed and not self.landed:
            self._fall(dt)
            return
        if sp is None or (self.landed and (sp.land or sp.down >= -0.05)):
            self.vn = self.ve = self.vd = 0.0
            self.an = self.ae = self.ad = 0.0
            self.yaw_rate_deg = 0.0
            return
        if self.landed:
            if self.t - self.armed_at < SPOOLUP_S:
                return  # motors spooling up (PX4 detects take-off ~1.8 s after arming)
            self.landed = False
            self.touchdown_at = None
            self.liftoff_at = self.t
            self.traj.reset(self.n, self.e, 0.0, 0.0)
            self.tracker.reset()
            self.truth("takeoff")
        vn_sp, ve_sp = self._horizontal(dt, sp)
        if sp.land:
            vd_des = LAND_FAST_SPEED if self.rel_alt > LAND_SLOW_ALT else self.params["MPC_LAND_SPEED"]
        else:
            dz = sp.down - self.d
            limit = sp.speed_down if dz > 0 else sp.speed_up
            ramp_t = self.params["MPC_TKO_RAMP_T"]
            if dz < 0 and ramp_t > 0 and self.t - self.liftoff_at < ramp_t:
                # PX4's smooth take-off ramps the climb-rate limit up over MPC_TKO_RAMP_T
                limit *= max(0.1, (self.t - self.liftoff_at) / ramp_t)
            vd_des = math.copysign(min(limit, math.sqrt(2 * ACC_VERT * abs(dz)), POSITION_GAIN * abs(dz)), dz)
        p = self.params
        gains = (p["MPC_XY_P"], p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["SIH_KDV"])
        vn, ve = self.tracker.velocity(self.traj, (self.n, self.e, self.vn, self.ve), dt, gains)
        dvd = max(-ACC_VERT * dt, min(ACC_VERT * dt, vd_des - self.vd))
        self.an, self.ae, self.ad = (vn - self.vn) / dt, (ve - self.ve) / dt, dvd / dt
        self.vn, self.ve = vn, ve
        self.vd += dvd
        # Wind: the part the velocity loop does not reject pushes the vehicle off its track; the
        # position loop then leans into it, leaving a small steady offset as on a real multicopter,
        # and gusts shake it about that offset.
        steady_n, steady_e = WIND_RESIDUAL * self.wind_ne[0], WIND_RESIDUAL * self.wind_ne[1]
        k = min(1.0, dt / VEL_INTEGRATOR_TAU_S)
        goal_n, goal_e = (steady_n, steady_e) if math.hypot(vn_sp, ve_sp) < HOLDING_SPEED_M_S else (0.0, 0.0)
        self.wind_i = (
            self.wind_i[0] + (goal_n - self.wind_i[0]) * k,
            self.wind_i[1] + (goal_e - self.wind_i[1]) * k,
        )
        push_n = steady_n - self.wind_i[0] + GUST_RESIDUAL * self.gust_ne[0]
        push_e = steady_e - self.wind_i[1] + GUST_RESIDUAL * self.gust_ne[1]
        self.tn += (self.vn + push_n) * dt
        self.te += (self.ve + push_e) * dt
        bob = 0.0 if sp.land else self.bob.step(dt)
        self.td += (self.vd + bob) * dt
        if self.td > 0.0:
            self.td = 0.0
            self.vd = min(self.vd, 0.0)
        self._yaw(dt, sp)

    def _horizontal(self, dt: float, sp: Setpoint) -> tuple[float, float]:
        """Advance PX4's jerk-limited trajectory setpoint towards ``sp``; its velocity.

        Like PositionSmoothing, the setpoint starts again from the vehicle when the vehicle is more
        than MPC_XY_ERR_MAX from it (lift-off, a push by the wind, a new mode).
        """
        p = self.params
        t = self.traj
        if math.hypot(t.n - self.n, t.e - self.e) > p["MPC_XY_ERR_MAX"]:
            t.reset(self.n, self.e, self.vn, self.ve)
        accel = max(0.5, p["MPC_ACC_HOR"])
        return t.step(dt, (sp.north, sp.east), sp.speed_h, accel, max(0.5, p["MPC_JERK_AUTO"]))

    def _fall(self, dt: float) -> None:
        """Motors off in the air (a forced disarm, a kill): a ballistic fall until the ground."""
        self.vd = min(self.vd + GRAVITY * dt, 30.0)
        self.tn += self.vn * dt
        self.te += self.ve * dt
        self.td += self.vd * dt
        if self.td >= 0.0:
            self.td = 0.0
            impact = self.vd
            self.vn = self.ve = self.vd = 0.0
            self.landed = True
            self.events.text(SEV_EMERGENCY, "Ground impact")
            self.truth("crash", impact_m_s=impact)

    def _yaw(self, dt: float, sp: Setpoint) -> None:
        target = sp.yaw_deg
        if target is None or not math.isfinite(target):
            speed = math.hypot(self.vn, self.ve)
            dist = math.hypot(sp.north - self.n, sp.east - self.e)
            target = (
                math.degrees(math.atan2(sp.east - self.e, sp.north - self.n))
                if dist > 2.0 and speed > 0.5
                else self.yaw_deg
            )
        # PX4's HeadingSmoothing: yaw rate up to MPC_YAWRAUTO_MAX, reached and braked at MPC_YAWRAUTO_ACC
        # (a 90 deg turn takes ~4 s, not 1.5 s), so the heading arrives without overshoot.
        err = wrap180(target - self.yaw_deg)
        accel = max(1.0, self.params["MPC_YAWRAUTO_ACC"])
        goal = math.copysign(
            min(self.params["MPC_YAWRAUTO_MAX"], math.sqrt(2.0 * accel * abs(err)), abs(err) / dt), err
        )
        rate = self.yaw_rate_deg + max(-accel * dt, min(accel * dt, goal - self.yaw_rate_deg))
        self.yaw_rate_deg = rate
        self.yaw_deg = wrap180(self.yaw_deg + rate * dt)

    def _ground_logic(self) -> None:
        p = self.params
        if not self.armed:
            return
        if not self.landed and not self.took_off and self.true_rel_alt > TAKEOFF_DETECT_ALT:
            self.took_off = True
            self.events.text(SEV_INFO, "Takeoff detected")
        sp = self.sp
        if not self.landed and sp is not None and sp.land and self.td >= -0.01:
            self.landed = True
            self.td = 0.0
            self.vn = self.ve = self.vd = 0.0
            self.touchdown_at = self.t
            self.events.text(SEV_INFO, "Landing detected")
            self.truth("landed")
            if self.mode == FlightMode.MISSION:
                self.runner.landed(self)
        if (
            self.landed
            and self.touchdown_at is not None
            and self.t - self.touchdown_at >= p["COM_DISARM_LAND"]
        ):
            self.disarm("Disarmed by landing")
            return
        if self.landed and not self.took_off and self.t - self.armed_at >= p["COM_DISARM_PRFLT"] > 0:
            self.disarm("Disarmed by auto preflight disarming")

    # -- failsafes ------------------------------------------------------------------------------
    def _battery_failsafe(self) -> None:
        """PX4 battery failsafe: warn at low, act at critical/emergency after a Hold delay."""
        state = self.battery.state
        reported = self._reported_battery_state
        if state < reported:
            self._reported_battery_state = state  # a fresh pack
            return
        if state > reported:
            self._reported_battery_state = state
            self._battery_level_changed(state)
        if self.failsafe_pending is not None and self.t >= self.failsafe_pending[0]:
            _, action = self.failsafe_pending
            if self.battery.state >= ChargeState.EMERGENCY and self._low_bat_act() in (2, 3):
                action = FlightMode.LAND
            self.failsafe_pending = None
            self.events.text(SEV_CRITICAL, "Failsafe activated")
            self.truth("failsafe", action=action.label, battery=self.battery.remaining)
            self.set_mode(action, reason="battery failsafe")

    def _low_bat_act(self) -> int:
        return int(self.params["COM_LOW_BAT_ACT"])

    def _battery_level_changed(self, state: ChargeState) -> None:
        texts = {
            ChargeState.LOW: (SEV_CRITICAL, "Low battery"),
            ChargeState.CRITICAL: (SEV_CRITICAL, "Critical battery"),
            ChargeState.EMERGENCY: (SEV_EMERGENCY, "Emergency battery level"),
        }
        severity, text = texts[state]
        self.events.text(severity, text)
        self.events.truth("battery_warning", level=state.name.lower(), remaining=self.battery.remaining)
        if not self.armed or self.landed or state == ChargeState.LOW:
            return
        act = self._low_bat_act()
        if act == 0:
            return
        if state == ChargeState.CRITICAL:
            action = FlightMode.LAND if act == 2 else FlightMode.RTL
        else:
            action = FlightMode.LAND if act in (2, 3) else FlightMode.RTL
        if self.mode == action or self.mode == FlightMode.LAND:
            return
        if self.failsafe_pending is not None:
            return  # the pending action is re-evaluated when the hold delay ends
        delay = self.params["COM_FAIL_ACT_T"]
        self.failsafe_active = True
        self.mode_before_failsafe = self.mode
        if delay > 0 and self.mode != FlightMode.RTL:
            self.events.text(SEV_CRITICAL, f"Failsafe activated: entering Hold for {delay:.0f} seconds")
            self.truth("failsafe", action="AUTO.LOITER", delay_s=delay, battery=self.battery.remaining)
            self.set_mode(FlightMode.HOLD, reason="battery failsafe")
            self.failsafe_pending = (self.t + delay, action)
        else:
            self.failsafe_pending = (self.t, action)
