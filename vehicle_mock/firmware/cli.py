"""``vehicle-mock --autopilot px4|ardupilot --firmware DIR``: real firmware flies the plant."""

from __future__ import annotations

import dataclasses
import json
import signal
import sys
from pathlib import Path

from offboard.configuration import ConfigError

from .locate import find_firmware, require_isolated_network
from .session import FirmwareVehicle, settings_from_mock_profile


def _say(text: str) -> None:
    print(f"vehicle-mock: {text}", file=sys.stderr, flush=True)


def run_firmware(
    autopilot: str,
    firmware_dir: str | Path | None,
    profile: str,
    instance: int,
    speedup: float | None,
    duration_s: float | None = None,
    stats_json: Path | None = None,
    wind_enu_mps: tuple[float, float, float] | None = None,
    gust_std_mps: float | None = None,
    quiet: bool = False,
    truth_csv: Path | None = None,
    seed: int | None = None,
    fill: float | None = None,
    field_events: tuple[float, float, float, float, tuple[float, float, float]] | None = None,
    latency_s: float = 0.0,
    params: dict[str, str] | None = None,
    tank_mqtt_url: str | None = None,
    tank_battery: bool = False,
    attitude_csv: Path | None = None,
) -> int:
    """Run until interrupted (or ``duration_s`` of sim time); returns the exit code."""
    try:
        firmware = find_firmware(autopilot, firmware_dir)
        require_isolated_network()
        settings = settings_from_mock_profile(profile, seed)
        settings = dataclasses.replace(
            settings,
            fill=fill,
            field_events=field_events,
            latency_s=latency_s,
            tank_mqtt_url=tank_mqtt_url,
            tank_battery=tank_battery,
        )
        if wind_enu_mps is not None or gust_std_mps is not None:
            settings = dataclasses.replace(
                settings, wind_enu_mps=wind_enu_mps, gust_std_mps=gust_std_mps
            )
        vehicle = FirmwareVehicle(
            autopilot,
            firmware,
            settings,
            instance,
            speedup=speedup,
            extra_params=params,
            on_ready=None if quiet else _say,
        )
    except ConfigError as exc:
        _say(str(exc))
        return 2
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: vehicle.stop())
    try:
        vehicle.start()
        if not quiet:
            pace = "as fast as the firmware runs" if speedup is None else f"at most x{speedup:g}"
            _say(
                f"{autopilot} firmware {firmware.root} (instance {instance}, pid "
                f"{vehicle.process.pid if vehicle.process else '?'}) on the plant, lockstep "
                f"{pace}; log {vehicle.process.log_path if vehicle.process else '?'}"
            )
        if attitude_csv is not None:
            vehicle.keep_attitude_setpoints()
        vehicle.run(duration_s, trace=truth_csv is not None)
    except (OSError, TimeoutError) as exc:
        _say(f"firmware bridge: {exc}")
        return 1
    finally:
        stats = vehicle.stats()
        if truth_csv is not None:
            vehicle.write_trace(truth_csv)
        if attitude_csv is not None:
            vehicle.write_attitude_setpoints(attitude_csv)
        vehicle.close()
        if stats_json is not None:
            stats_json.write_text(json.dumps(stats, indent=2))
        if not quiet:

            def fmt(value: float | None) -> str:
                return "-" if value is None else f"{value:.2f}"

            _say(
                f"stopped at sim {stats['sim_time_s']:.1f} s; real-time factor "
                f"{fmt(stats['real_time_factor'])} overall, boot "
                f"{fmt(stats['boot_real_time_factor'])}, from arming "
                f"{fmt(stats['real_time_factor_flight'])}"
            )
    return 0


