"""A remote heard on a link: its address, its own parser, and how to write to it.

Every peer has its own parser, so bytes from two senders never mix.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

Writer = Callable[[bytes], None]


class Peer:
    __slots__ = ("key", "last_heard_s", "last_seq", "parser", "write")

    def __init__(self, key: Any, parser: Any, write: Writer) -> None:
        self.key = key
        self.parser = parser
        self.write = write
        self.last_heard_s = 0.0
        # (system, component) -> last sequence number: the loss estimate of the link
        self.last_seq: dict[tuple[int, int], int] = {}

    def frames_lost_before(self, message: Any) -> int:
        """Frames missing from this sender's sequence numbers just before ``message``."""
        source = (message.get_srcSystem(), message.get_srcComponent())
        return self.frames_lost_before_seq(source, int(message.get_seq()))

    def frames_lost_before_seq(self, source: tuple[int, int], seq: int) -> int:
        """The same for a frame known only by its header (source system and component,
        sequence number)."""
        last = self.last_seq.get(source)
        self.last_seq[source] = seq
        if last is None:
            return 0
        gap = (seq - last - 1) % 256
        # a large "gap" is a reordered or duplicated frame, not 200 lost ones
        return gap if gap < 128 else 0
