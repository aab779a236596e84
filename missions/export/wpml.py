"""DJI WPML missions: one KMZ per flight, ``wpmz/template.kml`` + ``wpmz/waylines.wpml``.

DJI's Waypoint Markup Language (Cloud API "DJI WPML", namespace ``http://www.dji.com/wpmz/1.0.2``)
is what DJI Pilot 2, FlightHub 2 and the docks read. A KMZ is a zip holding:

* ``wpmz/template.kml``: the editable "waypoint" template (``wpml:templateType`` waypoint,
  WGS84 coordinates, heights relative to the start point), one ``Placemark`` per waypoint;
* ``wpmz/waylines.wpml``: the executable wayline the aircraft flies: one ``Folder``
  (``wpml:executeHeightMode`` relativeToStartPoint) with one ``Placemark`` per waypoint
  (``wpml:index``, ``wpml:executeHeight``, ``wpml:waypointSpeed``, ``wpml:waypointHeadingParam``,
  ``wpml:waypointTurnParam``) and, at every photo pose, a ``wpml:actionGroup`` triggered on
  ``reachPoint``: ``gimbalRotate`` (absolute pitch), ``hover`` (the hold), ``takePhoto``.

How a flight becomes a wayline: the take-off item is waypoint 0 (straight above the take-off
point at the climb's top: ``flyToWaylineMode`` safely climbs there first, and
``takeOffSecurityHeight`` is that height); every transit and photo item follows in order, each
a stop (``toPointAndStopWithDiscontinuityCurvature``, straight legs), so the safe path is
flown as planned; the last waypoint is above the take-off point again and ``finishAction``
autoLand lands there (never DJI's straight-line return home). ``exitOnRCLost`` executes the
lost action ``hover``, never a straight-line return through the building.

The format's limits are checked before anything is written; each is one ``InputError`` line
naming the flight and the value: waypoint count (2 to the aircraft's maximum), gimbal pitch
within the chosen aircraft's controllable range, no gimbal yaw off the nose, speed and take-off
height within WPML's.
"""

from __future__ import annotations

import itertools
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from missions.errors import InputError
from missions.model import DroneLimits, Flight, FlightItem, FlightItemKind, Survey

__all__ = [
    "KML_NS",
    "WPML_DRONES",
    "WPML_NS",
    "WpmlDrone",
    "check_wpml_limits",
    "template_document",
    "wayline_items",
    "waylines_document",
    "write_kmz",
]

KML_NS = "http://www.opengis.net/kml/2.2"
WPML_NS = "http://www.dji.com/wpmz/1.0.2"
TEMPLATE_PATH = "wpmz/template.kml"
WAYLINES_PATH = "wpmz/waylines.wpml"
# WPML's documented ranges (Cloud API, DJI WPML common elements / waylines.wpml)
SPEED_RANGE_M_S = (1.0, 15.0)  # wpml:autoFlightSpeed / wpml:waypointSpeed
TAKEOFF_SECURITY_HEIGHT_RANGE_M = (1.2, 1500.0)  # wpml:takeOffSecurityHeight (remote controller)
# The exported action turns the gimbal in pitch only (the heading turns the camera): a photo that
# needs the camera turned off the nose cannot be written, rather than written wrong.
GIMBAL_YAW_TOLERANCE_DEG = 0.5


@dataclass(frozen=True)
class WpmlDrone:
    """An aircraft + camera as WPML names them, and the limits its missions must keep.

    ``drone_enum``/``drone_sub_enum`` and ``payload_enum`` are the "type"/"sub_type" values of
    DJI's Cloud API product support tables; ``gimbal_pitch_deg`` is the camera's controllable
    tilt range from the maker's data sheet; ``max_waypoints`` the most one wayline may hold.
    """

    name: str
    drone_enum: int
    drone_sub_enum: int
    payload_enum: int | None
    gimbal_pitch_deg: tuple[float, float]
    max_waypoints: int = 65535  # wpml:index is an unsigned 16-bit number
    payload_position: int = 0


