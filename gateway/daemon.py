"""`cdpr-gateway run`: the gateway as a daemon, on zenoh, against the embedded emulator (the
default: in-process buses in this loop, real time) or against real or served buses.

Start-up failures (profile, bus, port, drive) end the process with a one-line reason and a
non-zero code before anything moves. SIGINT/SIGTERM/SIGHUP: a controlled stop — a moving platform
is brought to rest by ruckig and held (``stop``), the drives are disabled, zenoh closed,
exit 0; a second signal during that is an estop (drive quick stop) and an immediate exit.
"""

from __future__ import annotations

import asyncio
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from drivers.bus import BusPort, open_ports
from drivers.driver import PowerTarget, WinchDriver
from gateway.cycle import Cycle
from gateway.linkcheck import LinkCheck, check_link
from gateway.profile.calibration import Calibration
from gateway.profile.canplan import bus_list, make_driver, with_urls
from gateway.profile.schema import Robot, ZenohSettings
from gateway.realtime import RealtimeError, check_realtime, make_realtime
from gateway.recorder import Recorder
from gateway.robot import RobotModel
from gateway.state import PROCEDURES, Mode, refusal
from gateway.telemetry.auth import Verifier, create_key, default_key_path, load_key
from gateway.telemetry.bridge import ZenohBridge
from gateway.telemetry.endpoints import exposure_warnings
from gateway.telemetry.session import (
    DEFAULT_ENDPOINT,
    SessionError,
    listen_endpoints,
    open_session,
    zenoh_config,
)

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""A controlled stop: Ctrl-C, a supervisor's stop, the terminal closed."""
STOP_TIMEOUT_S = 10.0
MOTION = PROCEDURES | {Mode.PLANNING, Mode.MOVING, Mode.JOGGING, Mode.STOPPING}
"""States a controlled stop waits out."""


class DaemonStartError(RuntimeError):
    """Why the daemon could not start (one line); ``code`` the exit code (2: a flag value
    that does not fit, e.g. a ``--rate`` the link cannot carry)."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


@dataclass
class DaemonOptions:
    robot: Robot
    can_urls: list[str] = field(default_factory=list)
    """Empty: the embedded emulator."""
    rate_hz: float | None = None
    listen: list[str] = field(default_factory=lambda: [DEFAULT_ENDPOINT])
    connect: list[str] = field(default_factory=list)
    key_file: Path | None = None
    seed: int = 0
    state_every: int = 1
    cables_every: int = 10
    duration_s: float | None = None
    """Stop (as on SIGTERM) after this long; None: until a signal."""
    record_dir: Path | None = Path("runs")
    """MCAP recordings go here (one file per run); None: no recording."""
    cpus: list[int] | None = None
    """Pin the cycle's thread to these CPUs (:mod:`gateway.realtime`)."""
    rt_priority: int | None = None
    """Run the cycle's thread SCHED_FIFO at this priority."""
    rate_why: str = ""
    """Why the cycle runs at ``rate_hz`` (the rate fit's measurement), for the start line."""
    tick_p99_s: float | None = None
    """The tick's own p99 as the rate fit rehearsed it: the link check adds the round trip."""
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    """TLS, authentication, mode, zenoh's own config file (the profile's ``zenoh:``)."""
    calibration: Calibration | None = None
    """The calibration record merged into ``robot`` (its creep history continues)."""
    surveyed: Robot | None = None
    """The profile without the calibration: what the embedded emulator builds (the real
    robot does not change when it is calibrated). None: ``robot``."""
    calibration_source: Callable[[], Robot] | None = None
    """Reads the profile and its calibration record again (the reload_calibration command);
    raises :class:`~gateway.profile.issues.ProfileError` on a bad file."""
    link_check: bool = True
    """Against ``can_urls``: tick the configured drives first and keep a rate only if the
    link carries it (:mod:`gateway.linkcheck`)."""
    lower_rates_hz: list[float] = field(default_factory=list)
    """Rates to fall back to, highest first, when the link does not carry ``rate_hz``
    (empty: ``--rate`` was given, a rate the link cannot carry is refused)."""


def _key(options: DaemonOptions, echo: Callable[[str], None]) -> bytes:
    path = options.key_file or default_key_path()
    if options.key_file is None and not path.exists():
        create_key(path)
        echo(f"created the command key {path} (mode 0600): `cdpr-gateway cmd` reads it")
    return load_key(path)


