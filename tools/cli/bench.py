"""`cdpr-gateway bench ...`: each benchmark and its text rendering."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from tools.bench import bench_model
from tools.cli.options import (
    CpusOpt,
    JsonOpt,
    ProfileOpt,
    RtPriorityOpt,
    cycle_scheduling,
    emulator_scheduling,
    load_model,
)
from tools.cli.output import emit, fail, stats_line

bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks (median/p99/max µs).")


@bench_app.command("model")
def bench_model_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    samples: Annotated[int, typer.Option(min=100, max=1_000_000)] = 3000,
    seed: int = 1,
    as_json: JsonOpt = False,
) -> None:
    """Median/p99/max µs of IK+A, FK warm start, TD (exact, warm), TD by OSQP alone, closed form."""
    results = bench_model(load_model(profile, calibrated=False), samples, seed)
    if as_json:
        typer.echo(json.dumps(results))
        return
    for name, s in results.items():
        typer.echo(f"{name:16s} {stats_line(s)}")


@bench_app.command("can")
def bench_can_cmd(
    winches: Annotated[int, typer.Option(min=1, max=63)] = 8,
    ticks: Annotated[int, typer.Option(min=100)] = 2000,
    remote_frames: Annotated[int, typer.Option(min=100)] = 5000,
    as_json: JsonOpt = False,
) -> None:
    """µs per CiA 402 exchange (8 winches, responding peer) and remote frames/s."""
    from tools.bench_can import bench_can

    results = bench_can(winches, ticks, remote_frames)
    if as_json:
        typer.echo(json.dumps(results))
        return
    for bus in ("virtual", "inproc"):
        typer.echo(
            f"exchange, {winches} winches, {bus:8s} "
            f"{stats_line(results[f'exchange_{bus}'])}   missing frames "
            f"{results['missing_frames'][bus]}"
        )
    typer.echo(f"remote client → served bus  {results['remote']['frames_per_s']:.0f} frames/s")


@bench_app.command("sim")
def bench_sim_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    seconds: Annotated[float, typer.Option(min=0.1, max=600)] = 2.0,
    seed: int = 1,
    as_json: JsonOpt = False,
) -> None:
    """Simulated seconds per wall second: master + emulated drives + physics, lockstep."""
    from tools.bench_sim import bench_sim

    results = bench_sim(load_model(profile, calibrated=False).profile, seconds, seed)
    if as_json:
        typer.echo(json.dumps(results))
        return
    typer.echo(
        f"{results['cables']} cables, {results['nodes']} nodes at "
        f"{results['cycle_rate_hz']:g} Hz: {results['realtime_factor']:.2f}× real time "
        f"({results['wall_us_per_tick']:.0f} µs wall per tick, "
        f"{results['missing_frames']} missing frames)"
    )


@bench_app.command("peer")
def bench_peer_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    samples: Annotated[int, typer.Option(min=100, max=1_000_000)] = 2000,
    seed: int = 1,
    compare: Annotated[
        bool,
        typer.Option(
            help="Also run bench model, cycle and sim now and give the project/peer ratios."
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """The tick a user would write with the same libraries (numpy IK, scipy LM FK, OSQP,
    ruckig), per stage: the yardstick for the project's figures on this machine."""
    from tools.bench_peer import STAGES, bench_peer
    from tools.bench_peer import compare as compare_all

    model = load_model(profile)
    try:
        results = (
            compare_all(model, samples, seed=seed) if compare else bench_peer(model, samples, seed)
        )
    except ValueError as error:
        fail(str(error), 2)
    if as_json:
        typer.echo(json.dumps(results))
        return
    peer = results["peer"] if compare else results
    for stage in (*STAGES, "tick"):
        typer.echo(f"  peer {stage:10s} {stats_line(peer[stage])}")
    for name, row in results.get("ratios", {}).items():
        typer.echo(
            f"  {name:22s} project {row['project_us']:9.1f} µs  peer {row['peer_us']:9.1f} µs"
            f"  ratio {row['ratio']:.3f}"
        )


