"""However a recording daemon ends — Ctrl-C, the terminal closed (SIGHUP), or a supervisor's
SIGTERM after the reader of its stdout went away (`run ... | head -3`) — its MCAP file is
finished: summary and footer written, readable with the mcap library's indexed reader, with
wall-clock epoch log times (the cycle's own time stays in the payload)."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from gateway.telemetry.auth import create_key
from tests.conftest import PROFILES
from tests.test_sim_process import free_port
from tools.spawn import spawn_cli

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers


@pytest.mark.parametrize(
    ("sig", "close_stdout"),
    [(signal.SIGINT, False), (signal.SIGHUP, False), (signal.SIGTERM, True)],
    ids=["sigint", "sighup", "closed-stdout"],
)
def test_the_recording_is_finished(tmp_path: Path, sig: signal.Signals, close_stdout: bool):
    port = free_port()
    create_key(tmp_path / "key")
    started = time.time_ns()
    child, said = spawn_cli(
        [
            "run",
            "--profile",
            str(PROFILES / "planar-2.yaml"),
            "--rate",
            "100",
            "--no-rate-check",
            "--zenoh-listen",
            f"tcp/127.0.0.1:{port}",
            "--key-file",
            str(tmp_path / "key"),
            "--record",
            str(tmp_path / "runs"),
        ],
        lambda line: line.startswith("watch:"),
    )
    try:
        (line,) = [x for x in said if x.startswith("recording to ")]
        path = Path(line.removeprefix("recording to ").strip())
        time.sleep(1.0)
        if close_stdout:
            assert child.stdout is not None
            child.stdout.close()  # the reader left: the stop's lines go nowhere
        child.send_signal(sig)
        assert child.wait(30) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(10)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count > 50
        first = next(reader.iter_messages(topics=["/state"]))
    assert started - 5e9 < first[2].log_time < time.time_ns()  # epoch ns, not cycle s
