"""The simulator against what PX4 SITL 1.17 (SIH quadrotor) was recorded doing (docs/px4.md's list).

Each bound comes from a recording, not from the simulator's own constants: the 30 m-square flight
of ``shared/px4-sitl-capture/run1_flightA`` (15 m legs at 5 m/s, 1 s holds) and the box survey flown
on PX4 SITL on 2026-12-23 (49 photos, 2 m acceptance radius, 1 s hold per photo), whose tlog gave:
photos taken 0.35-1.3 m from their waypoint while still moving at 0.3-1.1 m/s; 2.2-3.6 s from photo
to photo 2.5-3 m apart; headings at the photos within 4 deg of plan (the old simulator: 11.9).
In-process (no sockets), the real Vehicle and MissionRunner in simulated time.
"""

from __future__ import annotations

import itertools
import math
import random
import statistics

import pytest
from test_sim_model import cmd, sim_vehicle, start_mission, truths, wp

from simulator.estimator import Estimator
from simulator.events import Capture
from simulator.vehicle import Vehicle


def fly(v: Vehicle, seconds: float, until: object, dt: float = 0.05) -> None:
    t0 = v.t
    while v.t - t0 < seconds and not until():  # type: ignore[operator]
        v.step(dt)


def test_a_15_m_leg_into_a_hold_takes_as_long_as_on_px4() -> None:
    """run1_flightA: 15 m legs at MPC_XY_CRUISE 5 m/s from one held corner to the next took 6.3-7.5 s
    from MISSION_CURRENT to MISSION_ITEM_REACHED, peaking at 3.8-4.3 m/s and arriving at ~1 m/s. The
    old point mass (2 m/s^2 average, speed 1.2/s x distance) flew them in 4-5 s."""
    v, _ = sim_vehicle()
    start_mission(
        v, [wp(0, 0, 0, 20, hold=1.0, radius=1.0), wp(0, 0, 15, 20, hold=1.0, radius=1.0), wp(0, 15, 15, 20)]
    )
    fly(v, 120, lambda: v.store.current >= 1 and v.runner.phase == "approach")
    start, peak, near = v.t, 0.0, []
    while v.runner.phase == "approach" and v.store.current == 1 and v.t - start < 30:
        v.step(0.05)
        speed = math.hypot(v.vn, v.ve)
        peak = max(peak, speed)
        if 0.9 <= 15.0 - v.e <= 1.3:
            near.append(speed)
    took = v.t - start
    assert 5.8 <= took <= 7.8, f"15 m leg took {took:.1f} s"
    assert 3.3 <= peak <= 4.8, f"peak {peak:.2f} m/s"
    assert near and 0.6 <= statistics.mean(near) <= 1.4, near  # flightA: 0.98 m/s at 1.0 m


def test_a_waypoint_with_a_hold_is_overshot_as_on_px4() -> None:
    """run1_flightA, corner items 9 and 17 (15 m legs at 5 m/s, 1 m radius): PX4 entered the radius
    at 1.0-1.1 m/s, passed the waypoint 1.0-1.3 s later still moving along the leg at 0.44-0.54 m/s,
    and item 17 was 0.31 m past it 1.5 s after entering (its hold then ended). So a photo waypoint is
    overshot by more than 0.3 m and the vehicle comes back to it afterwards: what precise capture's
    gate has to wait through (the old point mass stopped short of the waypoint)."""
    v, _ = sim_vehicle()
    start_mission(
        v, [wp(0, 0, 0, 20, hold=1.0, radius=1.0), wp(0, 15, 0, 20, hold=10.0, radius=1.0), wp(0, 15, -15, 20)]
    )
    fly(v, 120, lambda: v.store.current >= 1 and v.runner.phase == "approach")
    fly(v, 30, lambda: math.hypot(v.n - 15.0, v.e) <= 1.0)
    entered, passed, past = v.t, None, []
    while v.t - entered < 8.0:
        v.step(0.05)
        if passed is None and v.n >= 15.0:
            passed = (v.t - entered, v.vn)
        past.append(v.n - 15.0)
    assert passed is not None, max(past)
    assert 0.8 <= passed[0] <= 1.5, passed  # PX4: 1.0-1.3 s after entering
    assert 0.35 <= passed[1] <= 0.7, passed  # PX4: 0.44-0.54 m/s along the leg
    assert max(past) >= 0.31, max(past)  # PX4 item 17: 0.31 m past and still going
    assert abs(past[-1]) < max(past), past[-1]  # and back towards the waypoint in the hold


