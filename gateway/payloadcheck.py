"""Does the platform carry the payload it was told of? (the ``payload`` command at rest)

At rest the measured tensions balance whatever truly hangs on the platform, whatever the
tension loop asks: Aᵀ(q)·t + w_platform + w_declared = −m_missing·g. So the upward part
of that residual, averaged over :data:`WINDOW_S` at rest, says how much of the declared
payload the cables do not hold (or hold beyond it). What it may not tell apart is the
routing's friction band at rest — each cell may sit anywhere within e^{±μθ} of the
cable's tension (Euler–Eytelwein), Σ|u_z,i|·(e^{μθ} − 1)·t_i upward (IPAnema ~16 N,
room ~5 N at their homes) — and the cells' noise on the mean (4σ/√n). Beyond both, the
gateway says so: a payload declared and not (yet) hung, or hung and declared wrong. It is
a hint, not a verdict: nothing stops, and hanging the payload after declaring it is a
normal order of work.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WINDOW_S = 0.5
"""How long the residual is averaged at rest (≥ 100 ticks at 200 Hz)."""


@dataclass
class PayloadCheck:
    """One declaration's check: the running mean of the upward residual at rest."""

    declared_kg: float
    started_s: float
    sum_N: float = 0.0
    count: int = 0

    def add(self, lift_N: float) -> None:
        """One tick's upward residual (N) of Aᵀt + w_ext at rest."""
        self.sum_N += lift_N
        self.count += 1

    def done(self, now_s: float) -> bool:
        return self.count > 0 and now_s - self.started_s >= WINDOW_S

    def message(
        self,
        upward: np.ndarray,
        tension_N: np.ndarray,
        capstan_fraction: np.ndarray,
        noise_band_N: np.ndarray,
        gravity_m_s2: float,
    ) -> str | None:
        """What to tell the user (None: the tensions agree with the declaration). Per
        cable (N,): ``upward`` |u_z| of its direction, its tension, its routing's
        e^{μθ} − 1 and its cell's noise band 4σ (:class:`MonitorLimits`)."""
        mean = self.sum_N / self.count
        friction = float(np.sum(upward * capstan_fraction * np.abs(tension_N)))
        noise = float(np.sqrt(np.sum((upward * noise_band_N) ** 2)))
        tolerance = friction + noise / np.sqrt(self.count)
        if abs(mean) <= tolerance:
            return None
        held = round(self.declared_kg + mean / gravity_m_s2, 1) + 0.0  # no "-0.0 kg"
        return (
            f"payload: the cables hold {held:.1f} kg beyond the platform at rest, not the "
            f"{self.declared_kg:g} kg declared (±{tolerance / gravity_m_s2:.1f} kg: routing "
            "friction and load-cell noise): not hung yet, or declared wrong?"
        )