def _hardware(
    options: DaemonOptions, robot: Robot, loop: asyncio.AbstractEventLoop
) -> tuple[dict[str, BusPort], WinchDriver, Callable[[], None]]:
    """Ports and driver; the embedded emulator on in-process buses when no URL is given.
    The third item undoes what this opened."""
    if options.can_urls:
        robot = with_urls(robot, options.can_urls)
        ports = open_ports(bus_list(robot))
        for port in ports.values():
            port.start(loop)

        def close() -> None:
            for port in ports.values():
                port.close()

        return ports, make_driver(robot, ports), close
    from simhw.emulator import Emulator
    from simhw.lockstep import on_inproc_buses
    from simhw.physics.truth import Truth

    robot = on_inproc_buses(robot, tag=f"daemon-{robot.name}")
    surveyed = RobotModel.from_profile(options.surveyed or options.robot)
    emulator = Emulator(robot, options.seed, Truth.draw(surveyed, options.seed))
    emulator.start(loop)
    ports = open_ports(bus_list(robot))
    for port in ports.values():
        port.start(loop)

    def close_embedded() -> None:
        for port in ports.values():
            port.close()
        emulator.stop()

    return ports, make_driver(robot, ports), close_embedded


async def _configured(
    options: DaemonOptions, loop: asyncio.AbstractEventLoop, rate_hz: float | None
) -> tuple[Cycle, Callable[[], None]]:
    """The buses opened and the drives configured for ``rate_hz``; the second item closes
    what this opened."""
    robot = options.robot
    try:
        ports, driver, close_hardware = _hardware(options, robot, loop)
    except Exception as error:
        raise DaemonStartError(f"buses: {error}") from None
    cycle = Cycle(RobotModel.from_profile(robot), driver, ports, rate_hz)
    cycle.calibration_source = options.calibration_source
    record = options.calibration
    if record is not None and record.creep:
        last = record.creep[-1].cumulative_m
        cycle.procedures.cumulative_creep_m[:] = [last.get(c, 0.0) for c in cycle.model.cable_names]
    try:
        await cycle.configure(timeout_s=5.0)
    except Exception as error:
        cycle.paths.close()
        close_hardware()
        raise DaemonStartError(f"drives: {error}") from None
    return cycle, close_hardware


