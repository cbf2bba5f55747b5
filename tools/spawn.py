"""`cdpr-gateway` subcommands as child processes (the emulator, the daemon), for tests and
benchmarks that run them beside this process."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable


def spawn_cli(
    args: list[str], ready: Callable[[str], bool], timeout_s: float = 60.0
) -> tuple[subprocess.Popen[str], list[str]]:
    """Start ``cdpr-gateway ARGS``; return it once a line it prints is ``ready``, with the
    lines up to that one. RuntimeError (the child killed, its lines said) if it exits or
    stays silent for ``timeout_s``."""
    child = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", *args], stdout=subprocess.PIPE, text=True
    )
    assert child.stdout is not None
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = child.stdout.readline()
        if not line:
            break
        lines.append(line)
        if ready(line):
            return child, lines
    child.kill()
    child.wait(10)
    raise RuntimeError(
        f"`cdpr-gateway {args[0]}` did not come up (exit {child.poll()}): {''.join(lines)}"
    )
