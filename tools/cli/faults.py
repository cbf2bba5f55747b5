"""`cdpr-gateway faults ...`: the fault-injection harness (list, run, matrix, campaign)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from tools.cli.options import JsonOpt, load_model
from tools.cli.output import fail

faults_app = typer.Typer(
    no_args_is_help=True,
    help="Fault injection against the emulator, scored on its truth (README: Fault scenarios).",
)

ProfilesOpt = Annotated[
    list[Path], typer.Option("--profile", "-p", help="Robot profile YAML (repeat for several).")
]
RateOpt = Annotated[
    float | None,
    typer.Option(
        min=10,
        max=5000,
        help="Cycle rate, Hz (default: the profile's; in real time the one `run` would choose).",
    ),
]
ReportOpt = Annotated[
    Path | None, typer.Option(help="Write the report (JSON, Markdown, PNG) into this directory.")
]


def _seeds(text: str) -> list[int]:
    """'1-20', '3', '1,4,9' → seeds."""
    out: list[int] = []
    try:
        for part in text.split(","):
            low, _, high = part.strip().partition("-")
            first, last = int(low), int(high or low)
            if last < first:
                raise ValueError
            out += range(first, last + 1)
    except ValueError:
        fail(f"--seeds {text!r}: expected N, N-M or a comma list of them", 2)
    return out


def _robots(profiles: list[Path], rate: float | None, realtime: bool = False) -> list[Any]:
    """The profiles at ``rate`` (default theirs); in real time at the rate `run` would
    choose on this machine (a --rate that does not fit is refused, exit 2)."""
    from tools.rate_fit import RateError, bus_refusal, choose_rate, with_rate

    robots = []
    for path in profiles:
        robot = load_model(path, calibrated=False).profile
        if realtime:
            try:
                choice = choose_rate(robot, rate, embedded=True, realtime=True)
            except RateError as error:
                fail(f"{robot.name}: {error}", 2)
            typer.echo(f"{robot.name}: {choice.rate_hz:g} Hz ({choice.why})", err=True)
            rate_hz = choice.rate_hz
        else:
            rate_hz = rate if rate is not None else robot.can.cycle_rate_hz
        robot = with_rate(robot, rate_hz)
        refusal = bus_refusal(robot)
        if refusal is not None:
            fail(f"--rate {rate_hz:g} on {robot.name}: {refusal}", 2)
        robots.append(robot)
    return robots


def _scenarios(paths: list[Path]) -> list[Any]:
    from simhw.faults import ScenarioError
    from simhw.scenario import load_scenario

    files = []
    for path in paths:
        try:
            files.append(load_scenario(path))
        except ScenarioError as error:
            fail(str(error), 2)
    return files


@faults_app.command("list")
def list_cmd(as_json: JsonOpt = False) -> None:
    """Every fault kind: target, parameters (unit, range), the verdict rules meant to catch
    it."""
    from simhw.faults import catalogue

    kinds = catalogue()
    if as_json:
        typer.echo(json.dumps(kinds))
        return
    for k in kinds:
        typer.echo(
            f"{k['kind']}  ({k['target'] or 'platform'})  caught by {', '.join(k['caught_by'])}"
        )
        if k["about"]:
            typer.echo(f"    {k['about']}")
        for p in k["parameters"]:
            if p["name"] in ("at_s", "duration_s"):
                continue
            low = "" if p["min"] is None else f"{p['min']:g} {'<' if p['min_exclusive'] else '≤'} "
            high = "" if p["max"] is None else f" {'<' if p['max_exclusive'] else '≤'} {p['max']:g}"
            choice = f" one of {p['enum']}" if p["enum"] else ""
            unit = f" [{p['unit']}]" if p["unit"] else ""
            default = "" if p["required"] else f" (default {p['default']})"
            typer.echo(f"    {low}{p['name']}{high}{unit}{choice}{default}")
    typer.echo("every kind: at_s [s] ≥ 0 (default 0), duration_s [s] > 0 (default: stays)")


@faults_app.command("run")
def run_cmd(
    scenarios: Annotated[list[Path], typer.Argument(help="Scenario YAML files.")],
    profile: ProfilesOpt,
    seeds: Annotated[str, typer.Option(help="Seeds: N, N-M or a comma list.")] = "1",
    slowdown: Annotated[
        float | None,
        typer.Option(min=0.1, help="Charge each tick K× its measured compute (a slower machine)."),
    ] = None,
    realtime: Annotated[
        bool, typer.Option(help="On a real clock, the emulator in this process.")
    ] = False,
    rate: RateOpt = None,
    report: ReportOpt = None,
    record: Annotated[
        Path | None, typer.Option(help="An MCAP per run in this directory (faults on /faults).")
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Run each scenario's cases on each profile and seed and score them against their
    ``expect`` block; exit 1 when any expectation fails (each failure on its own line)."""
    from gateway.clock import Slowdown
    from simhw.faults import ScenarioError
    from simhw.harness import run_case
    from simhw.matrix import Cell, write_matrix

    if realtime and slowdown is not None:
        fail("--slowdown: a real-time run goes at this machine's own speed", 2)
    files = _scenarios(scenarios)
    robots = _robots(profile, rate, realtime)
    cells, failed = [], 0
    for robot in robots:
        for f in files:
            try:
                cases = f.cases(robot)
            except ScenarioError as error:
                fail(str(error), 2)
            if not cases:
                typer.echo(f"skip {f.scenario.name} on {robot.name}: not written for it", err=True)
            for case in cases:
                for seed in _seeds(seeds):
                    path = (
                        None
                        if record is None
                        else record / f"{robot.name}-{case.label}-{seed}.mcap"
                    )
                    outcome = run_case(
                        robot,
                        case,
                        seed,
                        Slowdown(slowdown) if slowdown else None,
                        realtime,
                        path,
                    )
                    cells.append(Cell(f.scenario.name, case.label, robot.name, outcome))
                    failed += not outcome.passed
                    if not as_json:
                        _say(outcome)
    if as_json:
        typer.echo(json.dumps([c.outcome.summary() for c in cells if c.outcome]))
    if report is not None:
        for path in write_matrix(cells, report):
            typer.echo(f"wrote {path}", err=True)
    if failed:
        typer.echo(f"{failed} of {len(cells)} run(s) did not meet their expectations", err=True)
        raise typer.Exit(1)


