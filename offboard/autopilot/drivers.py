"""How each autopilot stack wants to be flown in attitude offboard.

* PX4: the SET_ATTITUDE_TARGET stream must already run (> 1 s) before
  ``DO_SET_MODE`` (p1 = custom mode enabled, p2 = main mode OFFBOARD) is accepted; thrust is
  0..1 collective. Stream loss beyond ``COM_OF_LOSS_T`` triggers
  ``COM_OBL_RC_ACT``.
* ArduPilot: telemetry only flows once requested (SET_MESSAGE_INTERVAL);
  GUIDED_NOGPS (20); ``thrust`` is a climb rate unless ``GUID_OPTIONS`` bit 3
  is set, so we refuse (or set the bit, if the profile allows); setpoints
  older than ``GUID_TIMEOUT`` make it level out.

Hand-back: Hold / Land / Return in the stack's own modes, then the stream
stops, so even an unheard mode command ends in the autopilot's own failsafe.
"""

from __future__ import annotations

import logging

from offboard.autopilot.checks import PreflightRefused, PrepareReport
from offboard.autopilot.companion_failsafe import CompanionLossPolicy, check_companion_failsafe
from offboard.autopilot.link import CommandResult, VehicleLink
from offboard.autopilot.telemetry import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4
from offboard.mavlink import MAVLINK_MSG_ID_FUEL_STATUS, mavlink_dialect
from offboard.mavlink.modes import (
    ArduCopterMode,
    Px4AutoSubMode,
    Px4MainMode,
    ardupilot_mode_name,
    px4_is_main_mode,
    px4_mode_name,
)
from offboard.wire import ARDUPILOT, PX4, StackTraits

logger = logging.getLogger(__name__)
mav = mavlink_dialect

# the stack's own mode for each hand-back action
PX4_HAND_BACK_SUB_MODES = {
    "hold": Px4AutoSubMode.LOITER,
    "land": Px4AutoSubMode.LAND,
    "return": Px4AutoSubMode.RTL,
}
ARDUPILOT_HAND_BACK_MODES = {
    "hold": ArduCopterMode.LOITER,
    "land": ArduCopterMode.LAND,
    "return": ArduCopterMode.RTL,
}
GUID_OPTIONS_THRUST_BIT = 8  # bit 3: SET_ATTITUDE_TARGET thrust is thrust, not climb rate


# Streams PX4's onboard link sends at 10-50 Hz that no part of the flight reads:
# HIGHRES_IMU, GLOBAL_POSITION_INT, ODOMETRY, ESC_INFO, ESC_STATUS, GPS_RAW_INT,
# ALTITUDE, SERVO_OUTPUT_RAW, VFR_HUD, POSITION_TARGET_LOCAL_NED
UNUSED_STREAMS = (105, 33, 331, 290, 291, 24, 141, 36, 74, 85)
# the tank level's stream (FUEL_STATUS or the tank battery): the estimate believes a
# sudden change (a dump, a leak) after ten readings that agree, one second at 10 Hz
TANK_STREAM_HZ = 10.0


