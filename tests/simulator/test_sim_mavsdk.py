"""The simulator driven by the real MAVSDK 4.1 native binding over UDP, each test on a fresh simulator.

Speed-ups of 20-30x keep every flight to a few wall seconds; timing assertions are in simulated
time (truth log) or generous in wall time.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

import pytest
from mavsdk.plugins.action import ActionError
from mavsdk.plugins.mission_raw import MissionRawError
from mavsdk.plugins.telemetry import FlightMode
from mavsdk_client import NAN, Client, command_item, connected, distance_m, numbered, waypoint

from simulator.geo import LocalProjection
from simulator.testing import running_simulator

pytestmark = pytest.mark.timeout(90)


def run(coro: Any) -> Any:
    return asyncio.run(coro)


def survey(photo_points: list[tuple[float, float]], alt: float = 15.0) -> list[Any]:
    """Take gimbal control, then per point: waypoint with yaw, gimbal pitch, 1 s delay, one photo."""
    items = [waypoint(0, 0, 0, alt), command_item(0, 1001, -2, -2, -1, -1)]
    for k, (n, e) in enumerate(photo_points):
        items += [
            waypoint(0, n, e, alt, yaw=90.0 * (k % 4)),
            command_item(0, 1000, -90 + 15 * (k % 3), 0, NAN, NAN, x=12),
            command_item(0, 93, 1.0, -1, -1, -1),
            command_item(0, 2000, 0, 0, 1, 0, z=NAN),
        ]
    return numbered(items)


async def arm_and_start(c: Client) -> None:
    await c.wait_ready()
    await c.action.arm()
    await c.mission.start_mission()
    await c.wait_for(lambda: c.flight_mode == FlightMode.MISSION, 5, "Mission mode")


def test_99_item_mission_uploads_and_downloads_unchanged() -> None:
    items = numbered(
        [
            waypoint(0, 3.0 * k, 2.0 * (k % 7), 10 + k % 5, hold=k % 3, yaw=float(k % 360))
            if k % 3 == 0
            else command_item(0, 178 if k % 3 == 1 else 205, 1.0, 4.0 + k % 2, -1.0, 0.0)
            for k in range(99)
        ]
    )

    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                await c.mission.upload_mission(items)
                back = await c.mission.download_mission()
                assert len(back) == 99
                for sent, got in zip(items, back, strict=True):
                    assert (got.seq, got.frame, got.command, got.x, got.y) == (
                        sent.seq,
                        sent.frame,
                        sent.command,
                        sent.x,
                        sent.y,
                    )
                    assert (got.param1, got.param2, got.param3, got.param4, got.z) == pytest.approx(
                        (sent.param1, sent.param2, sent.param3, sent.param4, sent.z)
                    )
                assert sim.state()["mission_count"] == 99

    run(body())


def test_too_many_items_and_condition_yaw_are_rejected_like_px4() -> None:
    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                with pytest.raises(MissionRawError) as too_many:
                    await c.mission.upload_mission(
                        numbered([waypoint(0, k % 50, 0, 10) for k in range(10001)])
                    )
                assert too_many.value.result.name == "TOO_MANY_MISSION_ITEMS"
                yaw_mission = numbered(
                    [waypoint(0, 0, 0, 10), command_item(0, 115, 90, 30), waypoint(0, 10, 0, 10)]
                )
                with pytest.raises(MissionRawError) as unsupported:
                    await c.mission.upload_mission(yaw_mission)
                assert unsupported.value.result.name == "UNSUPPORTED"
                assert sim.state()["mission_count"] == 0

    run(body())


def test_survey_flight_gives_one_capture_per_photo_item_at_its_waypoint() -> None:
    points = [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]

    async def body() -> None:
        with running_simulator(speed=25, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(survey(points))
                await arm_and_start(c)
                state: dict[str, Any] = {}

                def finished() -> bool:
                    state.update(sim.state())
                    return bool(state["mission_finished"])

                await c.wait_for(finished, 40, "mission finished")
                await c.wait_for(lambda: len(c.captures) >= 3, 5, "three CAMERA_IMAGE_CAPTURED")
                await asyncio.sleep(0.3)
                assert [cap["image_index"] for cap in c.captures] == [0, 1, 2]
                proj = LocalProjection(47.397743, 8.545594)
                truth = [r for r in sim.truth() if r["event"] == "capture"]
                assert len(truth) == 3
                for k, (cap, point, true) in enumerate(zip(c.captures, points, truth, strict=True)):
                    assert cap["_compid"] == 1 and cap["capture_result"] == 1
                    n, e = proj.project(cap["lat"] / 1e7, cap["lon"] / 1e7)
                    assert math.hypot(n - point[0], e - point[1]) < 1.0
                    assert cap["relative_alt"] / 1000 == pytest.approx(15.0, abs=0.8)
                    w, x, y, z = cap["q"]
                    pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
                    assert pitch == pytest.approx(-90 + 15 * (k % 3), abs=1.0)
                    assert true["index"] == cap["image_index"]
                    assert distance_m(true["lat"], true["lon"], cap["lat"] / 1e7, cap["lon"] / 1e7) < 0.05
                    assert true["time_utc_us"] == cap["time_utc"]

    run(body())


def test_pause_holds_and_neutralises_gimbal_resume_retriggers_photo() -> None:
    points = [(25.0, 0.0), (25.0, 25.0), (0.0, 25.0)]

    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(survey(points))
                await arm_and_start(c)
                await c.wait_for(
                    lambda: len(c.captures) >= 1 and sim.state()["mission_current"] >= 7,
                    30,
                    "first photo taken, heading to the second",
                )
                await c.mission.pause_mission()
                await c.wait_for(lambda: c.flight_mode == FlightMode.HOLD, 5, "Hold")
                await c.wait_for(lambda: abs(sim.state()["gimbal_pitch"]) < 1.0, 5, "gimbal back to neutral")
                assert sim.state()["gimbal_primary"] == [0, 0]
                paused_at = sim.state()["mission_current"]
                await asyncio.sleep(0.5)
                assert sim.state()["mission_current"] == paused_at
                await c.mission.start_mission()
                await c.wait_for(lambda: sim.state()["mission_finished"], 40, "mission finished after resume")
                await c.wait_for(lambda: len(c.captures) >= 4, 3, "four captures")
                await asyncio.sleep(0.3)
                assert len(c.captures) == 4  # the resumed waypoint's photo is taken twice
                assert [cap["image_index"] for cap in c.captures] == [0, 1, 2, 3]

    run(body())


def test_return_to_launch_climbs_to_rtl_altitude_lands_home_and_disarms() -> None:
    async def body() -> None:
        with running_simulator(speed=30, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(
                    numbered([waypoint(0, 0, 0, 10), waypoint(0, 60, 0, 10), waypoint(0, 60, 60, 10)])
                )
                await arm_and_start(c)
                await c.wait_for(lambda: sim.state()["mission_current"] >= 2, 30, "second leg")
                await c.action.return_to_launch()
                top = 0.0
                while sim.state()["armed"]:
                    top = max(top, sim.state()["rel_alt"])
                    await asyncio.sleep(0.02)
                assert top == pytest.approx(30.0, abs=1.0)
                assert FlightMode.RETURN_TO_LAUNCH in c.modes_seen
                state = sim.state()
                assert state["landed"] and distance_m(state["lat"], state["lon"], 47.397743, 8.545594) < 1.0
                assert "Disarmed by landing" in [
                    r.get("reason") for r in sim.truth() if r["event"] == "disarm"
                ]

    run(body())


def test_battery_failsafe_seen_by_the_client() -> None:
    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(numbered([waypoint(0, 0, 0, 15), waypoint(0, 200, 0, 15)]))
                await arm_and_start(c)
                await c.wait_for(lambda: sim.state()["rel_alt"] > 10, 20, "climb")
                assert sim.control({"fault": "battery_drop", "to": 0.065})["ok"]
                await c.wait_for(lambda: FlightMode.HOLD in c.modes_seen, 5, "failsafe hold")
                await c.wait_for(lambda: c.flight_mode == FlightMode.RETURN_TO_LAUNCH, 5, "failsafe RTL")
                battery = await anext(aiter(c.telemetry.subscribe_battery()))
                assert battery.remaining_percent < 7.0
                for text in ("Critical battery", "Failsafe activated: entering Hold for 5 seconds"):
                    await c.wait_for(lambda text=text: text in c.status_texts, 5, repr(text))

    run(body())


def test_arm_denied_by_fault_then_accepted() -> None:
    from mavsdk.plugins.action import ActionError

    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True, faults=["deny:cmd=400,count=1"]) as sim:
            async with connected(sim.connection_url) as c:
                await c.wait_ready()
                with pytest.raises(ActionError) as denied:
                    await c.action.arm()
                assert denied.value.result.name == "COMMAND_DENIED"
                await c.action.arm()
                await c.wait_for(lambda: c.armed, 5, "armed")
                assert [r["kind"] for r in sim.truth() if r["event"] == "fault"] == ["deny"]

    run(body())


def test_failed_upload_once_then_success() -> None:
    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                assert sim.control({"fault": "fail_upload", "count": 1})["ok"]
                items = numbered([waypoint(0, 0, 0, 10), waypoint(0, 10, 0, 10)])
                with pytest.raises(MissionRawError):
                    await c.mission.upload_mission(items)
                assert sim.state()["mission_count"] == 0
                await c.mission.upload_mission(items)
                assert sim.state()["mission_count"] == 2

    run(body())


def test_link_drop_is_seen_as_lost_telemetry_and_recovers() -> None:
    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                await c.wait_for(lambda: c.position is not None, 5, "position")
                assert sim.control({"fault": "link_drop", "seconds": 4})["ok"]
                await asyncio.sleep(0.5)
                seen_during = c.last_position_wall
                await asyncio.sleep(3.3)
                assert c.last_position_wall == seen_during  # nothing arrived while the link was down
                assert not await c.system.is_connected()  # MAVSDK's heartbeat time-out fired
                await c.wait_for(lambda: c.last_position_wall > seen_during, 5, "telemetry back")
                await c.wait_for(lambda: sim.state()["link_down"] is False, 2, "link up")

    run(body())


def test_missed_capture_leaves_a_gap_in_image_indices() -> None:
    points = [(15.0, 0.0), (15.0, 15.0), (0.0, 15.0)]

    async def body() -> None:
        with running_simulator(speed=25, no_gcs=True, faults=["miss_capture:index=1"]) as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(survey(points))
                await arm_and_start(c)
                await c.wait_for(lambda: sim.state()["mission_finished"], 40, "mission finished")
                await c.wait_for(lambda: len(c.captures) >= 2, 3, "two captures")
                await asyncio.sleep(0.3)
                assert [cap["image_index"] for cap in c.captures] == [0, 2]
                events = [r["event"] for r in sim.truth() if r["event"].startswith("capture")]
                assert events == ["capture", "capture_missed", "capture"]

    run(body())


def test_two_clients_at_once_executor_and_ground_station() -> None:
    async def body() -> None:
        with running_simulator(speed=20) as sim:
            async with connected(sim.connection_url) as executor, connected(sim.gcs_connection_url) as gcs:
                items = numbered([waypoint(0, 0, 0, 10), waypoint(0, 10, 0, 10), waypoint(0, 10, 10, 10)])
                await executor.mission.upload_mission(items)
                seen_by_gcs = await gcs.mission.download_mission()
                assert [(i.x, i.y) for i in seen_by_gcs] == [(i.x, i.y) for i in items]
                await asyncio.sleep(0.7)
                await arm_and_start(executor)
                await gcs.wait_for(
                    lambda: gcs.flight_mode == FlightMode.MISSION and gcs.armed,
                    5,
                    "the ground station sees the mission flight",
                )
                assert sim.state()["peers"] == 2

    run(body())


def test_mavlink_camera_component_reports_captures_from_component_100() -> None:
    async def body() -> None:
        with running_simulator(speed=25, no_gcs=True, camera="mavlink") as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(survey([(10.0, 0.0)]))
                await arm_and_start(c)
                await c.wait_for(lambda: len(c.captures) == 1, 30, "one capture")
                cap = c.captures[0]
                assert cap["_compid"] == 100 and cap["file_url"] == "IMG_0001.JPG"
                assert await c.system.has_camera()
                assert sim.state()["captures"] == 1

    run(body())


def test_parameters_and_gimbal_plugin_like_px4() -> None:
    from mavsdk.asyncio.plugins.gimbal import GimbalAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.plugins.gimbal import ControlMode, GimbalMode, SendMode

    async def body() -> None:
        with running_simulator(speed=10, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                param = ParamAsync(c.system)
                assert await param.get_param_int("TRIG_MODE") == 4  # bytewise int as PX4 sends it
                assert await param.get_param_int("MNT_MODE_IN") == 4
                assert await param.get_param_float("RTL_RETURN_ALT") == pytest.approx(30.0)
                await param.set_param_float("RTL_RETURN_ALT", 45.0)
                assert await c.action.get_return_to_launch_altitude() == pytest.approx(45.0)
                await param.set_param_int("COM_LOW_BAT_ACT", 2)
                assert await param.get_param_int("COM_LOW_BAT_ACT") == 2
                gimbal = GimbalAsync(c.system)
                async with asyncio.timeout(10):
                    async for listing in gimbal.subscribe_gimbal_list():
                        if listing.gimbals:
                            break
                gimbal_id = listing.gimbals[0].gimbal_id
                await gimbal.take_control(gimbal_id, ControlMode.PRIMARY)
                await gimbal.set_angles(gimbal_id, 0.0, -60.0, 0.0, GimbalMode.YAW_FOLLOW, SendMode.ONCE)
                await c.wait_for(lambda: abs(sim.state()["gimbal_pitch"] + 60.0) < 1.0, 5, "gimbal at -60")
                assert sim.state()["gimbal_primary"] == [245, 190]  # MAVSDK took primary control as itself

    run(body())


def test_delayed_command_times_out_at_the_client_and_still_happens() -> None:
    from mavsdk.plugins.action import ActionError

    async def body() -> None:
        with running_simulator(speed=10, no_gcs=True, faults=["delay:cmd=400,seconds=4,count=1"]) as sim:
            async with connected(sim.connection_url) as c:
                await c.wait_ready()
                with pytest.raises(ActionError) as late:
                    await c.action.arm()
                assert late.value.result.name == "TIMEOUT"
                await c.wait_for(lambda: sim.state()["armed"], 6, "the delayed arm command taking effect")

    run(body())


def test_takeoff_refused_goto_and_land_commands() -> None:
    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                await c.wait_ready()
                await c.action.set_takeoff_altitude(8.0)
                await c.action.arm()
                await c.action.takeoff()
                await c.wait_for(lambda: FlightMode.TAKEOFF in c.modes_seen, 5, "Takeoff mode")
                await c.wait_for(
                    lambda: c.flight_mode == FlightMode.HOLD and sim.state()["rel_alt"] > 7.3,
                    15,
                    "hovering at the take-off altitude",
                )
                here = sim.state()
                await c.action.land()
                await c.wait_for(lambda: not sim.state()["armed"], 40, "landed and disarmed")
                state = sim.state()
                assert (
                    distance_m(state["lat"], state["lon"], here["lat"], here["lon"]) < 0.5 and state["landed"]
                )
                # MAVSDK 4.1 sends goto_location's DO_REPOSITION as COMMAND_INT in MAV_FRAME_GLOBAL (0),
                # which PX4 1.17 refuses before anything else (UNSUPPORTED_MAV_FRAME; MAVSDK: UNKNOWN).
                # Last: after that ack MAVSDK's next Action command never returned (land hung).
                lat, lon = LocalProjection(47.397743, 8.545594).reproject(20.0, -10.0)
                with pytest.raises(ActionError):
                    await c.action.goto_location(lat, lon, 489.6 + 12.0, 45.0)

    run(body())


def test_next_battery_restart_on_the_ground_resumes_at_previous_position_item() -> None:
    points = [(15.0, 0.0), (15.0, 15.0), (0.0, 15.0), (0.0, 30.0)]
    items = survey(points)  # photo waypoints at 2, 6, 10, 14

    async def body() -> None:
        with running_simulator(speed=25, no_gcs=True, battery_s=300) as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(items)
                await arm_and_start(c)
                await c.wait_for(lambda: len(c.captures) >= 2, 30, "two photos")
                await c.action.return_to_launch()
                await c.wait_for(lambda: not sim.state()["armed"], 40, "landed and disarmed")
                await c.wait_for(lambda: sim.state()["battery_swaps"] == 1, 5, "a fresh battery")
                assert sim.state()["mission_current"] == 0  # PX4 resets the mission position on disarm
                await c.mission.set_current_mission_item(10)
                assert sim.state()["mission_current"] == 10
                await c.action.arm()
                await c.mission.start_mission()
                await c.wait_for(lambda: sim.state()["mission_finished"], 40, "mission finished")
                await asyncio.sleep(0.3)
                records = sim.truth()
                truth = [r for r in records if r["event"] == "capture"]
                second_arm = [r["t"] for r in records if r["event"] == "arm"][1]
                proj = LocalProjection(47.397743, 8.545594)
                after = [proj.project(r["lat"], r["lon"]) for r in truth if r["t"] > second_arm]
                # back to the previous position item (6): the replayed trigger there, its own photo (item 9),
                # then the photos of items 10 and 14
                assert len(after) == 4, after
                for (n, e), (pn, pe) in zip(after, [points[1], points[1], points[2], points[3]], strict=True):
                    assert math.hypot(n - pn, e - pe) < 1.0
                await c.wait_for(lambda: len(c.captures) >= len(truth), 3, "every capture at the client")
                assert [cap["image_index"] for cap in c.captures] == list(range(len(truth)))

    run(body())


def test_sih_battery_drain_set_in_flight_ends_in_land_like_flight_c() -> None:
    from mavsdk.asyncio.plugins.param import ParamAsync

    async def body() -> None:
        with running_simulator(speed=20, no_gcs=True, sih_battery=True) as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(numbered([waypoint(0, 0, 0, 20), waypoint(0, 300, 0, 20)]))
                await arm_and_start(c)
                await c.wait_for(lambda: sim.state()["rel_alt"] > 15, 20, "climb")
                param = ParamAsync(c.system)
                await param.set_param_float("SIM_BAT_MIN_PCT", 2.0)
                await param.set_param_float("SIM_BAT_DRAIN", 30.0)
                await c.wait_for(lambda: not sim.state()["armed"], 60, "landed and disarmed")
                for text in (
                    "Low battery",
                    "Critical battery",
                    "Failsafe activated: entering Hold for 5 seconds",
                    "Emergency battery level",
                    "Disarmed by landing",
                ):  # the texts may still be on their way when the control port already says disarmed
                    await c.wait_for(lambda text=text: text in c.status_texts, 3, repr(text))
                assert FlightMode.LAND in c.modes_seen and FlightMode.RETURN_TO_LAUNCH not in c.modes_seen
                await c.wait_for(lambda: sim.state()["battery"] == 1.0, 3, "SIH battery reset on disarm")

    run(body())


def test_telemetry_streams_read_by_mavsdk() -> None:
    from mavsdk.plugins.telemetry import FixType, LandedState

    async def first(gen: Any) -> Any:
        async with asyncio.timeout(5):
            return await anext(aiter(gen))

    async def body() -> None:
        with running_simulator(speed=10, no_gcs=True, home=(46.0, 7.0, 1000.0)) as sim:
            async with connected(sim.connection_url) as c:
                await c.wait_ready()
                t = c.telemetry
                position = await first(t.subscribe_position())
                assert (position.latitude_deg, position.longitude_deg) == pytest.approx((46.0, 7.0), abs=1e-6)
                assert position.absolute_altitude_m == pytest.approx(1000.0, abs=0.1)
                home = await first(t.subscribe_home())
                assert home.latitude_deg == pytest.approx(46.0, abs=1e-6)
                gps = await first(t.subscribe_gps_info())
                assert gps.fix_type == FixType.FIX_3D and gps.num_satellites == 10
                battery = await first(t.subscribe_battery())
                assert battery.remaining_percent == pytest.approx(100.0, abs=1.0)
                assert battery.voltage_v == pytest.approx(16.2, abs=0.05)
                assert await first(t.subscribe_landed_state()) == LandedState.ON_GROUND
                assert await first(t.subscribe_in_air()) is False
                altitude = await first(t.subscribe_altitude())
                assert altitude.altitude_amsl_m == pytest.approx(1000.0, abs=0.1)
                epoch_us = await first(t.subscribe_unix_epoch_time())
                truth_utc = sim.truth()[0]["utc"]
                assert epoch_us / 1e6 > truth_utc  # simulated UTC, after boot
                await c.action.arm()
                await c.action.takeoff()
                await c.wait_for(
                    lambda: c.position is not None and c.position.relative_altitude_m > 2.0, 10, "in air"
                )
                assert await first(t.subscribe_in_air()) is True
                euler = await first(t.subscribe_attitude_euler())
                assert abs(euler.roll_deg) < 30 and abs(euler.pitch_deg) < 30

    run(body())


def test_mission_plugin_survey_like_flight_a() -> None:
    """MAVSDK's Mission plugin (10 items -> 42 raw items in the capture): one photo per TAKE_PHOTO item."""
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.plugins.mission import MissionItem as PluginItem
    from mavsdk.plugins.mission import MissionPlan

    proj = LocalProjection(47.397743, 8.545594)
    corners = {0, 2, 4, 6}
    points = [(0, 0), (0, 15), (0, 30), (15, 30), (30, 30), (30, 15), (30, 0), (15, 0)]

    def item(k: int, n: float, e: float) -> PluginItem:
        lat, lon = proj.reproject(n, e)
        photo = k in corners
        return PluginItem(
            lat,
            lon,
            20.0,
            5.0,
            False,
            -90.0 if photo else -45.0,
            0.0,
            PluginItem.CameraAction.TAKE_PHOTO if photo else PluginItem.CameraAction.NONE,
            1.0 if photo else NAN,
            NAN,
            1.0,
            90.0 * (k // 2),
            NAN,
            PluginItem.VehicleAction.NONE,
        )

    async def body() -> None:
        with running_simulator(speed=25, no_gcs=True) as sim:
            async with connected(sim.connection_url) as c:
                mission = MissionAsync(c.system)
                await mission.upload_mission(MissionPlan([item(k, n, e) for k, (n, e) in enumerate(points)]))
                raw = await c.mission.download_mission()
                assert {1001, 1000, 2000, 16, 178} <= {r.command for r in raw}
                await asyncio.sleep(0.7)
                await c.wait_ready()
                await c.action.arm()
                await mission.start_mission()
                await c.wait_for(lambda: sim.state()["mission_finished"], 60, "mission finished")
                await c.wait_for(lambda: len(c.captures) >= len(corners), 3, "a photo per TAKE_PHOTO item")
                await asyncio.sleep(0.3)
                assert len(c.captures) == len(corners)
                for cap, k in zip(c.captures, sorted(corners), strict=True):
                    n, e = proj.project(cap["lat"] / 1e7, cap["lon"] / 1e7)
                    assert math.hypot(n - points[k][0], e - points[k][1]) < 1.0
                    w, x, y, z = cap["q"]
                    pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
                    assert pitch == pytest.approx(-90.0, abs=1.0)

    run(body())


def test_captured_relative_altitude_is_the_height_over_the_ground_not_over_home() -> None:
    """PX4's CAMERA_IMAGE_CAPTURED.relative_alt is gpos.alt - terrain_alt (CameraFeedback.cpp: SIH's
    range finder over its flat ground), while its alt is EKF2's AMSL estimate: on PX4 SITL the box's
    roof photos came 2.0-2.3 m under the planned 24 m that way with AMSL only 0.8 m under (recorded
    2026-12-23). With the SIH estimator's vertical error the two disagree here too, by that error."""
    points = [(10.0, 0.0), (10.0, 10.0)]

    async def body() -> None:
        with running_simulator(speed=25, no_gcs=True, sih_noise=True, seed=5) as sim:
            async with connected(sim.connection_url) as c:
                await c.upload_and_settle(survey(points))
                await arm_and_start(c)
                await c.wait_for(lambda: bool(sim.state()["mission_finished"]), 40, "mission finished")
                await c.wait_for(lambda: len(c.captures) >= 2, 5, "two CAMERA_IMAGE_CAPTURED")
                truth = [r for r in sim.truth() if r["event"] == "capture"]
                errors = []
                for cap, true in zip(c.captures, truth, strict=True):
                    assert cap["relative_alt"] / 1000 == pytest.approx(true["rel_alt"], abs=0.002)
                    estimate_error = cap["alt"] / 1000 - true["alt_amsl"]
                    errors.append(abs(estimate_error))
                    # relative_alt does not carry the estimate's error, as a height above home would
                    # (the ground is flat at home's 489.6 m): they differ by exactly that error,
                    # whatever its size (under load the seeded noise is drawn at other ticks)
                    above_home = cap["alt"] / 1000 - 489.6
                    assert above_home - cap["relative_alt"] / 1000 == pytest.approx(estimate_error, abs=0.005)
                    # the truth log keeps both as sent: tests tie a geotag (its AMSL from `alt`) to
                    # its image by them
                    assert cap["alt"] / 1000 == pytest.approx(true["reported_alt_amsl"], abs=0.001)
                    assert cap["relative_alt"] / 1000 == pytest.approx(true["reported_rel_alt"], abs=0.001)
                assert max(errors) > 0.02  # the estimate is off (SIH noise), so the check has teeth

    run(body())
