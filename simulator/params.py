"""The parameter table a client may read or set, with PX4's encoding on the wire.

PX4 sends integer parameters "bytewise": the int32 bits are reinterpreted as the float field of
PARAM_VALUE (TRIG_MODE=4 arrives as 5.6e-45 with param_type 6, see the capture), and MAVSDK
decodes them that way. Only a small table is kept; PARAM_REQUEST_READ of an unknown name gets no
answer, as PX4 gives none. Defaults are PX4 1.17's (capture run config for TRIG_MODE/MNT_MODE_IN).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

__all__ = ["MAV_PARAM_TYPE_INT32", "MAV_PARAM_TYPE_REAL32", "Param", "ParamTable"]

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

# name: (default, is_int); order gives param_index.
_DEFAULTS: tuple[tuple[str, float, bool], ...] = (
    ("BAT1_N_CELLS", 4, True),
    ("BAT_CRIT_THR", 0.07, False),
    ("BAT_EMERGEN_THR", 0.05, False),
    ("BAT_LOW_THR", 0.15, False),
    ("COM_ARM_WO_GPS", 1, True),
    ("COM_DISARM_LAND", 2.0, False),
    ("COM_DISARM_PRFLT", 10.0, False),
    ("COM_FAIL_ACT_T", 5.0, False),
    ("COM_LOW_BAT_ACT", 3, True),
    ("COM_OBL_RC_ACT", 0, True),
    ("COM_RCL_EXCEPT", 0, True),
    ("COM_RC_IN_MODE", 1, True),
    ("MIS_DIST_1WP", 10000.0, False),
    ("MIS_TAKEOFF_ALT", 2.5, False),
    ("MIS_TKO_LAND_REQ", 0, True),
    ("MIS_YAW_ERR", 12.0, False),
    ("MIS_YAW_TMT", -1.0, False),
    ("MNT_MODE_IN", 4, True),
    ("MNT_MODE_OUT", 0, True),
    ("MPC_ACC_HOR", 3.0, False),
    ("MPC_JERK_AUTO", 4.0, False),
    ("MPC_LAND_SPEED", 0.7, False),
    ("MPC_TKO_RAMP_T", 3.0, False),
    ("MPC_TKO_SPEED", 1.5, False),
    ("MPC_XY_CRUISE", 5.0, False),
    ("MPC_XY_ERR_MAX", 2.0, False),
    ("MPC_XY_P", 0.95, False),
    ("MPC_XY_VEL_I_ACC", 0.4, False),
    ("MPC_XY_VEL_P_ACC", 1.8, False),
    ("MPC_XY_VEL_MAX", 12.0, False),
    ("MPC_YAWRAUTO_ACC", 20.0, False),
    ("MPC_YAWRAUTO_MAX", 60.0, False),
    ("MPC_Z_V_AUTO_DN", 1.5, False),
    ("MPC_Z_V_AUTO_UP", 3.0, False),
    ("NAV_ACC_RAD", 2.0, False),
    ("NAV_DLL_ACT", 0, True),
    ("NAV_MC_ALT_RAD", 0.8, False),
    ("NAV_RCL_ACT", 2, True),
    ("RTL_DESCEND_ALT", 30.0, False),
    ("RTL_LAND_DELAY", 0.0, False),
    ("RTL_RETURN_ALT", 30.0, False),
    ("SIM_BAT_DRAIN", 60.0, False),
    ("SIM_BAT_ENABLE", 1, True),
    ("SIM_BAT_MIN_PCT", 50.0, False),
    ("SIH_KDV", 1.0, False),
    ("SYS_AUTOSTART", 10040, True),
    ("SYS_FAILURE_EN", 1, True),
    ("TRIG_INTERFACE", 3, True),
    ("TRIG_MODE", 4, True),
)


# Accepted ranges (PX4's parameter metadata min/max); a PARAM_SET outside is ignored.
_RANGES: dict[str, tuple[float, float]] = {
    "BAT_CRIT_THR": (0.05, 0.5),
    "BAT_EMERGEN_THR": (0.03, 0.5),
    "BAT_LOW_THR": (0.12, 0.5),
    "COM_DISARM_LAND": (-1.0, 20.0),
    "COM_DISARM_PRFLT": (-1.0, 20.0),
    "COM_FAIL_ACT_T": (0.0, 25.0),
    "COM_LOW_BAT_ACT": (0, 3),
    "MIS_TAKEOFF_ALT": (0.0, 200.0),
    "MIS_YAW_ERR": (0.0, 90.0),
    "MPC_ACC_HOR": (2.0, 15.0),
    "MPC_JERK_AUTO": (1.0, 80.0),
    "MPC_LAND_SPEED": (0.6, 3.0),
    "MPC_TKO_SPEED": (1.0, 5.0),
    "MPC_XY_CRUISE": (3.0, 20.0),
    "MPC_XY_ERR_MAX": (0.1, 10.0),
    "MPC_XY_P": (0.0, 2.0),
    "MPC_XY_VEL_I_ACC": (0.0, 60.0),
    "MPC_XY_VEL_P_ACC": (1.2, 5.0),
    "MPC_XY_VEL_MAX": (0.0, 20.0),
    "MPC_YAWRAUTO_ACC": (5.0, 360.0),
    "MPC_YAWRAUTO_MAX": (5.0, 360.0),
    "MPC_Z_V_AUTO_DN": (0.5, 4.0),
    "MPC_Z_V_AUTO_UP": (0.5, 8.0),
    "NAV_ACC_RAD": (0.05, 200.0),
    "NAV_MC_ALT_RAD": (0.05, 5.0),
    "RTL_RETURN_ALT": (0.0, 150.0),
    "RTL_DESCEND_ALT": (2.0, 100.0),
    "SIM_BAT_DRAIN": (1.0, 86400.0),
    "SIM_BAT_MIN_PCT": (0.0, 100.0),
    "SIH_KDV": (0.0, 10.0),
    "BAT1_N_CELLS": (1, 50),
}


@dataclass
class Param:
    """One parameter: value kept as float (ints are whole numbers), its index and integer flag."""

    name: str
    value: float
    is_int: bool
    index: int

    @property
    def mav_type(self) -> int:
        """MAV_PARAM_TYPE of this parameter."""
        return MAV_PARAM_TYPE_INT32 if self.is_int else MAV_PARAM_TYPE_REAL32

    def wire_value(self) -> float:
        """The float sent in PARAM_VALUE: bytewise int32 for integers, as PX4 does."""
        if self.is_int:
            return float(struct.unpack("<f", struct.pack("<i", int(self.value)))[0])
        return float(self.value)

    def set_from_wire(self, wire: float, wire_type: int) -> bool:
        """Store a PARAM_SET value, decoding a bytewise integer; False (unchanged) if out of range."""
        if not math.isfinite(wire) and not self.is_int:
            return False
        if self.is_int:
            if wire_type == MAV_PARAM_TYPE_REAL32 or not math.isfinite(wire) or abs(wire) >= 1.0:
                if not math.isfinite(wire) or abs(wire) > 2**31:
                    return False
                value = float(int(wire))
            else:
                value = float(struct.unpack("<i", struct.pack("<f", wire))[0])
        else:
            value = float(wire)
        low, high = _RANGES.get(self.name, (-1e9, 1e9))
        if not low <= value <= high:
            return False
        self.value = value
        return True


class ParamTable:
    """Name -> Param; ``extra`` overrides defaults (``--param NAME=VALUE``)."""

    def __init__(self, extra: dict[str, float] | None = None) -> None:
        self._params: dict[str, Param] = {}
        for index, (name, value, is_int) in enumerate(_DEFAULTS):
            self._params[name] = Param(name, float(value), is_int, index)
        for name, value in (extra or {}).items():
            if name in self._params:
                self._params[name].value = float(value)
            else:
                self._params[name] = Param(name, float(value), float(value).is_integer(), len(self._params))

    def __len__(self) -> int:
        return len(self._params)

    def __getitem__(self, name: str) -> float:
        return self._params[name].value

    def get(self, name: str) -> Param | None:
        """The parameter or None."""
        return self._params.get(name)

    def by_index(self, index: int) -> Param | None:
        """The parameter with that param_index or None."""
        for param in self._params.values():
            if param.index == index:
                return param
        return None

    def all(self) -> list[Param]:
        """Every parameter in index order (for PARAM_REQUEST_LIST)."""
        return sorted(self._params.values(), key=lambda p: p.index)

    def set(self, name: str, value: float) -> None:
        """Set a known parameter locally (control port, faults)."""
        self._params[name].value = float(value)
