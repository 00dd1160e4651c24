"""Suite-wide set-up: under pytest-xdist, each worker gets a network of its own.

Real PX4 / ArduPilot SITL bind 0.0.0.0 and the closed-loop tests use the field's fixed
ports (14550, 14540, 5760...), so two workers sharing one loopback would hear each
other's vehicles. As root, each worker moves itself into a fresh network namespace
with only ``lo`` before any test opens a socket; the firmware tier's isolation check
then holds per worker. Without the privilege the worker keeps the shared network and
``scripts/test`` does not start workers at all.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import subprocess

import pytest

CLONE_NEWNET = 0x40000000


def _enter_private_network() -> str | None:
    """Move this process into a new network namespace with loopback up; why not, or None."""
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.unshare(CLONE_NEWNET) != 0:
        return f"unshare(CLONE_NEWNET) failed: {os.strerror(ctypes.get_errno())}"
    bring_up = subprocess.run(["ip", "link", "set", "lo", "up"], capture_output=True, text=True)
    if bring_up.returncode != 0:
        return f"ip link set lo up failed: {bring_up.stderr.strip()}"
    return None


def pytest_configure(config: pytest.Config) -> None:
    worker = os.environ.get("PYTEST_XDIST_WORKER")
    if worker is None or os.geteuid() != 0:
        return
    problem = _enter_private_network()
    if problem is not None:
        raise pytest.UsageError(f"worker {worker}: cannot get a private network: {problem}")
