"""The MQTT tank-level payload (pure parsing).

One JSON object per message, UTF-8::

    {"liquid_volume_l": 8.2, "t": 1765620000.25}

``liquid_volume_l`` (required, number): litres of liquid in the tank.
``t`` (optional, number): the sensor's timestamp in seconds (any epoch; used
only to order readings and drop repeats). Other keys are ignored, so a sensor
may add its own (``"temperature_c"``, ``"raw"``...). Both key names are
configurable in the profile (``[tank.mqtt] volume_key / time_key``).

Hostile or broken input is bounded before it is parsed: at most
``MAX_PAYLOAD_BYTES``, nesting at most ``MAX_NESTING`` deep, numbers at most
``MAX_NUMBER_CHARS`` characters, no NaN / Infinity literals. Every failure is a
:class:`PayloadError`; nothing else escapes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass


class PayloadError(ValueError):
    """A tank message that cannot be read; the message says why."""


@dataclass(frozen=True)
class TankPayload:
    liquid_volume_l: float
    sensor_time_s: float | None


MAX_PAYLOAD_BYTES = 4096
MAX_NESTING = 8
MAX_NUMBER_CHARS = 32
# seconds on any epoch a sensor plausibly uses (Unix time until the year 5000, or uptime)
MAX_SENSOR_TIME_S = 1e11


def _number(text: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise PayloadError(f"number of {len(text)} characters")
    value = float(text)
    if not math.isfinite(value):
        raise PayloadError(f"number out of range: {text}")
    return value


def _no_constant(text: str) -> float:
    raise PayloadError(f"{text} is not a number")


def _nesting(raw: bytes) -> int:
    """The deepest bracket nesting outside strings (before any parser recurses)."""
    depth = deepest = 0
    in_string = escaped = False
    for byte in raw:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > MAX_NESTING:
                    return deepest
        elif byte in (0x5D, 0x7D):
            depth -= 1
    return deepest


def parse_tank_payload(
    raw: bytes | bytearray | str, volume_key: str = "liquid_volume_l", time_key: str = "t"
) -> TankPayload:
    if isinstance(raw, str):
        raw = raw.encode("utf-8", "surrogatepass")
    elif not isinstance(raw, bytes | bytearray):
        raise PayloadError(f"payload of type {type(raw).__name__}")
    if len(raw) > MAX_PAYLOAD_BYTES:
        raise PayloadError(f"{len(raw)} bytes (limit {MAX_PAYLOAD_BYTES})")
    if _nesting(bytes(raw)) > MAX_NESTING:
        raise PayloadError(f"nested deeper than {MAX_NESTING}")
    try:
        text = bytes(raw).decode("utf-8")
        data = json.loads(text, parse_int=_number, parse_float=_number, parse_constant=_no_constant)
    except PayloadError:
        raise
    except (ValueError, RecursionError, UnicodeError) as exc:  # JSONDecodeError is a ValueError
        raise PayloadError(f"not JSON: {str(exc)[:80]}") from None
    if not isinstance(data, dict):
        raise PayloadError("expected a JSON object")
    if volume_key not in data:
        raise PayloadError(f"missing {volume_key!r}")
    volume = data[volume_key]
    if isinstance(volume, bool) or not isinstance(volume, int | float):
        raise PayloadError(f"{volume_key!r} must be a number, got {_short(volume)}")
    stamp = data.get(time_key)
    if stamp is not None:
        if isinstance(stamp, bool) or not isinstance(stamp, int | float):
            raise PayloadError(f"{time_key!r} must be a number, got {_short(stamp)}")
        if not 0.0 <= float(stamp) <= MAX_SENSOR_TIME_S:
            raise PayloadError(f"{time_key!r} = {float(stamp):.3g} s is not a plausible time")
    # a negative or over-capacity volume is passed on: the estimator flags it out of range
    return TankPayload(float(volume), None if stamp is None else float(stamp))


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def format_tank_payload(liquid_volume_l: float, sensor_time_s: float | None = None) -> bytes:
    data: dict[str, float] = {"liquid_volume_l": round(float(liquid_volume_l), 4)}
    if sensor_time_s is not None:
        data["t"] = round(float(sensor_time_s), 3)
    return json.dumps(data).encode()
