"""Monitor verdicts: records, never exceptions (DESIGN §4: cable, time, values, rule)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum


class Severity(IntEnum):
    OK = 0
    WARN = 1
    FAULT = 2


@dataclass(frozen=True, slots=True)
class Verdict:
    """What one monitor concluded about one cable (or the robot, ``cable`` None)."""

    rule: str
    severity: Severity
    cable: str | None
    message: str
    time_s: float
    values: dict[str, float | list[str]] = field(default_factory=dict)
    cause: str | None = None
    """The fault this verdict is a consequence of (:mod:`gateway.supervision`), else None."""

    @property
    def subject(self) -> str:
        """The rule and the cable it is about (``"snag w2"``; the rule alone for the robot)."""
        return self.rule if self.cable is None else f"{self.rule} {self.cable}"