def box_like_wall(v: Vehicle) -> list[Capture]:
    """Six photo waypoints 2.6 m apart along a wall (2 m radius, 1 s hold, heading 90 deg), as the
    box survey's; returns the captures."""
    items = [wp(0, 0, 0, 5, yaw=90.0), cmd(0, 1001, -2, -2)]
    for k in range(6):
        items += [wp(0, 2.6 * (k + 1), 0, 5, hold=1.0, yaw=90.0, radius=2.0), cmd(0, 2000, 0, 0, 1)]
    items.append(wp(0, 20, 0, 5))
    start_mission(v, items)
    events = v.events
    captures: list[Capture] = []
    fly(v, 300, lambda: v.store.finished or v.store.current >= len(items) - 1)
    captures = [e for e in events.drain() if isinstance(e, Capture)]
    return captures


def test_photos_along_a_wall_are_taken_still_moving_and_as_far_apart_in_time_as_on_px4() -> None:
    """PX4 SITL's box photos: taken when the 1 s hold inside the 2 m radius ended, 0.35-1.3 m short of
    the waypoint and still moving at 0.3-1.1 m/s, 2.2-3.6 s apart (2.5-3 m). The old model arrived
    0.5-0.7 m short and shot every 1.9-2.4 s."""
    v, _ = sim_vehicle()
    positions: list[tuple[float, float, float]] = []
    original = v.shoot

    def shoot(source: str) -> None:
        positions.append((v.t, v.n, math.hypot(v.vn, v.ve)))
        original(source)

    v.shoot = shoot  # type: ignore[method-assign]
    captures = box_like_wall(v)
    assert len(captures) == 6
    shots = positions[1:]  # the first photo comes after the climb, not along the wall
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(positions)]
    misses = [abs(2.6 * (k + 2) - n) for k, (_, n, _) in enumerate(shots)]
    speeds = [s for _, _, s in shots]
    assert all(2.2 <= g <= 3.6 for g in gaps), gaps
    assert all(0.35 <= m <= 1.3 for m in misses), misses
    assert all(0.3 <= s <= 1.1 for s in speeds), speeds


def test_the_heading_keeps_closing_on_the_plan_during_the_hold() -> None:
    """PX4 keeps the item's yaw as the setpoint through the hold (only the hold's end waits for
    MIS_YAW_ERR): a photo waypoint reached 70 deg before its heading, with a 3 s hold, is shot within
    4 deg of plan (PX4 SITL's box photos: max 3.5-4.0 deg). The old simulator started the hold once
    the heading was within MIS_YAW_ERR and froze it there: 12 deg off."""
    v, events = sim_vehicle()
    start_mission(
        v,
        [
            wp(0, 0, 0, 10, yaw=0.0),
            wp(0, 3, 0, 10, hold=3.0, yaw=90.0, radius=2.0),
            cmd(0, 2000, 0, 0, 1),
            wp(0, 6, 0, 10),
        ],
    )
    fly(v, 120, lambda: v.store.current >= 3)
    shot = next(e for e in events.drain() if isinstance(e, Capture))
    assert abs((shot.yaw_deg - 90.0 + 180.0) % 360.0 - 180.0) <= 4.0


def test_a_90_deg_turn_is_rate_and_acceleration_limited_like_px4() -> None:
    """MPC_YAWRAUTO_MAX 60 deg/s reached and braked at MPC_YAWRAUTO_ACC 20 deg/s^2 (HeadingSmoothing):
    a 90 deg turn takes 2 sqrt(90/20) = 4.2 s, not 90/45 = 2 s."""
    v, _ = sim_vehicle()
    start_mission(v, [wp(0, 0, 0, 10, hold=30.0, yaw=0.0)])
    fly(v, 60, lambda: v.runner.phase == "hold")
    v.reposition(None, None, None, 90.0, None)  # hold here, heading 90 (DO_REPOSITION)
    t0 = v.t
    fly(v, 20, lambda: abs(v.yaw_deg - 90.0) < 1.0)
    assert 3.6 <= v.t - t0 <= 5.0


