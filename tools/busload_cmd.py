"""`cdpr-gateway busload`: frame lengths and the per-bus budget of a profile."""

from __future__ import annotations

from typing import Any

from drivers.busload import FD_LENGTHS, FrameSpec, frame_time, worst_case_time
from gateway.profile.canplan import bus_budgets
from gateway.profile.schema import Robot
from tools.cli.output import UsageError


def parse_id(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise UsageError(f"--id: expected an integer like 0x181, got {text!r}") from None


def parse_data(text: str) -> bytes:
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise UsageError(f"--data: expected hex bytes like 0011aabb, got {text!r}") from None


def frame_report(
    arbitration_id: int,
    data: bytes,
    extended: bool,
    fd: bool,
    brs: bool,
    remote: bool,
    dlc: int | None,
    bitrate: int,
    data_bitrate: int | None,
) -> dict[str, Any]:
    length = len(data) if dlc is None else dlc
    if fd and length not in FD_LENGTHS:
        length = next(n for n in FD_LENGTHS if n >= length) if length <= 64 else length
    try:
        spec = FrameSpec(arbitration_id, length, extended, fd, brs, remote)
        exact = frame_time(spec, None if remote else data, bitrate, data_bitrate)
        worst = worst_case_time(spec, bitrate, data_bitrate)
    except ValueError as error:
        raise UsageError(f"frame: {error}") from None
    return {
        "id": arbitration_id,
        "extended": extended,
        "fd": fd,
        "brs": brs,
        "remote": remote,
        "dlc_bytes": length,
        "bits": exact.bits,
        "nominal_bits": exact.nominal_bits,
        "data_phase_bits": exact.data_bits,
        "worst_case_bits": worst.bits,
        "time_us": round(exact.time_s * 1e6, 4),
        "worst_case_time_us": round(worst.time_s * 1e6, 4),
    }


def profile_report(robot: Robot) -> dict[str, Any]:
    budgets = bus_budgets(robot)
    return {
        "profile": robot.name,
        "protocol": robot.can.protocol,
        "cycle_rate_hz": robot.can.cycle_rate_hz,
        "max_bus_share": robot.can.max_bus_share,
        "fits": all(b.fits for b in budgets),
        "buses": [
            {
                "bus": b.bus,
                "bitrate": b.bitrate,
                "data_bitrate": b.data_bitrate,
                "frames_per_cycle": b.frames,
                "time_per_cycle_us": round(b.time_per_cycle_s * 1e6, 2),
                "load_percent": round(100 * b.load, 2),
                "max_rate_hz": round(b.max_rate_hz, 1),
                "fits": b.fits,
                "verdict": b.verdict(),
            }
            for b in budgets
        ],
    }


def render_profile(report: dict[str, Any]) -> str:
    lines = [
        f"{report['profile']}: {report['protocol']} at {report['cycle_rate_hz']:g} Hz, "
        f"limit {100 * report['max_bus_share']:.0f} % of the period per bus",
        f"{'bus':8s} {'bit rate':>16s} {'frames':>6s} {'µs/cycle':>9s} {'load':>7s} "
        f"{'max Hz':>8s}  verdict",
    ]
    for b in report["buses"]:
        rate = f"{b['bitrate'] / 1e6:g}M" + (
            f"/{b['data_bitrate'] / 1e6:g}M FD" if b["data_bitrate"] else ""
        )
        lines.append(
            f"{b['bus']:8s} {rate:>16s} {b['frames_per_cycle']:6d} "
            f"{b['time_per_cycle_us']:9.1f} {b['load_percent']:6.1f}% "
            f"{b['max_rate_hz']:8.0f}  {'ok' if b['fits'] else 'TOO SLOW'}"
        )
    return "\n".join(lines)
