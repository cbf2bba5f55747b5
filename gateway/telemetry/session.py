"""One zenoh session per process: peer mode, multicast scouting off, explicit loopback
endpoints only (DESIGN §7; a zenoh router on another machine joins sites, not this code)."""

from __future__ import annotations

import json

import zenoh

LOOPBACK_PREFIXES = ("tcp/127.0.0.1:", "tcp/localhost:", "tcp/[::1]:")
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def zenoh_config(listen: list[str], connect: list[str]) -> zenoh.Config:
    """A peer config listening on / connecting to exactly these endpoints; ValueError names
    an endpoint that is not loopback tcp."""
    for endpoint in listen + connect:
        if not endpoint.startswith(LOOPBACK_PREFIXES):
            raise ValueError(
                f"zenoh endpoint {endpoint!r}: only loopback tcp endpoints "
                "(tcp/127.0.0.1:PORT) are allowed here"
            )
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return config