WPML_DRONES: dict[str, WpmlDrone] = {
    "m3e": WpmlDrone("DJI Mavic 3 Enterprise", 77, 0, 66, (-90.0, 35.0)),
    "m3t": WpmlDrone("DJI Mavic 3 Thermal", 77, 1, 67, (-90.0, 35.0)),
    "m30": WpmlDrone("DJI Matrice 30", 67, 0, 52, (-90.0, 30.0)),
    "m30t": WpmlDrone("DJI Matrice 30T", 67, 1, 53, (-90.0, 30.0)),
    "m300-p1": WpmlDrone("DJI Matrice 300 RTK + Zenmuse P1", 60, 0, 50, (-90.0, 30.0)),
    "m350-p1": WpmlDrone("DJI Matrice 350 RTK + Zenmuse P1", 89, 0, 50, (-90.0, 30.0)),
    # DJI Fly's waypoint missions on the Mini 4 Pro: at most 200 waypoints, no payload element.
    "mini4pro": WpmlDrone("DJI Mini 4 Pro", 68, 0, None, (-90.0, 60.0), max_waypoints=200),
}


def wayline_items(flight: Flight) -> list[FlightItem]:
    """The flight's items flown as waypoints: take-off (at its top) and every item but the landing."""
    return [item for item in flight.items if item.kind is not FlightItemKind.LAND]


def _where(flight: Flight, index: int | None = None) -> str:
    return f"flight {flight.index:02d}" + ("" if index is None else f" waypoint {index}")


def check_wpml_limits(flight: Flight, survey: Survey, drone: WpmlDrone, limits: DroneLimits) -> None:
    """``InputError`` (exit 2) naming the flight, the waypoint and the value the format cannot hold."""
    items = wayline_items(flight)
    if not 2 <= len(items) <= drone.max_waypoints:
        raise InputError(
            f"{len(items)} waypoints; a WPML wayline of the {drone.name} holds 2 to {drone.max_waypoints} "
            "(lower drone.max_mission_items to cut shorter flights)",
            field=_where(flight),
        )
    low, high = SPEED_RANGE_M_S
    if not low <= limits.cruise_speed_m_s <= high:
        raise InputError(
            f"cruise speed {limits.cruise_speed_m_s:g} m/s is outside WPML's {low:g} to {high:g} m/s",
            field="drone.cruise_speed_m_s",
        )
    low, high = TAKEOFF_SECURITY_HEIGHT_RANGE_M
    climb = items[0].relative_altitude_m
    if not low <= climb <= high:
        raise InputError(
            f"take-off climb of {climb:.1f} m is outside WPML's takeOffSecurityHeight {low:g} to {high:g} m",
            field=_where(flight, 0),
        )
    low, high = drone.gimbal_pitch_deg
    for index, item in enumerate(items):
        if item.kind is FlightItemKind.PHOTO and not low <= item.gimbal_pitch_deg <= high:
            raise InputError(
                f"gimbal pitch {item.gimbal_pitch_deg:g} deg is outside the {drone.name}'s "
                f"{low:g} to {high:g} deg",
                field=_where(flight, index),
            )
        if item.kind is FlightItemKind.PHOTO and abs(item.gimbal_yaw_deg) > GIMBAL_YAW_TOLERANCE_DEG:
            raise InputError(
                f"gimbal yaw {item.gimbal_yaw_deg:g} deg: the {drone.name}'s camera looks along the nose "
                "(plan with the vehicle heading instead)",
                field=_where(flight, index),
            )
        if not all(
            math.isfinite(v) for v in (item.latitude_deg, item.longitude_deg, item.relative_altitude_m)
        ):
            raise InputError("position is not a finite number", field=_where(flight, index))


def _q(tag: str, ns: str = WPML_NS) -> str:
    return f"{{{ns}}}{tag}"


def _add(parent: ET.Element, tag: str, text: object | None = None, ns: str = WPML_NS) -> ET.Element:
    element = ET.SubElement(parent, _q(tag, ns))
    if text is not None:
        element.text = _text(text)
    return element


def _text(value: object) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return f"{value:.8f}".rstrip("0").rstrip(".") if math.isfinite(value) else "0"
    return str(value)


def _signed_heading(heading_deg: float) -> float:
    """Compass degrees [0, 360) as WPML's heading angle in [-180, 180]."""
    return heading_deg - 360.0 if heading_deg > 180.0 else heading_deg


