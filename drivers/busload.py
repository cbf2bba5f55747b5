"""CAN frame lengths and the bus-load budget of a cycle (DESIGN §5: bus load is physics).

Exact length of a concrete frame: the bits are laid out as ISO 11898-1:2015 sends them and
the stuff rule is applied (after five equal bits the complement is inserted, the stuff bit
counting toward the next run).

* Classical frame: SOF, identifier (11, or 11 + SRR + IDE + 18), RTR, IDE/r1, r0, DLC, data,
  CRC-15 (x¹⁵+x¹⁴+x¹⁰+x⁸+x⁷+x⁴+x³+1 over the unstuffed bits) — all dynamically stuffed — then
  CRC delimiter, ACK slot and delimiter, EOF (7) and the 3-bit intermission (IFS).
* CAN FD frame: SOF, identifier, RRS, IDE, FDF, res, BRS, ESI, DLC, data are dynamically
  stuffed; then the stuff-count field (3-bit Gray code of the stuff count mod 8 and a parity
  bit) and the CRC-17 (≤ 16 data bytes) or CRC-21 with a fixed stuff bit before the stuff
  count and after every 4 bits, whatever their values; then delimiter, ACK, EOF, IFS. With
  BRS, ESI … CRC run at the data bit rate.

Worst case, classical (Davis, Burns, Bril & Lukkien 2007, eq. 2):
    C = (g + 8s + 13 + ⌊(g + 8s − 1)/4⌋)·τ,  g = 34 (standard) or 54 (extended).
Worst case, FD: the same ⌊(L − 1)/4⌋ bound on the dynamically stuffed part of L bits, the
fixed-stuffed CRC field exactly, each part at its phase's bit rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
_CRC15_POLY = 0x4599
#: CRC delimiter, ACK slot, ACK delimiter, EOF (7), intermission (3).
_TRAILER_BITS = 13


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """One frame on the wire: identifier, payload length and format."""

    arbitration_id: int
    dlc_bytes: int
    extended: bool = False
    fd: bool = False
    brs: bool = False
    remote: bool = False

    def __post_init__(self) -> None:
        limit = 0x1FFFFFFF if self.extended else 0x7FF
        if not 0 <= self.arbitration_id <= limit:
            raise ValueError(f"arbitration id 0x{self.arbitration_id:X} above 0x{limit:X}")
        if self.fd and self.dlc_bytes not in FD_LENGTHS:
            raise ValueError(f"CAN FD payload of {self.dlc_bytes} bytes: expected {FD_LENGTHS}")
        if not self.fd and not 0 <= self.dlc_bytes <= 8:
            raise ValueError(f"classical payload of {self.dlc_bytes} bytes: expected 0..8")
        if self.fd and self.remote:
            raise ValueError("CAN FD has no remote frames")
        if self.brs and not self.fd:
            raise ValueError("bit-rate switch (BRS) needs a CAN FD frame")


@dataclass(frozen=True, slots=True)
class FrameTime:
    """bits: total incl. stuff bits and the 3-bit IFS; nominal_bits/data_bits by phase."""

    bits: int
    nominal_bits: int
    data_bits: int
    time_s: float


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - k)) & 1 for k in range(width)]


def _dlc_code(length: int) -> int:
    return length if length <= 8 else FD_LENGTHS.index(length)


def crc15(bits: list[int]) -> int:
    """CAN CRC-15 of a bit sequence (ISO 11898-1 §10.4.2.6 shift register, init 0)."""
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= _CRC15_POLY
    return crc


def stuff_count(bits: list[int]) -> int:
    """Number of stuff bits the rule inserts into ``bits`` (SOF first)."""
    count, run, last = 0, 0, -1
    for bit in bits:
        if bit == last:
            run += 1
        else:
            run, last = 1, bit
        if run == 5:
            count += 1
            last, run = 1 - bit, 1  # the inserted complement starts the next run
    return count


def _header(frame: FrameSpec) -> list[int]:
    """Arbitration and control bits up to the end of the DLC (unstuffed)."""
    ident = frame.arbitration_id
    if frame.extended:
        bits = [0, *_bits(ident >> 18, 11), 1, 1, *_bits(ident & 0x3FFFF, 18)]
    else:
        bits = [0, *_bits(ident, 11)]
    if frame.fd:
        # RRS (dominant), [IDE if standard], FDF (recessive), res, BRS, ESI (error active)
        control = [0] if frame.extended else [0, 0]
        control += [1, 0, 1 if frame.brs else 0, 0]
    else:
        # RTR, then IDE and r0 (standard) or r1 and r0 (extended; its IDE is in the id)
        control = [1 if frame.remote else 0, 0, 0]
    return bits + control + _bits(_dlc_code(frame.dlc_bytes), 4)


def _arbitration_len(frame: FrameSpec) -> int:
    """Bits sent at the nominal rate before the data phase: SOF … BRS."""
    return len(_header(frame)) - 5  # ESI and the 4 DLC bits run at the data rate


def _fd_crc_field_bits(length: int) -> int:
    """Stuff count (4) + CRC (17/21) + fixed stuff bits before and every 4 bits."""
    crc = 17 if length <= 16 else 21
    return 4 + crc + math.ceil((4 + crc) / 4)


def frame_time(
    frame: FrameSpec,
    data: bytes | None = None,
    bitrate: int = 1_000_000,
    data_bitrate: int | None = None,
) -> FrameTime:
    """Exact stuffed length and duration of ``frame`` carrying ``data`` (zeros if None)."""
    payload = bytes(frame.dlc_bytes) if data is None else bytes(data)
    if len(payload) > frame.dlc_bytes:
        raise ValueError(f"{len(payload)} data bytes do not fit a {frame.dlc_bytes}-byte frame")
    payload = payload.ljust(frame.dlc_bytes, b"\0")
    header = _header(frame)
    body = [] if frame.remote else [b for byte in payload for b in _bits(byte, 8)]
    if not frame.fd:
        stuffed = header + body
        stuffed += _bits(crc15(stuffed), 15)
        bits = len(stuffed) + stuff_count(stuffed) + _TRAILER_BITS
        return FrameTime(bits, bits, 0, bits / bitrate)
    dynamic = header + body
    n_arb = _arbitration_len(frame)
    arb_stuff = stuff_count(dynamic[:n_arb])
    total_stuff = stuff_count(dynamic)
    nominal = n_arb + arb_stuff + _TRAILER_BITS
    data_phase = (
        len(dynamic) - n_arb + (total_stuff - arb_stuff) + _fd_crc_field_bits(frame.dlc_bytes)
    )
    return _fd_time(frame, nominal, data_phase, bitrate, data_bitrate)


def _fd_time(
    frame: FrameSpec, nominal: int, data_phase: int, bitrate: int, data_bitrate: int | None
) -> FrameTime:
    if frame.brs:
        if data_bitrate is None:
            raise ValueError("a BRS frame needs the data-phase bit rate")
        seconds = nominal / bitrate + data_phase / data_bitrate
    else:
        nominal, data_phase = nominal + data_phase, 0
        seconds = nominal / bitrate
    return FrameTime(nominal + data_phase, nominal, data_phase, seconds)


def worst_case_time(
    frame: FrameSpec, bitrate: int = 1_000_000, data_bitrate: int | None = None
) -> FrameTime:
    """Longest the frame can take whatever its identifier and data bits (Davis 2007)."""
    s = 0 if frame.remote else frame.dlc_bytes
    if not frame.fd:
        g = 54 if frame.extended else 34
        bits = g + 8 * s + 13 + (g + 8 * s - 1) // 4
        return FrameTime(bits, bits, 0, bits / bitrate)
    dynamic = len(_header(frame)) + 8 * s
    n_arb = _arbitration_len(frame)
    arb_stuff = (n_arb - 1) // 4
    total_stuff = (dynamic - 1) // 4
    nominal = n_arb + arb_stuff + _TRAILER_BITS
    data_phase = dynamic - n_arb + (total_stuff - arb_stuff) + _fd_crc_field_bits(s)
    return _fd_time(frame, nominal, data_phase, bitrate, data_bitrate)


@dataclass(frozen=True, slots=True)
class BusBudget:
    """Worst-case time the frames of one cycle take on one bus, against its share.

    time_per_cycle_s = Σ worst-case frame times; load = time × rate; the largest feasible
    rate is share / time_per_cycle_s.
    """

    bus: str
    bitrate: int
    data_bitrate: int | None
    frames: int
    time_per_cycle_s: float
    rate_hz: float
    share: float

    @property
    def load(self) -> float:
        return self.time_per_cycle_s * self.rate_hz

    @property
    def max_rate_hz(self) -> float:
        return self.share / self.time_per_cycle_s if self.time_per_cycle_s > 0 else math.inf

    @property
    def fits(self) -> bool:
        return self.time_per_cycle_s <= self.share / self.rate_hz

    def verdict(self) -> str:
        period_us = 1e6 / self.rate_hz
        numbers = (
            f"{self.frames} frames take {self.time_per_cycle_s * 1e6:.0f} µs worst case "
            f"of the {period_us:.0f} µs period at {self.rate_hz:g} Hz "
            f"({100 * self.load:.0f} % load, limit {100 * self.share:.0f} %); "
            f"max rate {self.max_rate_hz:.0f} Hz"
        )
        return ("fits: " if self.fits else "does not fit: ") + numbers


def bus_budget(
    bus: str,
    frames: list[FrameSpec],
    rate_hz: float,
    share: float,
    bitrate: int,
    data_bitrate: int | None = None,
) -> BusBudget:
    total = sum(worst_case_time(f, bitrate, data_bitrate).time_s for f in frames)
    return BusBudget(bus, bitrate, data_bitrate, len(frames), total, rate_hz, share)
