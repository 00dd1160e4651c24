"""Start and stop the SITL firmware processes (the only I/O here is the subprocess)."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from offboard.configuration import ConfigError

from .locate import Firmware

REPO_ROOT = Path(__file__).resolve().parents[2]
PX4_PARAMS = REPO_ROOT / "configs" / "firmware" / "px4-sprayer-30kg.params"
ARDUPILOT_PARAMS = REPO_ROOT / "configs" / "firmware" / "ardupilot-sprayer-30kg.parm"


def read_params(path: Path) -> dict[str, str]:
    """``NAME VALUE`` lines (``#`` comments, commas allowed as separators, ArduPilot style)."""
    params: dict[str, str] = {}
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.replace(",", " ").split()
        if len(parts) != 2:
            raise ConfigError(f"{path}:{number}: expected NAME VALUE, got {raw!r}")
        name, value = parts
        try:
            float(value)
        except ValueError:
            raise ConfigError(f"{path}:{number}: {name}: {value!r} is not a number") from None
        params[name] = value
    return params


def run_in_own_group(
    argv: list[str],
    log: Path,
    timeout_s: float,
    cwd: Path,
    env: dict[str, str] | None = None,
) -> tuple[int | None, str]:
    """Exit code (None: timed out) and output of ``argv`` run in a process group of its
    own, its output through the file ``log``: a child left behind holding a pipe would
    keep a read of it waiting for ever; on a timeout, and after the exit, every process
    of the group goes."""
    with open(log, "wb") as sink:
        process = subprocess.Popen(
            argv,
            cwd=cwd,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=sink,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        try:
            returncode: int | None = process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            returncode = None
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
    return returncode, log.read_text(errors="replace")


class FirmwareProcess:
    """A firmware child process with its own working directory and log file."""

    def __init__(self, argv: list[str], env: dict[str, str], workdir: Path, log_name: str):
        self.argv = argv
        self.workdir = workdir
        self.log_path = workdir / log_name
        self._log = open(self.log_path, "wb")  # noqa: SIM115 - lives as long as the process
        self.process = subprocess.Popen(
            argv,
            cwd=workdir,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.process.pid

    def running(self) -> bool:
        return self.process.poll() is None

    def log_text(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, then SIGKILL (PX4 waiting for its simulator ignores SIGTERM)."""
        if self.process.poll() is None:
            try:
                self.process.send_signal(signal.SIGTERM)
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout_s)
        self._log.close()
        return self.process.returncode


def _workdir(prefix: str, workdir: Path | None) -> Path:
    if workdir is not None:
        workdir.mkdir(parents=True, exist_ok=True)
        return workdir
    return Path(tempfile.mkdtemp(prefix=prefix))


def _px4_command_links(firmware: Firmware, work: Path) -> Path:
    """The px4 binary to start, with its ``px4-<command>`` links beside it.

    rcS runs ``px4-param`` and friends from the binary's folder; they are symlinks to
    ``px4`` in a build tree, but a copied build may hold them as plain text files
    naming the target, which cannot be executed. Then they are linked anew in ``work``.
    """
    bin_dir = firmware.binary.parent
    probe = bin_dir / "px4-param"
    if probe.exists() and os.access(probe, os.X_OK):
        return firmware.binary
    links = work / "bin"
    links.mkdir(exist_ok=True)
    target = links / "px4"
    if not target.exists():
        target.symlink_to(firmware.binary)
    for command in bin_dir.iterdir():
        link = links / command.name
        if command.name.startswith("px4-") and not command.name.endswith(".sh"):
            if not link.exists():
                link.symlink_to(firmware.binary)
        elif command.name != "px4" and not link.exists():
            link.symlink_to(command)
    return target


def _start_px4(
    firmware: Firmware,
    instance: int,
    sim_env: dict[str, str],
    params: dict[str, str],
    workdir: Path | None,
) -> FirmwareProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PX4_", "SPRAYER_"))}
    env.update(sim_env)
    env.update({f"PX4_PARAM_{name}": value for name, value in params.items()})
    work = _workdir(f"px4-{instance}-", workdir)
    binary = _px4_command_links(firmware, work)
    env["PATH"] = f"{binary.parent}{os.pathsep}{env.get('PATH', '')}"
    argv = [str(binary), "-d", "-i", str(instance), "-w", str(work), str(firmware.px4_etc)]
    return FirmwareProcess(argv, env, work, "px4.log")


def start_px4(
    firmware: Firmware,
    instance: int,
    params_path: Path = PX4_PARAMS,
    extra_params: dict[str, str] | None = None,
    workdir: Path | None = None,
) -> FirmwareProcess:
    """PX4 SITL on an external simulator (airframe none_iris + the sprayer's parameters);
    its ``simulator_mavlink`` connects to TCP 4560 + instance."""
    params = read_params(params_path)
    params.update(extra_params or {})
    return _start_px4(firmware, instance, {"PX4_SIM_MODEL": "none_iris"}, params, workdir)


def start_px4_sih(
    firmware: Firmware,
    instance: int,
    params: dict[str, str] | None = None,
    workdir: Path | None = None,
) -> FirmwareProcess:
    """PX4 SITL flying its built-in SIH physics: a 1 kg quadrotor X hovering near
    thrust 0.5 (airframe sihsim_quadx); ``params`` go in as ``PX4_PARAM_<NAME>``."""
    sim_env = {"PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim"}
    return _start_px4(firmware, instance, sim_env, dict(params or {}), workdir)


def start_arducopter(
    firmware: Firmware,
    instance: int,
    serial_urls: list[str],
    params_path: Path | None = ARDUPILOT_PARAMS,
    home: str = "47.397742,8.545594,488.0,0",
    speedup: float = 1.0,
    workdir: Path | None = None,
    extra_params_path: Path | None = None,
    model: str = "JSON:127.0.0.1",
    scripts: list[Path] | None = None,
) -> FirmwareProcess:
    """ArduCopter SITL on the JSON physics backend (frames to UDP 9002 + 10 * instance),
    or on one of its own models (``model="quad"``: 3 kg, hover throttle 0.39).

    ``serial_urls``: SERIAL0.. as SITL spells them (``udpclient:127.0.0.1:14550``);
    ``params_path`` None: the firmware's own ``copter.parm`` defaults only.
    """
    defaults = [str(firmware.ardupilot_defaults)]
    for path in (params_path, extra_params_path):
        if path is not None:
            read_params(path)  # a bad line is one clear error, before the firmware starts
            defaults.append(str(path))
    work = _workdir(f"arducopter-{instance}-", workdir)
    if scripts:  # Lua scripts: SITL runs ./scripts/*.lua of its working directory
        folder = work / "scripts"
        folder.mkdir(parents=True, exist_ok=True)
        for script in scripts:
            shutil.copy(script, folder / script.name)
    argv = [
        str(firmware.binary),
        "--model",
        model,
        "--speedup",
        f"{speedup:g}",
        "--defaults",
        ",".join(defaults),
        f"-I{instance}",
        "--home",
        home,
    ]
    for index, url in enumerate(serial_urls):
        argv += [f"--serial{index}", url]
    env = {k: v for k, v in os.environ.items() if not k.startswith("SPRAYER_")}
    return FirmwareProcess(argv, env, work, "arducopter.log")
