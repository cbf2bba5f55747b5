"""Command authorization: an HMAC-SHA256 credential from a key file only the operator reads.

Why this and not zenoh's own access control: zenoh's ACL and user/password authentication
gate whole sessions and key expressions at the transport, and a monitor on the same session
still needs read access; a per-command MAC lets anyone on loopback watch while only holders
of the key command, names the command and its arguments (a captured ``stop`` cannot be
replayed as a ``move_to``), and works the same through a zenoh router.

The credential is the payload's ``auth`` member, removed before the arguments are parsed:
``{"t": UNIX time s, "nonce": hex, "mac": hex}`` with
mac = HMAC-SHA256(key, "cdpr-cmd-v1\\n<command>\\n<t>\\n<nonce>\\n<canonical JSON of the
arguments>") (canonical: sorted keys, no spaces). A credential is accepted once, within
``window_s`` of the gateway's clock; the nonces seen in that window are remembered.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
import stat
import time
from pathlib import Path
from typing import Any

KEY_HEX_CHARS = 64
"""A key file holds 32 random bytes as hex (one line)."""


class AuthError(ValueError):
    """A key file that cannot be used, or a credential that is refused."""


def default_key_path() -> Path:
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "cdpr-gateway" / "command.key"


def create_key(path: Path) -> None:
    """Write a fresh key readable by its owner only (0600); refuse to overwrite one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as out:
        out.write(secrets.token_hex(KEY_HEX_CHARS // 2) + "\n")


def load_key(path: Path) -> bytes:
    """The key of ``path``; AuthError if it is missing, readable by others or malformed."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise AuthError(f"key file {path}: not found") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise AuthError(
            f"key file {path}: mode {stat.S_IMODE(mode):04o} lets others read it; chmod 600"
        )
    text = path.read_text().strip()
    if len(text) != KEY_HEX_CHARS or any(c not in "0123456789abcdef" for c in text.lower()):
        raise AuthError(f"key file {path}: expected {KEY_HEX_CHARS} hex characters")
    return bytes.fromhex(text)


def _message(command: str, time_s: float, nonce: str, args: dict[str, Any]) -> bytes:
    body = json.dumps(args, sort_keys=True, separators=(",", ":"))
    return f"cdpr-cmd-v1\n{command}\n{time_s:.6f}\n{nonce}\n{body}".encode()


def sign(
    key: bytes, command: str, args: dict[str, Any], time_s: float | None = None
) -> dict[str, Any]:
    """The ``auth`` member for ``command`` with ``args``."""
    t = time.time() if time_s is None else time_s
    nonce = secrets.token_hex(12)
    mac = hmac.new(key, _message(command, t, nonce, args), hashlib.sha256).hexdigest()
    return {"t": t, "nonce": nonce, "mac": mac}


class Verifier:
    """Checks credentials against one key; each accepted nonce once within the window."""

    def __init__(self, key: bytes, window_s: float = 30.0) -> None:
        self._key, self.window_s = key, window_s
        self._seen: dict[str, float] = {}

    def check(
        self, command: str, args: dict[str, Any], auth: Any, now_s: float | None = None
    ) -> str | None:
        """None when authorized, else the reason (for the reply)."""
        if not isinstance(auth, dict):
            return "unauthorized: the payload has no 'auth' credential (see cdpr-gateway cmd)"
        t, nonce, mac = auth.get("t"), auth.get("nonce"), auth.get("mac")
        if not isinstance(t, int | float) or not isinstance(nonce, str) or not isinstance(mac, str):
            return "unauthorized: auth needs t (number), nonce (string) and mac (string)"
        now = time.time() if now_s is None else now_s
        if abs(now - t) > self.window_s:
            return (
                f"unauthorized: credential time {t:.3f} is {now - t:+.1f} s from the gateway's "
                f"clock (window ±{self.window_s:g} s)"
            )
        expected = hmac.new(self._key, _message(command, t, nonce, args), hashlib.sha256)
        if not hmac.compare_digest(expected.hexdigest(), mac):
            return "unauthorized: the credential does not match this command and key"
        self._seen = {n: s for n, s in self._seen.items() if now - s <= self.window_s}
        if nonce in self._seen:
            return "unauthorized: credential already used (replay)"
        self._seen[nonce] = now
        return None
