"""A minimal TOML writer for gain files (tomllib only reads): tables of numbers,
booleans, strings and (nested) lists of numbers."""

from __future__ import annotations

import math
import re
from typing import Any


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"TOML cannot hold {value!r}")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if hasattr(value, "value") and isinstance(value.value, (str, int)):  # enums
        return _value(value.value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if hasattr(value, "tolist"):
        return _value(value.tolist())
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(key: str) -> str:
    """A bare key when TOML allows one, else a quoted key."""
    return key if _BARE.fullmatch(key) else _value(str(key))


def dumps(data: dict[str, Any], header: str = "") -> str:
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    plain = {k: v for k, v in data.items() if not isinstance(v, dict) and v is not None}
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    lines += [f"{_key(key)} = {_value(value)}" for key, value in plain.items()]

    def emit(prefix: str, table: dict[str, Any]) -> None:
        lines.append("")
        lines.append(f"[{prefix}]")
        subtables = {}
        for key, value in table.items():
            if value is None:
                continue
            if isinstance(value, dict):
                subtables[key] = value
            else:
                lines.append(f"{_key(key)} = {_value(value)}")
        for key, value in subtables.items():
            emit(f"{prefix}.{_key(key)}", value)

    for key, table in tables.items():
        emit(_key(key), table)
    return "\n".join(lines) + "\n"
