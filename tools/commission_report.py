"""The commissioning report: JSON (everything), Markdown (what an integrator reads) and a
PNG (rest-pose residuals before/after; identified vs nominal anchors, shifts magnified)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

ANCHOR_SHIFT_SCALE = 100.0
"""The anchor plot draws each shift this many times its length."""


def write_report(summary: dict[str, Any], directory: Path, stem: str) -> list[Path]:
    """``stem``.json, .md and .png in ``directory``; the paths written."""
    directory.mkdir(parents=True, exist_ok=True)
    json_path = directory / f"{stem}.json"
    json_path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    md_path = directory / f"{stem}.md"
    md_path.write_text(markdown(summary), encoding="utf-8")
    png_path = directory / f"{stem}.png"
    plot(summary, png_path)
    return [json_path, md_path, png_path]


def _mm(x: float) -> str:
    return f"{x * 1e3:.3f}"


def markdown(summary: dict[str, Any]) -> str:
    lines = [f"# Commissioning of {summary['robot']}", ""]
    for key in ("calibration_file", "wfw_map"):
        if summary.get(key):
            lines.append(f"- {key.replace('_', ' ')}: `{summary[key]}`")
    for name, t in summary.get("timings", {}).items():
        simulated = f"{t['simulated_s']:.1f} s simulated, " if "simulated_s" in t else ""
        lines.append(f"- {name}: {simulated}{t['wall_s']:.1f} s wall")
    lines.append("")
    for report in summary["reports"]:
        lines += _section(report)
    truth = summary.get("truth")
    if truth:
        lines += [
            "## Against the emulator's truth (scoring only)",
            "",
            "```",
            json.dumps(truth, indent=2),
            "```",
            "",
        ]
    if summary.get("verdicts"):
        lines += ["## Verdicts", ""] + [f"- {v}" for v in summary["verdicts"]] + [""]
    return "\n".join(lines)


def _section(report: dict[str, Any]) -> list[str]:
    kind = report["procedure"]
    out = [f"## {kind}", ""]
    if "residual_rms_m" in report:
        out.append(
            f"- {report['rest_poses']} rest poses; length residual rms "
            f"{_mm(report['residual_before_rms_m'])} → {_mm(report['residual_rms_m'])} mm; "
            f"condition {report['condition']:.3g}"
        )
    if kind in ("home", "retension"):
        pose = ", ".join(f"{x:.5f}" for x in report["pose"])
        std = ", ".join(f"{a} {v * 1e3:.3f}" for a, v in report["pose_std"].items())
        out += [f"- pose [{pose}]", f"- σ (mm, mrad): {std}"]
    if kind == "calibrate":
        out += [
            "",
            "| cable | nominal (m) | calibrated (m) | shift (mm) | σ (mm) |",
            "|---|---|---|---|---|",
        ]
        for name, new in report["base_anchors_m"].items():
            old = report["nominal_base_anchors_m"][name]
            shift = float(np.linalg.norm(np.subtract(new, old)))
            sigma = max(report["base_anchor_std_m"][name])
            out.append(
                f"| {name} | {_vec(old)} | {_vec(new)} | {shift * 1e3:.2f} | {sigma * 1e3:.3f} |"
            )
    if kind == "loadcells":
        out += ["", "| cable | offset (N) | σ (N) | gain | σ |", "|---|---|---|---|---|"]
        for name, offset in report["offset_N"].items():
            out.append(
                f"| {name} | {offset:.2f} | {report['offset_std_N'][name]:.2f} | "
                f"{report['gain'][name]:.4f} | {report['gain_std'][name]:.4f} |"
            )
        out.append(
            f"- wrench residual rms {report['residual_before_rms_N']:.2f} → "
            f"{report['residual_rms_N']:.2f} N"
        )
        out += [f"- **bad**: {b}" for b in report["bad"]]
    if kind == "retension":
        out += ["", "| cable | creep (mm) | since calibration (mm) |", "|---|---|---|"]
        for name, c in report["creep_m"].items():
            out.append(
                f"| {name} | {c * 1e3:.3f} | {report['cumulative_creep_m'][name] * 1e3:.3f} |"
            )
        out += [f"- **{line}**" for line in report["inspect"]]
    return [*out, ""]


def _vec(v: list[float]) -> str:
    return "[" + ", ".join(f"{x:.4f}" for x in v) + "]"


def plot(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    reports = [r for r in summary["reports"] if "residual_before_m" in r or "offset_N" in r]
    last = reports[-1] if reports else summary["reports"][-1]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    left, right = axes
    if "residual_before_m" in last:
        before = np.abs(np.array(last["residual_before_m"])).max(axis=1) * 1e3
        after = np.abs(np.array(last["residual_after_m"])).max(axis=1) * 1e3
        k = np.arange(1, before.size + 1)
        left.semilogy(k, before, "o-", label="nominal geometry")
        left.semilogy(k, np.maximum(after, 1e-6), "s-", label="calibrated")
        left.set_xlabel("rest pose")
        left.set_ylabel("largest length residual (mm)")
        left.set_title("residuals before / after")
        left.legend()
        nominal = np.array(list(last["nominal_base_anchors_m"].values()))
        new = np.array(list(last["base_anchors_m"].values()))
        right.scatter(nominal[:, 0], nominal[:, 1], marker="o", label="nominal")
        shifted = nominal + ANCHOR_SHIFT_SCALE * (new - nominal)
        right.scatter(shifted[:, 0], shifted[:, 1], marker="x", label="identified")
        for a, b in zip(nominal, shifted, strict=True):
            right.annotate("", b[:2], a[:2], arrowprops={"arrowstyle": "->"})
        right.set_title(f"base anchors (x, y), shifts ×{ANCHOR_SHIFT_SCALE:g}")
        right.set_xlabel("x (m)")
        right.set_ylabel("y (m)")
        right.legend()
    elif "offset_N" in last:
        names = list(last["offset_N"])
        left.bar(
            names,
            [last["offset_N"][n] for n in names],
            yerr=[last["offset_std_N"][n] for n in names],
        )
        left.set_ylabel("identified offset (N)")
        left.set_title("load-cell offsets")
        right.bar(names, [last["gain"][n] - 1.0 for n in names])
        right.set_ylabel("gain − 1")
        right.set_title("load-cell gains")
    else:
        values = last.get("creep_m") or last.get("offsets_m", {})
        names = list(values)
        left.bar(names, [values[n] * 1e3 for n in names])
        left.set_ylabel("creep (mm)" if "creep_m" in last else "length offset (mm)")
        left.set_title(last["procedure"])
        std = last.get("pose_std", {})
        right.bar(list(std), [v * 1e3 for v in std.values()])
        right.set_ylabel("pose σ (mm, mrad)")
        right.set_title("pose uncertainty")
    fig.suptitle(f"{summary['robot']}: {' → '.join(r['procedure'] for r in summary['reports'])}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
