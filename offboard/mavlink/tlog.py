"""Telemetry logs in the ``.tlog`` format MAVProxy and QGroundControl write.

Each record is an 8-byte big-endian timestamp (microseconds since the Unix
epoch) followed by one raw MAVLink frame. pymavlink's ``mavutil.mavlink_connection``
and MAVExplorer read these files.
"""

from __future__ import annotations

import contextlib
import logging
import queue
import struct
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from offboard.mavlink.dialect import new_mavlink

_TIMESTAMP = struct.Struct(">Q")
# the writer thread gathers this long's frames into one write: woken per frame (a few
# hundred a second) its wake-ups and writes cost more CPU than the flight's tick
BATCH_S = 0.05
logger = logging.getLogger(__name__)


class TlogWriter:
    """Append raw frames with a timestamp; one writer may be shared by several endpoints.

    ``write`` never blocks and never raises: frames go into a bounded queue that a
    thread writes out, so a slow or full disk never delays a frame on the wire. A
    write error stops the log (``stopped_reason``); a full queue drops frames
    (``dropped``).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        opener: Callable[[Path, str], IO[bytes]] | None = None,
        queue_size: int = 65536,
    ) -> None:
        self.path = Path(path)
        self.records = 0
        self.dropped = 0
        self.stopped_reason: str | None = None
        self._closed = False
        self._queue: queue.Queue[bytes | None] = queue.Queue(queue_size)
        self._file: IO[bytes] | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = (opener or _open_append)(self.path, "ab")
        except OSError as exc:
            self._stop(f"cannot open {self.path.name}: {exc}")
        self._flushed = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tlog-writer", daemon=True)
        self._thread.start()

    def write(self, frame: bytes | bytearray, timestamp_us: int | None = None) -> None:
        if self._closed or self.stopped_reason is not None:
            return
        if timestamp_us is None:
            timestamp_us = time.time_ns() // 1000
        try:
            self._queue.put_nowait(_TIMESTAMP.pack(timestamp_us) + bytes(frame))
            self.records += 1
        except queue.Full:
            self.dropped += 1

    def _stop(self, reason: str) -> None:
        if self.stopped_reason is None:
            self.stopped_reason = reason
            logger.error("tlog stopped: %s", reason)
        if self._file is not None:
            with contextlib.suppress(OSError, ValueError):
                self._file.close()
            self._file = None

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            chunks = []
            done = item is None
            if item is not None:
                chunks.append(item)
                time.sleep(BATCH_S)  # let the batch gather
            while not done and len(chunks) < 16384:
                try:
                    more = self._queue.get_nowait()
                except queue.Empty:
                    break
                if more is None:
                    done = True
                else:
                    chunks.append(more)
            if chunks and self._file is not None:
                try:
                    self._file.write(b"".join(chunks))
                    self._file.flush()
                except (OSError, ValueError) as exc:
                    self.dropped += len(chunks)
                    self._stop(f"writing {self.path.name}: {exc}")
            if self._queue.empty():
                self._flushed.set()
            if done:
                return

    def flush(self, timeout_s: float = 2.0) -> None:
        """Wait (up to ``timeout_s``) until what was written so far is on disk."""
        if self._closed or not self._thread.is_alive():
            return
        self._flushed.clear()
        if self._queue.empty():
            return
        self._flushed.wait(timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(queue.Full):
            self._queue.put(None, timeout=timeout_s)
        self._thread.join(timeout_s)
        if self._file is not None:
            with contextlib.suppress(OSError, ValueError):
                self._file.close()
            self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _open_append(path: Path, mode: str) -> IO[bytes]:
    return path.open(mode)


def read_tlog(path: str | Path) -> Iterator[tuple[int, Any]]:
    """Yield ``(timestamp_us, message)`` for every decodable frame of a ``.tlog``."""
    data = Path(path).read_bytes()
    parser = new_mavlink()
    offset = 0
    while offset + _TIMESTAMP.size + 3 <= len(data):
        (timestamp_us,) = _TIMESTAMP.unpack_from(data, offset)
        offset += _TIMESTAMP.size
        magic, payload_len, incompat = data[offset], data[offset + 1], data[offset + 2]
        if magic == 0xFD:
            frame_len = 10 + payload_len + 2 + (13 if incompat & 0x01 else 0)
        elif magic == 0xFE:
            frame_len = 6 + payload_len + 2
        else:
            return  # not a tlog record boundary: stop rather than guess
        frame = data[offset : offset + frame_len]
        offset += frame_len
        for message in parser.parse_buffer(frame) or []:
            if message.get_type() not in ("BAD_DATA", "UNKNOWN"):
                yield timestamp_us, message
