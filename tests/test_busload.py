"""Bit-exact CAN frame lengths and the bus budget (DESIGN §5), against hand counts, an
independent bit-string oracle (polynomial division for the CRC, regex for stuffing) and the
Davis et al. (2007) worst-case formula."""

from __future__ import annotations

import json
import re

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from drivers.busload import FD_LENGTHS, FrameSpec, bus_budget, frame_time, worst_case_time
from drivers.protocol import cia402
from tests.conftest import PROFILES
from tools.cli import app


def crc15_by_division(bits: str) -> str:
    """Remainder of M(x)·x¹⁵ / G(x), G = 0xC599 (x¹⁵+x¹⁴+x¹⁰+x⁸+x⁷+x⁴+x³+1)."""
    value = int(bits, 2) << 15 if bits else 0
    poly = 0xC599
    for shift in range(value.bit_length() - 16, -1, -1):
        if value >> (shift + 15) & 1:
            value ^= poly << shift
    return format(value, "015b")


def stuffed(bits: str) -> str:
    """Insert the complement after every run of five equal bits (runs include stuff bits)."""
    out, run = "", ""
    for bit in bits:
        out += bit
        run = run + bit if run.endswith(bit) else bit
        if len(run) == 5:
            complement = "1" if bit == "0" else "0"
            out += complement
            run = complement
    return out


def classical_bits(
    ident: int, data: bytes, extended: bool = False, rtr: bool = False, dlc: int | None = None
) -> int:
    """Total frame bits incl. IFS, from the frame layout written out as a bit string."""
    n = len(data) if dlc is None else dlc
    if extended:
        head = "0" + format(ident >> 18, "011b") + "11" + format(ident & 0x3FFFF, "018b")
        head += ("1" if rtr else "0") + "00"
    else:
        head = "0" + format(ident, "011b") + ("1" if rtr else "0") + "00"
    body = head + format(n, "04b") + "".join(format(b, "08b") for b in data)
    return len(stuffed(body + crc15_by_division(body))) + 1 + 2 + 7 + 3


def test_all_dominant_frame_by_hand() -> None:
    # ID 0, DLC 0: SOF..DLC are 19 zeros and the CRC of zeros is 0: 34 zeros in a row,
    # a stuff bit after every fifth → 6; 34 + 6 + 13 (delimiter, ACK, EOF, IFS) = 53.
    assert frame_time(FrameSpec(0, 0)).bits == 53
    assert classical_bits(0, b"") == 53


@pytest.mark.parametrize(
    "spec, data",
    [
        (FrameSpec(0x181, 8), bytes(8)),  # all-zero 8-byte payload
        (FrameSpec(0x181, 8), bytes.fromhex("0011223344556677")),
        (FrameSpec(0x080, 0), b""),  # SYNC without counter
        (FrameSpec(0x080, 1), b"\x05"),  # SYNC with counter
        (FrameSpec(0x7FF, 8), b"\xff" * 8),  # all recessive
        (FrameSpec(0x1ABCDE12, 8, extended=True), bytes.fromhex("deadbeef00000000")),
    ],
)
def test_exact_length_matches_the_bit_string_oracle(spec: FrameSpec, data: bytes) -> None:
    expected = classical_bits(spec.arbitration_id, data, spec.extended)
    assert frame_time(spec, data).bits == expected


def test_remote_frame_has_no_data_field_but_keeps_its_dlc() -> None:
    spec = FrameSpec(0x701, 1, remote=True)  # a node-guarding RTR asks for 1 byte
    assert frame_time(spec).bits == classical_bits(0x701, b"", rtr=True, dlc=1)
    assert worst_case_time(spec).bits == 34 + 13 + (34 - 1) // 4


def test_worst_case_formula_of_davis_2007() -> None:
    # (g + 8s + 13 + ⌊(g + 8s − 1)/4⌋): 8 bytes standard 135, extended 160; 0 bytes 55.
    assert worst_case_time(FrameSpec(0x181, 8)).bits == 135
    assert worst_case_time(FrameSpec(0x181, 8, extended=True)).bits == 160
    assert worst_case_time(FrameSpec(0x080, 0)).bits == 55
    assert worst_case_time(FrameSpec(0x181, 8)).time_s == pytest.approx(135e-6)


@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_exact_lies_between_unstuffed_and_worst_case(ident: int, data: bytes) -> None:
    spec = FrameSpec(ident, len(data))
    exact = frame_time(spec, data).bits
    assert 47 + 8 * len(data) <= exact <= worst_case_time(spec).bits
    assert exact == classical_bits(ident, data)


@given(st.integers(0, 0x7FF), st.sampled_from(FD_LENGTHS), st.randoms(use_true_random=False))
def test_fd_exact_lies_within_its_bound(ident: int, length: int, rnd) -> None:
    data = bytes(rnd.getrandbits(8) for _ in range(length))
    spec = FrameSpec(ident, length, fd=True, brs=True)
    exact = frame_time(spec, data, 1_000_000, 5_000_000)
    worst = worst_case_time(spec, 1_000_000, 5_000_000)
    assert exact.bits <= worst.bits and exact.time_s <= worst.time_s
    crc_field = 4 + (17 if length <= 16 else 21) + (6 if length <= 16 else 7)
    assert exact.data_bits >= 5 + 8 * length + crc_field


