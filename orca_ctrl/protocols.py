"""Reference protocols for ``run``: a tiny object with ``ref(t)`` and a duration.

The default is the wire-track square strain reference of scenes.md: period 20 s,
2 s at the low value (contracted, heated) then 18 s at the high value, 3 cycles
(60 s), starting from the cold wire at about 5.5 % strain.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SquareReference:
    """Square strain reference (plain fractions, seconds)."""

    low: float = 0.01
    high: float = 0.03
    period_s: float = 20.0
    activation_s: float = 2.0
    cycles: int = 3
    delay_s: float = 0.0
    hold_after: str = "high"

    def __post_init__(self) -> None:
        if not (0.0 <= self.low < self.high <= 0.1):
            raise ValueError(f"need 0 <= low < high <= 0.1 (strain), got low={self.low}, high={self.high}")
        if not (0.0 < self.activation_s < self.period_s):
            raise ValueError(f"activation_s = {self.activation_s} must be in (0, period_s = {self.period_s})")
        if self.cycles < 1:
            raise ValueError(f"cycles = {self.cycles} must be >= 1")
        if self.delay_s < 0.0:
            raise ValueError(f"delay_s = {self.delay_s} must be >= 0")

    @property
    def duration_s(self) -> float:
        return self.delay_s + self.cycles * self.period_s

    def ref(self, t: float) -> float:
        """Reference strain at time t (s); before the delay and after the last cycle: high."""
        tc = t - self.delay_s
        if tc < 0.0 or tc >= self.cycles * self.period_s:
            return self.high
        return self.low if math.fmod(tc, self.period_s) < self.activation_s else self.high

    def ref_array(self, t: np.ndarray) -> np.ndarray:
        """``ref`` at each of the times ``t`` (the same IEEE operations, element-wise)."""
        tc = t - self.delay_s
        low = np.fmod(tc, self.period_s) < self.activation_s
        out = np.where(low, self.low, self.high)
        out[(tc < 0.0) | (tc >= self.cycles * self.period_s)] = self.high
        return out


@dataclass(frozen=True)
class ConstantReference:
    value: float = 0.03
    duration_s: float = 60.0

    def ref(self, t: float) -> float:
        return self.value

    def ref_array(self, t: np.ndarray) -> np.ndarray:
        return np.full(len(t), self.value)


SCENES = {
    "wire-track": lambda: SquareReference(),
    "wire-track-small": lambda: SquareReference(low=0.01, high=0.012),
    "hold": lambda: ConstantReference(),
}


def make_protocol(name: str):
    try:
        return SCENES[name]()
    except KeyError:
        raise ValueError(f"scene = {name!r}: allowed one of: {', '.join(sorted(SCENES))}") from None
