"""`cdpr-gateway replay FILE`: what a recorded run did, and optionally its plot."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from gateway.recorder import read_messages


def summarize(path: Path) -> dict[str, Any]:
    """Duration, message counts, modes, injected faults, fault and warning verdicts,
    tension extremes per cable
    and the largest gap between pose command and estimate (m) — from a finished or a killed
    file."""
    counts: dict[str, int] = {}
    times: list[float] = []
    modes: list[str] = []
    faults, warnings, injected = [], [], []
    low: dict[str, float] = {}
    high: dict[str, float] = {}
    gap = 0.0
    for topic, body in read_messages(path):
        counts[topic] = counts.get(topic, 0) + 1
        if topic == "/state":
            times.append(body["time_s"])
            if not modes or modes[-1] != body["mode"]:
                modes.append(body["mode"])
            cmd, est = body["pose_command"], body["pose_estimate"]
            dim = min(3, len(cmd))
            if body["mode"] in ("moving", "holding") and None not in cmd[:dim] + est[:dim]:
                gap = max(gap, float(np.linalg.norm(np.subtract(cmd[:dim], est[:dim]))))
        elif topic == "/cables":
            for c in body["cables"]:
                t = c["tension_measured_N"]
                if t is not None:
                    low[c["name"]] = min(low.get(c["name"], t), t)
                    high[c["name"]] = max(high.get(c["name"], t), t)
        elif topic == "/faults":
            injected.append(
                f"{body['time_s']:.3f} {'applied' if body['on'] else 'reverted'} "
                f"{_fault_text(body['fault'])}"
            )
        elif topic == "/events" and body["verdict"] is not None:
            target = faults if body["verdict"]["severity"] == "fault" else warnings
            target.append(f"{body['time_s']:.3f} {body['message']}")
    return {
        "file": str(path),
        "duration_s": (times[-1] - times[0]) if times else 0.0,
        "messages": counts,
        "modes": modes,
        "injected": injected,
        "faults": faults,
        "warnings": warnings,
        "tension_min_N": low,
        "tension_max_N": high,
        "max_command_estimate_gap_m": gap,
    }


def _fault_text(fault: dict[str, Any]) -> str:
    rest = {k: v for k, v in fault.items() if k not in ("kind", "at_s") and v is not None}
    return f"{fault['kind']} " + " ".join(f"{k}={v}" for k, v in rest.items())


def _num(value: float | None) -> float:
    return np.nan if value is None else value


def plot(path: Path, out: Path) -> None:
    """Tensions, unstretched lengths and pose against time, one PNG; injected faults (red)
    and verdicts (orange) as dashed lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_cab, tension, length, names = [], [], [], []
    t_state, pose = [], []
    marks: list[tuple[float, str, str]] = []
    for topic, body in read_messages(path):
        if topic == "/faults" and body["on"]:
            marks.append((body["time_s"], "tab:red", body["kind"]))
        elif topic == "/events" and body["verdict"] is not None:
            marks.append((body["time_s"], "tab:orange", body["verdict"]["rule"]))
        if topic == "/cables":
            names = [c["name"] for c in body["cables"]]
            t_cab.append(body["time_s"])
            tension.append(
                [
                    np.nan if c["tension_measured_N"] is None else c["tension_measured_N"]
                    for c in body["cables"]
                ]
            )
            length.append(
                [
                    np.nan if c["unstretched_command_m"] is None else c["unstretched_command_m"]
                    for c in body["cables"]
                ]
            )
        elif topic == "/state":
            t_state.append(body["time_s"])
            pose.append([_num(v) for v in body["pose_estimate"]])
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(10, 9))
    for ax, t, data, label in (
        (axes[0], t_cab, tension, "tension (N)"),
        (axes[1], t_cab, length, "unstretched length cmd (m)"),
        (axes[2], t_state, pose, "pose estimate (m, rad)"),
    ):
        if t:
            ax.plot(np.asarray(t) - t[0], np.asarray(data))
        ax.set_ylabel(label)
        ax.grid(True)
    origin = t_cab[0] if t_cab else 0.0
    seen: set[str] = set()
    for when, colour, label in marks:  # injected faults red, verdicts orange
        for ax in axes:
            ax.axvline(when - origin, color=colour, lw=0.8, ls="--")
        if label not in seen:
            seen.add(label)
            axes[0].annotate(
                label,
                (when - origin, 1.0),
                xycoords=("data", "axes fraction"),
                rotation=90,
                va="top",
                fontsize="x-small",
                color=colour,
            )
    if names:
        axes[0].legend(names, ncol=4, fontsize="small")
    axes[2].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
