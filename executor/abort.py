"""Safe ways home and remainders: new raw missions built from the one being flown.

Why not a plain RTL: PX4's RTL climbs to RTL_RETURN_ALT and flies straight home, which can cut
through the building or a tree. Every leg the vehicle already flew was checked for clearance,
so the safe way home retraces the flown position items in reverse, as transits (no holds, no
captures), down to the take-off point, and lands there.

A remainder resumes an interrupted flight in the air (after a pause) or on the ground: it begins
with DO_GIMBAL_MANAGER_CONFIGURE and the gimbal angle in force at that point, because PX4 sets
the gimbal neutral in HOLD and denies PITCHYAW without CONFIGURE (FINDINGS.md).

>>> from missions.mavlink_items import RawItem, Command as C
>>> raw = [RawItem(seq=0, frame=3, command=C.NAV_TAKEOFF, x=47.0, y=8.0, z=10),
...        RawItem(seq=1, frame=2, command=C.DO_CHANGE_SPEED, param2=3.0),
...        RawItem(seq=2, frame=3, command=C.NAV_WAYPOINT, x=47.0001, y=8.0, z=10, photo_id="a"),
...        RawItem(seq=3, frame=2, command=C.IMAGE_START_CAPTURE, photo_id="a"),
...        RawItem(seq=4, frame=3, command=C.NAV_WAYPOINT, x=47.0002, y=8.0, z=10, photo_id="b"),
...        RawItem(seq=5, frame=3, command=C.NAV_LAND, x=47.0, y=8.0, z=0)]
>>> [(i.command, i.x) for i in safe_home_items(raw, last_reached=2)]
[(178, 0.0), (16, 47.0001), (16, 47.0), (21, 47.0)]
"""

from __future__ import annotations

from collections.abc import Sequence

from missions.mavlink_items import Command, Frame, RawItem

__all__ = [
    "SAFE_HOME_ACCEPTANCE_M",
    "gimbal_state_before",
    "position_seqs",
    "remainder_items",
    "safe_home_items",
]

SAFE_HOME_ACCEPTANCE_M = 2.0


def _renumber(items: Sequence[RawItem]) -> list[RawItem]:
    return [
        item.model_copy(update={"seq": seq, "current": 1 if seq == 0 else 0})
        for seq, item in enumerate(items)
    ]


def position_seqs(raw: Sequence[RawItem]) -> list[int]:
    """Seq numbers of the position items (the ones MISSION_ITEM_REACHED reports)."""
    return [item.seq for item in raw if item.is_position]


def _speed_item(raw: Sequence[RawItem]) -> RawItem | None:
    return next((item for item in raw if item.command == Command.DO_CHANGE_SPEED), None)


def safe_home_items(raw: Sequence[RawItem], last_reached: int) -> list[RawItem]:
    """The flown position items up to ``last_reached``, in reverse, then LAND at the take-off point."""
    flown = [
        item
        for item in raw
        if item.is_position and item.seq <= max(last_reached, 0) and item.command != Command.NAV_LAND
    ]
    takeoff = raw[0]
    out: list[RawItem] = []
    speed = _speed_item(raw)
    if speed is not None:
        out.append(speed.model_copy(update={"photo_id": None}))
    for item in reversed(flown):
        out.append(
            RawItem(
                seq=0,
                frame=Frame.GLOBAL_RELATIVE_ALT,
                command=Command.NAV_WAYPOINT,
                param1=0.0,
                # never a radius PX4 can overshoot and run away from (run 3): at least NAV_ACC_RAD's 2 m
                param2=max(item.param2 or 0.0, SAFE_HOME_ACCEPTANCE_M),
                param3=0.0,
                param4=None,
                x=item.x,
                y=item.y,
                z=item.z,
                flight_item=item.flight_item,
            )
        )
    out.append(
        RawItem(
            seq=0,
            frame=Frame.GLOBAL_RELATIVE_ALT,
            command=Command.NAV_LAND,
            param1=0.0,
            param4=None,
            x=takeoff.x,
            y=takeoff.y,
            z=0.0,
            flight_item=raw[-1].flight_item,
        )
    )
    return _renumber(out)


def gimbal_state_before(raw: Sequence[RawItem], seq: int) -> RawItem | None:
    """The last DO_GIMBAL_MANAGER_PITCHYAW at or before ``seq`` (the angle in force there)."""
    found = None
    for item in raw:
        if item.seq > seq:
            break
        if item.command == Command.DO_GIMBAL_MANAGER_PITCHYAW:
            found = item
    return found


def remainder_items(raw: Sequence[RawItem], from_seq: int) -> list[RawItem]:
    """The mission from position item ``from_seq`` on, led by speed, gimbal CONFIGURE and PITCHYAW."""
    if not (0 <= from_seq < len(raw)) or not raw[from_seq].is_position:
        raise ValueError(f"item {from_seq} is not a position item of the mission")
    out: list[RawItem] = []
    speed = _speed_item(raw)
    if speed is not None:
        out.append(speed)
    configure = next((i for i in raw if i.command == Command.DO_GIMBAL_MANAGER_CONFIGURE), None)
    if configure is not None:
        out.append(configure)
    gimbal = gimbal_state_before(raw, from_seq)
    if gimbal is not None:
        out.append(gimbal)
    out.extend(raw[from_seq:])
    return _renumber(out)
