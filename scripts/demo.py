"""The README's main command: the bundled mock and a full sprayer flight on loopback.

    python scripts/demo.py [--autopilot px4|ardupilot] [--real-time] [--record-dir DIR]

Starts ``vehicle-mock`` (the chosen personality, its SITL-like links, so it
sends to udp 14550 like PX4 SITL) and then runs exactly

    offboard --connect udp:127.0.0.1:14550

which identifies the autopilot, picks ``configs/sim-<autopilot>``, takes off,
flies the spray pass while the tank drains from full to empty
(the pump stops at empty), lands, disarms and prints where the flight record
went. By default the mock runs in lockstep and offboard on the vehicle clock
(``--clock vehicle``: deterministic, faster than real time); ``--real-time``
runs both in real time with offboard's fixed-rate scheduler, as on a vehicle.

The mock is a separate process started by its own command line: ``offboard``
never imports it (a field deployment carries ``offboard`` alone, and this
script, which only the simulated setup needs, lives outside the package).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GCS_PORT = 14550


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="scripts/demo.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    parser.add_argument("--real-time", action="store_true", help="no lockstep; wall clock")
    parser.add_argument("--record-dir", type=Path, default=Path("records"))
    parser.add_argument("--quiet", action="store_true", help="no live status line")
    parser.add_argument(
        "--port",
        type=int,
        default=GCS_PORT,
        help="the UDP port the mock sends its one link to (default: SITL's 14550 and its others)",
    )
    parser.add_argument(
        "--profile",
        type=Path,
        default=None,
        help="default: the one offboard picks for the autopilot it finds",
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="vehicle-mock-") as state_dir:
        mock_command = [
            sys.executable,
            "-m",
            "vehicle_mock.cli",
            "--autopilot",
            args.autopilot,
            "--params-file",
            str(Path(state_dir) / "params.json"),
            "--wipe-params",
            "--quiet",
        ]
        if args.port != GCS_PORT:
            # one link to that port alone: two demos side by side share no port
            mock_command += ["--no-default-links", "--link", f"udpout://127.0.0.1:{args.port}"]
        if not args.real_time:
            mock_command.append("--lockstep")
        offboard_command = [
            sys.executable,
            "-m",
            "offboard.cli",
            "--connect",
            f"udp:127.0.0.1:{args.port}",
            *(["--profile", str(args.profile)] if args.profile else []),
            "--clock",
            "wall" if args.real_time else "vehicle",
            "--record-dir",
            str(args.record_dir),
        ]
        if args.quiet:
            offboard_command.append("--quiet")
        print("$ " + " ".join(["vehicle-mock", *mock_command[3:]]), flush=True)
        mock = subprocess.Popen(mock_command, cwd=REPO)
        try:
            time.sleep(0.5)
            if mock.poll() is not None:
                print("demo: vehicle-mock did not start", file=sys.stderr)
                return 1
            print("$ " + " ".join(["offboard", *offboard_command[3:]]), flush=True)
            return subprocess.call(offboard_command)
        finally:
            mock.terminate()
            try:
                mock.wait(timeout=10)
            except subprocess.TimeoutExpired:
                mock.kill()
                mock.wait()


if __name__ == "__main__":
    sys.exit(main())