def _say(o: Any) -> None:
    latency = ", ".join(
        f"{k} {'not raised' if v is None else f'{v:.1f} ms'}" for k, v in o.latency_ms.items()
    )
    typer.echo(
        f"{'pass' if o.passed else 'FAIL'}  {o.profile} {o.case} seed {o.seed} @ {o.rate_hz:g} Hz: "
        f"{latency or 'no verdict expected'}; {o.reaction}; deviation "
        f"{o.max_deviation_m * 1e3:.2f} mm, peak {o.peak_tension_N:.0f} N"
    )
    for line in o.failures:
        typer.echo(f"      {line}")


@faults_app.command("matrix")
def matrix_cmd(
    profile: ProfilesOpt,
    scenarios: Annotated[
        list[Path] | None,
        typer.Option("--scenario", help="Scenario files (default: the shipped library)."),
    ] = None,
    fast: Annotated[bool, typer.Option(help="Skip the scenarios marked slow.")] = False,
    rate: RateOpt = None,
    seed: int = 1,
    report: ReportOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """The library on every profile: detected, latency (ms, ticks), true deviation, peak
    tension, reaction, extra verdicts — as JSON, Markdown and a PNG heat map (--report)."""
    from simhw.matrix import markdown, run_matrix, write_matrix
    from simhw.scenario import library

    files = _scenarios(scenarios or library())
    if fast:
        files = [f for f in files if not f.scenario.slow]
    robots = _robots(profile, rate)
    progress = None if as_json else (lambda what: typer.echo(f"  {what}", err=True))
    cells = run_matrix(files, robots, seed, progress)
    rows = [c.row() for c in cells]
    if as_json:
        typer.echo(json.dumps(rows))
    else:
        typer.echo(markdown(rows))
    if report is not None:
        for path in write_matrix(cells, report):
            typer.echo(f"wrote {path}", err=True)
    if any(r.get("passed") is False for r in rows):
        raise typer.Exit(1)


@faults_app.command("campaign")
def campaign_cmd(
    profile: Annotated[Path, typer.Option("--profile", "-p", help="Robot profile YAML.")],
    runs: Annotated[int, typer.Option(min=1, max=100_000)] = 100,
    seed: int = 1,
    rate: RateOpt = None,
    report: ReportOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Random runs (kind, target, time, magnitude, start, overruns; a quarter fault-free):
    detection rate, false-alarm rate (Wilson 95 %), latency distribution. Exit 1 on any
    false alarm."""
    from simhw.campaign import run_campaign

    (robot,) = _robots([profile], rate)

    def progress(run: Any) -> None:
        if not as_json and (run.index + 1) % 10 == 0:
            typer.echo(f"  {run.index + 1}/{runs}", err=True)

    summary = run_campaign(robot, runs, seed, progress).summary()
    text = json.dumps(summary, indent=None if as_json else 1)
    typer.echo(text)
    if report is not None:
        report.mkdir(parents=True, exist_ok=True)
        (report / "campaign.json").write_text(json.dumps(summary, indent=1))
        typer.echo(f"wrote {report / 'campaign.json'}", err=True)
    if summary["false_alarm_rate"]["k"]:
        raise typer.Exit(1)
