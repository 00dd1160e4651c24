"""The resumable results table: one CSV row per finished run, appended as it finishes.

A row is keyed by ``(controller, cell, seed, code_version, gains_hash)``; a rerun
skips every key already in the table. A table cut short (a process killed in the
middle of a write) is read up to its last whole row and rewritten clean before
anything is appended, so it is completed, never duplicated.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

KEY_COLUMNS = ("controller", "cell", "seed", "code_version", "gains_hash")
RowKey = tuple[str, str, int, str, str]


def row_key(row: Mapping[str, Any]) -> RowKey:
    return (
        str(row["controller"]),
        str(row["cell"]),
        int(row["seed"]),
        str(row["code_version"]),
        str(row["gains_hash"]),
    )


def _parse(value: str) -> Any:
    if value in ("True", "False"):
        return value == "True"
    try:
        number = float(value)
    except ValueError:
        return value
    if value.lstrip("-").isdigit():
        return int(value)
    return number


class ResultsTable:
    """CSV at ``path``; ``columns`` fixed by the first row written."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.columns: list[str] | None = None
        self.rows: list[dict[str, Any]] = []
        self._keys: set[RowKey] = set()
        self._load()

    def _load(self) -> None:
        if not self.path.is_file() or self.path.stat().st_size == 0:
            return
        text = self.path.read_text()
        lines = text.splitlines(keepends=True)
        if lines and not lines[-1].endswith("\n"):
            lines = lines[:-1]  # a write cut short: the torn last line goes
        reader = csv.reader(io.StringIO("".join(lines)))
        header = next(reader, None)
        if header is None:
            self.path.unlink()
            return
        self.columns = header
        clean = True
        for record in reader:
            if len(record) != len(header):
                clean = False
                continue
            row = {name: _parse(value) for name, value in zip(header, record, strict=True)}
            key = row_key(row)
            if key in self._keys:
                clean = False
                continue
            self._keys.add(key)
            self.rows.append(row)
        if not clean or "".join(lines) != text:
            self._rewrite()

    def _rewrite(self) -> None:
        assert self.columns is not None
        tmp = self.path.with_suffix(self.path.suffix + ".tmp")
        with tmp.open("w", newline="") as handle:
            writer = csv.DictWriter(handle, self.columns)
            writer.writeheader()
            writer.writerows(self.rows)
        os.replace(tmp, self.path)

    def __contains__(self, key: object) -> bool:
        return key in self._keys

    def __len__(self) -> int:
        return len(self.rows)

    def append(self, row: Mapping[str, Any]) -> bool:
        """Append one finished run (flushed to disk at once); False if already there."""
        key = row_key(row)
        if key in self._keys:
            return False
        new_file = self.columns is None
        if self.columns is None:
            self.columns = list(row)
        elif list(row) != self.columns:
            raise ValueError(f"row columns {list(row)} differ from the table's {self.columns}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a", newline="") as handle:
            writer = csv.DictWriter(handle, self.columns)
            if new_file:
                writer.writeheader()
            writer.writerow({k: _format(v) for k, v in row.items()})
            handle.flush()
        stored = dict(row)
        self.rows.append(stored)
        self._keys.add(key)
        return True

    def select(self, keys: Iterable[RowKey]) -> list[dict[str, Any]]:
        wanted = set(keys)
        return [row for row in self.rows if row_key(row) in wanted]


def _format(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value