@bench_app.command("cycle")
def bench_cycle_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    seconds: Annotated[float, typer.Option(min=0.5, max=600)] = 4.0,
    seed: int = 1,
    as_json: JsonOpt = False,
) -> None:
    """Per-tick compute of the control cycle by stage, lockstep against the emulator."""
    from gateway.records import STAGES
    from tools.bench_cycle import bench_cycle

    results = bench_cycle(load_model(profile, calibrated=False).profile, seconds, seed)
    if as_json:
        typer.echo(json.dumps(results))
        return
    typer.echo(
        f"{results['cables']} cables at {results['cycle_rate_hz']:g} Hz, {results['ticks']} ticks"
    )
    for stage in (*STAGES, "compute"):
        typer.echo(f"  {stage:10s} {stats_line(results[stage])}")
    typer.echo(f"  {'gateway':10s} {stats_line(results['gateway_us'])}  (compute − exchange)")
    for fault in results["faults"]:
        typer.echo(f"  fault: {fault}")


@bench_app.command("tour")
def bench_tour_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    moves: Annotated[int, typer.Option(min=1, max=10_000)] = 20,
    seed: int = 1,
    slowdown: Annotated[
        float | None,
        typer.Option(min=0.1, help="Charge each tick K× its measured compute (a slower machine)."),
    ] = None,
    rate: Annotated[
        float | None,
        typer.Option(
            min=10, max=5000, help="Cycle rate, Hz (default: the one `run` would choose here)."
        ),
    ] = None,
    realtime: Annotated[
        bool, typer.Option(help="On a real clock, the emulator embedded (as `make run`).")
    ] = False,
    max_angle: Annotated[float, typer.Option(min=0, max=1.0, help="± rad about home.")] = 0.05,
    payload: Annotated[
        float,
        typer.Option(min=0, help="kg hung at the COM and declared (≤ workspace.payload_kg)."),
    ] = 0.0,
    rate_check: Annotated[
        bool, typer.Option(help="--no-rate-check: run at --rate even if it does not fit here.")
    ] = True,
    cpus: CpusOpt = "auto",
    rt_priority: RtPriorityOpt = "auto",
    as_json: JsonOpt = False,
) -> None:
    """Random moves across the accepted workspace (lockstep unless --realtime, then with
    the cycle's thread scheduled as `run` schedules it): moves done, refusals, verdicts (0
    on a fault-free robot), true pose error, tension margins to the monitors' thresholds,
    overruns."""
    from gateway.clock import Slowdown
    from gateway.realtime import RealtimeError, check_realtime
    from simhw.tour import TooFewTargetsError, run_tour
    from tools.rate_fit import RateError, choose_rate, with_rate

    if realtime and slowdown is not None:
        fail("--slowdown: a real-time tour runs at this machine's own speed", 2)
    scheduling = cycle_scheduling(cpus, rt_priority) if realtime else (None, None)
    try:
        check_realtime(*scheduling)
    except RealtimeError as error:
        fail(str(error), 2)
    robot = load_model(profile, calibrated=False).profile
    if payload > robot.workspace.payload_kg:
        fail(
            f"--payload: {payload:g} kg above workspace.payload_kg {robot.workspace.payload_kg:g}",
            2,
        )
    try:
        choice = choose_rate(
            robot,
            rate,
            embedded=True,
            rehearse=rate_check,
            slowdown=slowdown or 1.0,
            realtime=realtime,
            scheduling=scheduling,
        )
    except RateError as error:
        fail(str(error), 2)
    robot = with_rate(robot, choice.rate_hz)
    charge = Slowdown(slowdown) if slowdown is not None else None
    try:
        summary = run_tour(
            robot, moves, seed, charge, max_angle, realtime, payload, scheduling
        ).summary()
    except TooFewTargetsError as error:  # nothing ran
        fail(str(error), 2)
    except RuntimeError as error:  # never reached ready
        summary = {"profile": robot.name, "moves_done": 0, "verdicts": [str(error)]}
    summary |= {
        "slowdown": slowdown,
        "realtime": realtime,
        "payload_kg": payload,
        "rate_why": choice.why,
        "scheduling": {"cpus": scheduling[0], "rt_priority": scheduling[1]},
    }
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        log = summary.pop("move_log", [])
        for m in log:
            state = "done" if m["done"] else ("refused" if not m["accepted"] else "FAILED")
            typer.echo(
                f"  {state:8s} {m['target']} at {m['max_velocity']:g} m/s  "
                f"error {m['position_error_m'] * 1e3:.2f} mm {m['angle_error_rad'] * 1e3:.2f} mrad"
                + (f"  {m['reason']}" if m["reason"] else "")
            )
        emit(summary, False)
    if summary["verdicts"]:
        raise typer.Exit(1)


