"""Several robots through one zenoh router, on loopback (DESIGN §7): a router process, two
daemons connected to it, commands that find their gateway on the first try, a monitor
that lists both, a recorder elsewhere, a router restart the daemons ride out, and TLS that
refuses a client without the CA."""

from __future__ import annotations

import io
import json
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import zenoh
from rich.console import Console

from gateway.profile.schema import ZenohSettings, ZenohTls
from gateway.recorder import read_messages
from gateway.telemetry.auth import create_key
from gateway.telemetry.discovery import NoGatewayError, choose_robot, wait_for_robots
from gateway.telemetry.endpoints import check_endpoint, exposure_warnings, is_loopback
from gateway.telemetry.session import SessionError, open_session, zenoh_config
from tests.conftest import PROFILES
from tests.test_sim_process import free_port
from tools.cmd_client import send_command
from tools.monitor import run_monitor
from tools.record_cmd import RemoteRecorder
from tools.spawn import spawn_cli

pytestmark = pytest.mark.realtime  # on a real clock: run alone, not beside other workers

ROBOTS = ("room-4x4x3", "planar-2")
RATE_HZ = 100


def start_router(args: list[str]) -> subprocess.Popen[str]:
    child, _ = spawn_cli(["router", *args], lambda line: "listening on" in line)
    return child


def start_gateway(robot: str, key: Path, args: list[str]) -> subprocess.Popen[str]:
    child, _ = spawn_cli(
        [
            "run",
            "--profile",
            str(PROFILES / f"{robot}.yaml"),
            "--no-rate-check",
            "--rate",
            str(RATE_HZ),
            "--key-file",
            str(key),
            "--no-record",
            "--cpus",
            "none",
            *args,
        ],
        lambda line: line.startswith("watch:"),
    )
    return child


def stop(children: list[subprocess.Popen[str]]) -> list[int | None]:
    for child in children:
        if child.poll() is None:
            child.send_signal(signal.SIGTERM)
    codes = []
    for child in children:
        try:
            codes.append(child.wait(20))
        except subprocess.TimeoutExpired:
            child.kill()
            codes.append(child.wait(10))
    return codes


class Ticks:
    """(wall time, tick) of a robot's state messages."""

    def __init__(self, session: zenoh.Session, robot: str) -> None:
        self.seen: list[tuple[float, int]] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(f"cdpr/{robot}/state", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.seen.append((time.monotonic(), json.loads(sample.payload.to_string())["tick"]))

    def last(self) -> tuple[float, int]:
        with self._lock:
            return self.seen[-1]


def test_two_robots_through_one_router(tmp_path: Path) -> None:
    router_ep = f"tcp/127.0.0.1:{free_port()}"
    key = tmp_path / "command.key"
    create_key(key)
    router = start_router(["--listen", router_ep])
    gateways = [start_gateway(r, key, ["--zenoh-connect", router_ep]) for r in ROBOTS]
    try:
        session = open_session([], [router_ep])
        try:
            for robot in ROBOTS:
                wait_for_robots(session, robot, [router_ep], 10.0)
            ticks = Ticks(session, "planar-2")
            # cmd without a robot name refuses, naming both; with one, the first try works
            with pytest.raises(ValueError, match="planar-2, room-4x4x3"):
                send_command(None, "enable", {}, [router_ep], key, 10.0)
            for robot in ROBOTS:
                assert send_command(robot, "enable", {}, [router_ep], key, 10.0)["ok"] is True

            view = run_monitor(None, [router_ep], 1.5, console=Console(file=io.StringIO()))
            assert view.robots == sorted(ROBOTS) and view.info["robot"] == "planar-2"
            assert view.received > 20

            recorder = RemoteRecorder(session, tmp_path / "rec", None, lambda _: None)
            time.sleep(1.5)
            files = recorder.close()
            assert set(files) == set(ROBOTS)
            for robot, path in files.items():
                messages = list(read_messages(path))
                states = [m for t, m in messages if t == "/state"]
                assert states and {m["robot"] for m in states} == {robot}
                assert any(t == "/cables" for t, _ in messages)

            # the router goes away and comes back: the gateways keep ticking meanwhile and
            # are reached again (the clients reconnect)
            before = ticks.last()
            router.send_signal(signal.SIGTERM)
            router.wait(10)
            time.sleep(1.0)
            router = start_router(["--listen", router_ep])
            reply = send_command("planar-2", "pretension", {}, [router_ep], key, 15.0)
            assert reply["ok"] is True, reply
            # the first state message that crossed the new router (one still in flight
            # through the old one when it went is no measure of the outage)
            back = time.monotonic()
            deadline = back + 10
            while ticks.last()[0] < back and time.monotonic() < deadline:
                time.sleep(0.05)
            after = ticks.last()
            rate = (after[1] - before[1]) / (after[0] - before[0])
            assert rate > 0.8 * RATE_HZ, (before, after)  # the cycle never waited on zenoh
        finally:
            session.close()
    finally:
        codes = stop([*gateways, router])
    assert codes[:2] == [0, 0]


def _certificates(folder: Path) -> dict[str, Path]:
    """A CA and a router certificate (SAN 127.0.0.1, localhost) it signed, by openssl."""
    ca_key, ca, key, csr, cert = (
        folder / n for n in ("ca.key", "ca.pem", "router.key", "router.csr", "router.pem")
    )
    ext = folder / "ext.cnf"
    ext.write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "keyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:P-256", "-nodes"]
    ca_subject = ["-subj", "/CN=cdpr test CA"]
    ca_ext = ["-addext", "basicConstraints=critical,CA:TRUE"]
    ca_use = ["-addext", "keyUsage=critical,keyCertSign,cRLSign"]
    sign = ["-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-extfile", ext]
    for command in (
        [
            "req",
            "-x509",
            *ec,
            "-keyout",
            ca_key,
            "-out",
            ca,
            "-days",
            "2",
            *ca_subject,
            *ca_ext,
            *ca_use,
        ],
        ["req", *ec, "-keyout", key, "-out", csr, "-subj", "/CN=localhost"],
        ["x509", "-req", "-in", csr, *sign, "-out", cert, "-days", "2"],
    ):
        subprocess.run(["openssl", *map(str, command)], check=True, capture_output=True)
    return {"ca": ca, "key": key, "cert": cert}


@pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl to make certificates")
def test_tls_router_serves_the_gateway_and_refuses_a_client_without_the_ca(
    tmp_path: Path,
) -> None:
    pem = _certificates(tmp_path)
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router_config = tmp_path / "router.json5"
    tls = {"listen_certificate": str(pem["cert"]), "listen_private_key": str(pem["key"])}
    router_config.write_text(
        json.dumps(
            {
                "mode": "router",
                "listen": {"endpoints": [endpoint]},
                "transport": {"link": {"tls": tls}},
            }
        )
    )
    client_config = tmp_path / "client.json5"
    client_config.write_text(
        json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": str(pem["ca"])}}}})
    )
    key = tmp_path / "command.key"
    create_key(key)
    router = start_router(["--zenoh-config", str(router_config)])
    gateway = start_gateway(
        "planar-2", key, ["--zenoh-connect", endpoint, "--zenoh-config", str(client_config)]
    )
    try:
        trusted = ZenohSettings(config_file=client_config)
        assert send_command("planar-2", "enable", {}, [endpoint], key, 10.0, trusted)["ok"]
        with pytest.raises(SessionError, match="root_ca_certificate"):
            send_command("planar-2", "enable", {}, [endpoint], key, 5.0)
    finally:
        codes = stop([gateway, router])
    assert codes[0] == 0


def test_endpoints_are_the_operators_and_bad_ones_are_named() -> None:
    for good in ("tcp/10.1.2.3:7447", "tls/robot-cell.example:7447", "quic/[::1]:7447"):
        assert check_endpoint(good) == good
    for bad, rule in (
        ("tcp/127.0.0.1", "expected tcp/HOST:PORT"),
        ("tcp/127.0.0.1:99999", "port 0..65535"),
        ("can/1.2.3.4:1", "unknown protocol"),
        ("127.0.0.1:7447", "PROTOCOL/ADDRESS"),
    ):
        with pytest.raises(ValueError, match=rule) as error:
            check_endpoint(bad, "--zenoh-connect")
        assert "--zenoh-connect" in str(error.value) and bad in str(error.value)
    assert is_loopback("tcp/127.0.0.1:7447") and is_loopback("tcp/localhost:1")
    assert not is_loopback("tcp/0.0.0.0:7447") and not is_loopback("tcp/cell.example:7447")
    (warning,) = exposure_warnings(["tcp/0.0.0.0:7447", "tls/0.0.0.0:7448", "tcp/[::1]:7449"])
    assert "tcp/0.0.0.0:7447 without TLS" in warning


def test_the_session_config_follows_the_endpoints_and_refuses_tls_without_certificates() -> None:
    def mode(listen: list[str], connect: list[str]) -> str:
        return json.loads(zenoh_config(listen, connect).get_json("mode"))

    assert mode([], ["tcp/127.0.0.1:1"]) == "client"  # one router or one gateway
    assert mode([], ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]) == "peer"
    assert mode(["tcp/127.0.0.1:1"], []) == "peer"
    config = zenoh_config(["tcp/127.0.0.1:1"], [])
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False
    with pytest.raises(ValueError, match="listen_certificate"):
        zenoh_config(["tls/127.0.0.1:1"], [])
    with_ca = ZenohSettings(tls=ZenohTls(root_ca_certificate=Path("/ca.pem")))
    config = zenoh_config([], ["tls/10.0.0.5:7447"], with_ca)
    assert json.loads(config.get_json("transport/link/tls/root_ca_certificate")) == "/ca.pem"


def test_a_client_picks_the_one_live_robot_and_refuses_to_guess_among_several() -> None:
    assert choose_robot(["planar-2"], None) == "planar-2"
    assert choose_robot(["a", "b"], "b") == "b"
    with pytest.raises(ValueError, match="a, b"):
        choose_robot(["a", "b"], None)


def test_a_client_says_which_robot_and_endpoints_when_no_gateway_appears() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    host = open_session([endpoint], [])
    try:
        nowhere = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
        with pytest.raises(SessionError, match=f"{nowhere}.*is it running"):
            open_session([], [nowhere])
        with pytest.raises(NoGatewayError, match=f"robot 'ghost'.*{endpoint}"):
            send_command("ghost", "enable", {}, [endpoint], None, 0.5)
    finally:
        host.close()


def test_cmd_to_an_endpoint_where_nothing_listens_is_one_line_not_a_traceback(
    tmp_path: Path,
) -> None:
    from typer.testing import CliRunner

    from tools.cli import app

    key = tmp_path / "command.key"
    create_key(key)
    nowhere = f"tcp/127.0.0.1:{free_port()}"
    result = CliRunner().invoke(
        app, ["cmd", "enable", "--connect", nowhere, "--key-file", str(key), "--timeout", "1"]
    )
    assert result.exit_code == 1
    assert f"{nowhere}" in result.stderr and "is it running" in result.stderr
    assert "Traceback" not in result.output + result.stderr
