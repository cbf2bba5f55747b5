"""What every command prints and how it fails: one JSON object or readable lines, ``error:``
on stderr with the exit code (2 bad usage, 1 the answer is "no")."""

from __future__ import annotations

import json
import os
import sys
from typing import Any, NoReturn

import typer


class UsageError(ValueError):
    """A flag value that does not parse or does not fit the profile (exit 2)."""


def fail(message: str, code: int) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def emit(data: dict[str, Any], as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps(data))
        return
    for key, value in data.items():
        if isinstance(value, list) and value and isinstance(value[0], list):
            typer.echo(f"{key}:")
            for r in value:
                typer.echo(f"  {vector_text(r)}")
        elif isinstance(value, list) and value and isinstance(value[0], float | None):
            typer.echo(f"{key}: {vector_text(value)}")
        else:
            typer.echo(f"{key}: {value}")


def vector_text(values: list[float | None]) -> str:
    return "[" + ", ".join("null" if v is None else f"{v:.6g}" for v in values) + "]"


def guard(run: Any) -> None:
    try:
        run()
    except UsageError as error:
        fail(str(error), 2)


def stats_line(s: dict[str, float]) -> str:
    return (
        f"median {s['median_us']:8.1f} µs   p99 {s['p99_us']:8.1f} µs   max {s['max_us']:8.1f} µs"
    )


def say(line: str) -> None:
    """A daemon's line on stdout, flushed at once. A stdout that went away (the reader of
    its pipe left, ``| head``; the terminal closed) silences it instead of ending the run
    before its record is finished: stdout then points at /dev/null."""
    try:
        typer.echo(line)
        sys.stdout.flush()
    except (OSError, ValueError):  # BrokenPipeError, EIO of a hung-up tty, closed file
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
