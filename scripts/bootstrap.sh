#!/usr/bin/env bash
# Make ./.venv hold everything the project needs. Sourced by scripts/fly and
# scripts/test; safe to run again (it reinstalls only when pyproject.toml changed).
set -euo pipefail
repo_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$repo_root/.venv"
python_bin="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    echo "bootstrap: creating virtual environment in .venv" >&2
    "$python_bin" -m venv "$venv"
fi

stamp="$venv/.sprayer-installed"
wanted="$(sha256sum "$repo_root/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$wanted" ]; then
    echo "bootstrap: installing sprayer-offboard and its test dependencies" >&2
    log="$venv/pip-install.log"
    pip_install() {
        if ! "$venv/bin/python" -m pip install --disable-pip-version-check "$@" >>"$log" 2>&1; then
            echo "bootstrap: pip install $* failed; its output:" >&2
            tail -n 40 "$log" >&2
            exit 1
        fi
    }
    : >"$log"
    pip_install --upgrade pip
    pip_install -e "$repo_root[test]"
    # MAVProxy's own requirements pull ~1.5 GB of GUI extras; text mode needs
    # only pymavlink and pyserial, which the project already installs.
    pip_install --no-deps "MAVProxy==1.8.75"
    echo "$wanted" > "$stamp"
fi

# The tank-level tests talk to a real MQTT broker; the tests start it themselves.
if ! command -v mosquitto >/dev/null 2>&1 && [ ! -x /usr/sbin/mosquitto ]; then
    if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
        echo "bootstrap: installing the mosquitto MQTT broker" >&2
        apt-get update -qq >/dev/null
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends mosquitto >/dev/null
        # the package starts a system broker on 1883; the tests run their own
        (service mosquitto stop || systemctl stop mosquitto || true) >/dev/null 2>&1
    else
        echo "bootstrap: mosquitto is not installed and cannot be installed here (need root + apt)" >&2
    fi
fi

# The plant and the control laws are JIT-compiled: fill numba's cache now (seconds
# on a fresh clone, well under one when warm) so that no flight starts by compiling.
# (SPRAYER_SKIP_KERNEL_CACHE=1 skips it, to see what a cold cache does to a flight.)
if [ -z "${SPRAYER_SKIP_KERNEL_CACHE:-}" ]; then
    # imported, not run with -m: vehicle_mock.autopilot imports its kernels itself, and
    # runpy warns when a module it is about to run as __main__ is already loaded
    "$venv/bin/python" - >&2 <<'PY'
from offboard.control import kernels as control
from vehicle_mock.autopilot import cascade_kernels as autopilot
from vehicle_mock.plant import kernels as plant
from vehicle_mock.study import rate_kernels as study

print(f"vehicle-mock: plant kernels compiled in {plant.compile_kernels():.1f} s")
print(f"vehicle-mock: autopilot kernels compiled in {autopilot.compile_kernels():.1f} s")
print(f"vehicle-mock: study rate-tick kernel compiled in {study.compile_kernels():.1f} s")
print(f"offboard: control kernels compiled in {control.compile_kernels():.1f} s")
PY
fi
