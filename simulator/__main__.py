"""``python -m simulator``: start the PX4-like vehicle simulator (see docs/simulator.md).

Bad arguments exit with status 2 and one line naming the option, like the rest of archcapture.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import math
import sys
from collections.abc import Sequence

from simulator.app import DEFAULT_HOME, SimOptions, Simulator
from simulator.faults import FaultError, parse_fault

__all__ = ["build_parser", "main", "options_from_args"]


def _home(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--home must be LAT,LON,ALT_AMSL, got {text!r}")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--home must be three numbers, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"--home latitude/longitude out of range: {text!r}")
    return lat, lon, alt


def _wind(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        north, east = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--wind must be NORTH,EAST in m/s, got {text!r}") from None
    if math.hypot(north, east) > 25:
        raise argparse.ArgumentTypeError(f"--wind above 25 m/s is beyond a multicopter: {text!r}")
    return north, east


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port out of range: {text!r}")
    return value


def _param(text: str) -> tuple[str, float]:
    name, eq, value = text.partition("=")
    try:
        if not eq:
            raise ValueError
        return name.strip().upper(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--param must be NAME=NUMBER, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    """The command line of the simulator."""
    p = argparse.ArgumentParser(
        prog="python -m simulator",
        description="PX4-like MAVLink quadcopter simulator (PX4 SITL 1.17 behaviour).",
    )
    p.add_argument("--host", default="127.0.0.1", help="where the API and GCS links send to")
    p.add_argument("--api-port", type=_port, default=14540, help="API link remote port (MAVSDK udpin)")
    p.add_argument("--gcs-port", type=_port, default=14550, help="GCS link remote port")
    p.add_argument("--api-bind-port", type=_port, default=0, help="local port of the API link (PX4: 14580)")
    p.add_argument("--gcs-bind-port", type=_port, default=0, help="local port of the GCS link (PX4: 18570)")
    p.add_argument("--no-gcs", action="store_true", help="do not open the GCS link")
    p.add_argument("--sysid", type=int, default=1, choices=range(1, 255), metavar="1..254")
    p.add_argument("--speed", type=_positive, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--home", type=_home, default=DEFAULT_HOME, help="LAT,LON,ALT_AMSL of home")
    p.add_argument("--battery-s", type=_positive, default=1200.0, help="flight seconds per full battery")
    p.add_argument(
        "--swap-s", type=float, default=1.0, help="disarmed seconds on ground before a fresh battery"
    )
    p.add_argument(
        "--sih-battery",
        action="store_true",
        help="PX4 SIH battery: SIM_BAT_DRAIN/SIM_BAT_MIN_PCT, reset on disarm",
    )
    p.add_argument(
        "--sih-noise",
        action="store_true",
        help="the noise PX4 SITL's SIH shows: EKF2's jitter and wandering height, the height bobbing",
    )
    p.add_argument(
        "--sih",
        action="store_true",
        help="PX4 SITL SIH as recorded: --sih-noise --sih-battery, no wind and no GNSS drift",
    )
    p.add_argument(
        "--camera",
        choices=("autopilot", "mavlink"),
        default="autopilot",
        help="autopilot: captures from comp 1 as PX4 SITL; mavlink: a camera component 100",
    )
    p.add_argument("--truth-log", default=None, metavar="FILE.jsonl")
    p.add_argument(
        "--control-port", type=_port, default=None, help="JSON-lines TCP control port on 127.0.0.1"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fault", action="append", default=[], metavar="SPEC", help="e.g. deny:cmd=176,count=1")
    p.add_argument("--ready-s", type=float, default=3.0, help="simulated seconds until GPS fix and home")
    p.add_argument(
        "--gps-noise-m",
        type=float,
        default=0.0,
        help="RMS of the drifting GNSS position error (Gauss-Markov, 60 s), metres",
    )
    p.add_argument(
        "--wind",
        type=_wind,
        default=(0.0, 0.0),
        metavar="NORTH,EAST",
        help="mean wind (m/s, blowing towards) with gusts, pushing the vehicle off track",
    )
    p.add_argument(
        "--armed-lag-s",
        type=float,
        default=0.3,
        help="wall seconds from arming to the heartbeat that shows it (PX4: up to its 1 s heartbeat period)",
    )
    p.add_argument(
        "--upload-window-s",
        type=float,
        default=0.5,
        help="wall seconds after an upload in which a mission start is TEMPORARILY_REJECTED (0: off)",
    )
    p.add_argument("--rate-scale", type=_positive, default=1.0, help="multiply every telemetry rate")
    p.add_argument("--param", action="append", type=_param, default=[], metavar="NAME=VALUE")
    p.add_argument("--log-level", default="warning", choices=("debug", "info", "warning", "error"))
    return p


def options_from_args(args: argparse.Namespace) -> SimOptions:
    """SimOptions from parsed arguments; FaultError for a bad --fault."""
    return SimOptions(
        host=args.host,
        api_port=args.api_port,
        gcs_port=args.gcs_port,
        no_gcs=args.no_gcs,
        api_bind_port=args.api_bind_port,
        gcs_bind_port=args.gcs_bind_port,
        sysid=args.sysid,
        speed=args.speed,
        home=args.home,
        battery_s=args.battery_s,
        swap_s=args.swap_s,
        sih_battery=args.sih_battery or args.sih,
        sih_noise=args.sih_noise or args.sih,
        camera=args.camera,
        truth_log=args.truth_log,
        control_port=args.control_port,
        seed=args.seed,
        faults=[parse_fault(spec) for spec in args.fault],
        ready_s=args.ready_s,
        gps_noise_m=args.gps_noise_m,
        wind_ne=args.wind,
        upload_window_s=args.upload_window_s,
        armed_lag_s=args.armed_lag_s,
        rate_scale=args.rate_scale,
        params=dict(args.param),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Parse, run until SIGTERM/SIGINT, exit 0 (2 on bad arguments)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.sih and (args.gps_noise_m > 0 or args.wind != (0.0, 0.0)):
        parser.error("argument --sih: PX4's SIH has no wind and no GNSS drift; drop --wind / --gps-noise-m")
    try:
        options = options_from_args(args)
    except FaultError as exc:
        parser.error(f"argument --fault: {exc}")
    logging.basicConfig(
        level=args.log_level.upper(),
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    try:
        asyncio.run(Simulator(options).run())
    except OSError as exc:
        print(f"python -m simulator: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
