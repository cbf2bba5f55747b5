"""Serve an in-process bus (``virtual:`` or ``inproc:``) to other processes over
python-can-remote's protocol (batched: :mod:`drivers.remote`).

The server listens on 127.0.0.1 only, on a free port chosen by the kernel; every client
connection gets its own endpoint on the same channel, so the frames of all clients and of
this process meet as on one wire. An ``inproc:`` channel hands the clients' frames straight
to the event loop of an endpoint with a callback (no reader thread, no copy per endpoint):
the emulator process serves its buses that way.
"""

from __future__ import annotations

import threading

from drivers.remote import BatchedServer

_INTERFACES = {"virtual": "virtual", "inproc": "cdpr_inproc"}


class ServedBus:
    """A websocket server on 127.0.0.1:``port`` (0 = free) for the in-process bus ``url``
    (``virtual:NAME`` or ``inproc:NAME``)."""

    def __init__(self, url: str, port: int = 0) -> None:
        scheme, _, channel = url.partition(":")
        if scheme not in _INTERFACES or not channel:
            raise ValueError(f"cannot serve {url!r}: only virtual:NAME and inproc:NAME are")
        self.channel = channel
        try:
            self._server = BatchedServer(
                host="127.0.0.1",
                port=port,
                interface=_INTERFACES[scheme],
                channel=channel,
                preserve_timestamps=True,
            )
        except OSError as error:
            raise OSError(f"cannot serve {url} on 127.0.0.1:{port}: {error.strerror}") from None
        self._thread = threading.Thread(
            target=self._server.serve_forever, name=f"serve {url}", daemon=True
        )
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self._server.server_port)

    @property
    def url(self) -> str:
        """The bus URL other processes open: ``remote:ws://127.0.0.1:PORT/``."""
        return f"remote:ws://127.0.0.1:{self.port}/"

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()
        self._thread.join(timeout=2.0)

    def __enter__(self) -> ServedBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
