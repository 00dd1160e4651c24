"""The field and the study fly one tick: the field's Flight on the mock in lockstep and a
FlightTick built the way the study's setpoint loop builds it, handed the same inputs,
give the same commands tick by tick."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.app.controllers import build_flight_tick, controller_for
from offboard.app.flight import Flight, FlightOptions, Outcome
from offboard.app.supervisor import Do
from offboard.app.tick import FlightTick, TickInput, TickOutput
from offboard.wire import stack_traits
from tests.offboard.mock_harness import SHORT_PASS, running_mock, sim_profile

pytestmark = pytest.mark.slow  # flies a vehicle: not in the quick tier


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
async def test_the_field_and_the_study_send_the_same_commands(personality, tmp_path, monkeypatch):
    profile = sim_profile(personality, mission={"kind": "spray_pass", "spray_pass": SHORT_PASS})
    ticks: list[tuple[TickInput, TickOutput]] = []
    update = FlightTick.update

    def recording_update(self: FlightTick, inp: TickInput) -> TickOutput:
        out = update(self, inp)
        ticks.append((inp, out))
        return out

    monkeypatch.setattr(FlightTick, "update", recording_update)
    options = FlightOptions(
        clock="vehicle", record_dir=tmp_path / "records", console=False,
        install_signal_handlers=False,
    )  # fmt: skip
    async with running_mock(personality, tmp_path, liquid_l=0.5) as (_vehicle, _runner, url):
        options.connect_url = url
        flight = Flight(profile, options)
        result = await flight.run()
    monkeypatch.undo()
    driver, tank = flight.driver, profile.tank
    assert driver is not None
    assert result.outcome is Outcome.COMPLETED, result.reason
    flown = [out.do for _, out in ticks]
    assert Do.TAKE_OFF in flown and Do.FLY in flown and Do.TOUCHDOWN in flown

    # the study's way: the tick from the profile and the stack, nothing of the link; the
    # stack's pump (ArduPilot's sprayer scales with speed) is an input both share
    replay = build_flight_tick(
        profile, controller_for(profile, profile.control.controller), stack_traits(personality),
        vehicle_clock=True,
        pump_flow_lpm=lambda on, speed: driver.pump_flow_lpm(
            on, speed, tank.pump_flow_lpm, tank.pump_max_flow_lpm
        ),
    )  # fmt: skip
    compared = 0
    for inp, field in ticks:
        study = replay.update(inp)
        assert study.do is field.do, (inp.snapshot.now, study.decision, field.decision)
        assert (study.target is None) == (field.target is None)
        if field.target is not None and study.target is not None:
            np.testing.assert_allclose(
                study.target.q_frd_to_ned, field.target.q_frd_to_ned, rtol=0, atol=1e-12
            )
            assert study.target.thrust == pytest.approx(field.target.thrust, abs=1e-12)
            assert study.target.type_mask == field.target.type_mask
            compared += 1
        assert study.pump_on == field.pump_on
    assert compared > 500
