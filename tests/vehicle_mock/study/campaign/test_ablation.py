"""The campaign's ablation flies AIPI-SMC's own gains with its parts switched off."""

from __future__ import annotations

from pathlib import Path

import pytest

from vehicle_mock.study.campaign.run import ABLATIONS, RunConfig, _control_step

REPO = Path(__file__).resolve().parents[4]


@pytest.mark.parametrize("gains_dir", [None, REPO / "configs" / "gains" / "sprayer-30kg"])
def test_each_ablation_switches_off_its_parts_and_keeps_the_other_gains(gains_dir):
    config = RunConfig(gains_dir=gains_dir)
    whole = _control_step("aipi_smc", config).controller.gains
    assert whole.use_nn and whole.use_switching and whole.adaptive_pi
    switches = set(next(iter(ABLATIONS.values())))
    for name, wanted in ABLATIONS.items():
        gains = _control_step(name, config).controller.gains
        assert {key: getattr(gains, key) for key in switches} == wanted
        others = {k: v for k, v in gains.model_dump().items() if k not in switches}
        assert others == {k: v for k, v in whole.model_dump().items() if k not in switches}
    # cumulative: each variant adds a part to the one before
    parts = [sum(flags.values()) for flags in ABLATIONS.values()]
    assert parts == sorted(parts) and len(set(parts)) == len(parts)
