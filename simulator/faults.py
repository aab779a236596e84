"""Fault injection, from the command line (``--fault SPEC``) or the control port at run time.

Specs are ``NAME:key=value,key=value``:

* ``link_drop:at=30,seconds=10`` - at simulated second ``at`` (default now) stop sending and
  receiving on every link for ``seconds`` of WALL time (so the client's 3 s heartbeat time-out sees it
  at any speed-up);
* ``deny:cmd=176,count=1`` - answer the next ``count`` COMMAND_LONG/INT ``cmd`` with MAV_RESULT_DENIED;
* ``delay:cmd=400,seconds=2,count=1`` - hold the ack (and the effect) of a command for wall seconds;
* ``fail_upload:count=1`` - the next mission upload ends with MAV_MISSION_ERROR;
* ``reboot:seconds=3`` - the autopilot restarts now (a PX4 SITL process restarted, a brown-out):
  silent for ``seconds`` of wall time, then back at home on the ground, disarmed, in HOLD, image
  index from 0 again, the stored mission kept (PX4 keeps it in dataman);
* ``upload_link_drop:seconds=3,count=1`` - the link goes down (as ``link_drop``) the moment the next
  mission upload starts (MISSION_COUNT), in the middle of the transfer;
* ``battery_drop:at=40,to=0.2`` - the charge falls to ``to`` at simulated second ``at``;
* ``miss_capture:index=3`` or ``miss_capture:count=1`` - that image (or the next N) is never taken;
* ``late_current:seconds=2,count=1`` - the next ``count`` MISSION_SET_CURRENT take effect at once,
  but MISSION_CURRENT keeps naming the item before for ``seconds`` of wall time (a loaded link or
  machine: on PX4 SITL the executor saw the jump past a capture item up to 2 s after its shot);
* ``home_shift:at=40,by=-1.5`` - PX4's home altitude moves by ``by`` metres (EKF2's height reset in
  flight: on PX4 SITL home moved 486.5-488.5 m within one flight, 488.0 m set at the ground). Items
  relative to home and the reported relative altitude follow it; AMSL items and AMSL reports do not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["FAULT_NAMES", "FaultError", "FaultSpec", "parse_fault"]

FAULT_NAMES = (
    "battery_drop",
    "delay",
    "deny",
    "fail_upload",
    "home_shift",
    "late_current",
    "link_drop",
    "miss_capture",
    "upload_link_drop",
)
_KEYS = {
    "link_drop": {"at", "seconds"},
    "deny": {"cmd", "command", "count"},
    "delay": {"cmd", "command", "count", "seconds"},
    "fail_upload": {"count"},
    "battery_drop": {"at", "to"},
    "home_shift": {"at", "by"},
    "late_current": {"seconds", "count"},
    "miss_capture": {"index", "count"},
    "upload_link_drop": {"seconds", "count"},
    "reboot": {"at", "seconds"},
}


class FaultError(ValueError):
    """A fault spec that cannot be understood; the message names the spec and the field."""


@dataclass(frozen=True)
class FaultSpec:
    """A parsed fault: its name and numeric arguments."""

    name: str
    args: dict[str, float] = field(default_factory=dict)

    def get(self, key: str, default: float) -> float:
        """An argument or its default."""
        return self.args.get(key, default)

    @property
    def command(self) -> int:
        """The MAV_CMD a deny/delay fault applies to."""
        if "cmd" in self.args:
            return int(self.args["cmd"])
        if "command" in self.args:
            return int(self.args["command"])
        raise FaultError(f"fault {self.name!r}: field 'cmd' is required")


def parse_fault(spec: str) -> FaultSpec:
    """Parse ``NAME:key=value,...``; raises FaultError naming the bad field.

    >>> parse_fault("deny:cmd=176,count=1")
    FaultSpec(name='deny', args={'cmd': 176.0, 'count': 1.0})
    """
    name, _, rest = spec.strip().partition(":")
    if name not in _KEYS:
        raise FaultError(f"fault {spec!r}: unknown fault {name!r} (choose from {', '.join(FAULT_NAMES)})")
    args: dict[str, float] = {}
    for part in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = part.partition("=")
        if not eq or key not in _KEYS[name]:
            raise FaultError(f"fault {spec!r}: bad field {key!r} (valid: {', '.join(sorted(_KEYS[name]))})")
        try:
            args[key] = float(value)
        except ValueError:
            raise FaultError(f"fault {spec!r}: field {key!r} is not a number: {value!r}") from None
    fault = FaultSpec(name, args)
    if name in ("deny", "delay"):
        _ = fault.command
    if name == "battery_drop" and "to" not in args:
        raise FaultError(f"fault {spec!r}: field 'to' is required")
    if name == "home_shift" and "by" not in args:
        raise FaultError(f"fault {spec!r}: field 'by' is required")
    return fault


def fault_from_json(obj: dict[str, object]) -> FaultSpec:
    """A control-port object such as ``{"fault": "deny", "command": 400, "count": 1}``."""
    name = obj.get("fault")
    if not isinstance(name, str) or name not in _KEYS:
        raise FaultError(f"field 'fault' must be one of {', '.join(FAULT_NAMES)}, got {name!r}")
    args: dict[str, float] = {}
    for key, value in obj.items():
        if key == "fault":
            continue
        if key not in _KEYS[name]:
            raise FaultError(f"fault {name!r}: bad field {key!r} (valid: {', '.join(sorted(_KEYS[name]))})")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise FaultError(f"fault {name!r}: field {key!r} must be a number")
        args[key] = float(value)
    fault = FaultSpec(name, args)
    if name in ("deny", "delay"):
        _ = fault.command
    if name == "battery_drop" and "to" not in args:
        raise FaultError(f"fault {name!r}: field 'to' is required")
    if name == "home_shift" and "by" not in args:
        raise FaultError(f"fault {name!r}: field 'by' is required")
    return fault
