"""The redundant views of every cable that the monitors compare, one record per tick.

The cycle builds it from the drives' feedback and the model: load-cell tension (converted to
the platform side through the capstan), the tension the motor torque implies
(τ·g/ρ, DESIGN §4), the desired tension of the distribution, the paid-out length seen by
the drum encoder and by the motor encoder through the gear, and the FK residual.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gateway.safety.kernels import judgeable

if TYPE_CHECKING:
    from gateway.safety.limits import MonitorLimits


@dataclass(frozen=True, slots=True)
class CableViews:
    """(N,) arrays in cable order; NaN where a view is not available this tick."""

    time_s: float
    tension_loadcell_N: np.ndarray
    tension_torque_N: np.ndarray
    tension_desired_N: np.ndarray
    drum_length_m: np.ndarray
    motor_length_m: np.ndarray
    fk_residual_m: np.ndarray
    fresh: np.ndarray
    """The drive's feedback of this cable arrived this tick."""
    active: np.ndarray
    """The cable is part of the tension distribution (not dropped after a break)."""
    loadcell_reading_N: np.ndarray | None = None
    """The load cells' own readings, before the routing's capstan gain (which changes with
    the pay-out rate); None: the same as :attr:`tension_loadcell_N`."""
    _memo: dict[tuple[str, bytes], np.ndarray] = field(
        default_factory=dict, repr=False, compare=False
    )
    """What :meth:`tension_N` and :meth:`judgeable` gave this tick, by their inputs (several
    monitors and the distribution ask for the same; one robot's limits): shared, so never
    changed in place (they stay writable: a read-only array is another type to the compiled
    kernels, compiled anew in the tick)."""

    def tension_N(self, degraded: np.ndarray) -> np.ndarray:
        """The tension the cycle trusts (N,): the torque view where the load cell is
        degraded (``degraded`` (N,)), else the load cell."""
        key = ("tension", degraded.tobytes())
        out = self._memo.get(key)
        if out is None:
            out = self._memo[key] = np.where(
                degraded, self.tension_torque_N, self.tension_loadcell_N
            )
        return out

    def judgeable(self, degraded: np.ndarray, limits: MonitorLimits) -> np.ndarray:
        """(N,) cables whose trusted tension a limit may be judged on: active, fresh, finite,
        and not disputed — a load cell not yet degraded that disagrees with the torque view
        by more than :func:`~gateway.safety.kernels.agreement` is for the load cell monitor
        to decide first (a dead cell reads 0 N like a slack cable; a slack cable unloads
        the motor as well)."""
        key = ("judgeable", degraded.tobytes())
        out = self._memo.get(key)
        if out is None:
            trusted, out = judgeable(
                self.tension_loadcell_N,
                self.tension_torque_N,
                self.tension_desired_N,
                degraded,
                self.active,
                self.fresh,
                limits.loadcell_torque_N,
                limits.capstan_fraction,
            )
            self._memo[key] = out
            self._memo.setdefault(("tension", key[1]), trusted)
        return out
