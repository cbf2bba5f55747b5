"""CiA 402 codecs and tables against hand-computed bytes and the standard's tables."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.cia402.power import next_controlword
from drivers.driver import PowerTarget
from drivers.protocol import cia402 as proto
from drivers.protocol.cia402 import Command, PowerState, power_state

i16 = st.integers(-(2**15), 2**15 - 1)
i32 = st.integers(-(2**31), 2**31 - 1)
u16 = st.integers(0, 2**16 - 1)


def test_rpdo1_bytes_by_hand() -> None:
    # controlword 0x000F, target 0x12345678, torque offset −2 → little endian:
    # 0F 00 | 78 56 34 12 | FE FF
    assert proto.RPDO1.pack(0x000F, 0x12345678, -2) == bytes.fromhex("0f0078563412feff")
    assert proto.TPDO2.pack(-1, 150_000) == bytes.fromhex("ffffffff" + "f0490200")
    assert proto.SYNC_COUNTER.pack(7) == b"\x07"


@given(u16, i32, i16)
def test_pdo_codecs_round_trip(word: int, position: int, torque: int) -> None:
    assert proto.RPDO1.unpack(proto.RPDO1.pack(word, position, torque)) == (word, position, torque)
    assert proto.TPDO1.unpack(proto.TPDO1.pack(word, position, torque)) == (word, position, torque)
    assert proto.RPDO1_LEVEL_WIND.unpack(proto.RPDO1_LEVEL_WIND.pack(word, position)) == (
        word,
        position,
    )


@given(i32, st.integers(-128, 127), u16)
def test_slow_status_round_trip(velocity: int, mode: int, error: int) -> None:
    assert proto.TPDO3.unpack(proto.TPDO3.pack(velocity, mode, error)) == (velocity, mode, error)


def test_pdo_sizes_match_their_mappings() -> None:
    for codec, mapping in (
        (proto.RPDO1, proto.RPDO1_WINCH_MAP),
        (proto.RPDO1_LEVEL_WIND, proto.RPDO1_LEVEL_WIND_MAP),
        (proto.TPDO1, proto.TPDO1_MAP),
        (proto.TPDO2, proto.TPDO2_MAP),
        (proto.TPDO3, proto.TPDO3_MAP),
    ):
        assert codec.size * 8 == sum(bits for _, _, bits in mapping)
    assert proto.mapping_entry(0x607A, 0, 32) == 0x607A0020


@pytest.mark.parametrize(
    "statusword, state",
    [
        (0x0000, PowerState.NOT_READY_TO_SWITCH_ON),
        (0x0250, PowerState.SWITCH_ON_DISABLED),  # bits 4, 9 set: voltage, remote
        (0x0231, PowerState.READY_TO_SWITCH_ON),
        (0x0233, PowerState.SWITCHED_ON),
        (0x1637, PowerState.OPERATION_ENABLED),  # bit 12 "target position ignored" etc.
        (0x0217, PowerState.QUICK_STOP_ACTIVE),
        (0x021F, PowerState.FAULT_REACTION_ACTIVE),
        (0x0218, PowerState.FAULT),
        (0x0001, PowerState.UNKNOWN),
    ],
)
def test_statusword_decoding(statusword: int, state: PowerState) -> None:
    assert power_state(statusword) is state


def test_statuswords_the_emulator_reports_decode_to_their_state() -> None:
    for state, word in proto.STATUSWORD_OF.items():
        assert power_state(word) is state


@pytest.mark.parametrize(
    "state, target, expected",
    [
        (PowerState.SWITCH_ON_DISABLED, PowerTarget.ENABLED, Command.SHUTDOWN),
        (PowerState.READY_TO_SWITCH_ON, PowerTarget.ENABLED, Command.SWITCH_ON),
        (PowerState.SWITCHED_ON, PowerTarget.ENABLED, Command.ENABLE_OPERATION),
        (PowerState.OPERATION_ENABLED, PowerTarget.ENABLED, Command.ENABLE_OPERATION),
        (PowerState.OPERATION_ENABLED, PowerTarget.SWITCHED_ON, Command.DISABLE_OPERATION),
        (PowerState.OPERATION_ENABLED, PowerTarget.QUICK_STOP, Command.QUICK_STOP),
        (PowerState.QUICK_STOP_ACTIVE, PowerTarget.ENABLED, Command.DISABLE_VOLTAGE),
        (PowerState.OPERATION_ENABLED, PowerTarget.DISABLED, Command.DISABLE_VOLTAGE),
        (PowerState.UNKNOWN, PowerTarget.ENABLED, Command.DISABLE_VOLTAGE),
    ],
)
def test_controlword_toward_the_target(
    state: PowerState, target: PowerTarget, expected: int
) -> None:
    assert next_controlword(state, target, reset_faults=False, odd_tick=False) == expected


def test_fault_reset_is_a_rising_edge_of_bit_7() -> None:
    words = [
        next_controlword(PowerState.FAULT, PowerTarget.ENABLED, True, t % 2 == 1) for t in range(4)
    ]
    assert words == [0x0000, 0x0080, 0x0000, 0x0080]
    assert next_controlword(PowerState.FAULT, PowerTarget.ENABLED, False, True) == 0x0000


def test_emcy_decoding() -> None:
    emcy = proto.decode_emcy(4, bytes.fromhex("1043080102030405"))
    assert (emcy.error_code, emcy.error_register, emcy.vendor) == (
        0x4310,
        0x08,
        bytes.fromhex("0102030405"),
    )
    assert emcy.text == "drive temperature too high"
    assert proto.decode_emcy(4, bytes.fromhex("2143")).text == "temperature"  # class 0x4000
    assert str(emcy) == (
        "EMCY node 4: 0x4310 drive temperature too high, register 0x08, vendor 0102030405"
    )


def test_cycle_frames_stagger_the_slow_status() -> None:
    nodes = [proto.NodePlan(n, n <= 4) for n in range(1, 9)]
    frames = proto.cycle_frames(nodes, fd=False, slow_every=4)
    ids = [f.arbitration_id for f in frames]
    assert ids[0] == proto.SYNC_ID
    assert len(frames) == 1 + 4 * 3 + 4 * 2 + 2  # two of eight nodes report slow status
    assert all(f.dlc_bytes == 6 for f in frames if f.arbitration_id in range(0x205, 0x209))
