"""The link check: configured drives ticked before enable, a rate kept only where the link
delivers the answers (ticks lacking a frame ≤ 0.5 %, missed deadlines ≤ 0.5 %)."""

from __future__ import annotations

import dataclasses

from gateway.clock import run_lockstep
from gateway.linkcheck import LinkCheck, check_link
from gateway.profile.loader import load_profile
from gateway.state import Mode
from simhw import faults as F  # noqa: N812 - the fault types read as F.FrameDrop
from simhw.lockstep import Rig, configured_cycle, on_inproc_buses
from tests.conftest import PROFILES


def _check(drop: float | None) -> tuple[LinkCheck, Mode]:
    robot = on_inproc_buses(load_profile(PROFILES / "room-4x4x3.yaml"))

    async def main() -> tuple[LinkCheck, Mode]:
        rig = await Rig.start(robot, seed=1, start_up=False)
        try:
            cycle = await configured_cycle(rig)
            if drop is not None:
                rig.emulator.inject(F.FrameDrop(kind="frame_drop", bus="can1", probability=drop))
            return await check_link(cycle, 1.0), cycle.mode
        finally:
            rig.close()

    return run_lockstep(main())


def test_a_link_that_delivers_every_answer_carries_the_rate() -> None:
    check, mode = _check(None)
    assert check.ticks == 500 and check.incomplete == 0 and check.overruns == 0  # 2.5 s
    assert check.fits and mode is Mode.CONFIGURED  # nothing enabled, nothing moved
    assert "200 Hz over the link: 0 of 500 ticks lacked a frame (0.0 %, limit 0.5 %)" in (
        check.summary()
    )


def test_a_link_that_loses_frames_does_not() -> None:
    """can1 loses 3 % of its frames: one of its 8 axes' answers is missing on ~20 % of the
    ticks — a link for a lower rate (or a repair), said with the numbers."""
    check, _ = _check(0.03)
    assert not check.fits
    assert check.incomplete > 0.005 * check.ticks
    text = check.summary()
    assert f"{check.incomplete} of 500 ticks lacked a frame" in text and "limit 0.5 %" in text


def test_a_link_whose_round_trip_and_tick_leave_too_little_of_the_period_does_not() -> None:
    """Every answer in, yet the rehearsed tick plus the round trip leave less than 40 % of
    the 5 ms period free: a move would overrun. The check measures the round trip (here
    on the wall clock of a lockstep run, so the rule is shown with a round trip set)."""
    check, _ = _check(None)
    assert check.exchange_p99_s > 0
    at = dataclasses.replace(check, exchange_p99_s=1e-3)
    fast = dataclasses.replace(at, tick_p99_s=1.9e-3)  # 2.9 ms of the 3 ms budget
    slow = dataclasses.replace(at, tick_p99_s=2.1e-3)  # 3.1 ms
    assert fast.fits and not slow.fits
    assert "round trip p99 1000 µs + tick p99 2100 µs = 62 % of the period (limit 60 %)" in (
        slow.summary()
    )
