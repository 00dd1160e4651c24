"""The companion's install: ``pip install sprayer-offboard`` is offboard alone. Its
dependencies leave out the bench (the mock's plots, the study, the campaign, the test
tools), and offboard runs, writes complete records and answers ``report --no-png``
without them. (That the core resolves to aarch64 / CPython 3.11 wheels is checked
against the package index by scripts/field_install_check.py, not here: no network.)"""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BENCH = ("matplotlib", "mavsdk", "dask", "pytest", "hypothesis", "mypy", "ruff")


def requirement_names(requirements: list[str]) -> set[str]:
    names = set()
    for requirement in requirements:
        name = requirement.split(";")[0]
        for stop in "<>=![ ~":
            name = name.split(stop)[0]
        names.add(name.strip().lower())
    return names


def test_the_core_install_carries_no_bench_dependency():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    core = requirement_names(project["dependencies"])
    assert core.isdisjoint(BENCH), core & set(BENCH)
    assert {"numpy", "numba", "pymavlink", "pydantic", "pyserial"} <= core
    extras = project["optional-dependencies"]
    assert "matplotlib" in requirement_names(extras["plots"])
    assert "matplotlib" in requirement_names(extras["sim"])
    assert "sprayer-offboard" in requirement_names(extras["test"])  # the bench, for tests


BLOCKED_RUN = """
import sys
for name in {blocked!r}:
    sys.modules[name] = None  # import fails as if not installed
import math
from pathlib import Path
import offboard.cli, offboard.app.flight, offboard.app.signing_setup, offboard.tank.mqtt
from offboard.app.record import COLUMNS, FlightRecorder
recorder = FlightRecorder(Path({root!r}), "field", stamp="20260101-000000")
for i in range(10):
    values = {{c: math.nan for c in COLUMNS}}
    values.update(t_s=i * 0.01, phase="mission")
    recorder.row(**values)
folder = recorder.write(png=True)
print("problems", recorder.problems)
print("skipped", recorder.summary.get("report_skipped"))
print("png", (folder / "report.png").exists())
from offboard.cli import main
try:
    main(["report", str(folder)])
except SystemExit as exc:
    print("report", exc.code)
try:
    main(["report", "--no-png", str(folder)])
except SystemExit as exc:
    print("report --no-png", exc.code)
"""


def test_offboard_runs_and_records_without_the_bench(tmp_path):
    code = BLOCKED_RUN.format(blocked=(*BENCH, "vehicle_mock"), root=str(tmp_path))
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    out = result.stdout
    assert result.returncode == 0, out + result.stderr
    assert "problems []" in out  # a complete record, exit 0 for a completed flight
    assert "skipped report.png not drawn: matplotlib is not installed" in out
    assert "png False" in out
    assert "report 2" in out and "[plots]" in result.stderr
    assert "report --no-png 0" in out or "report --no-png None" in out
