"""What the pilot and the ground station see of the companion: STATUSTEXT and
NAMED_VALUE_FLOAT, as real companion computers send them.

STATUSTEXT on engage, each flight phase, every failsafe and hand-back;
NAMED_VALUE_FLOAT a few times a second with the mass estimate, the tank level,
the tracking error and the controller's saturation. They go to the autopilot
(PX4 forwards them with ``mavlink start -f``, ArduPilot routes them to its other
links, so MAVProxy / QGroundControl on the autopilot's GCS port show them) and,
if the profile names one, straight to a ground-station link.

The message building (:func:`statustext_messages`, :func:`named_values`) and the
rate limit (:class:`GroundStationReporter`) are pure; sending is the caller's
``send`` callables.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

logger = logging.getLogger(__name__)

STATUSTEXT_CHARS = 50  # one STATUSTEXT carries 50 characters; longer texts are chunked
MAX_CHUNKS = 4  # the rest of a very long text is dropped ("..." marks it)
PREFIX = "offboard: "

# event kinds of the flight record that the pilot hears about, and how loudly
EVENT_SEVERITY = {
    "engaged": mav.MAV_SEVERITY_NOTICE,
    "pilot": mav.MAV_SEVERITY_NOTICE,  # waiting for the pilot's engage; engage; abort
    "phase": mav.MAV_SEVERITY_INFO,
    "failsafe": mav.MAV_SEVERITY_CRITICAL,
    "hand_back": mav.MAV_SEVERITY_WARNING,
    "hand_back_retry": mav.MAV_SEVERITY_WARNING,
    "link_quality": mav.MAV_SEVERITY_WARNING,
    "finding": mav.MAV_SEVERITY_WARNING,  # a pre-flight check that did not pass
    "refused": mav.MAV_SEVERITY_CRITICAL,  # the flight will not start
    "watchdog": mav.MAV_SEVERITY_CRITICAL,
    "tank_fault": mav.MAV_SEVERITY_WARNING,
    "position_reset": mav.MAV_SEVERITY_WARNING,  # an estimator reset, re-anchored
    "completed": mav.MAV_SEVERITY_NOTICE,
    "touchdown": mav.MAV_SEVERITY_INFO,
    "disarmed": mav.MAV_SEVERITY_INFO,
}

# NAMED_VALUE_FLOAT names (at most 10 characters on the wire)
VALUE_NAMES = ("OB_MASS", "OB_TANK", "OB_ERR", "OB_SAT")

Send = Callable[[Any], object]


def statustext_messages(severity: int, text: str, text_id: int) -> list[Any]:
    """One STATUSTEXT, or up to ``MAX_CHUNKS`` chunks sharing ``text_id`` (MAVLink 2)."""
    body = (PREFIX + " ".join(text.split())).encode("ascii", "replace")
    if len(body) <= STATUSTEXT_CHARS:
        return [mav.MAVLink_statustext_message(severity, body, 0, 0)]
    room = STATUSTEXT_CHARS * MAX_CHUNKS
    if len(body) > room:
        body = body[: room - 3] + b"..."
    chunks = [body[i : i + STATUSTEXT_CHARS] for i in range(0, len(body), STATUSTEXT_CHARS)]
    ident = text_id % 65535 + 1  # 0 means "not chunked"
    return [
        mav.MAVLink_statustext_message(severity, chunk, ident, seq)
        for seq, chunk in enumerate(chunks)
    ]


def named_values(
    time_boot_ms: int,
    mass_kg: float,
    tank_l: float,
    tracking_error_m: float,
    saturated: float,
) -> list[Any]:
    """The companion's live values; non-finite ones are not sent."""
    values = (mass_kg, tank_l, tracking_error_m, saturated)
    stamp = max(0, int(time_boot_ms)) & 0xFFFFFFFF
    return [
        mav.MAVLink_named_value_float_message(stamp, name.encode(), float(value))
        for name, value in zip(VALUE_NAMES, values, strict=True)
        if math.isfinite(value)
    ]


class GroundStationReporter:
    """Turns flight events and tick values into messages for the ``senders``."""

    def __init__(self, senders: Iterable[Send], values_rate_hz: float = 4.0) -> None:
        self.senders = list(senders)
        self.values_period_s = 1.0 / values_rate_hz if values_rate_hz > 0 else math.inf
        self._last_values_s = -math.inf
        self._text_id = 0
        self._phase: str | None = None
        self.sent_texts: list[str] = []
        self.send_failures = 0

    def _send(self, messages: list[Any]) -> None:
        # what the pilot hears is a courtesy: it never costs a hand-back or a tick
        for send in self.senders:
            for msg in messages:
                try:
                    send(msg)
                except Exception:
                    self.send_failures += 1
                    logger.debug("ground-station message not sent", exc_info=True)

    def text(self, severity: int, text: str) -> None:
        self._text_id += 1
        self.sent_texts.append(text)
        self._send(statustext_messages(severity, text, self._text_id))

    def event(self, kind: str, text: str) -> None:
        """A flight-record event: the pilot hears the ones in ``EVENT_SEVERITY``."""
        severity = EVENT_SEVERITY.get(kind)
        if severity is not None:
            self.text(severity, f"{kind}: {text}" if kind != "phase" else text)

    def phase(self, phase: str) -> None:
        """Announce a flight phase once, when it starts."""
        if phase != self._phase:
            self._phase = phase
            self.event("phase", f"phase {phase}")

    def values_due(self, now_s: float) -> bool:
        return now_s - self._last_values_s >= self.values_period_s

    def values(
        self,
        now_s: float,
        time_boot_ms: int,
        mass_kg: float,
        tank_l: float,
        tracking_error_m: float,
        saturated: float,
    ) -> bool:
        """Send the live values if their period has passed; True if sent."""
        if not self.values_due(now_s):
            return False
        self._last_values_s = now_s
        self._send(named_values(time_boot_ms, mass_kg, tank_l, tracking_error_m, saturated))
        return True