def main(argv: list[str] | None = None) -> None:
    """``python -m vehicle_mock.firmware.cli``: the same as ``vehicle-mock --firmware``,
    with the options of the firmware run alone (wind, ground-truth trace)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m vehicle_mock.firmware.cli")
    parser.add_argument("--autopilot", choices=["px4", "ardupilot"], required=True)
    parser.add_argument("--firmware", default=None, help="build DIR (default: locate it)")
    parser.add_argument("--profile", default="configs/mock/sprayer-30kg")
    parser.add_argument("--instance", type=int, default=0)
    parser.add_argument(
        "--speedup", type=float, default=1.0, help="at most N x real time; 0: unlimited"
    )
    parser.add_argument("--duration", type=float, default=None, help="sim seconds")
    parser.add_argument("--stats-json", type=Path, default=None)
    parser.add_argument("--truth-csv", type=Path, default=None)
    parser.add_argument(
        "--attitude-csv",
        type=Path,
        default=None,
        help="write each attitude setpoint as it reached the firmware (plant time, ENU/FLU)"
        " and keep the ground truth at every plant step",
    )
    parser.add_argument(
        "--wind", type=float, nargs=3, default=None, metavar=("E", "N", "U"), help="steady m/s"
    )
    parser.add_argument("--gust", type=float, default=None, help="gust std, m/s, horizontal")
    parser.add_argument("--seed", type=int, default=None, help="plant seed (default: profile's)")
    parser.add_argument("--fill", type=float, default=None, help="initial liquid, 0..1 of tank")
    parser.add_argument(
        "--dump-at",
        type=float,
        nargs=2,
        default=None,
        metavar=("S", "FRACTION"),
        help="dump FRACTION of the liquid S after the first pump start (needs --gust-at)",
    )
    parser.add_argument(
        "--gust-at",
        type=float,
        nargs=5,
        default=None,
        metavar=("S", "HOLD", "FE", "FN", "FU"),
        help="a world force (N, ENU) from S after the first pump start, held HOLD s",
    )
    parser.add_argument(
        "--latency", type=float, default=0.0, help="companion link delay each way, s (vehicle)"
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a firmware parameter set at boot (repeatable)",
    )
    parser.add_argument(
        "--tank-mqtt",
        default=None,
        metavar="URL",
        help="the tank level sensor publishes to this broker (mqtt://127.0.0.1:PORT)",
    )
    parser.add_argument(
        "--tank-battery",
        action="store_true",
        help="ArduCopter: the level sensor feeds a Lua tank battery monitor (BATTERY_STATUS id 1)",
    )
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    if not 0 <= args.instance <= 50:
        parser.error("--instance: 0..50")
    if args.fill is not None and not 0.0 <= args.fill <= 1.0:
        parser.error("--fill: 0..1")
    if not 0.0 <= args.latency <= 1.0:
        parser.error("--latency: 0..1 s")
    events = None
    if (args.dump_at is None) != (args.gust_at is None):
        parser.error("--dump-at and --gust-at go together")
    if args.dump_at is not None:
        (dump_s, fraction), (gust_s, hold, *force) = args.dump_at, args.gust_at
        if not 0.0 <= fraction <= 1.0 or min(dump_s, gust_s, hold) < 0.0:
            parser.error("--dump-at / --gust-at: times >= 0, fraction 0..1")
        events = (dump_s, fraction, gust_s, hold, (force[0], force[1], force[2]))
    params: dict[str, str] = {}
    for item in args.param:
        name, sep, value = item.partition("=")
        try:
            float(value)
        except ValueError:
            sep = ""
        if not sep or not name.replace("_", "").isalnum():
            parser.error(f"--param {item!r}: expected NAME=NUMBER")
        params[name] = value
    code = run_firmware(
        args.autopilot,
        args.firmware,
        args.profile,
        args.instance,
        None if args.speedup == 0 else args.speedup,
        duration_s=args.duration,
        stats_json=args.stats_json,
        wind_enu_mps=None if args.wind is None else tuple(args.wind),
        gust_std_mps=args.gust,
        quiet=args.quiet,
        truth_csv=args.truth_csv,
        attitude_csv=args.attitude_csv,
        seed=args.seed,
        fill=args.fill,
        field_events=events,
        latency_s=args.latency,
        params=params,
        tank_mqtt_url=args.tank_mqtt,
        tank_battery=args.tank_battery,
    )
    sys.exit(code)


if __name__ == "__main__":
    main()
