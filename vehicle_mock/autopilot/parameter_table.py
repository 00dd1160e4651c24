"""The autopilot's parameter table: typed values, ranges, persistence, wire values.

The wire encoding (PX4 bytewise, ArduPilot C cast) is the shared codec of
:mod:`offboard.mavlink.params`; the table picks the one of its stack.

A :class:`ParameterStore` holds typed values, enforces ranges, and persists
changed values to a JSON file between runs (SITL keeps its parameters in
``eeprom.bin`` the same way).
"""

from __future__ import annotations

import builtins
import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from offboard.mavlink import mavlink_dialect as mavlink
from offboard.mavlink.params import (
    INTEGER_PARAM_TYPES,
    ParamEncoding,
    decode_param_value,
    encode_param_value,
    integer_range,
)

__all__ = [
    "INT8",
    "INT16",
    "INT32",
    "REAL32",
    "ParamEncoding",
    "ParamError",
    "ParamSpec",
    "ParameterStore",
    "decode_param_value",
    "encode_param_value",
]

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT8 = mavlink.MAV_PARAM_TYPE_INT8


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: MAVLink name (<= 16 chars), type, default, allowed range."""

    name: str
    param_type: int
    default: float
    minimum: float = -math.inf
    maximum: float = math.inf
    description: str = ""

    def __post_init__(self) -> None:
        if not 0 < len(self.name) <= 16:
            raise ValueError(f"parameter name {self.name!r} must be 1..16 characters")

    @property
    def is_integer(self) -> bool:
        return self.param_type in INTEGER_PARAM_TYPES


class ParamError(ValueError):
    pass


class ParameterStore:
    """Typed parameter values with range checks and optional JSON persistence."""

    def __init__(
        self,
        specs: Iterable[ParamSpec],
        encoding: ParamEncoding,
        path: str | Path | None = None,
        overrides: dict[str, float] | None = None,
    ) -> None:
        self.specs: dict[str, ParamSpec] = {}
        for spec in specs:
            if spec.name in self.specs:
                raise ValueError(f"duplicate parameter {spec.name}")
            self.specs[spec.name] = spec
        self.names = sorted(self.specs)  # index order on the wire
        self.encoding = encoding
        self.path = Path(path) if path is not None else None
        self._values = {name: float(spec.default) for name, spec in self.specs.items()}
        self._listeners: list[Callable[[str, float], None]] = []
        for name, value in (overrides or {}).items():
            self.set(name, value, persist=False)
        self.load_errors: list[str] = []
        if self.path is not None and self.path.is_file():
            self._load()

    def __contains__(self, name: str) -> bool:
        return name in self.specs

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str, default: float | None = None) -> float | None:
        return self._values.get(name, default)

    def int(self, name: str) -> int:
        return int(self._values[name])

    def index_of(self, name: str) -> builtins.int:
        return self.names.index(name)

    def add_listener(self, listener: Callable[[str, float], None]) -> None:
        """``listener(name, value)`` after every successful set."""
        self._listeners.append(listener)

    def set(self, name: str, value: float, persist: bool = True) -> float:
        """Set a value (rounded for integer types); raises ParamError if unknown/out of range."""
        spec = self.specs.get(name)
        if spec is None:
            raise ParamError(f"unknown parameter {name}")
        value = float(value)
        if not math.isfinite(value):
            raise ParamError(f"{name}: value must be finite")
        if spec.is_integer:
            low, high = integer_range(spec.param_type)
            value = float(round(value))
            if not low <= value <= high:
                raise ParamError(f"{name}: {value} does not fit its integer type")
        if not spec.minimum <= value <= spec.maximum:
            raise ParamError(f"{name}: {value} outside [{spec.minimum}, {spec.maximum}]")
        self._values[name] = value
        if persist:
            self.save()
        for listener in self._listeners:
            listener(name, value)
        return value

    def wire_value(self, name: str) -> float:
        spec = self.specs[name]
        return encode_param_value(self._values[name], spec.param_type, self.encoding)

    def value_from_wire(self, name: str, wire_value: float, param_type: builtins.int) -> float:
        spec = self.specs[name]
        # The sender's declared type decides how it packed the float; fall back to ours.
        declared = param_type if param_type in INTEGER_PARAM_TYPES or param_type == REAL32 else None
        return decode_param_value(wire_value, declared or spec.param_type, self.encoding)

    def changed(self) -> dict[str, float]:
        return {
            name: value
            for name, value in self._values.items()
            if value != float(self.specs[name].default)
        }

    def save(self) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        tmp.write_text(json.dumps(dict(sorted(self._values.items())), indent=1))
        tmp.replace(self.path)

    def _load(self) -> None:
        assert self.path is not None
        try:
            stored = json.loads(self.path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            self.load_errors.append(f"{self.path}: unreadable parameter file ({exc})")
            return
        if not isinstance(stored, dict):
            self.load_errors.append(f"{self.path}: not a JSON object")
            return
        for name, value in stored.items():
            try:
                self.set(name, value, persist=False)
            except (ParamError, TypeError, ValueError) as exc:
                # a parameter from an older build or a bad value: keep the default
                self.load_errors.append(str(exc))
