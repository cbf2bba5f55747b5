"""What the cycle and a procedure exchange each tick (DESIGN §8).

A procedure is started once (it may refuse, with the reason), then stepped every tick
with what the cycle knows (:class:`Context`); each step returns the cable velocities it
wants (the cycle plans them with ruckig within the cable limits, so every monitor stays
armed) and its outcome. The cycle knows this interface, not the procedure's insides.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numpy as np


class Outcome(StrEnum):
    RUNNING = "running"
    DONE = "done"
    """Finished: the cycle takes the pose over (pose mode, ready)."""
    FAILED = "failed"
    """The cycle stops and faults with the step's message."""


@dataclass(frozen=True, slots=True)
class Context:
    """The cycle's state a procedure may read this tick; arrays (N,) in cable order."""

    now_s: float
    period_s: float
    tension_N: np.ndarray
    """The trusted tension (load cell, or the torque view where it is degraded)."""
    tension_desired_N: np.ndarray
    stiffness_N_m: np.ndarray
    """EA/L of each cable at its current length."""
    active: np.ndarray
    velocity_limit_m_s: np.ndarray


@dataclass(frozen=True, slots=True)
class Step:
    velocity_m_s: np.ndarray
    """(N,) pay-out velocity each cable should go to."""
    outcome: Outcome = Outcome.RUNNING
    message: str = ""


class Procedure(Protocol):
    name: str

    def start(self, ctx: Context) -> str | None:
        """Begin (state reset); the reason it cannot, else None."""
        ...

    def step(self, ctx: Context) -> Step: ...
