"""Connection URLs in both the pymavlink and the MAVSDK spelling.

=============================  ==========================================
``udp:HOST:PORT``              listen (pymavlink: ``udp:`` means ``udpin:``)
``udpin:HOST:PORT``            listen; replies go to the peers heard
``udpout:HOST:PORT``           send to HOST:PORT (from an ephemeral port)
``tcp:HOST:PORT``              connect (pymavlink: ``tcp:`` is a client)
``tcpin:HOST:PORT``            accept TCP clients
``udpin://HOST:PORT``          MAVSDK: listen (HOST must be given, 0.0.0.0)
``udp://HOST:PORT``            MAVSDK's deprecated spelling of ``udpin://``
``udpout://HOST:PORT``         MAVSDK: send to HOST:PORT
``tcpin://HOST:PORT``          MAVSDK: accept TCP clients
``tcpout://HOST:PORT``         MAVSDK: connect (``tcp://`` is the same)
``serial:///dev/ttyX:BAUD``    serial port (``serial:/dev/ttyX:BAUD`` too)
``/dev/ttyX,BAUD``             MAVProxy's spelling (``/dev/ttyX:BAUD`` too)
``...?flow=rtscts``            a serial port with RTS/CTS flow control
=============================  ==========================================

A serial URL names its baud rate: a wrong guess reads as silence (or garbage),
indistinguishable from a dead autopilot, so there is no default.

A listening UDP/TCP port may be 0 (the OS picks one; see
``MavlinkEndpoint.local_address``), which tests use to avoid port clashes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

LinkKind = Literal["udpin", "udpout", "tcpin", "tcpout", "serial"]

# the query a serial URL may carry: ``flow=rtscts`` (hardware flow control) or ``flow=none``
_SERIAL_FLOW = {"rtscts": True, "none": False}

_PYMAVLINK_SCHEMES: dict[str, LinkKind] = {
    "udp": "udpin",
    "udpin": "udpin",
    "udpout": "udpout",
    "tcp": "tcpout",
    "tcpin": "tcpin",
}
_MAVSDK_SCHEMES: dict[str, LinkKind] = {
    "udp": "udpin",
    "udpin": "udpin",
    "udpout": "udpout",
    "tcp": "tcpout",
    "tcpin": "tcpin",
    "tcpout": "tcpout",
}


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection URL."""

    kind: LinkKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    rtscts: bool = False  # serial: RTS/CTS hardware flow control

    @property
    def listens(self) -> bool:
        return self.kind in ("udpin", "tcpin")

    @property
    def url(self) -> str:
        """The canonical (MAVSDK-style) spelling."""
        if self.kind == "serial":
            flow = "?flow=rtscts" if self.rtscts else ""
            return f"serial://{self.device}:{self.baud}{flow}"
        return f"{self.kind}://{self.host}:{self.port}"


def parse_connection_url(url: str) -> ConnectionSpec:
    """Parse ``url``; raises ``ValueError`` naming what is wrong and what is accepted."""
    if not isinstance(url, str) or not url.strip():
        raise ValueError(f"empty connection url {url!r}; expected e.g. udpin://0.0.0.0:14540")
    text = url.strip()
    if text.startswith("/dev/") or text.startswith("COM"):
        return _parse_serial(text, url)
    if ":" not in text:
        raise ValueError(_help(url, "missing scheme"))
    scheme, rest = text.split(":", 1)
    scheme = scheme.lower()
    if scheme == "serial":
        device_part = rest[2:] if rest.startswith("//") else rest
        return _parse_serial(device_part, url)
    if rest.startswith("//"):
        kind = _MAVSDK_SCHEMES.get(scheme)
        address = rest[2:]
    else:
        kind = _PYMAVLINK_SCHEMES.get(scheme)
        address = rest
    if kind is None:
        raise ValueError(_help(url, f"unknown scheme {scheme!r}"))
    host, port = _split_host_port(address, url)
    if not host:
        raise ValueError(
            _help(url, "missing host (MAVSDK rejects udpin://:PORT; listen on 0.0.0.0)")
        )
    if port == 0 and kind in ("udpout", "tcpout"):
        raise ValueError(_help(url, "port 0 is only allowed for a listening link"))
    return ConnectionSpec(kind=kind, host=host, port=port)


def _split_host_port(address: str, url: str) -> tuple[str, int]:
    if address.count(":") != 1:
        raise ValueError(_help(url, "expected HOST:PORT"))
    host, port_text = address.split(":")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(_help(url, f"port {port_text!r} is not a number")) from None
    if not 0 <= port <= 65535:
        raise ValueError(_help(url, f"port {port} out of range 0..65535"))
    return host.strip("[]"), port


def _parse_serial(device_part: str, url: str) -> ConnectionSpec:
    device_part, _, query = device_part.partition("?")
    rtscts = _serial_flow(query, url)
    if not device_part:
        raise ValueError(_help(url, "missing serial device"))
    separator = "," if "," in device_part else ":"
    device, _, baud_text = device_part.rpartition(separator)
    if not device or not baud_text:
        raise ValueError(
            f"serial connection url {url!r} has no baud rate; give the autopilot port's "
            f"rate, e.g. serial://{device or device_part}:921600 "
            f"(or {device or device_part},921600)"
        )
    try:
        baud = int(baud_text)
    except ValueError:
        raise ValueError(_help(url, f"baud rate {baud_text!r} is not a number")) from None
    if baud <= 0:
        raise ValueError(_help(url, f"baud rate {baud} must be positive"))
    return ConnectionSpec(kind="serial", device=device, baud=baud, rtscts=rtscts)


def _serial_flow(query: str, url: str) -> bool:
    if not query:
        return False
    key, _, value = query.partition("=")
    if key != "flow" or value not in _SERIAL_FLOW:
        raise ValueError(_help(url, f"unknown serial option {query!r} (flow=rtscts or flow=none)"))
    return _SERIAL_FLOW[value]


def _help(url: str, problem: str) -> str:
    return (
        f"bad MAVLink connection url {url!r}: {problem}. Accepted: udpin://HOST:PORT, "
        "udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT, serial:///dev/ttyX:BAUD"
        "[?flow=rtscts], /dev/ttyX,BAUD, or pymavlink's udp:/udpin:/udpout:/tcp:/tcpin:HOST:PORT"
    )
