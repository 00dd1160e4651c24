"""The vehicle's links: one per MAVLink endpoint, with what is streamed on it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class Link:
    """One MAVLink endpoint of the vehicle and its per-link stream state."""

    endpoint: Any  # MavlinkEndpoint (or a test double with send/send_all/peers)
    mode: str = "normal"
    intervals_s: dict[int, float] = field(default_factory=dict)
    next_due_s: dict[int, float] = field(default_factory=dict)
    name: str = ""
    forward: bool = False  # route other systems' messages to the other forwarding links

    def send(self, message: Any, peer: Any = None) -> None:
        if peer is not None:
            self.endpoint.send(message, peer=peer)
        elif getattr(self.endpoint.spec, "listens", False):
            self.endpoint.send_all(message)
        else:
            self.endpoint.send(message)