def test_the_hold_runs_from_the_position_and_ends_once_the_heading_is_also_in() -> None:
    """MissionBlock: the hold time starts when the position is reached; the item completes when it is
    over and the heading is within MIS_YAW_ERR, whichever comes last (not 'heading, then hold')."""
    v, events = sim_vehicle(seed=0)
    v.params.set("MPC_YAWRAUTO_MAX", 8.0)  # a slow turn: the heading comes in long after the position
    start_mission(
        v,
        [
            wp(0, 0, 0, 10, yaw=0.0),
            wp(0, 2.5, 0, 10, hold=2.0, yaw=120.0, radius=2.0),
            cmd(0, 2000, 0, 0, 1),
            wp(0, 6, 0, 10),
        ],
    )
    yaw_in = None
    while v.store.current < 3 and v.t < 200:
        v.step(0.05)
        if yaw_in is None and v.store.current == 1 and abs(v.yaw_deg - 120.0) <= 12.0:
            yaw_in = v.t
    log = events.drain()
    arrived = next(r.t for r in truths(log, "waypoint_reached") if r.fields["seq"] == 1)
    shot = next(e for e in log if isinstance(e, Capture))
    assert yaw_in is not None and yaw_in - arrived > 2.0  # the heading came in after the 2 s hold
    assert shot.t_s - yaw_in < 0.2  # done at once then, no second wait of 2 s


def test_sih_noise_jitters_horizontally_and_wanders_vertically_as_px4_sih() -> None:
    """run1_pre (PX4 SITL at rest): the reported local position jitters 0.03-0.06 m per axis with a
    ~1.4 s correlation time; the box survey: the estimated height minus SIH's range finder had sd 0.63
    m and stayed +1.0..+1.6 m for a whole 4-minute flight. Without the SIH estimator there is none."""
    est = Estimator(0.0, random.Random(4), sih=True)
    north, up = [], []
    for _ in range(20000):  # 2000 s at 0.1 s
        n, _, u = est.step(0.1)
        north.append(n)
        up.append(u)
    sd_n = statistics.pstdev(north)
    assert 0.03 <= sd_n <= 0.07
    lag = 14  # 1.4 s
    mean = statistics.fmean(north)
    corr = sum((a - mean) * (b - mean) for a, b in zip(north, north[lag:], strict=False)) / (
        (len(north) - lag) * sd_n * sd_n
    )
    assert 0.2 <= corr <= 0.55  # e^-1 at ~1.4 s
    assert 0.35 <= statistics.pstdev(up) <= 0.9
    steps = [abs(b - a) for a, b in zip(up[::100], up[100::100], strict=False)]  # 10 s apart
    assert statistics.median(steps) < 0.35  # a slow wander, not noise
    quiet = Estimator(0.0, random.Random(4))
    assert quiet.step(0.1) == (0.0, 0.0, 0.0)


def test_the_vehicle_flies_the_sih_estimate_so_its_true_height_is_off_by_it() -> None:
    """PX4 flies EKF2's estimate: with the SIH estimator the reported AMSL altitude is off the true one
    by the estimate's vertical error at the shot, and CAMERA_IMAGE_CAPTURED's relative altitude is the
    true height over the ground (PX4: gpos.alt - terrain_alt from SIH's range finder)."""
    v, events = sim_vehicle(sih_noise=True, seed=11)
    errors: list[float] = []
    original = v.shoot

    def shoot(source: str) -> None:
        errors.append(v.drift.value[2])
        original(source)

    v.shoot = shoot  # type: ignore[method-assign]
    start_mission(v, [wp(0, 0, 0, 10), wp(0, 5, 0, 10, hold=3.0), cmd(0, 2000, 0, 0, 1), wp(0, 10, 0, 10)])
    fly(v, 200, lambda: v.store.current >= 3)
    shot = next(e for e in events.drain() if isinstance(e, Capture))
    assert abs(errors[0]) > 0.1  # this seed's estimate is off
    assert shot.reported_alt_amsl_m - shot.alt_amsl_m == pytest.approx(errors[0], abs=0.05)  # one 50 ms step
    assert shot.ground_distance_m == pytest.approx(shot.rel_alt_m, abs=1e-6)


def test_the_sih_vehicle_bobs_in_height_as_px4_sitl_did_at_the_wall_photos() -> None:
    """PX4 SITL (box survey tlog): at the wall photos the estimated height was 0.23 m (median) and up to
    0.7 m off the setpoint. With --sih-noise the simulator's vehicle is as unsteady; without, it holds
    its height to the centimetre."""
    for noisy in (True, False):
        v, _ = sim_vehicle(sih_noise=noisy, seed=2)
        start_mission(v, [wp(0, 0, 0, 5, hold=1000.0)])
        fly(v, 120, lambda v=v: v.runner.phase == "hold")
        offsets = []
        for _ in range(6000):  # 300 s
            v.step(0.05)
            offsets.append(abs(v.reported_rel_alt - 5.0))  # as PX4 reports it (estimate above home)
        offsets.sort()
        median, top = offsets[len(offsets) // 2], offsets[int(len(offsets) * 0.99)]
        if noisy:
            assert 0.12 <= median <= 0.4 and 0.4 <= top <= 1.2, (median, top)
        else:
            assert top < 0.02
