"""zenoh endpoints as an operator writes them: ``PROTOCOL/ADDRESS[#config]``, and which of
them stay on this machine or are encrypted."""

from __future__ import annotations

import ipaddress

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
NETWORK_PROTOCOLS = frozenset({"tcp", "udp", "tls", "quic", "ws"})
"""Link protocols whose address is HOST:PORT."""
LOCAL_PROTOCOLS = frozenset({"unixsock-stream", "unixpipe", "vsock", "serial"})
"""Link protocols that never leave the machine."""
ENCRYPTED = frozenset({"tls", "quic"})


def check_endpoint(endpoint: str, field: str = "endpoint") -> str:
    """``endpoint`` if it is ``PROTOCOL/ADDRESS`` with a known protocol and, for the network
    ones, HOST:PORT with a port in 0..65535; ValueError naming ``field``, the value and the
    rule otherwise."""
    proto, slash, rest = endpoint.partition("/")
    address = rest.split("#", 1)[0]
    if not slash or not address:
        raise ValueError(f"{field}: {endpoint!r} is not PROTOCOL/ADDRESS (e.g. {DEFAULT_ENDPOINT})")
    if proto in LOCAL_PROTOCOLS:
        return endpoint
    if proto not in NETWORK_PROTOCOLS:
        known = ", ".join(sorted(NETWORK_PROTOCOLS | LOCAL_PROTOCOLS))
        raise ValueError(f"{field}: {endpoint!r}: unknown protocol {proto!r} (known: {known})")
    host, colon, port = address.rpartition(":")
    if not colon or not host or not port.isdigit() or int(port) > 65535:
        raise ValueError(f"{field}: {endpoint!r}: expected {proto}/HOST:PORT, port 0..65535")
    return endpoint


def is_loopback(endpoint: str) -> bool:
    """The endpoint stays on this machine (a loopback address, localhost, a local link)."""
    proto, _, rest = endpoint.partition("/")
    if proto in LOCAL_PROTOCOLS:
        return True
    host = rest.split("#", 1)[0].rpartition(":")[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: wherever it resolves


def exposure_warnings(listen: list[str]) -> list[str]:
    """One line per listen endpoint other machines can reach without encryption."""
    return [
        f"warning: zenoh listens on {e} without TLS: anyone on that network can read the "
        "telemetry (commands still need the HMAC key); listen on tls/ with certificates "
        "(profile zenoh.tls or --zenoh-config)"
        for e in listen
        if not is_loopback(e) and e.partition("/")[0] not in ENCRYPTED
    ]
