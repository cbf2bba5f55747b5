"""CiA 402 power state machine, driven from the master's side (CiA 402-2 §8.4.1).

Pure: given the decoded state of a drive and the target, which controlword to send next.
Fault reset needs a rising edge of bit 7, so a drive in FAULT gets 0x0000 and 0x0080 on
alternate ticks while a reset is requested.
"""

from __future__ import annotations

import functools

from drivers.driver import PowerTarget
from drivers.protocol.cia402 import Command, PowerState

_TOWARD_ENABLED = {
    PowerState.NOT_READY_TO_SWITCH_ON: Command.DISABLE_VOLTAGE,
    PowerState.SWITCH_ON_DISABLED: Command.SHUTDOWN,
    PowerState.READY_TO_SWITCH_ON: Command.SWITCH_ON,
    PowerState.SWITCHED_ON: Command.ENABLE_OPERATION,
    PowerState.OPERATION_ENABLED: Command.ENABLE_OPERATION,
    PowerState.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,
    PowerState.FAULT_REACTION_ACTIVE: Command.DISABLE_VOLTAGE,
    PowerState.FAULT: Command.DISABLE_VOLTAGE,
    PowerState.UNKNOWN: Command.DISABLE_VOLTAGE,
}
_TOWARD_SWITCHED_ON = {
    **_TOWARD_ENABLED,
    PowerState.SWITCHED_ON: Command.SWITCH_ON,
    PowerState.OPERATION_ENABLED: Command.DISABLE_OPERATION,
}

REACHED = {
    PowerTarget.DISABLED: PowerState.SWITCH_ON_DISABLED,
    PowerTarget.SWITCHED_ON: PowerState.SWITCHED_ON,
    PowerTarget.ENABLED: PowerState.OPERATION_ENABLED,
    PowerTarget.QUICK_STOP: PowerState.QUICK_STOP_ACTIVE,
}


@functools.cache  # a pure function of few values, evaluated for every axis on every tick
def next_controlword(
    state: PowerState, target: PowerTarget, reset_faults: bool, odd_tick: bool
) -> int:
    """Controlword that moves a drive in ``state`` one transition toward ``target``."""
    if state is PowerState.FAULT and reset_faults:
        return Command.FAULT_RESET if odd_tick else Command.DISABLE_VOLTAGE
    if target is PowerTarget.DISABLED:
        return Command.DISABLE_VOLTAGE
    if target is PowerTarget.QUICK_STOP:
        if state in (PowerState.OPERATION_ENABLED, PowerState.QUICK_STOP_ACTIVE):
            return Command.QUICK_STOP
        return Command.DISABLE_VOLTAGE
    table = _TOWARD_ENABLED if target is PowerTarget.ENABLED else _TOWARD_SWITCHED_ON
    return table[state]
