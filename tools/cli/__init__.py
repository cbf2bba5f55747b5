"""The `cdpr-gateway` command line: :data:`app` and its entry point :func:`main`."""

from tools.cli.root import app, main

__all__ = ["app", "main"]
