"""In-process tests of the simulator's model: parameters, geodesy, battery, gimbal, faults, navigator.

No sockets: the real Vehicle, MissionRunner and MissionStore are stepped in simulated time, so
behaviour (take-off rate, acceptance, holds, resume rules, failsafes) is checked exactly and fast.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import development as mavlink

from simulator.battery import Battery, ChargeState
from simulator.events import Capture, EventQueue, StatusText, Truth
from simulator.faults import FaultError, fault_from_json, parse_fault
from simulator.geo import LocalProjection
from simulator.gimbal_camera import Gimbal
from simulator.mission import MissionItem, MissionStore, validate_item
from simulator.params import ParamTable
from simulator.px4 import FlightMode, custom_mode_for, mode_from_custom
from simulator.vehicle import Vehicle

HOME = (47.397743, 8.545594, 489.6)
NAN = float("nan")


# -- helpers -----------------------------------------------------------------------------------------
def sim_vehicle(**kwargs: object) -> tuple[Vehicle, EventQueue]:
    """A vehicle on the ground at HOME with default parameters; ``kwargs`` go to Vehicle (wind, noise, seed)."""
    table = ParamTable()
    events = EventQueue()
    v = Vehicle(
        params=table, battery=Battery(table), store=MissionStore(), events=events, home=HOME, ready_s=0.0, **kwargs
    )  # type: ignore[arg-type]
    return v, events


def make_vehicle(**params: float) -> tuple[Vehicle, EventQueue]:
    table = ParamTable(params)
    events = EventQueue()
    battery = Battery(table, battery_s=params.pop("battery_s", 1200.0) if "battery_s" in params else 1200.0)
    v = Vehicle(params=table, battery=battery, store=MissionStore(), events=events, home=HOME, ready_s=0.0)
    return v, events


def wp(
    seq: int, north: float, east: float, alt: float, hold: float = 0.0, yaw: float = NAN, radius: float = 1.0
) -> MissionItem:
    lat, lon = LocalProjection(HOME[0], HOME[1]).reproject(north, east)
    return MissionItem(
        seq, 6, 16, int(seq == 0), 1, hold, radius, 0.0, yaw, round(lat * 1e7), round(lon * 1e7), alt
    )


def cmd(
    seq: int,
    command: int,
    p1: float = 0.0,
    p2: float = 0.0,
    p3: float = 0.0,
    p4: float = 0.0,
    x: int = 0,
    y: int = 0,
    z: float = 0.0,
) -> MissionItem:
    return MissionItem(seq, 2, command, 0, 1, p1, p2, p3, p4, x, y, z)


def renumber(items: list[MissionItem]) -> list[MissionItem]:
    return [
        MissionItem(
            i,
            it.frame,
            it.command,
            int(i == 0),
            it.autocontinue,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
        )
        for i, it in enumerate(items)
    ]


def run(v: Vehicle, seconds: float, until: object = None, dt: float = 0.1) -> float:
    t0 = v.t
    while v.t - t0 < seconds:
        v.step(dt)
        if until is not None and until():  # type: ignore[operator]
            break
    return v.t - t0


def texts(events: list[object]) -> list[str]:
    return [e.text for e in events if isinstance(e, StatusText)]


def truths(events: list[object], name: str) -> list[Truth]:
    return [e for e in events if isinstance(e, Truth) and e.event == name]


def table_value(v: Vehicle, name: str) -> float:
    return float(v.params[name])


def start_mission(v: Vehicle, items: list[MissionItem]) -> None:
    v.store.replace(0, renumber(items))
    v.set_mode(FlightMode.MISSION)
    assert v.arm_denied_reason() is None
    v.arm()


# -- parameters, modes, geodesy ------------------------------------------------------------------------
def test_integer_parameters_go_bytewise_like_px4() -> None:
    table = ParamTable()
    trig = table.get("TRIG_MODE")
    assert trig is not None and trig.mav_type == 6
    assert trig.wire_value() == pytest.approx(5.605193857299268e-45, rel=1e-6)  # as in the capture
    trig.set_from_wire(trig.wire_value() * 0.25, 6)  # bytewise 1
    assert trig.value == 1
    rtl = table.get("RTL_RETURN_ALT")
    assert rtl is not None and rtl.wire_value() == 30.0 and rtl.mav_type == 9


def test_px4_custom_modes() -> None:
    assert custom_mode_for(FlightMode.HOLD) == 50593792  # AUTO.LOITER in the capture's heartbeats
    assert custom_mode_for(FlightMode.MISSION) == 67371008
    assert mode_from_custom(4, 4) is FlightMode.MISSION
    assert mode_from_custom(4, 5) is FlightMode.RTL
    assert mode_from_custom(3, 0) is FlightMode.POSCTL
    assert mode_from_custom(9, 0) is None


def test_projection_round_trip() -> None:
    proj = LocalProjection(*HOME[:2])
    lat, lon = proj.reproject(123.4, -56.7)
    n, e = proj.project(lat, lon)
    assert (n, e) == pytest.approx((123.4, -56.7), abs=1e-6)
    lat1, _ = proj.reproject(1000.0, 0.0)
    assert (lat1 - HOME[0]) * 111195 == pytest.approx(1000.0, rel=1e-3)


# -- battery ---------------------------------------------------------------------------------------------
def test_normal_battery_drains_linearly_and_is_swapped_on_the_ground() -> None:
    table = ParamTable()
    battery = Battery(table, battery_s=100.0, swap_s=2.0)
    for _ in range(500):
        battery.step(0.1, armed=True, landed=False)
    assert battery.remaining == pytest.approx(0.5, abs=1e-6)
    for _ in range(10):
        battery.step(0.1, armed=False, landed=True)
    assert battery.remaining == pytest.approx(0.5, abs=1e-6)  # not yet swapped after 1 s
    swapped = [battery.step(0.1, armed=False, landed=True) for _ in range(11)]
    assert any(swapped) and battery.remaining == 1.0 and battery.swaps == 1


def test_sih_battery_floors_at_min_pct_and_resets_on_disarm() -> None:
    table = ParamTable()
    battery = Battery(table, sih=True)
    for _ in range(1000):
        battery.step(0.1, armed=True, landed=False)
    assert battery.remaining == pytest.approx(0.5)  # SIM_BAT_MIN_PCT
    assert battery.voltage_v() == pytest.approx(15.3)  # as the capture shows at 50 %
    assert battery.step(0.1, armed=False, landed=True)
    assert battery.remaining == 1.0


def test_battery_warning_levels_latch() -> None:
    battery = Battery(ParamTable(), battery_s=100.0)
    battery.drop_to(0.1)
    assert battery.state == ChargeState.LOW
    battery.drop_to(0.06)
    assert battery.state == ChargeState.CRITICAL
    battery.drop_to(0.5)
    assert battery.state == ChargeState.CRITICAL  # only a new pack clears it
    battery.reset()
    assert battery.state == ChargeState.OK


# -- gimbal ----------------------------------------------------------------------------------------------
def test_gimbal_pitchyaw_needs_control_mount_control_always_applies() -> None:
    g = Gimbal()
    client = (245, 190)
    assert not g.pitch_yaw(client, -45.0, 0.0, 12).accepted
    g.configure(client, 245, 190)
    assert g.pitch_yaw(client, -45.0, 0.0, 12).accepted
    assert not g.pitch_yaw((1, 1), -90.0, 0.0, 12).accepted  # the autopilot does not hold control now
    g.configure((1, 1), -2, -2)
    assert g.primary == (1, 1) and g.pitch_yaw((1, 1), -90.0, 0.0, 12).accepted
    g.configure(client, -3, -3)
    assert g.primary == (1, 1)  # only the holder releases
    g.neutral()
    assert g.primary == (0, 0) and g.target_pitch_deg == 0.0
    assert g.mount_control(-30.0, 0.0).accepted and g.target_pitch_deg == -30.0


def test_gimbal_slews_at_a_finite_rate() -> None:
    g = Gimbal()
    g.mount_control(-90.0, 0.0)
    g.step(0.1, (0, 0, 0), 0.0)
    assert -90.0 < g.pitch_deg < 0.0
    for _ in range(20):
        g.step(0.1, (0, 0, 0), 0.0)
    assert g.pitch_deg == pytest.approx(-90.0)


# -- faults and mission validation ------------------------------------------------------------------------
def test_fault_specs_and_errors_name_the_field() -> None:
    assert parse_fault("link_drop:at=30,seconds=10").args == {"at": 30.0, "seconds": 10.0}
    assert parse_fault("deny:cmd=176,count=1").command == 176
    assert fault_from_json({"fault": "deny", "command": 400, "count": 1}).command == 400
    with pytest.raises(FaultError, match="'bogus'"):
        parse_fault("deny:cmd=176,bogus=1")
    with pytest.raises(FaultError, match="'to'"):
        parse_fault("battery_drop:at=3")
    with pytest.raises(FaultError, match="unknown fault"):
        parse_fault("explode:at=1")
    with pytest.raises(FaultError, match="'count' must be a number"):
        fault_from_json({"fault": "fail_upload", "count": "x"})


def test_upload_validation_like_px4() -> None:
    assert validate_item(cmd(1, 115, 90, 30)) == mavlink.MAV_MISSION_UNSUPPORTED
    assert validate_item(cmd(1, 31000)) == mavlink.MAV_MISSION_UNSUPPORTED
    assert validate_item(cmd(1, 1000, -90)) == mavlink.MAV_MISSION_ACCEPTED
    local_wp = MissionItem(0, 1, 16, 0, 1, 0, 0, 0, 0, 10, 10, 10)
    assert validate_item(local_wp) == mavlink.MAV_MISSION_UNSUPPORTED_FRAME


# -- flight ----------------------------------------------------------------------------------------------
def test_takeoff_climbs_at_mpc_tko_speed_and_mission_photo_is_taken_at_the_waypoint() -> None:
    v, events = make_vehicle()
    start_mission(
        v,
        [
            wp(0, 0, 0, 20),
            cmd(0, 1001, -2, -2),
            cmd(0, 1000, -90, 0, NAN, NAN, x=12),
            wp(0, 30, 0, 20, hold=1.0, yaw=90.0),
            cmd(0, 2000, 0, 0, 1),
            wp(0, 30, 30, 20),
        ],
    )
    took = run(v, 60, until=lambda: v.rel_alt > 19.2)
    assert 14.5 < took < 18.5  # spool-up 1.8 s, 3 s ramp, 1.5 m/s (PX4 SITL: ~19 s from arming to 20 m)
    run(v, 120, until=lambda: v.store.finished)
    log = events.drain()
    assert "Climb to 20.0 meters above home" in texts(log)
    assert "Mission finished, loitering" in texts(log)
    captures = [e for e in log if isinstance(e, Capture)]
    assert len(captures) == 1
    shot = captures[0]
    n, e = v.proj.project(shot.lat_deg, shot.lon_deg)
    assert math.hypot(n - 30, e) < 1.0 and shot.rel_alt_m == pytest.approx(20, abs=0.8)
    assert shot.yaw_deg == pytest.approx(90, abs=12) and shot.gimbal_pitch_deg == pytest.approx(-90)
    assert v.mode == FlightMode.MISSION  # PX4 loiters in Mission mode when finished


def test_a_waypoint_is_done_only_after_its_hold_and_with_its_heading() -> None:
    """The item after a held waypoint starts only once the hold is over and the heading is within
    MIS_YAW_ERR (when the hold starts is test_sim_px4_fidelity's)."""
    v, events = make_vehicle()
    start_mission(v, [wp(0, 0, 0, 10), wp(0, 10, 0, 10, hold=3.0, yaw=180.0), wp(0, 20, 0, 10)])
    run(v, 200, until=lambda: v.store.current == 2)
    reached = truths(events.drain(), "waypoint_reached")
    at_1 = next(r for r in reached if r.fields["seq"] == 1)
    assert abs(at_1.fields["yaw"]) == pytest.approx(180, abs=12)
    t_reached = v.t
    run(v, 10, until=lambda: v.seq_reached == 2)
    assert v.seq_reached == 2 and v.t - t_reached > 0


def test_pitchyaw_without_configure_is_denied_at_run_time() -> None:
    v, events = make_vehicle()
    start_mission(v, [wp(0, 0, 0, 10), cmd(0, 1000, -90, 0, NAN, NAN, x=12), wp(0, 10, 0, 10)])
    run(v, 100, until=lambda: v.store.finished)
    assert v.gimbal.pitch_deg == 0.0
    assert truths(events.drain(), "gimbal_denied")


def test_pause_puts_gimbal_to_neutral_and_resume_retriggers_the_photo() -> None:
    v, events = make_vehicle()
    items = [
        wp(0, 0, 0, 15),
        cmd(0, 1001, -2, -2),
        cmd(0, 1000, -45, 0, NAN, NAN, x=12),
        wp(0, 15, 0, 15),
        cmd(0, 93, 1.0),
        cmd(0, 2000, 0, 0, 1),
        wp(0, 30, 0, 15),
        cmd(0, 93, 1.0),
        cmd(0, 2000, 0, 0, 1),
        wp(0, 45, 0, 15),
    ]
    start_mission(v, items)
    run(v, 200, until=lambda: v.store.current == 6 and v.n > 20)
    v.set_mode(FlightMode.HOLD)
    run(v, 3)
    assert v.gimbal.pitch_deg == pytest.approx(0.0) and v.gimbal.primary == (0, 0)
    before = sum(isinstance(e, Capture) for e in events.drain())
    assert before == 1
    v.set_mode(FlightMode.MISSION)
    run(v, 0.2)
    assert v.gimbal.target_pitch_deg == -45.0  # cached gimbal state replayed at once
    run(v, 100, until=lambda: v.store.current >= 9)
    shots = [e for e in events.drain() if isinstance(e, Capture)]
    assert len(shots) == 2  # the replayed trigger at waypoint 6 and the item's own photo
    assert 0.9 < shots[1].t_s - shots[0].t_s < 2.0


def test_a_mission_started_within_250_ms_of_a_pause_loses_its_gimbal_to_neutral() -> None:
    """PX4 SITL (roof-p015): the pause arms the navigator's 250 ms gimbal-neutral timer and nothing
    cancels it, so a mission started again at once replays its -45 deg and then goes neutral; a start
    after the timer keeps the replayed pitch."""
    v, _ = make_vehicle()
    items = [
        wp(0, 0, 0, 15),
        cmd(0, 1001, -2, -2),
        cmd(0, 1000, -45, 0, NAN, NAN, x=12),
        wp(0, 15, 0, 15, hold=30),
    ]
    start_mission(v, items)
    run(v, 200, until=lambda: v.store.current == 3 and abs(v.n - 15) < 0.5)
    v.set_mode(FlightMode.HOLD)
    run(v, 0.1)
    v.set_mode(FlightMode.MISSION)
    run(v, 0.05)
    assert v.gimbal.target_pitch_deg == -45.0  # replayed
    run(v, 1.0)
    assert v.gimbal.target_pitch_deg == pytest.approx(0.0)  # and lost to the timer
    v.set_mode(FlightMode.HOLD)
    run(v, 0.5)
    v.set_mode(FlightMode.MISSION)
    run(v, 1.0)
    assert v.gimbal.target_pitch_deg == -45.0


def test_setting_the_current_item_again_does_not_restart_its_hold() -> None:
    """PX4 (MissionBase::checkMissionDataChanged): MISSION_SET_CURRENT naming the item already
    current changes nothing, the hold under way goes on."""
    v, _ = make_vehicle()
    start_mission(v, [wp(0, 0, 0, 15), wp(0, 10, 0, 15, hold=6.0), wp(0, 20, 0, 15)])
    run(v, 200, until=lambda: v.store.current == 1 and v.runner.phase == "hold")
    held = run(v, 3.0)
    v.runner.set_current(v, 1)
    left = run(v, 10.0, until=lambda: v.store.current == 2)
    assert held + left == pytest.approx(6.0, abs=0.25)


def test_restart_on_the_ground_goes_back_to_the_previous_position_item() -> None:
    v, events = make_vehicle()
    items = [
        wp(0, 0, 0, 10),
        cmd(0, 2000, 0, 0, 1),
        wp(0, 10, 0, 10),
        cmd(0, 2000, 0, 0, 1),
        wp(0, 20, 0, 10),
        cmd(0, 2000, 0, 0, 1),
    ]
    v.store.replace(0, renumber(items))
    v.store.current = 4
    v.set_mode(FlightMode.MISSION)
    v.arm()
    assert v.store.current == 2
    run(v, 200, until=lambda: v.store.finished)
    shots = [e for e in events.drain() if isinstance(e, Capture)]
    assert len(shots) == 3  # an extra photo at item 2, its own, and item 5's


def test_disarm_resets_the_mission_position() -> None:
    v, _ = make_vehicle()
    v.store.replace(0, renumber([wp(0, 0, 0, 10), wp(0, 10, 0, 10), wp(0, 20, 0, 10)]))
    v.store.current = 2
    v.arm()
    v.disarm("Disarmed by external command")
    assert v.store.current == 0 and not v.armed


def test_nav_land_item_lands_and_disarms_two_seconds_after_touchdown() -> None:
    v, events = make_vehicle()
    land = MissionItem(0, 6, 21, 0, 1, 0, 0, 0, NAN, 0, 0, 0.0)
    start_mission(v, [wp(0, 0, 0, 5), wp(0, 10, 0, 5), land])
    run(v, 200, until=lambda: not v.armed)
    log = events.drain()
    landed = truths(log, "landed")[0]
    disarm = truths(log, "disarm")[0]
    assert disarm.fields["reason"] == "Disarmed by landing"
    assert math.hypot(*v.proj.project(landed.fields["lat"], landed.fields["lon"])) == pytest.approx(
        10, abs=1.0
    )
    assert "Mission finished, landed" in texts(log)
    assert v.mode == FlightMode.MISSION  # PX4 stays in Mission mode, disarmed (run 3)


def test_arming_again_in_mission_mode_flies_the_old_mission_again() -> None:
    """The phantom-flight trap of run 3: a vehicle left in Mission mode takes off on the mission it
    still holds as soon as it is armed, whatever the client believes."""
    v, events = make_vehicle()
    land = MissionItem(0, 6, 21, 0, 1, 0, 0, 0, NAN, 0, 0, 0.0)
    start_mission(v, [wp(0, 0, 0, 5), wp(0, 10, 0, 5), land])
    run(v, 200, until=lambda: not v.armed)
    events.drain()
    v.arm()
    run(v, 30, until=lambda: v.rel_alt > 2.0)
    assert v.rel_alt > 2.0 and "Executing Mission" in texts(events.drain())


def test_reached_names_the_capture_item_after_the_hold_never_the_photo_waypoint() -> None:
    """PX4 reports MISSION_ITEM_REACHED for the IMAGE_START_CAPTURE after the waypoint's hold (3, 5, 7...)."""
    v, events = make_vehicle()
    start_mission(
        v,
        [
            wp(0, 0, 0, 10),
            wp(0, 10, 0, 10, hold=2.0),
            cmd(0, 2000, 0, 0, 1),
            wp(0, 20, 0, 10, hold=2.0),
            cmd(0, 2000, 0, 0, 1),
            wp(0, 30, 0, 10),
        ],
    )
    seen: list[tuple[float, int]] = []
    while not v.store.finished and v.t < 300:
        v.step(0.1)
        if not seen or seen[-1][1] != v.seq_reached:
            seen.append((v.t, v.seq_reached))
    reported = [seq for _, seq in seen]
    assert 2 in reported and 4 in reported
    assert 1 not in reported and 3 not in reported  # the photo waypoints themselves never show
    arrived = {r.fields["seq"]: r.t for r in truths(events.drain(), "waypoint_reached")}
    assert next(t for t, seq in seen if seq == 2) >= arrived[1] + 2.0 - 0.1


@pytest.mark.parametrize(("radius_m", "runs_away"), [(0.3, True), (2.0, False)])
def test_a_waypoint_passed_outside_a_small_radius_is_never_reached_and_the_vehicle_creeps_away(
    radius_m: float, runs_away: bool
) -> None:
    """Run 3: with a 0.5 m radius PX4 overshot, then crept on along the previous->target line."""
    v, events = sim_vehicle(wind_ne=(5.0, 0.0), seed=1)
    start_mission(v, [wp(0, 0, 0, 10), wp(0, 20, 0, 10, radius=radius_m), wp(0, 20, 20, 10)])
    run(v, 240, until=lambda: v.store.current >= 2)
    if runs_away:
        assert v.store.current == 1  # never reached
        assert truths(events.drain(), "runaway")
        assert v.n > 40.0 and abs(v.e) < 3.0  # crept far beyond the target, along the line
    else:
        assert v.store.current == 2 and not truths(events.drain(), "runaway")


def test_a_heading_arriving_after_the_hold_is_photographed_within_mis_yaw_err() -> None:
    """A slow turn that is still under way when the hold is over: PX4 ends the item as soon as the
    heading is within MIS_YAW_ERR, so the photo may be that far off, no further (PX4 SITL's roof
    photo after a large turn: 10.6 deg)."""
    v, events = make_vehicle(MPC_YAWRAUTO_MAX=8.0)
    start_mission(
        v,
        [
            wp(0, 0, 0, 10),
            wp(0, 6, 0, 10, hold=2.0, yaw=120.0, radius=2.0),
            cmd(0, 2000, 0, 0, 1),
            wp(0, 12, 0, 10),
        ],
    )
    run(v, 300, until=lambda: v.store.current >= 3)
    shot = next(e for e in events.drain() if isinstance(e, Capture))
    error = abs((shot.yaw_deg - 120.0 + 180.0) % 360.0 - 180.0)
    assert 3.0 < error <= table_value(v, "MIS_YAW_ERR") + 0.5


def test_rtl_climbs_to_return_altitude_flies_home_lands_and_disarms() -> None:
    v, events = make_vehicle()
    start_mission(v, [wp(0, 0, 0, 10), wp(0, 40, 0, 10), wp(0, 40, 40, 10)])
    run(v, 200, until=lambda: v.store.current == 2)
    v.set_mode(FlightMode.RTL)
    max_alt = 0.0
    while v.armed and v.t < 1000:
        v.step(0.1)
        max_alt = max(max_alt, v.rel_alt)
    assert max_alt == pytest.approx(30.0, abs=0.6)
    assert math.hypot(v.n, v.e) < 1.0 and v.landed
    assert any(t == "RTL: start return at 520 m (30 m above destination)" for t in texts(events.drain()))


def test_battery_failsafe_warns_holds_then_returns_and_lands_at_emergency() -> None:
    v, events = make_vehicle()
    v.battery.battery_s = 1200.0
    start_mission(v, [wp(0, 0, 0, 20), wp(0, 500, 0, 20), cmd(0, 177, 0, 50)])  # DO_JUMP: back and forth
    run(v, 1300, until=lambda: not v.armed, dt=0.2)
    log = events.drain()
    said = texts(log)
    for line in (
        "Low battery",
        "Critical battery",
        "Failsafe activated: entering Hold for 5 seconds",
        "Failsafe activated",
        "Emergency battery level",
        "Disarmed by landing",
    ):
        assert line in said
    modes = [t.fields["mode"] for t in truths(log, "mode")]
    assert modes[:4] == ["AUTO.MISSION", "AUTO.LOITER", "AUTO.RTL", "AUTO.LAND"]
    critical = next(t for t in truths(log, "battery_warning") if t.fields["level"] == "critical")
    assert critical.fields["remaining"] == pytest.approx(0.07, abs=0.002)


def test_emergency_during_the_hold_delay_lands_in_place_as_in_the_capture() -> None:
    v, events = make_vehicle()
    v.battery.battery_s = 200.0  # 7 % -> 5 % takes 4 s, inside the 5 s hold
    start_mission(v, [wp(0, 0, 0, 20), wp(0, 300, 0, 20), wp(0, 300, 300, 20), wp(0, 0, 300, 20)])
    run(v, 400, until=lambda: not v.armed)
    modes = [t.fields["mode"] for t in truths(events.drain(), "mode")]
    assert modes[:3] == ["AUTO.MISSION", "AUTO.LOITER", "AUTO.LAND"]


def test_wind_pushes_the_vehicle_but_the_mission_still_completes() -> None:
    v, _ = sim_vehicle(wind_ne=(0.0, 6.0))
    start_mission(v, [wp(0, 0, 0, 10), wp(0, 30, 0, 10, hold=20.0), wp(0, 30, 30, 10)])
    run(v, 200, until=lambda: v.store.current == 1 and v.runner.phase == "hold")
    run(v, 10)
    offset = math.hypot(v.n - 30, v.e)
    assert 0.05 < offset < 1.0  # blown off the point, held within the acceptance radius
    run(v, 200, until=lambda: v.store.finished)
    assert v.store.finished


def test_gps_noise_is_a_slow_drift_of_about_its_size_not_white_noise() -> None:
    """Real EKF position error wanders by a metre or two over tens of seconds; consecutive reports
    agree closely (white noise per sample made neighbours disagree by metres)."""
    v, _ = sim_vehicle(gps_noise_m=2.0, seed=7)
    errors = []
    for _ in range(3000):
        v.step(2.0)
        errors.append(math.hypot(*v.proj.project(*v.reported_latlon())))
    jumps = []
    previous = v.proj.project(*v.reported_latlon())
    for _ in range(1000):
        v.step(0.1)
        now = v.proj.project(*v.reported_latlon())
        jumps.append(math.hypot(now[0] - previous[0], now[1] - previous[1]))
        previous = now
    assert v.latlon() == pytest.approx(HOME[:2])  # the vehicle itself never moved
    rms = math.sqrt(sum(x * x for x in errors) / len(errors))
    assert 1.2 < rms < 2.8
    # 0.1 s apart (a 10 Hz position stream): centimetres, where white noise of 2 m jumps by metres
    assert max(jumps) < 0.6 and sorted(jumps)[len(jumps) // 2] < 0.2


def test_the_vehicle_flies_its_estimate_so_the_truth_carries_the_drift() -> None:
    """PX4 navigates on the EKF's estimate: the reported capture position sits on the waypoint,
    the true one is off by the GNSS drift (the truth log says where the photo really was)."""
    v, events = sim_vehicle(gps_noise_m=2.0, seed=3)
    start_mission(
        v, [wp(0, 0, 0, 10), wp(0, 20, 0, 10, hold=2.0, radius=0.5), cmd(0, 2000, 0, 0, 1), wp(0, 20, 20, 10)]
    )
    run(v, 300, until=lambda: v.store.current >= 3)
    shot = next(e for e in events.drain() if isinstance(e, Capture))
    reported = v.proj.project(shot.reported_lat_deg, shot.reported_lon_deg)
    true = v.proj.project(shot.lat_deg, shot.lon_deg)
    assert math.hypot(reported[0] - 20, reported[1]) < 1.5
    assert math.hypot(true[0] - reported[0], true[1] - reported[1]) > 0.05


# -- mission protocol in process -------------------------------------------------------------------------
class Sink:
    """Collects what the protocol sends back."""

    def __init__(self) -> None:
        self.sent: list[mavlink.MAVLink_message] = []

    def __call__(self, msg: mavlink.MAVLink_message) -> None:
        self.sent.append(msg)

    def last(self) -> mavlink.MAVLink_message:
        return self.sent[-1]


def _from(msg: mavlink.MAVLink_message, sysid: int = 245, compid: int = 190) -> mavlink.MAVLink_message:
    """Give a locally built message a source, as parsing a frame would."""
    enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    parser = mavlink.MAVLink(None)
    return parser.parse_buffer(msg.pack(enc))[0]


def test_float_mission_items_upload_and_download_in_degrees() -> None:
    from simulator.mission import MissionProtocol

    store, events, sink = MissionStore(), EventQueue(), Sink()
    proto = MissionProtocol(store, events)
    proto.handle(_from(mavlink.MAVLink_mission_count_message(1, 1, 2, 0)), sink)
    assert sink.last().get_type() == "MISSION_REQUEST_INT"
    proto.handle(
        _from(
            mavlink.MAVLink_mission_item_message(1, 1, 0, 3, 16, 1, 1, 0, 2, 0, NAN, 47.3977, 8.5456, 20.0, 0)
        ),
        sink,
    )
    assert sink.last().get_type() == "MISSION_REQUEST"  # PX4 follows the client's float items
    proto.handle(
        _from(mavlink.MAVLink_mission_item_message(1, 1, 1, 2, 2000, 0, 1, 0, 0, 1, 0, 0, 0, NAN, 0)), sink
    )
    assert sink.last().get_type() == "MISSION_ACK" and sink.last().type == 0
    assert store.items[0].x == pytest.approx(473977000, abs=40)  # float32 degrees: ~0.4 m steps, as in PX4
    assert store.items[0].frame == 6
    proto.handle(_from(mavlink.MAVLink_mission_request_message(1, 1, 0, 0)), sink)
    item = sink.last()
    assert item.get_type() == "MISSION_ITEM" and item.frame == 3
    assert (item.x, item.y) == pytest.approx((47.3977, 8.5456), abs=4e-6)
    proto.handle(_from(mavlink.MAVLink_mission_request_int_message(1, 1, 5, 0)), sink)
    assert (
        sink.last().get_type() == "MISSION_ACK" and sink.last().type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    )


def test_out_of_order_item_aborts_upload_and_clear_all_empties() -> None:
    from simulator.mission import MissionProtocol

    store, events, sink = MissionStore(), EventQueue(), Sink()
    proto = MissionProtocol(store, events)
    proto.handle(_from(mavlink.MAVLink_mission_count_message(1, 1, 3, 0)), sink)
    proto.handle(
        _from(mavlink.MAVLink_mission_item_int_message(1, 1, 2, 6, 16, 0, 1, 0, 0, 0, 0, 1, 1, 10, 0)), sink
    )
    assert sink.last().type == mavlink.MAV_MISSION_INVALID_SEQUENCE and store.items == []
    other = Sink()  # a second client may upload once the first transfer is over
    proto.handle(_from(mavlink.MAVLink_mission_count_message(1, 1, 1, 0), sysid=246), other)
    proto.handle(_from(mavlink.MAVLink_mission_count_message(1, 1, 1, 0)), sink)
    assert sink.last().type == mavlink.MAV_MISSION_DENIED  # busy with the other client's upload
    proto.handle(
        _from(
            mavlink.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 1, 1, 0, 0, 0, 0, 1, 1, 10, 0), sysid=246
        ),
        other,
    )
    assert other.last().type == 0 and len(store.items) == 1
    proto.handle(_from(mavlink.MAVLink_mission_clear_all_message(1, 1, 0)), sink)
    assert sink.last().type == 0 and store.items == []


def test_forced_disarm_in_the_air_falls_to_the_ground() -> None:
    v, events = make_vehicle()
    v.set_mode(FlightMode.TAKEOFF)
    v.takeoff_alt = 10.0
    v.arm()
    run(v, 60, until=lambda: v.mode == FlightMode.HOLD)
    assert v.rel_alt == pytest.approx(10.0, abs=0.8)
    v.disarm("Disarmed by external command")
    took = run(v, 10, until=lambda: v.landed, dt=0.05)
    assert took == pytest.approx(math.sqrt(2 * 10 / 9.81), abs=0.15)
    crash = truths(events.drain(), "crash")
    assert crash and crash[0].fields["impact_m_s"] > 12


def test_repeated_last_item_gets_the_ack_again_and_silence_is_re_requested() -> None:
    import time

    from simulator.mission import RETRY_S, MissionProtocol

    store, events, sink = MissionStore(), EventQueue(), Sink()
    proto = MissionProtocol(store, events)
    proto.handle(_from(mavlink.MAVLink_mission_count_message(1, 1, 1, 0)), sink)
    time.sleep(RETRY_S + 0.05)
    proto.tick()
    assert [m.get_type() for m in sink.sent] == ["MISSION_REQUEST_INT", "MISSION_REQUEST_INT"]
    last = mavlink.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 1, 1, 0, 0, 0, 0, 1, 1, 10, 0)
    proto.handle(_from(last), sink)
    proto.handle(_from(last), sink)  # our ack was lost: the client sends the last item again
    assert [m.get_type() for m in sink.sent[-2:]] == ["MISSION_ACK", "MISSION_ACK"]
    assert sink.sent[-1].type == 0 and len(store.items) == 1