def _mission_config(
    parent: ET.Element, items: list[FlightItem], drone: WpmlDrone, limits: DroneLimits
) -> None:
    config = _add(parent, "missionConfig")
    _add(config, "flyToWaylineMode", "safely")
    _add(config, "finishAction", "autoLand")
    _add(config, "exitOnRCLost", "executeLostAction")
    _add(config, "executeRCLostAction", "hover")
    _add(config, "takeOffSecurityHeight", float(items[0].relative_altitude_m))
    _add(config, "globalTransitionalSpeed", float(limits.cruise_speed_m_s))
    info = _add(config, "droneInfo")
    _add(info, "droneEnumValue", drone.drone_enum)
    _add(info, "droneSubEnumValue", drone.drone_sub_enum)
    if drone.payload_enum is not None:
        payload = _add(config, "payloadInfo")
        _add(payload, "payloadEnumValue", drone.payload_enum)
        _add(payload, "payloadPositionIndex", drone.payload_position)


def _point(parent: ET.Element, item: FlightItem) -> None:
    point = _add(parent, "Point", ns=KML_NS)
    _add(point, "coordinates", f"{item.longitude_deg:.9f},{item.latitude_deg:.9f}", ns=KML_NS)


def _heading_param(parent: ET.Element, item: FlightItem) -> None:
    param = _add(parent, "waypointHeadingParam")
    if item.heading_deg is None:
        _add(param, "waypointHeadingMode", "followWayline")
        _add(param, "waypointHeadingAngle", 0)
        _add(param, "waypointHeadingAngleEnable", 0)
    else:
        _add(param, "waypointHeadingMode", "smoothTransition")
        _add(param, "waypointHeadingAngle", float(_signed_heading(item.heading_deg)))
        _add(param, "waypointHeadingAngleEnable", 1)
    _add(param, "waypointHeadingPathMode", "followBadArc")


