"""`check_link_url`: check a MAVLink URL's form before anything starts.

pymavlink accepts `udpout:HOST:70000` and fails only at the first send, deep inside a flight
(an OverflowError traceback). The command-line programs check their `--connect` / `--link` /
`--to` URLs first thing, so a malformed URL is a LINK error (exit 5) with a one-line message
before a controller is built or a socket opened. A host that does not resolve is found when
the link opens (`MavLink`, also LINK); a serial device that does not exist likewise.
"""

from __future__ import annotations

from .errors import LinkError

NETWORK_SCHEMES = ("udpin", "udpout", "udp", "udpbcast", "tcp", "tcpin")
PORT_RANGE = (0, 65535)


def check_link_url(url: str) -> str:
    """`url` if it is well formed; LinkError naming what is wrong otherwise."""
    try:
        return _check(url)
    except ValueError as exc:
        raise LinkError(f"cannot open MAVLink link {exc}") from None


def _check(url: str) -> str:
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in NETWORK_SCHEMES:
        device, _, baud = url.partition(",")
        if not device:
            raise ValueError(f"{url!r}: no device or address")
        if baud and not (baud.isdigit() and int(baud) > 0):
            raise ValueError(f"{url!r}: the baud rate after ',' must be a positive integer")
        return url  # a serial device (/dev/ttyUSB0,921600) or a name pymavlink knows
    host, sep, port = rest.rpartition(":")
    if not sep or not port:
        raise ValueError(f"{url!r}: expected {scheme}:HOST:PORT")
    if not port.isdigit():
        raise ValueError(f"{url!r}: the port {port!r} is not a number")
    lo, hi = PORT_RANGE
    if not lo <= int(port) <= hi:
        raise ValueError(f"{url!r}: the port {port} is outside {lo}..{hi}")
    if scheme in ("udpout", "tcp") and not host:
        raise ValueError(f"{url!r}: {scheme} needs a host to send to ({scheme}:HOST:PORT)")
    return url
