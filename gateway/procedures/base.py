"""What the cycle and a procedure exchange each tick (DESIGN §8).

A procedure is started once (it may refuse, with the reason), then stepped every tick
with what the cycle knows (:class:`Context`). In cable mode (``pose_mode`` False) each step
returns the cable velocities it wants (the cycle plans them with ruckig within the cable
limits) and the pose the platform should be held at (the cycle distributes the tensions
there); in pose mode it names the next rest pose to go to (the cycle plans the move at the
commissioning speed). Every monitor stays armed either way. A step also reports progress and
in the end the outcome, the report, and what was found (a pose and length offsets: the cycle
references its lengths on them). The cycle knows this interface, not the procedure's insides.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np


class Outcome(StrEnum):
    RUNNING = "running"
    DONE = "done"
    """Finished: the cycle holds the pose (cable mode: takes the pose over; ready)."""
    FAILED = "failed"
    """The cycle stops and faults with the step's message."""


Offload = Callable[[Callable[..., Any], Any], Future[Any]]
"""Run fn(checker, arg) off the tick (the path-check worker; inline in lockstep)."""


@dataclass(frozen=True, slots=True)
class Context:
    """The cycle's state a procedure may read this tick; arrays (N,) in cable order."""

    now_s: float
    period_s: float
    tension_N: np.ndarray
    """The trusted tension (load cell, or the torque view where it is degraded)."""
    tension_desired_N: np.ndarray
    tension_cell_N: np.ndarray
    """The load cells alone (capstan-corrected, calibrated), NaN where a cell gives none."""
    stiffness_N_m: np.ndarray
    """EA/L of each cable at its current length."""
    active: np.ndarray
    velocity_limit_m_s: np.ndarray
    drum_length_m: np.ndarray
    """ρ·θ of each drum encoder: wound-out length up to an unknown offset."""
    unstretched_m: np.ndarray
    """L0 on the current reference (drum encoder): L0 − ρθ is the offset in use."""
    pose_estimate: np.ndarray
    """(dof,) the FK estimate on the current reference and geometry."""
    pose_cmd: np.ndarray
    """(dof,) the commanded pose (pose mode)."""
    held_pose: np.ndarray
    """(dof,) the pose the tensions are distributed for: the commanded pose in pose mode,
    else where the running procedure holds the platform (the reference pose at first)."""
    arrived: bool
    """Pose mode: no move running (the last goto is done)."""
    homed: bool
    """The lengths are referenced on a pose a procedure found, not on an assumed one."""
    offload: Offload


@dataclass(frozen=True, slots=True)
class Found:
    """Where a procedure found the platform: ``pose`` (dof,) now, and ``offsets_m`` (N,)
    each cable's unstretched length at drum angle 0."""

    pose: np.ndarray
    offsets_m: np.ndarray
    homed: bool = True
    """Found by homing (a reference re-tension can measure creep against); False: located
    at rest from the tensions' equilibrium, less exactly."""


@dataclass(frozen=True, slots=True)
class Progress:
    step: int
    of: int
    what: str


@dataclass(frozen=True, slots=True)
class Step:
    velocity_m_s: np.ndarray | None = None
    """Cable mode: (N,) pay-out velocity each cable should go to."""
    pose: np.ndarray | None = None
    """Cable mode: (dof,) where the platform is held (the distribution's pose)."""
    goto: np.ndarray | None = None
    """Pose mode: (dof,) the next rest pose to move to (once)."""
    outcome: Outcome = Outcome.RUNNING
    message: str = ""
    progress: Progress | None = None
    report: dict[str, Any] = field(default_factory=dict)
    found: Found | None = None
    still: bool = False
    """Pose mode: hold every length where it is this tick (no admittance step): a rest
    measurement is averaging."""
    taut: bool = True
    """Every cable carries tension now: a procedure started from slack cables (enabled)
    runs in state pretensioning, its tension monitors unarmed, until it says so."""


class Procedure(Protocol):
    name: str
    pose_mode: bool
    """True: runs from a known pose in pose mode (moves); False: in cable mode."""

    def start(self, ctx: Context) -> str | None:
        """Begin (state reset); the reason it cannot, else None."""
        ...

    def step(self, ctx: Context) -> Step: ...
