"""The gateway's operating states and which command each one accepts (DESIGN §3).

A command is accepted only in the states listed for it; anything else is refused with the
state and the reason, and changes nothing. Monitor verdicts move the machine on their own
(fault, estop); commands never bypass them.

    unconfigured ─configure→ configured ─enable→ enabled ─pretension→ pretensioning
      → pretensioned → ready ─move_to→ moving ─(done)→ holding ─move_to→ moving …
      enabled/ready/holding ─home→ homing ─(found)→ ready
      ready/holding ─retension→ retensioning ─(found)→ ready
      ready/holding ─calibrate|loadcells→ calibrating ─(report)→ ready
      ready/holding ─jog→ jogging;  moving/jogging/pretensioning ─stop|hold→ stopping → holding
      any powered state ─fault verdict→ fault (stop, hold);  ─estop→ estop (drive quick stop)
      fault/estop ─reset→ enabled;  enabled…holding ─disable→ configured
"""

from __future__ import annotations

from enum import StrEnum


class Mode(StrEnum):
    UNCONFIGURED = "unconfigured"
    CONFIGURED = "configured"
    ENABLED = "enabled"
    PRETENSIONING = "pretensioning"
    PRETENSIONED = "pretensioned"
    READY = "ready"
    PLANNING = "planning"
    """A move was accepted and its path is being checked against the WFW."""
    MOVING = "moving"
    JOGGING = "jogging"
    HOLDING = "holding"
    STOPPING = "stopping"
    HOMING = "homing"
    """The homing procedure: tensioned excursions in cable mode, then the pose is found."""
    CALIBRATING = "calibrating"
    """A calibration tour of rest poses (geometry or load cells) in pose mode."""
    RETENSIONING = "retensioning"
    """Re-tension: homing again, the creep since the last reference measured."""
    FAULT = "fault"
    ESTOP = "estop"


POWERED = frozenset(Mode) - {Mode.UNCONFIGURED, Mode.CONFIGURED}
"""States in which the drives are enabled (or in quick stop)."""

AT_REST = frozenset({Mode.READY, Mode.HOLDING})
"""Tensioned, pose known, not moving: where moves and jogs may start."""

HANGING = AT_REST | {
    Mode.PRETENSIONED,
    Mode.PLANNING,
    Mode.MOVING,
    Mode.JOGGING,
    Mode.STOPPING,
    Mode.HOMING,
    Mode.CALIBRATING,
    Mode.RETENSIONING,
}
"""The cables hold the platform (taken up, no fault, no quick stop): its tensions balance
its wrench, so they tell where it is."""

PROCEDURES = frozenset({Mode.PRETENSIONING, Mode.HOMING, Mode.CALIBRATING, Mode.RETENSIONING})
"""States in which a procedure object runs (DESIGN §8)."""

ACCEPTS: dict[str, frozenset[Mode]] = {
    "enable": frozenset({Mode.CONFIGURED}),
    "disable": frozenset(
        {Mode.ENABLED, Mode.PRETENSIONED, Mode.READY, Mode.HOLDING, Mode.FAULT, Mode.ESTOP}
    ),
    "pretension": frozenset({Mode.ENABLED, Mode.PRETENSIONED, Mode.READY, Mode.HOLDING}),
    "move_to": AT_REST,
    "jog": AT_REST | {Mode.JOGGING},
    "home": AT_REST | {Mode.ENABLED},
    "calibrate": AT_REST,
    "loadcells": AT_REST,
    "retension": AT_REST,
    "reload_calibration": AT_REST,
    "payload": AT_REST | {Mode.ENABLED, Mode.PRETENSIONED},
    "hold": PROCEDURES
    | {Mode.PLANNING, Mode.MOVING, Mode.JOGGING, Mode.STOPPING, Mode.READY, Mode.HOLDING},
    "stop": PROCEDURES | {Mode.PLANNING, Mode.MOVING, Mode.JOGGING},
    "estop": POWERED - {Mode.ESTOP},
    "reset": frozenset({Mode.FAULT, Mode.ESTOP}),
}

_WHY = {
    "enable": "the drives must be configured and disabled",
    "disable": "stop the motion first (disable is accepted at rest, in fault or estop)",
    "pretension": "the drives must be enabled and the platform at rest",
    "move_to": "a move starts only from ready or holding",
    "jog": "a jog starts only from ready, holding or jogging",
    "home": "homing starts from enabled, or at rest (ready or holding)",
    "calibrate": "a calibration starts at rest from a known pose (ready or holding)",
    "loadcells": "a load-cell calibration starts at rest from a known pose (ready or holding)",
    "retension": "re-tension starts at rest from a known pose (ready or holding)",
    "reload_calibration": "a calibration is taken over at rest (ready or holding)",
    "payload": "a payload is declared at rest (enabled, pretensioned, ready or holding)",
    "hold": "nothing to hold",
    "stop": "nothing is moving",
    "estop": "the drives are not powered",
    "reset": "reset clears a fault or an estop only",
}


def refusal(command: str, mode: Mode, entered: str = "") -> str | None:
    """None if ``command`` is accepted in ``mode``, else the reason it is not, with why the
    robot ``entered`` that mode (a held jog key's renewal refused while stopping says what
    stopped it)."""
    if command not in ACCEPTS:
        return f"unknown command {command!r} (known: {', '.join(ACCEPTS)})"
    if mode in ACCEPTS[command]:
        return None
    since = f" ({entered})" if entered else ""
    return f"{command} refused in state {mode.value}{since}: {_WHY[command]}"
