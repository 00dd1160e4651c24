"""Does the companion's install (``pip install sprayer-offboard``, no extras) resolve to
binary wheels for a companion computer's platform? Asks the package index (network).

    python scripts/field_install_check.py                      # aarch64, CPython 3.11
    python scripts/field_install_check.py --python 3.12        # Ubuntu 24.04's Python
    python scripts/field_install_check.py --json OUT.json

Raspberry Pi OS Bookworm (glibc 2.36, Python 3.11) and Ubuntu 24.04 on a Jetson
(glibc 2.39, Python 3.12) take manylinux wheels up to manylinux_2_36. Only wheels are
allowed (no compiler on the companion): a dependency without one for the platform fails
the check, naming it. Prints each resolved package with its version.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PLATFORMS = ("manylinux_2_28_aarch64", "manylinux_2_17_aarch64", "manylinux2014_aarch64")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--python", default="3.11", help="CPython version (default 3.11)")
    parser.add_argument("--platform", action="append", help="wheel platform tags")
    parser.add_argument("--json", type=Path, help="write the resolved set here")
    args = parser.parse_args()
    requirements = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    platforms = args.platform or list(PLATFORMS)
    with tempfile.TemporaryDirectory() as work:
        report = Path(work) / "report.json"
        command = [
            sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed",
            "--quiet", "--disable-pip-version-check", "--only-binary=:all:",
            "--python-version", args.python, "--implementation", "cp",
            "--target", str(Path(work) / "target"), "--report", str(report),
            *[arg for tag in platforms for arg in ("--platform", tag)],
            *requirements,
        ]  # fmt: skip
        result = subprocess.run(command, capture_output=True, text=True, check=False)
        if result.returncode != 0:
            print(f"field install: does not resolve for {platforms} / CPython {args.python}:")
            print(result.stderr.strip() or result.stdout.strip())
            return 1
        resolved = json.loads(report.read_text())["install"]
    packages = sorted(
        (item["metadata"]["name"], item["metadata"]["version"], item["download_info"]["url"])
        for item in resolved
    )
    where = f"CPython {args.python}, {platforms[0]}"
    print(f"field install: {len(packages)} packages, all wheels, {where}")
    for name, version, url in packages:
        print(f"  {name} {version}  {url.rsplit('/', 1)[-1]}")
    if args.json is not None:
        args.json.write_text(
            json.dumps(
                {
                    "python": args.python,
                    "platforms": platforms,
                    "packages": [
                        {"name": n, "version": v, "wheel": u.rsplit("/", 1)[-1]}
                        for n, v, u in packages
                    ],
                },
                indent=2,
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
