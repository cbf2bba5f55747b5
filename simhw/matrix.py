"""The fault matrix: every case of a scenario library on every profile, scored by the
harness, and its report (JSON, Markdown, a PNG heat map)."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gateway.profile.schema import Robot
from simhw.faults import ScenarioError
from simhw.harness import Outcome, run_case
from simhw.scenario import Case, ScenarioFile


@dataclass(frozen=True)
class Cell:
    """One (case, profile) of the matrix; ``outcome`` None when the case does not apply to
    the profile (written for other robots, or needs more redundancy)."""

    scenario: str
    case: str
    profile: str
    outcome: Outcome | None
    why_not: str = "not written for this robot"

    def row(self) -> dict[str, Any]:
        o = self.outcome
        if o is None:
            return {
                "scenario": self.scenario,
                "case": self.case,
                "profile": self.profile,
                "not_run": self.why_not,
            }
        latencies = [v for v in o.latency_ms.values() if v is not None]
        return {
            "scenario": self.scenario,
            "case": self.case,
            "profile": self.profile,
            "passed": o.passed,
            "detected": (
                all(v is not None for v in o.latency_ms.values()) if o.latency_ms else None
            ),
            "latency_ms": max(latencies) if latencies else None,
            "latency_ticks": (round(max(latencies) * 1e-3 * o.rate_hz, 1) if latencies else None),
            "max_deviation_m": o.max_deviation_m,
            "peak_tension_N": o.peak_tension_N,
            "reaction": o.reaction,
            "expected_reaction": o.expected_reaction,
            "extra_verdicts": [v.message for v in o.verdicts if not _expected(o, v.rule, v.cable)],
            "consequences": sum(v.cause is not None for v in o.verdicts),
            "failures": o.failures,
            "rate_hz": o.rate_hz,
        }


def _expected(o: Outcome, rule: str, cable: str | None) -> bool:
    for key in o.latency_ms:
        rules, _, on = key.partition(" ")
        if rule in rules.split("|") and on in ("", cable):
            return True
    return False


def cases_for(files: Iterable[ScenarioFile], robot: Robot) -> list[tuple[ScenarioFile, Case]]:
    return [(f, case) for f in files for case in f.cases(robot)]


def run_matrix(
    files: list[ScenarioFile],
    robots: list[Robot],
    seed: int = 1,
    progress: Callable[[str], None] | None = None,
) -> list[Cell]:
    """Each file's cases on each robot (at the rate it carries), in lockstep."""
    cells = []
    for robot in robots:
        for f in files:
            try:
                cases = f.cases(robot)
            except ScenarioError as error:  # written for other robots: said, not run
                cells.append(Cell(f.scenario.name, f.scenario.name, robot.name, None, str(error)))
                continue
            if not cases:
                cells.append(Cell(f.scenario.name, f.scenario.name, robot.name, None))
            for case in cases:
                if progress is not None:
                    progress(f"{robot.name}: {case.label}")
                cells.append(
                    Cell(f.scenario.name, case.label, robot.name, run_case(robot, case, seed))
                )
    return cells


def write_matrix(cells: list[Cell], directory: Path) -> list[Path]:
    """``matrix.json``, ``matrix.md`` and ``matrix.png`` in ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    rows = [c.row() for c in cells]
    paths = [directory / "matrix.json", directory / "matrix.md", directory / "matrix.png"]
    paths[0].write_text(json.dumps(rows, indent=1))
    paths[1].write_text(markdown(rows))
    heat_map(rows, paths[2])
    return paths


def markdown(rows: list[dict[str, Any]]) -> str:
    head = (
        "| case | profile | detected | latency ms (ticks) | max deviation mm | peak N "
        "| reaction | other verdicts (consequences) | result |\n"
        "|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        if "passed" not in r:
            why = r["not_run"].splitlines()[-1].strip()
            lines.append(f"| {r['case']} | {r['profile']} | n/a | | | | | | {why} |")
            continue
        latency = (
            "—" if r["latency_ms"] is None else f"{r['latency_ms']:.1f} ({r['latency_ticks']:g})"
        )
        reaction = r["reaction"]
        if reaction != r["expected_reaction"]:
            reaction += f" (expected {r['expected_reaction']})"
        result = "pass" if r["passed"] else "FAIL: " + "; ".join(r["failures"])[:200]
        lines.append(
            f"| {r['case']} | {r['profile']} | {_yes(r['detected'])} | {latency} "
            f"| {r['max_deviation_m'] * 1e3:.2f} | {r['peak_tension_N']:.0f} | {reaction} "
            f"| {len(r['extra_verdicts'])} ({r['consequences']}) | {result} |"
        )
    return head + "\n".join(lines) + "\n"


def _yes(flag: bool | None) -> str:
    return "—" if flag is None else "yes" if flag else "no"


def heat_map(rows: list[dict[str, Any]], path: Path) -> None:
    """Cases × profiles: green pass, red fail, grey not applicable; the detection latency
    (ms) written in each cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cases = list(dict.fromkeys(r["case"] for r in rows))
    profiles = list(dict.fromkeys(r["profile"] for r in rows))
    grid = np.full((len(cases), len(profiles)), np.nan)
    text = [["" for _ in profiles] for _ in cases]
    for r in rows:
        i, j = cases.index(r["case"]), profiles.index(r["profile"])
        if "passed" in r:
            grid[i, j] = 1.0 if r["passed"] else 0.0
            if r["latency_ms"] is not None:
                text[i][j] = f"{r['latency_ms']:.0f}"
    fig, ax = plt.subplots(figsize=(2 + 1.6 * len(profiles), 1 + 0.28 * len(cases)))
    cmap = matplotlib.colors.ListedColormap(["#d9534f", "#5cb85c"])
    cmap.set_bad("#dddddd")
    ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, vmin=0, vmax=1, aspect="auto")
    ax.set_xticks(range(len(profiles)), profiles)
    ax.set_yticks(range(len(cases)), cases, fontsize=7)
    for i in range(len(cases)):
        for j in range(len(profiles)):
            ax.text(j, i, text[i][j], ha="center", va="center", fontsize=7)
    ax.set_title("fault matrix: pass (green) / fail (red), detection latency ms")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
