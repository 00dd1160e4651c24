"""Time one controller step: AIPI-SMC on 6 channels (target <= 50 us median), and the
other controllers for comparison.

    python benchmarks/controller_step.py [--steps N] [--json OUT.json]

Each controller runs a short closed loop on a double-integrator stand-in (so its
internal states move as in flight); only the ``step`` call is timed.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from offboard.control import (
    AipiSmc,
    AipiSmcGains,
    Channels,
    ControlInput,
    PidController,
    PidGains,
)
from vehicle_mock.autopilot.cascade import CascadeGains, Px4CascadeController
from vehicle_mock.study.reference_controller import ReferenceController, TrueDisturbance

MASS_KG = 17.0
INERTIA = (1.5, 1.5, 3.0)
DT_S = 0.004


def time_controller(
    controller, channels: Channels, steps: int, closed_loop: bool = True
) -> dict[str, float]:
    n, p = channels.state_size, channels.count
    xi = np.zeros(n)
    xi_ref = np.zeros(n)
    xi_ref[0::2][:3] = [1.0, -1.0, 2.0]
    accel_ref = np.zeros(p)
    inertia = np.array(INERTIA)
    mass_per_channel = np.array([MASS_KG] * 3 + list(INERTIA))[:p]
    samples = np.empty(steps)
    for k in range(steps + 200):  # the first 200 warm up (JIT, caches)
        start = time.perf_counter()
        u = controller.step(ControlInput(DT_S, xi, xi_ref, accel_ref, MASS_KG, -0.02, inertia))
        elapsed = time.perf_counter() - start
        if k >= 200:
            samples[k - 200] = elapsed
        if not closed_loop:
            continue
        accel = u / mass_per_channel
        accel[2] -= 9.80665
        xi[1::2] += accel * DT_S
        xi[0::2] += xi[1::2] * DT_S
    micro = samples * 1e6
    return {
        "median_us": float(np.median(micro)),
        "p90_us": float(np.percentile(micro, 90)),
        "p99_us": float(np.percentile(micro, 99)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()

    reference = ReferenceController(channels=Channels.ALL)
    reference.set_true_disturbance(
        TrueDisturbance(np.zeros(3), np.zeros(3), MASS_KG, np.array(INERTIA))
    )
    # The printed random gain set does not stabilise the 6-channel stand-in (see
    # docs/control.md); it is timed with the state held.
    open_loop = {"aipi_smc_paper_6ch"}
    cases = {
        "aipi_smc_6ch": (
            AipiSmc(AipiSmcGains(inertia_diag_kgm2=INERTIA), Channels.ALL),
            Channels.ALL,
        ),
        "aipi_smc_paper_6ch": (
            AipiSmc(
                AipiSmcGains.paper_printed().model_copy(update={"inertia_diag_kgm2": INERTIA}),
                Channels.ALL,
            ),
            Channels.ALL,
        ),
        "aipi_smc_3ch": (AipiSmc(AipiSmcGains(), Channels.TRANSLATIONAL), Channels.TRANSLATIONAL),
        "pid_6ch": (PidController(PidGains(inertia_diag_kgm2=INERTIA), Channels.ALL), Channels.ALL),
        "px4_cascade_6ch": (
            Px4CascadeController(CascadeGains(), Channels.ALL, np.array([30.0, 30.0, 8.0])),
            Channels.ALL,
        ),
        "reference_6ch": (reference, Channels.ALL),
    }
    results = {}
    for name, (controller, channels) in cases.items():
        results[name] = time_controller(
            controller, channels, args.steps, closed_loop=name not in open_loop
        )
        figures = results[name]
        print(
            f"{name:20s} median {figures['median_us']:7.2f} us   p90 {figures['p90_us']:7.2f} us"
            f"   p99 {figures['p99_us']:7.2f} us"
        )
    headline = results["aipi_smc_6ch"]["median_us"]
    print(f"AIPI-SMC 6-channel step: {headline:.2f} us median (target <= 50 us)")
    if args.json is not None:
        payload = {"aipi_smc_step_us_median": headline, "controllers": results}
        args.json.write_text(json.dumps(payload, indent=2) + "\n")


if __name__ == "__main__":
    main()