async def serve(options: DaemonOptions, echo: Callable[[str], None]) -> int:
    """Run until a signal (or ``duration_s``); the exit code."""
    loop = asyncio.get_running_loop()
    robot = options.robot
    if not options.listen and not options.connect and options.zenoh.config_file is None:
        raise DaemonStartError("zenoh: give an endpoint to listen on or to connect to")
    try:
        check_realtime(options.cpus, options.rt_priority)
    except RealtimeError as error:
        raise DaemonStartError(str(error)) from None
    try:
        verifier = Verifier(_key(options, echo))
    except (OSError, ValueError) as error:
        raise DaemonStartError(str(error)) from None
    try:
        listening = listen_endpoints(zenoh_config(options.listen, options.connect, options.zenoh))
        session = open_session(options.listen, options.connect, options.zenoh)
    except (ValueError, SessionError) as error:  # a bad endpoint, a taken port, no router
        raise DaemonStartError(str(error)) from None
    close_hardware: Callable[[], None] = lambda: None  # noqa: E731 - until opened
    recorder: Recorder | None = None
    try:
        checks: list[LinkCheck] = []
        for rate in [options.rate_hz, *options.lower_rates_hz]:
            cycle, close_hardware = await _configured(options, loop, rate)
            if not (options.can_urls and options.link_check):
                break
            checks.append(await check_link(cycle, tick_p99_s=options.tick_p99_s))
            if checks[-1].fits:
                break
            await cycle.shutdown()
            close_hardware()
            close_hardware = lambda: None  # noqa: E731 - closed
        else:
            said = "; ".join(c.summary() for c in checks)
            if options.lower_rates_hz:
                raise DaemonStartError(f"no rate fits the link: {said}")
            raise DaemonStartError(f"--rate {options.rate_hz:g}: {said}; give a lower one", 2)
        rate_why = options.rate_why
        if checks:
            rate_why = "; ".join([*filter(None, [rate_why]), *(c.summary() for c in checks)])
        record = options.calibration
        bridge = ZenohBridge(
            cycle, session, robot.name, verifier, options.state_every, options.cables_every
        )
        publisher = bridge.start()
        if options.record_dir is not None:
            stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
            recorder = Recorder(options.record_dir / f"{robot.name}-{stamp}.mcap", robot.name)
            recorder.start(cycle)
            echo(f"recording to {recorder.path}")
        # the loop's thread is the cycle's: pinned and prioritised now, after the threads
        # that must not inherit it (zenoh, the recorder) exist
        scheduling = make_realtime(options.cpus, options.rt_priority)
        task = asyncio.create_task(cycle.run(), name="cycle")
        for line in exposure_warnings(listening):
            echo(line)
        where = ", ".join(listening + options.connect) or f"{options.zenoh.config_file}"
        source = ", ".join(options.can_urls) or "the embedded emulator"
        echo(
            f"cdpr-gateway {robot.name}: {cycle.rate_hz:g} Hz"
            + (f" ({rate_why})" if rate_why else "")
            + f" ({scheduling}), {cycle.n} cables "
            f"on {source}; zenoh on {where}, key space cdpr/{robot.name}/; state "
            f"{cycle.mode.value}"
            + (
                f"; calibration of {record.updated:%Y-%m-%d %H:%M} UTC merged"
                if record is not None
                else "; uncalibrated (commission calibrate writes one)"
            )
        )
        endpoint = (options.connect or listening or [DEFAULT_ENDPOINT])[0]
        echo(
            f"watch: cdpr-gateway monitor --robot {robot.name} --connect {endpoint}; command: "
            f"cdpr-gateway cmd enable --robot {robot.name} --connect {endpoint}"
        )
        await _until_signal(loop, options.duration_s, task)
        if task.done() and task.exception() is not None:  # a bug in the tick: say it, stop
            echo(f"the cycle failed: {task.exception()!r}; drives to quick stop")
            cycle.driver.request(PowerTarget.QUICK_STOP)
            code = 1
        else:
            echo(f"stopping from state {cycle.mode.value}")
            code = await _controlled_stop(loop, cycle, echo)
            cycle.request_stop()
            await task
        publisher.cancel()
        bridge.close()
        await cycle.shutdown()
        if recorder is not None:
            recorder.close()
            echo(f"recorded {recorder.messages} messages to {recorder.path}")
        echo(f"stopped after {cycle.ticks} ticks, {cycle.overruns} overruns")
        return code
    finally:
        if recorder is not None:
            recorder.close()  # finished whatever ended the run (idempotent)
        close_hardware()
        session.close()


async def _until_signal(
    loop: asyncio.AbstractEventLoop, duration_s: float | None, task: asyncio.Task[None]
) -> None:
    stop = asyncio.Event()
    for sig in STOP_SIGNALS:
        loop.add_signal_handler(sig, stop.set)
    waiters = [asyncio.create_task(stop.wait()), task]
    if duration_s is not None:
        waiters.append(asyncio.create_task(asyncio.sleep(duration_s)))
    await asyncio.wait(waiters, return_when=asyncio.FIRST_COMPLETED)
    for w in waiters[:1] + waiters[2:]:
        w.cancel()


async def _controlled_stop(
    loop: asyncio.AbstractEventLoop, cycle: Cycle, echo: Callable[[str], None]
) -> int:
    """Bring the platform to rest (``stop``) and disable the drives; a second signal, or
    no rest within STOP_TIMEOUT_S, is an estop instead."""
    forced = asyncio.Event()
    for sig in STOP_SIGNALS:
        loop.add_signal_handler(sig, forced.set)
    if refusal("stop", cycle.mode) is None:
        await cycle.command("stop")
    waited = 0.0
    while cycle.mode in MOTION and waited < STOP_TIMEOUT_S and not forced.is_set():
        await asyncio.sleep(0.05)
        waited += 0.05
    if cycle.mode in MOTION:
        reason = "second signal" if forced.is_set() else f"not at rest after {STOP_TIMEOUT_S:g} s"
        echo(f"{reason}: estop")
        await cycle.command("estop")
    if refusal("disable", cycle.mode) is None:
        await cycle.command("disable")
    return 0
