"""Serve an in-process virtual bus to other processes over python-can-remote.

The server listens on 127.0.0.1 only, on a free port chosen by the kernel; every client
connection gets its own virtual-bus instance on the same channel, so the frames of all
clients and of this process meet as on one wire.
"""

from __future__ import annotations

import threading

from can_remote import RemoteServer


class ServedBus:
    """A websocket server for virtual channel ``channel`` on 127.0.0.1:``port`` (0 = free)."""

    def __init__(self, channel: str, port: int = 0) -> None:
        self.channel = channel
        try:
            self._server = RemoteServer(
                host="127.0.0.1",
                port=port,
                interface="virtual",
                channel=channel,
                preserve_timestamps=True,
            )
        except OSError as error:
            raise OSError(
                f"cannot serve virtual:{channel} on 127.0.0.1:{port}: {error.strerror}"
            ) from None
        self._thread = threading.Thread(
            target=self._server.serve_forever, name=f"serve virtual:{channel}", daemon=True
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