@bench_app.command("realtime")
def bench_realtime_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    rate: Annotated[
        list[float] | None, typer.Option(help="Cycle rate, Hz (repeat; default 500 and 1000).")
    ] = None,
    seconds: Annotated[float, typer.Option(min=1, max=3600)] = 20.0,
    seed: int = 1,
    embedded: Annotated[
        bool, typer.Option(help="The emulator in this process (in-process buses), not its own.")
    ] = False,
    cpus: CpusOpt = "auto",
    rt_priority: RtPriorityOpt = "off",
    sim_cpus: Annotated[
        str,
        typer.Option(
            "--sim-cpus",
            help="Pin the emulator process to these CPUs; auto: all but the last; none.",
        ),
    ] = "auto",
    sim_rt_priority: Annotated[
        str,
        typer.Option(
            "--sim-rt-priority",
            help="The emulator process SCHED_FIFO: auto (40 when pinned and permitted), off "
            "or a priority.",
        ),
    ] = "auto",
    serve_over: Annotated[
        str,
        typer.Option(help="Transport to the emulator process: unix (seqpacket) or remote."),
    ] = "unix",
    as_json: JsonOpt = False,
) -> None:
    """The cycle in real time against the emulator process: lateness, overruns, compute."""
    from gateway.realtime import RealtimeError, check_realtime
    from tools.bench_realtime import bench_realtime

    scheduling = cycle_scheduling(cpus, rt_priority)
    sim_scheduling = emulator_scheduling(sim_cpus, sim_rt_priority)
    try:
        check_realtime(*scheduling)
        check_realtime(*sim_scheduling)
    except RealtimeError as error:
        fail(str(error), 2)
    results = bench_realtime(
        load_model(profile, calibrated=False).profile,
        str(profile),
        rate or [500.0, 1000.0],
        seconds,
        seed,
        embedded,
        scheduling,
        sim_scheduling,
        serve_over,
    )
    if as_json:
        typer.echo(json.dumps(results))
        return
    for hz, r in results["rates"].items():
        typer.echo(
            f"{results['cables']} cables at {hz} Hz for {r['ticks']} ticks "
            f"({r.get('moves', 0)} moves): {r['overruns']} overruns ({r['overruns_per_min']}/min, "
            f"{r['overrun_percent']} % of deadlines); frames missing on "
            f"{r['ticks_with_missing_frames_percent']} % of ticks"
        )
        if "stopped" in r:
            typer.echo(f"  stopped early: {r['stopped']}")
        typer.echo(f"  {'lateness':10s} {stats_line(r['lateness'])}")
        for stage in ("exchange", "compute", "gateway_us"):
            typer.echo(f"  {stage:10s} {stats_line(r[stage])}")
        for fault in r["faults"]:
            typer.echo(f"  fault: {fault}")


@bench_app.command("telemetry")
def bench_telemetry_cmd(
    ticks: Annotated[int, typer.Option(min=100, max=1_000_000)] = 5000,
    seconds: Annotated[float, typer.Option(min=0.5, max=60)] = 3.0,
    port: Annotated[int, typer.Option(help="Loopback port for the bench session.")] = 17499,
    as_json: JsonOpt = False,
) -> None:
    """Per-tick cost of publishing and recording; zenoh delivery; MCAP size."""
    from tools.bench_telemetry import bench_telemetry

    r = bench_telemetry(port, ticks, seconds)
    if as_json:
        typer.echo(json.dumps(r))
        return
    typer.echo(f"  {'publish':16s} {stats_line(r['publish_us'])}  (state + cables, 8 cables)")
    typer.echo(f"  {'record enqueue':16s} {stats_line(r['record_enqueue_us'])}")
    typer.echo(f"  record thread    {r['record_thread_us']} µs per tick (JSON + MCAP)")
    typer.echo(
        f"  zenoh delivered  {r['delivered_per_s']} state messages/s to a subscriber process "
        f"({r['delivered_fraction']:.1%} of {r['sent_flat_out']} put flat out)"
    )
    typer.echo(f"  MCAP             {r['mcap_MB_per_min']} MB/min at 1 kHz; {r['message_bytes']}")