class AutopilotDriver:
    name = "generic"
    autopilot_id = -1
    # answers to engage() that may turn into an acceptance if asked again: the stack
    # is not ready yet (or, booting, did not answer at all)
    transient_engage_refusals = frozenset(
        {CommandResult.TEMPORARILY_REJECTED, CommandResult.TIMEOUT}
    )

    # what the stack does with our attitude + thrust setpoints (offboard.wire)
    traits: StackTraits = ARDUPILOT

    def __init__(self, link: VehicleLink, telemetry_rate_hz: float) -> None:
        self.link = link
        self.telemetry_rate_hz = telemetry_rate_hz
        # True: the autopilot's own position controller flies our position targets
        self.position_targets = False

    async def request_streams(
        self, tank_source: str, stop_unused: bool = False, rc_channels: bool = False
    ) -> None:
        """The streams the flight reads, at its rates; with ``stop_unused`` the
        high-rate ones it never reads are stopped (interval -1); ``rc_channels`` for the
        pilot's engage switch."""
        rate = self.telemetry_rate_hz
        streams = [
            (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED, rate),
            (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, rate),
            (mav.MAVLINK_MSG_ID_ATTITUDE, 10.0),
            # the vehicle's health (offboard/app/vehicle_faults.py): seen within 0.5 s
            (mav.MAVLINK_MSG_ID_SYS_STATUS, 5.0),
            (mav.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 5.0),  # PX4
            (mav.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 5.0),  # ArduPilot
            # the take-off ground, the land detector, the thrust the autopilot flies
            (mav.MAVLINK_MSG_ID_HOME_POSITION, 1.0),
            (mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
            (mav.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10.0),
        ]
        if tank_source == "fuel_status":
            streams.append((MAVLINK_MSG_ID_FUEL_STATUS, TANK_STREAM_HZ))
        # the propulsion pack's charge state (and, with tank.source = "battery", the tank:
        # ArduPilot sends one monitor per BATTERY_STATUS, its monitors in turn, so with
        # the flight battery and the tank each comes at half the rate asked)
        battery_hz = 2.0 * TANK_STREAM_HZ if tank_source == "battery" else 2.0
        streams.append((mav.MAVLINK_MSG_ID_BATTERY_STATUS, battery_hz))
        if rc_channels:  # the pilot's engage switch
            streams.append((mav.MAVLINK_MSG_ID_RC_CHANNELS, 10.0))
        if stop_unused:
            streams += [(message_id, 0.0) for message_id in UNUSED_STREAMS]
        for message_id, hz in streams:
            result = await self.link.set_message_interval(message_id, hz)
            if not result.ok:
                logger.info("message interval for %d refused: %s", message_id, result.value)

    async def prepare(self, report: PrepareReport, check_failsafe_params: bool) -> None:
        raise NotImplementedError

    def is_engaged(self) -> bool:
        raise NotImplementedError

    async def engage(self) -> CommandResult:
        raise NotImplementedError

    async def arm(self, arm: bool = True) -> CommandResult:
        return await self.link.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    async def hand_back(self, action: str) -> CommandResult:
        raise NotImplementedError

    async def lift_off(self, height_m: float) -> CommandResult:
        """Armed on the ground with position targets: whatever the stack needs to leave
        the ground for them (PX4's position controller climbs to the first target)."""
        return CommandResult.ACCEPTED

    @property
    def takeoff_holds_targets(self) -> bool:
        """True when our position targets must wait while the stack's own take-off
        (started by :meth:`lift_off`) leaves the ground: a target would end it."""
        return False

    async def pump(self, on: bool, fraction: float) -> CommandResult:
        raise NotImplementedError

    def pump_flow_lpm(
        self, on: bool, ground_speed_mps: float, commanded_lpm: float, max_flow_lpm: float
    ) -> float:
        """The flow the pump delivers for our command (the tank model's input)."""
        return commanded_lpm if on else 0.0

    def mode_name(self) -> str:
        hb = self.link.heartbeat
        return "?" if hb is None else f"{hb.custom_mode:#x}"


class Px4Driver(AutopilotDriver):
    name = "px4"
    autopilot_id = MAV_AUTOPILOT_PX4
    traits = PX4

    def __init__(
        self,
        link: VehicleLink,
        telemetry_rate_hz: float,
        actuator_index: int = 1,
        actuator_range: str = "minus_one_to_one",
    ) -> None:
        super().__init__(link, telemetry_rate_hz)
        self.actuator_index = actuator_index
        self.actuator_range = actuator_range

    async def prepare(self, report: PrepareReport, check_failsafe_params: bool) -> None:
        if not check_failsafe_params:
            return
        # unreadable refuses: what PX4 does when this process stops would be unknown
        loss_t = await self.link.read_param("COM_OF_LOSS_T")
        if loss_t is None:
            report.add("COM_OF_LOSS_T", False, "not readable; offboard-loss timeout unknown")
        else:
            report.add("COM_OF_LOSS_T", 0.0 < loss_t <= 3.0, f"{loss_t:.2f} s (want 0..3 s)")
        action = await self.link.read_param("COM_OBL_RC_ACT")
        if action is None:
            report.add("COM_OBL_RC_ACT", False, "not readable; offboard-loss action unknown")
        else:
            # 6 Terminate and 7 Disarm drop a loaded sprayer out of the sky
            report.add("COM_OBL_RC_ACT", int(action) not in (6, 7), f"{int(action)} (6/7 refused)")

    def is_engaged(self) -> bool:
        hb = self.link.heartbeat
        return hb is not None and px4_is_main_mode(hb.custom_mode, Px4MainMode.OFFBOARD)

    async def engage(self) -> CommandResult:
        return await self.link.command(
            mav.MAV_CMD_DO_SET_MODE,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            Px4MainMode.OFFBOARD,
            0,
        )

    async def hand_back(self, action: str) -> CommandResult:
        return await self.link.command(
            mav.MAV_CMD_DO_SET_MODE,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            Px4MainMode.AUTO,
            PX4_HAND_BACK_SUB_MODES[action],
            retries=2,
        )

    async def pump(self, on: bool, fraction: float) -> CommandResult:
        # DO_SET_ACTUATOR: actuator set 1..6 in -1..1 (NaN leaves one unchanged),
        # param7 = index of the set; -1 is the off end of the output range
        values = [float("nan")] * 6
        if self.actuator_range == "zero_to_one":
            values[self.actuator_index - 1] = fraction if on else 0.0
        else:
            values[self.actuator_index - 1] = (2.0 * fraction - 1.0) if on else -1.0
        return await self.link.command(mav.MAV_CMD_DO_SET_ACTUATOR, *values, 0.0, retries=2)

    def mode_name(self) -> str:
        hb = self.link.heartbeat
        if hb is None:
            return "?"
        return px4_mode_name(hb.custom_mode)


class ArduPilotDriver(AutopilotDriver):
    name = "ardupilot"
    autopilot_id = MAV_AUTOPILOT_ARDUPILOTMEGA
    traits = ARDUPILOT
    # ArduCopter answers FAILED to a mode it cannot enter yet (not ready, EKF settling)
    transient_engage_refusals = frozenset(
        {CommandResult.TEMPORARILY_REJECTED, CommandResult.TIMEOUT, CommandResult.FAILED}
    )

    def __init__(
        self,
        link: VehicleLink,
        telemetry_rate_hz: float,
        guid_options_policy: str,
        companion_loss: CompanionLossPolicy | None = None,
    ) -> None:
        super().__init__(link, telemetry_rate_hz)
        self.guid_options_policy = guid_options_policy
        # None: the companion-loss failsafe is not checked (tests of other parts)
        self.companion_loss = companion_loss
        self.spray_params: dict[str, float] | None = None

    # position targets (the autopilot's own controller flies) need GUIDED, which
    # needs a position estimate; attitude + thrust needs none: GUIDED_NOGPS

    @property
    def guided_mode(self) -> int:
        return ArduCopterMode.GUIDED if self.position_targets else ArduCopterMode.GUIDED_NOGPS

    def pump_flow_lpm(
        self, on: bool, ground_speed_mps: float, commanded_lpm: float, max_flow_lpm: float
    ) -> float:
        """ArduPilot's sprayer: ``SPRAY_PUMP_RATE`` % per m/s of ground speed, at least
        ``SPRAY_PUMP_MIN`` %, nothing below ``SPRAY_SPEED_MIN`` cm/s."""
        if not on:
            return 0.0
        p = self.spray_params
        if p is None:
            return commanded_lpm
        if ground_speed_mps < p["SPRAY_SPEED_MIN"] / 100.0:
            return 0.0
        percent = min(100.0, max(p["SPRAY_PUMP_RATE"] * ground_speed_mps, p["SPRAY_PUMP_MIN"]))
        return percent / 100.0 * max_flow_lpm

    async def prepare(self, report: PrepareReport, check_failsafe_params: bool) -> None:
        options = await self.link.read_param("GUID_OPTIONS")
        if options is None:
            report.add("GUID_OPTIONS", False, "not readable: cannot know what thrust means")
            return
        bits = int(options)
        if bits & GUID_OPTIONS_THRUST_BIT:
            report.add("GUID_OPTIONS", True, f"{bits}: bit 3 set, thrust is thrust")
        elif self.guid_options_policy == "set_bit3":
            new = await self.link.set_param("GUID_OPTIONS", bits | GUID_OPTIONS_THRUST_BIT)
            ok = new is not None and int(new) & GUID_OPTIONS_THRUST_BIT
            report.add("GUID_OPTIONS", bool(ok), f"{bits} -> {new}: set bit 3 (profile allows)")
        else:
            report.add(
                "GUID_OPTIONS",
                False,
                f"{bits}: bit 3 clear, thrust would be read as climb rate; set GUID_OPTIONS "
                "bit 3 (add 8) or allow autopilot.guid_options_policy = 'set_bit3'",
            )
        spray = {}
        for name in ("SPRAY_ENABLE", "SPRAY_PUMP_RATE", "SPRAY_PUMP_MIN", "SPRAY_SPEED_MIN"):
            value = await self.link.read_param(name, retries=1)
            if value is not None:
                spray[name] = value
        if len(spray) == 4:
            self.spray_params = spray
            report.add(
                "SPRAY",
                bool(spray["SPRAY_ENABLE"]),
                f"enable {int(spray['SPRAY_ENABLE'])}, {spray['SPRAY_PUMP_RATE']:.0f} %/(m/s), "
                f"min {spray['SPRAY_PUMP_MIN']:.0f} %, from {spray['SPRAY_SPEED_MIN']:.0f} cm/s",
                fatal=False,
            )
        else:
            report.add("SPRAY", False, "SPRAY_* not readable; pump flow from the profile", False)
        if check_failsafe_params:
            timeout = await self.link.read_param("GUID_TIMEOUT")
            if timeout is None:
                report.add("GUID_TIMEOUT", False, "not readable; setpoint timeout unknown")
            else:
                report.add("GUID_TIMEOUT", 0.0 < timeout <= 5.0, f"{timeout:.2f} s (want 0..5 s)")
            if self.companion_loss is not None:
                await check_companion_failsafe(self.link, self.companion_loss, report)

    def is_engaged(self) -> bool:
        hb = self.link.heartbeat
        return hb is not None and hb.custom_mode == self.guided_mode

    async def engage(self) -> CommandResult:
        return await self.link.command(
            mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.guided_mode
        )

    async def hand_back(self, action: str) -> CommandResult:
        result = await self.link.command(
            mav.MAV_CMD_DO_SET_MODE,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            ARDUPILOT_HAND_BACK_MODES[action],
            retries=2,
        )
        if not result.ok and action == "hold":
            # LOITER needs a position estimate; ALT_HOLD does not
            result = await self.link.command(
                mav.MAV_CMD_DO_SET_MODE,
                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                ArduCopterMode.ALT_HOLD,
                retries=1,
            )
        return result

    @property
    def takeoff_holds_targets(self) -> bool:
        # every position target switches GUIDED out of its take-off sub-mode
        # (ModeGuided::set_destination -> pos_control_start), back to the landed
        # vehicle's ground handling: targets wait until the take-off has lifted it
        return self.position_targets

    async def lift_off(self, height_m: float) -> CommandResult:
        # GUIDED keeps a landed vehicle on the ground whatever the position target
        # (ModeGuided::pos_control_run: make_safe_ground_handling) until a take-off
        if not self.position_targets:
            return CommandResult.ACCEPTED
        return await self.link.command(
            mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, max(height_m, 0.5), retries=2
        )

    async def pump(self, on: bool, fraction: float) -> CommandResult:
        # the flow is ArduPilot's own (SPRAY_PUMP_RATE, scaled by ground speed)
        return await self.link.command(mav.MAV_CMD_DO_SPRAYER, 1.0 if on else 0.0, retries=2)

    def mode_name(self) -> str:
        hb = self.link.heartbeat
        if hb is None:
            return "?"
        return ardupilot_mode_name(hb.custom_mode)


def driver_for(
    link: VehicleLink,
    telemetry_rate_hz: float,
    guid_options_policy: str,
    px4_actuator_index: int = 1,
    px4_actuator_range: str = "minus_one_to_one",
    companion_loss: CompanionLossPolicy | None = None,
) -> AutopilotDriver:
    autopilot = link.autopilot
    if autopilot == MAV_AUTOPILOT_PX4:
        return Px4Driver(link, telemetry_rate_hz, px4_actuator_index, px4_actuator_range)
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilotDriver(link, telemetry_rate_hz, guid_options_policy, companion_loss)
    raise PreflightRefused(f"unsupported autopilot type {autopilot} (want 12 PX4 or 3 ArduPilot)")