def _turn_param(parent: ET.Element) -> None:
    param = _add(parent, "waypointTurnParam")
    _add(param, "waypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
    _add(param, "waypointTurnDampingDist", 0)


def _photo_actions(parent: ET.Element, item: FlightItem, index: int, group_id: int, drone: WpmlDrone) -> None:
    group = _add(parent, "actionGroup")
    _add(group, "actionGroupId", group_id)
    _add(group, "actionGroupStartIndex", index)
    _add(group, "actionGroupEndIndex", index)
    _add(group, "actionGroupMode", "sequence")
    trigger = _add(group, "actionTrigger")
    _add(trigger, "actionTriggerType", "reachPoint")
    gimbal = _add(group, "action")
    _add(gimbal, "actionId", 0)
    _add(gimbal, "actionActuatorFunc", "gimbalRotate")
    params = _add(gimbal, "actionActuatorFuncParam")
    _add(params, "gimbalHeadingYawBase", "aircraft")
    _add(params, "gimbalRotateMode", "absoluteAngle")
    _add(params, "gimbalPitchRotateEnable", 1)
    _add(params, "gimbalPitchRotateAngle", float(item.gimbal_pitch_deg))
    _add(params, "gimbalRollRotateEnable", 0)
    _add(params, "gimbalRollRotateAngle", 0)
    _add(params, "gimbalYawRotateEnable", 0)
    _add(params, "gimbalYawRotateAngle", 0)
    _add(params, "gimbalRotateTimeEnable", 0)
    _add(params, "gimbalRotateTime", 0)
    _add(params, "payloadPositionIndex", drone.payload_position)
    next_id = 1
    if item.hold_time_s > 0.0:
        hover = _add(group, "action")
        _add(hover, "actionId", next_id)
        _add(hover, "actionActuatorFunc", "hover")
        _add(_add(hover, "actionActuatorFuncParam"), "hoverTime", float(item.hold_time_s))
        next_id += 1
    shot = _add(group, "action")
    _add(shot, "actionId", next_id)
    _add(shot, "actionActuatorFunc", "takePhoto")
    params = _add(shot, "actionActuatorFuncParam")
    _add(params, "fileSuffix", item.item_id or f"wp{index}")
    _add(params, "payloadPositionIndex", drone.payload_position)


def _root() -> tuple[ET.Element, ET.Element]:
    kml = ET.Element(_q("kml", KML_NS))
    return kml, ET.SubElement(kml, _q("Document", KML_NS))


def _serialise(root: ET.Element) -> bytes:
    ET.register_namespace("", KML_NS)
    ET.register_namespace("wpml", WPML_NS)
    ET.indent(root)
    text: bytes = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    return text


def waylines_document(
    flight: Flight, survey: Survey, drone: WpmlDrone, limits: DroneLimits | None = None
) -> bytes:
    """``waylines.wpml`` of one flight: mission config and one executable wayline."""
    limits = limits or survey.drone
    items = wayline_items(flight)
    kml, document = _root()
    _mission_config(document, items, drone, limits)
    folder = _add(document, "Folder", ns=KML_NS)
    _add(folder, "templateId", 0)
    _add(folder, "executeHeightMode", "relativeToStartPoint")
    _add(folder, "waylineId", 0)
    _add(folder, "distance", float(_length_m(items)))
    _add(folder, "duration", float(flight.estimated_time_s))
    _add(folder, "autoFlightSpeed", float(limits.cruise_speed_m_s))
    group_id = 0
    for index, item in enumerate(items):
        placemark = _add(folder, "Placemark", ns=KML_NS)
        _point(placemark, item)
        _add(placemark, "index", index)
        _add(placemark, "executeHeight", float(item.relative_altitude_m))
        _add(placemark, "waypointSpeed", float(limits.cruise_speed_m_s))
        _heading_param(placemark, item)
        _turn_param(placemark)
        _add(placemark, "useStraightLine", 1)
        if item.kind is FlightItemKind.PHOTO:
            _photo_actions(placemark, item, index, group_id, drone)
            group_id += 1
    return _serialise(kml)


def template_document(
    flight: Flight, survey: Survey, drone: WpmlDrone, limits: DroneLimits | None = None
) -> bytes:
    """``template.kml`` of one flight: the same waypoints as an editable waypoint template."""
    limits = limits or survey.drone
    items = wayline_items(flight)
    kml, document = _root()
    _add(document, "author", "archcapture")
    _mission_config(document, items, drone, limits)
    folder = _add(document, "Folder", ns=KML_NS)
    _add(folder, "templateType", "waypoint")
    _add(folder, "templateId", 0)
    coordinates = _add(folder, "waylineCoordinateSysParam")
    _add(coordinates, "coordinateMode", "WGS84")
    _add(coordinates, "heightMode", "relativeToStartPoint")
    _add(folder, "autoFlightSpeed", float(limits.cruise_speed_m_s))
    _add(folder, "gimbalPitchMode", "usePointSetting")
    _add(_add(folder, "globalWaypointHeadingParam"), "waypointHeadingMode", "followWayline")
    _add(folder, "globalWaypointTurnMode", "toPointAndStopWithDiscontinuityCurvature")
    _add(folder, "globalUseStraightLine", 1)
    ground = survey.takeoff.altitude_amsl_m
    group_id = 0
    for index, item in enumerate(items):
        placemark = _add(folder, "Placemark", ns=KML_NS)
        _point(placemark, item)
        _add(placemark, "index", index)
        _add(placemark, "ellipsoidHeight", float(ground + item.relative_altitude_m))
        _add(placemark, "height", float(item.relative_altitude_m))
        _add(placemark, "useGlobalHeight", 0)
        _add(placemark, "useGlobalSpeed", 1)
        _add(placemark, "useGlobalHeadingParam", 0)
        _heading_param(placemark, item)
        _add(placemark, "useGlobalTurnParam", 1)
        _add(placemark, "gimbalPitchAngle", float(item.gimbal_pitch_deg))
        if item.kind is FlightItemKind.PHOTO:
            _photo_actions(placemark, item, index, group_id, drone)
            group_id += 1
    return _serialise(kml)


def _length_m(items: list[FlightItem]) -> float:
    return float(
        sum(math.dist((a.x_m, a.y_m, a.z_m), (b.x_m, b.y_m, b.z_m)) for a, b in itertools.pairwise(items))
    )


def write_kmz(
    flight: Flight, survey: Survey, path: str | Path, drone: WpmlDrone, limits: DroneLimits | None = None
) -> Path:
    """Check the format's limits, then write one flight as a WPML KMZ (``InputError`` and nothing written)."""
    limits = limits or survey.drone
    check_wpml_limits(flight, survey, drone, limits)
    template = template_document(flight, survey, drone, limits)
    waylines = waylines_document(flight, survey, drone, limits)
    target = Path(path)
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as kmz:
        kmz.writestr(TEMPLATE_PATH, template)
        kmz.writestr(WAYLINES_PATH, waylines)
    return target