@bench_app.command("ticker")
def bench_ticker_cmd(
    rate: Annotated[float, typer.Option(min=10, max=5000)] = 1000.0,
    seconds: Annotated[float, typer.Option(min=0.5, max=600)] = 5.0,
    early_us: Annotated[
        float, typer.Option(min=0, max=5000, help="Wake from the loop this early.")
    ] = 1500.0,
    spin_us: Annotated[
        float, typer.Option(min=0, max=5000, help="Busy-spin the last µs (thread sleep before).")
    ] = 100.0,
    as_json: JsonOpt = False,
) -> None:
    """Real-time tick lateness (loop sleep, thread sleep, spin to each absolute deadline)."""
    import asyncio
    import gc

    from gateway.ticker import Ticker

    async def run() -> dict:
        ticker = Ticker(1.0 / rate, early_s=early_us * 1e-6, spin_s=spin_us * 1e-6)
        for _ in range(round(seconds * rate)):
            await ticker.wait()
        return {
            "lateness": ticker.lateness_stats_us(),
            "overruns": ticker.overruns,
            "missed_ticks": ticker.missed_total,
            "ticks": round(seconds * rate),
            "rate_hz": rate,
            "early_us": early_us,
            "spin_us": spin_us,
        }

    gc.collect()
    gc.freeze()
    results = asyncio.run(run())
    if as_json:
        typer.echo(json.dumps(results))
        return
    typer.echo(
        f"{rate:g} Hz, early {early_us:g} µs, spin {spin_us:g} µs: "
        f"lateness {stats_line(results['lateness'])}"
        f"   overruns {results['overruns']} / {results['ticks']} ticks"
    )


@bench_app.command("router")
def bench_router_cmd(
    rate: Annotated[float, typer.Option(min=10, max=5000, help="Paced state rate, Hz.")] = 500.0,
    seconds: Annotated[float, typer.Option(min=0.5, max=60)] = 3.0,
    port: Annotated[int, typer.Option(help="First of two loopback ports.")] = 17497,
    as_json: JsonOpt = False,
) -> None:
    """State through a zenoh router vs direct: delivery, latency p50/p99, messages/s."""
    from tools.bench_router import bench_router

    r = bench_router((port, port + 1), rate, seconds)
    if as_json:
        typer.echo(json.dumps(r))
        return
    for path in ("direct", "routed"):
        p = r[path]
        typer.echo(
            f"  {path:7s} {p['paced_delivered']}/{p['paced_sent']} delivered at {rate:g} Hz, "
            f"latency p50 {p['latency_p50_us']} µs p99 {p['latency_p99_us']} µs "
            f"max {p['latency_max_us']} µs; flat out {p['flat_out_per_s']} msgs/s"
        )
    typer.echo(f"  routed / direct: {r['routed_over_direct']}")


@bench_app.command("commission")
def bench_commission_cmd(
    profile: ProfileOpt = Path("profiles/ipanema1.yaml"),
    seed: int = 1,
    rate: Annotated[
        float | None, typer.Option(min=10, max=5000, help="Cycle rate, Hz (default the profile's).")
    ] = None,
    held_out: Annotated[
        int, typer.Option(min=0, max=500, help="Held-out poses visited before and after.")
    ] = 50,
    platform: Annotated[
        bool, typer.Option(help="Calibrate the platform anchors too (40 poses, ±0.15 rad).")
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Every commissioning procedure in lockstep: wall and simulated time, errors vs truth."""
    from gateway.profile.canplan import with_rate
    from tools.bench_commission import bench_commission
    from tools.commission import CommissionError

    robot = load_model(profile, calibrated=False).profile
    if rate is not None:
        robot = with_rate(robot, rate)
    try:
        results = bench_commission(robot, seed, held_out, platform)
    except CommissionError as error:
        fail(f"bench commission: {error}", 1)
    if as_json:
        typer.echo(json.dumps(results))
        return
    typer.echo(json.dumps(results, indent=2))
