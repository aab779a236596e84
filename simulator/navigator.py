"""Mission execution as PX4's navigator does it (``src/modules/navigator/mission*.cpp``).

Walks the stored items from the current one: DO items run at once and are marked reached; NAV
items fly to their position; the hold time (param1) starts when the vehicle is inside the acceptance
radius (param2, else NAV_ACC_RAD) and within NAV_MC_ALT_RAD vertically, and the item is done when the
hold has run out and, if param4 gives a yaw, the heading is within MIS_YAW_ERR of it. The yaw setpoint
stays the item's throughout, so the heading keeps closing on the plan during the hold (PX4 SITL's box
photos were within 4 deg of plan; the old "heading frozen where accepted" gave 11.9).
MISSION_ITEM_REACHED goes out when an item is *done* (after its hold): the DO items after it finish in
the same navigator cycle,
so PX4 reports the IMAGE_START_CAPTURE after a photo waypoint, never the waypoint (run 3). A waypoint
passed outside a small acceptance radius is never reached again: PX4's PositionSmoothing steers to a
point 5 m ahead on the previous->target line and the vehicle creeps away at a fraction of a metre per
second until someone intervenes (run 3, "runaway"). Starting on the ground inserts a take-off to the first
waypoint's altitude ("Climb to 20.0 meters above home"). Resuming (a start at an item > 0) replays the
cached gimbal state at once and the camera trigger on reaching the first waypoint, so the current
item's photo is taken twice; restarting on the ground with camera triggering active goes back to the
previous position item, both as the capture shows. A finished mission loiters in Mission mode
("Mission finished, loitering"), or, ended by NAV_LAND, stays in Mission mode disarmed ("Mission
finished, landed"); the next start (or arming in Mission mode) begins at item 0.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from simulator.events import SEV_INFO
from simulator.mission import NAV_COMMANDS, MissionItem, MissionStore
from simulator.px4 import FlightMode

if TYPE_CHECKING:
    from simulator.vehicle import Setpoint, Vehicle

__all__ = ["CAMERA_COMMANDS", "MissionRunner"]

CAMERA_COMMANDS = {2000, 203, 206, 214, 2003}
GIMBAL_COMMANDS = {1000, 1001, 205}
MAX_ITEMS_PER_TICK = 64
RUNAWAY_LOOKAHEAD_M = 5.0  # PositionSmoothing's "turning" branch aims this far ahead on the line
RUNAWAY_SPEED_M_S = 0.35  # the creep seen in PX4's log (0.2-0.5 m/s)
MIN_LEG_FOR_RUNAWAY_M = 1.0  # legs shorter than this have no usable line direction
TURNING_MIN_SPEED_M_S = 0.2  # PositionSmoothing::_isTurning: velocity longer than this ...
TURNING_COS_ALIGN = 0.98  # ... and more than ~11 deg off the direction to the target


def _finite(value: float) -> bool:
    return value is not None and math.isfinite(value)


class MissionRunner:
    """Executes the mission of a MissionStore for a Vehicle, one tick at a time."""

    def __init__(self, store: MissionStore) -> None:
        self.store = store
        self.phase = "idle"
        self.hold_left = 0.0
        self.takeoff_alt = 0.0
        self.takeoff_ne = (0.0, 0.0)
        self.target: tuple[float, float, float, float | None] | None = None
        self.replay_camera = False
        self.jumps: dict[int, int] = {}
        self.finish_point: tuple[float, float, float, float] | None = None
        self.leg_from: tuple[float, float] = (0.0, 0.0)
        self.runaway = False

    # -- activation -----------------------------------------------------------------------------
    def activate(self, v: Vehicle) -> None:
        """Entering Mission mode (armed): choose where to (re)start, replay cached state."""
        store = self.store
        items = store.items
        if store.finished or store.current >= len(items):
            store.current = 0
            store.finished = False
            self.jumps.clear()
        if v.landed and store.current > 0 and self._camera_before(store.current):
            previous = self._previous_position_item(store.current)
            if previous is not None:
                store.current = previous
        if store.current > 0:
            self._replay_gimbal(v, store.current)
            self.replay_camera = self._camera_before(store.current)
        else:
            self.replay_camera = False
        store.started = True
        self.finish_point = None
        v.events.text(SEV_INFO, "Executing Mission")
        if v.landed:
            item = self._first_position_item(store.current)
            alt = v.params["MIS_TAKEOFF_ALT"]
            if item is not None:
                alt = max(alt, self._rel_alt_of(v, item))
            self.takeoff_alt = alt
            self.takeoff_ne = (v.n, v.e)
            v.events.text(SEV_INFO, f"Climb to {alt:.1f} meters above home")
            self.phase = "takeoff"
        else:
            self.phase = "start"

    def set_current(self, v: Vehicle, seq: int) -> None:
        """MISSION_SET_CURRENT: in flight in Mission mode the vehicle heads for it at once. The item
        already current changes nothing (MissionBase::checkMissionDataChanged compares current_seq):
        a hold under way goes on from where it was, it does not start again."""
        if seq == self.store.current and not self.store.finished and self.phase in ("approach", "hold"):
            return
        self.store.current = seq
        self.store.finished = False
        if v.mode == FlightMode.MISSION and v.armed and self.phase != "takeoff":
            self.phase = "start"

    def mission_changed(self, v: Vehicle) -> None:
        """A new upload while flying the mission: continue from the new current item."""
        self.jumps.clear()
        if v.mode == FlightMode.MISSION and v.armed and self.phase != "takeoff":
            self.phase = "start"

    def landed(self, v: Vehicle) -> None:
        """Touchdown during a mission (NAV_LAND): the mission is complete (PX4 stays in Mission mode)."""
        if not self.store.finished:
            v.events.text(SEV_INFO, "Mission finished, landed")
            v.events.truth("mission_finished")
        self.store.finished = True
        self.phase = "done"

    # -- helpers --------------------------------------------------------------------------------
    def _camera_before(self, seq: int) -> bool:
        return any(item.command in CAMERA_COMMANDS for item in self.store.items[:seq])

    def _previous_position_item(self, seq: int) -> int | None:
        for index in range(seq - 1, -1, -1):
            if self.store.items[index].has_position:
                return index
        return None

    def _first_position_item(self, seq: int) -> MissionItem | None:
        for item in self.store.items[seq:]:
            if item.has_position:
                return item
        return None

    @staticmethod
    def _rel_alt_of(v: Vehicle, item: MissionItem) -> float:
        return v.height_of(item.z, item.relative_alt)

    def _replay_gimbal(self, v: Vehicle, seq: int) -> None:
        """PX4 replays the last gimbal items before the resume point (mission_base.cpp cache)."""
        configure = None
        angles = None
        for item in self.store.items[:seq]:
            if item.command == 1001:
                configure = item
            elif item.command in (1000, 205):
                angles = item
        if configure is not None:
            self._do(v, configure)
        if angles is not None:
            self._do(v, angles)

    def _target_of(self, v: Vehicle, item: MissionItem) -> tuple[float, float, float, float | None]:
        if item.command in (93, 20) or (item.x == 0 and item.y == 0):
            n, e = v.n, v.e
        else:
            n, e = v.proj.project(item.lat_deg, item.lon_deg)
        d = v.d if item.command == 93 or not _finite(item.z) else -self._rel_alt_of(v, item)
        yaw = item.param4 if item.command in (16, 19, 17) and _finite(item.param4) else None
        return n, e, d, yaw

    # -- tick -----------------------------------------------------------------------------------
    def tick(self, v: Vehicle, dt: float) -> Setpoint | None:
        """One navigator cycle; the setpoint for the controller."""
        from simulator.vehicle import Setpoint

        p = v.params
        dt_left = dt
        for _ in range(MAX_ITEMS_PER_TICK):
            store = self.store
            if self.phase == "takeoff":
                n, e = self.takeoff_ne
                if not v.landed and abs(v.rel_alt - self.takeoff_alt) < p["NAV_MC_ALT_RAD"]:
                    self.phase = "start"
                    first = store.items[store.current] if store.current < len(store.items) else None
                    if first is not None and first.command == 22:
                        v.arrived(store.current)
                        v.item_reached(store.current)
                        self._advance()
                    continue
                return Setpoint(
                    n, e, -self.takeoff_alt, None, v.cruise, p["MPC_TKO_SPEED"], p["MPC_Z_V_AUTO_DN"]
                )
            if self.phase == "done" or store.current >= len(store.items):
                return self._finished(v)
            item = store.items[store.current]
            if item.command not in NAV_COMMANDS:
                self._do(v, item)
                v.item_reached(item.seq)
                if item.command == 177:
                    continue
                self._advance()
                continue
            if item.command == 20:
                v.arrived(item.seq)
                v.item_reached(item.seq)
                self._advance()
                v.set_mode(FlightMode.RTL, reason="mission RTL item")
                return None
            if self.phase == "start":
                self.target = self._target_of(v, item)
                self.leg_from = self._previous_point(v, store.current)
                self.runaway = False
                self.phase = "approach"
            assert self.target is not None
            n, e, d, yaw = self.target
            if item.command == 21 and self.phase == "landing":
                return Setpoint(n, e, 0.0, v.yaw_deg, v.cruise, land=True)
            sp = Setpoint(n, e, d, yaw, v.cruise, p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"])
            if self.phase == "approach":
                if not self._position_reached(v, item, sp):
                    return self._creep(v, item, sp)
                if item.command == 21:
                    self.phase = "landing"
                    return Setpoint(n, e, 0.0, v.yaw_deg, v.cruise, land=True)
                v.arrived(item.seq)
                if self.replay_camera:
                    self.replay_camera = False
                    v.shoot("resume replay")
                self.phase = "hold"
                if item.command == 17:
                    self.hold_left = math.inf
                elif item.command in (16, 19, 93):
                    self.hold_left = max(0.0, item.param1) if _finite(item.param1) else 0.0
                else:
                    self.hold_left = 0.0
            if self.phase == "hold":
                # PX4 (MissionBlock::is_mission_item_reached_or_completed): the hold time runs from the
                # moment the position is reached; the item is done once it has run out AND the heading
                # is within MIS_YAW_ERR; the yaw setpoint stays the item's all along, so the heading keeps
                # closing on the plan during the hold (PX4 SITL's photos: within 3.5 deg).
                if sp.yaw_deg is None:
                    sp.yaw_deg = v.yaw_deg
                self.hold_left -= dt_left
                dt_left = 0.0
                if self.hold_left > 0 or not item.autocontinue or not self._yaw_reached(v, sp, yaw):
                    return sp
                v.item_reached(item.seq)
                self._advance()
                continue
        return None

    def _previous_point(self, v: Vehicle, seq: int) -> tuple[float, float]:
        """Where the leg to item ``seq`` starts: the previous position item, else the vehicle."""
        for item in reversed(self.store.items[:seq]):
            if item.has_position and item.command != 22 and (item.x or item.y):
                return v.proj.project(item.lat_deg, item.lon_deg)
        return v.n, v.e

    @staticmethod
    def _turning(v: Vehicle, sp: Setpoint, distance: float, radius: float) -> bool:
        """PositionSmoothing::_isTurning: moving (> 0.2 m/s) more than ~11 deg off the direction to
        the target while outside its acceptance radius."""
        speed = math.hypot(v.vn, v.ve)
        if speed <= TURNING_MIN_SPEED_M_S or distance <= radius:
            return False
        cos_align = (v.vn * (sp.north - v.n) + v.ve * (sp.east - v.e)) / (speed * distance)
        return cos_align < TURNING_COS_ALIGN

    def _creep(self, v: Vehicle, item: MissionItem, sp: Setpoint) -> Setpoint:
        """The approach setpoint; once past the target outside its radius, PX4's runaway creep."""
        from simulator.vehicle import Setpoint

        if item.command != 16:
            return sp
        fn, fe = self.leg_from
        leg_n, leg_e = sp.north - fn, sp.east - fe
        length = math.hypot(leg_n, leg_e)
        if length < MIN_LEG_FOR_RUNAWAY_M:
            return sp
        un, ue = leg_n / length, leg_e / length
        along = (v.n - fn) * un + (v.e - fe) * ue
        across = abs(-(v.n - fn) * ue + (v.e - fe) * un)
        distance = math.hypot(sp.north - v.n, sp.east - v.e)
        # Overshot along the leg (the point mass swings wide at corners where PX4's trajectory
        # generator turns inside the radius: only a miss mostly along the line counts).
        overshot = along - length > across
        if not self.runaway and overshot and self._turning(v, sp, distance, self._radius(v, item)):
            self.runaway = True
            v.truth("runaway", seq=item.seq, distance_m=distance)
        if not self.runaway:
            return sp
        ahead = along + RUNAWAY_LOOKAHEAD_M
        north, east = fn + un * ahead, fe + ue * ahead
        return Setpoint(north, east, sp.down, sp.yaw_deg, RUNAWAY_SPEED_M_S, sp.speed_up, sp.speed_down)

    @staticmethod
    def _radius(v: Vehicle, item: MissionItem) -> float:
        """The item's acceptance radius: param2 of a NAV_WAYPOINT, else NAV_ACC_RAD."""
        if item.command == 16 and _finite(item.param2) and item.param2 > 0:
            return float(item.param2)
        return float(v.params["NAV_ACC_RAD"])

    def _position_reached(self, v: Vehicle, item: MissionItem, sp: Setpoint) -> bool:
        """Inside the acceptance radius and NAV_MC_ALT_RAD (a NAV_LAND: horizontally only)."""
        if item.command == 93:
            return True
        radius = self._radius(v, item)
        if math.hypot(sp.north - v.n, sp.east - v.e) > radius:
            return False
        return item.command == 21 or abs(sp.down - v.d) <= v.params["NAV_MC_ALT_RAD"]

    @staticmethod
    def _yaw_reached(v: Vehicle, sp: Setpoint, yaw: float | None) -> bool:
        """The item's heading (if it gives one) within MIS_YAW_ERR."""
        if yaw is None or sp.yaw_deg is None:
            return True
        return abs((sp.yaw_deg - v.yaw_deg + 180.0) % 360.0 - 180.0) <= v.params["MIS_YAW_ERR"]

    def _advance(self) -> None:
        self.store.current += 1
        self.phase = "start"

    def _finished(self, v: Vehicle) -> Setpoint | None:
        from simulator.vehicle import Setpoint

        store = self.store
        if not store.finished:
            store.finished = True
            store.current = max(0, len(store.items) - 1)
            self.phase = "done"
            v.events.text(SEV_INFO, "Mission finished, loitering")
            v.events.truth("mission_finished")
        if v.landed:
            return None
        if self.finish_point is None:
            self.finish_point = (v.n, v.e, v.d, v.yaw_deg)
        n, e, d, yaw = self.finish_point
        return Setpoint(n, e, d, yaw, v.cruise)

    # -- DO items -------------------------------------------------------------------------------
    def _do(self, v: Vehicle, item: MissionItem) -> None:
        """Run one DO item as the autopilot (sender 1/1) would."""
        cmd = item.command
        me = (1, 1)
        if cmd == 178:
            if _finite(item.param2) and item.param2 > 0:
                v.cruise_m_s = item.param2
        elif cmd == 1001:
            v.gimbal.configure(me, item.param1, item.param2)
        elif cmd == 1000:
            result = v.gimbal.pitch_yaw(me, item.param1, item.param2, float(item.x))
            if not result.accepted:
                v.events.truth("gimbal_denied", seq=item.seq, reason=result.reason)
        elif cmd == 205:
            v.gimbal.mount_control(item.param1, item.param3)
        elif cmd in (195, 201):
            if item.x or item.y:
                v.gimbal.roi = v.ned_of(item.lat_deg, item.lon_deg, item.z, item.relative_alt)
        elif cmd == 197:
            v.gimbal.roi = None
        elif cmd == 2000:
            v.camera.used_in_mission = True
            count = int(item.param3) if _finite(item.param3) else 1
            interval = item.param2 if _finite(item.param2) else 0.0
            if count == 1:
                v.shoot(f"mission item {item.seq}")
            elif interval > 0:
                v.camera.set_interval(interval, count)
        elif cmd == 2001:
            v.camera.stop()
        elif cmd == 203:
            if item.x == 1:  # param5 "shoot" travels in x of MISSION_ITEM_INT
                v.shoot(f"mission item {item.seq}")
        elif cmd == 206:
            v.camera.set_distance(item.param1)
            if _finite(item.param3) and item.param3 >= 1:
                v.shoot(f"mission item {item.seq}")
        elif cmd == 214:
            if _finite(item.param1) and item.param1 > 0:
                v.camera.set_interval(item.param1 / 1000.0, 0)
            else:
                v.camera.stop()
        elif cmd == 2003:
            if _finite(item.param1) and item.param1 == 0:
                v.camera.stop()
            if _finite(item.param3) and item.param3 >= 1:
                v.shoot(f"mission item {item.seq}")
        elif cmd == 177:
            self._jump(item)

    def _jump(self, item: MissionItem) -> None:
        target = int(item.param1) if _finite(item.param1) else -1
        repeat = int(item.param2) if _finite(item.param2) else 0
        done = self.jumps.get(item.seq, 0)
        if 0 <= target < len(self.store.items) and (repeat < 0 or done < repeat):
            self.jumps[item.seq] = done + 1
            self.store.current = target
            self.phase = "start"
        else:
            self._advance()