def test_fd_frame_at_1_and_5_mbit_by_hand() -> None:
    # ID 0x181: SOF..BRS = 17 nominal bits, one stuff bit (SOF + '00' + six zeros of
    # '000000' → run of 5 after 0011 0000 0), + 13 trailer bits = 31 at 1 Mbit/s.
    # Data phase: ESI + DLC (5) + 64 data bits + dynamic stuffing + stuff count (4) +
    # CRC-17 + 6 fixed stuff bits.  All-zero data: ESI 0, DLC 1000, then 64 zeros: the
    # zeros after DLC '1000' run 3 + 64 = 67, preceded by a run that started in the header.
    spec = FrameSpec(0x181, 8, fd=True, brs=True)
    t = frame_time(spec, bytes(8), 1_000_000, 5_000_000)
    assert t.nominal_bits == 31
    dynamic = "0" + format(0x181, "011b") + "0" + "0" + "1" + "0" + "1" + "0" + "1000" + "0" * 64
    stuff_bits = len(stuffed(dynamic)) - len(dynamic)
    assert t.data_bits == 5 + 64 + (stuff_bits - 1) + 4 + 17 + 6
    assert t.time_s == pytest.approx(31 / 1e6 + t.data_bits / 5e6)
    # without BRS the whole frame runs at the nominal rate
    slow = frame_time(FrameSpec(0x181, 8, fd=True), bytes(8), 1_000_000)
    assert slow.bits == t.bits and slow.time_s == pytest.approx(t.bits / 1e6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"arbitration_id": 0x800, "dlc_bytes": 0}, "above 0x7FF"),
        ({"arbitration_id": 1, "dlc_bytes": 9}, "expected 0..8"),
        ({"arbitration_id": 1, "dlc_bytes": 10, "fd": True}, "CAN FD payload of 10 bytes"),
        ({"arbitration_id": 1, "dlc_bytes": 8, "brs": True}, "needs a CAN FD frame"),
        ({"arbitration_id": 1, "dlc_bytes": 8, "fd": True, "remote": True}, "no remote frames"),
    ],
)
def test_invalid_frames_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        FrameSpec(**kwargs)


def test_one_classical_bus_carries_about_300_hz_for_eight_winches() -> None:
    """DESIGN §5: SYNC + 8 RPDO + 16 TPDO at 1 Mbit/s take ~2.8–3.3 ms → ~300–360 Hz."""
    nodes = [cia402.NodePlan(n, True) for n in range(1, 9)]
    frames = cia402.cycle_frames(nodes, fd=False, slow_every=1000)
    assert len(frames) == 1 + 8 + 16 + 1
    budget = bus_budget("can0", frames[:-1], rate_hz=250, share=1.0, bitrate=1_000_000)
    assert budget.time_per_cycle_s == pytest.approx(65e-6 + 24 * 135e-6)  # 3305 µs
    assert 300 <= budget.max_rate_hz <= 360
    assert budget.fits
    unstuffed = (47 + 8) + 24 * 111
    assert 2.7e-3 <= unstuffed / 1e6 <= 2.8e-3


def test_profile_budget_refuses_a_rate_that_does_not_fit() -> None:
    nodes = [cia402.NodePlan(n, True) for n in range(1, 9)]
    budget = bus_budget("can0", cia402.cycle_frames(nodes, False, 10), 300, 0.7, 1_000_000)
    assert not budget.fits
    # SYNC(1 byte) 65 + 24 × 135 + one 7-byte slow status 125 = 3430 µs
    assert budget.verdict() == (
        "does not fit: 26 frames take 3430 µs worst case of the 3333 µs period at 300 Hz "
        "(103 % load, limit 70 %); max rate 204 Hz"
    )


runner = CliRunner()


def test_cli_frame_json() -> None:
    result = runner.invoke(
        app, ["busload", "frame", "--id", "0x181", "--data", "0011223344556677", "--json"]
    )
    out = json.loads(result.stdout)
    expected = classical_bits(0x181, bytes.fromhex("0011223344556677"))
    assert out["bits"] == expected and out["worst_case_bits"] == 135
    assert out["time_us"] == pytest.approx(expected)
    fd = json.loads(
        runner.invoke(
            app,
            [
                "busload",
                "frame",
                "--id",
                "0x181",
                "--data",
                "00" * 8,
                "--fd",
                "--brs",
                "--data-bitrate",
                "5000000",
                "--json",
            ],
        ).stdout
    )
    assert fd["nominal_bits"] == 31 and fd["time_us"] == pytest.approx(
        31 + fd["data_phase_bits"] / 5
    )
    bad = runner.invoke(app, ["busload", "frame", "--id", "0x181", "--brs"])
    assert bad.exit_code == 2 and "--brs: needs --data-bitrate" in bad.stderr


def test_cli_profile_table() -> None:
    out = json.loads(
        runner.invoke(
            app, ["busload", "--profile", str(PROFILES / "ipanema1.yaml"), "--json"]
        ).stdout
    )
    assert out["fits"] and out["cycle_rate_hz"] == 1000 and len(out["buses"]) == 4
    assert all(b["frames_per_cycle"] == 12 and b["load_percent"] <= 70 for b in out["buses"])
    table = runner.invoke(app, ["busload", "--profile", str(PROFILES / "cogiro.yaml")]).stdout
    assert re.search(r"can0\s+1M\s+22\s+2810\.0\s+56\.2%\s+249\s+ok", table), table
