"""A real mosquitto broker for one firmware flight: the companion network's MQTT hub.

The tank level sensor (``level_sensor.py``) publishes to it and offboard's
``tank.source = "mqtt"`` subscribes. One broker per flight, on a port the OS
picks, inside the flight's network namespace; ``scripts/bootstrap.sh`` installs
mosquitto (``apt-get install -y mosquitto``).
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from pathlib import Path


def mosquitto_path() -> Path | None:
    found = shutil.which("mosquitto")
    for candidate in (found, "/usr/sbin/mosquitto"):
        if candidate and Path(candidate).exists():
            return Path(candidate)
    return None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class Broker:
    """``start()`` runs mosquitto on 127.0.0.1 and waits until it accepts connections."""

    def __init__(self, work_dir: Path) -> None:
        self.work_dir = work_dir
        self.port = 0
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 10.0) -> str:
        binary = mosquitto_path()
        if binary is None:
            raise FileNotFoundError("mosquitto is not installed (apt-get install -y mosquitto)")
        self.work_dir.mkdir(parents=True, exist_ok=True)
        for _ in range(3):  # the port may be taken between picking and binding
            self.port = _free_port()
            config = self.work_dir / "mosquitto.conf"
            config.write_text(
                f"listener {self.port} 127.0.0.1\nallow_anonymous true\npersistence false\n"
                f"log_dest file {self.work_dir / 'mosquitto.log'}\n"
            )
            self.process = subprocess.Popen(
                [str(binary), "-c", str(config)],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            deadline = time.monotonic() + timeout_s
            while self.process.poll() is None and time.monotonic() < deadline:
                try:
                    with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                        return self.url
                except OSError:
                    time.sleep(0.05)
            self.stop()
        raise RuntimeError(f"mosquitto did not start (log in {self.work_dir})")

    def stop(self) -> None:
        process, self.process = self.process, None
        if process is None:
            return
        process.terminate()
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
