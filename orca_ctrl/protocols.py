"""The protocols ``orca-ctrl run --scene NAME`` runs, by name.

``wire-track`` (the default) and ``estimator-test`` are the wire-track scene's protocol
(``orca_ctrl.scenes.wire_track``: square strain reference, its metrics); ``gripper-grasp``
the Orca gripper's grasp (``orca_ctrl.scenes.gripper_grasp``: its plant on sim and hil, the
10 Hz P loop); ``hold`` a constant reference.  ``SquareReference`` / ``ConstantReference`` are the plain time-only
references (tests, ad-hoc runs).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from orca_ctrl.runtime.protocol import Protocol

# a reference edge that falls on a tick within this (s) belongs to the later segment: loop
# times are sums of periods and land a few ulp either side of a segment's start
EDGE_S = 1e-9


@dataclass(frozen=True)
class SquareReference(Protocol):
    """Square strain reference (plain fractions, seconds): ``delay_s`` at high, then per
    period ``activation_s`` at low and the rest at high; after the last cycle, high."""

    low: float = 0.01
    high: float = 0.03
    period_s: float = 20.0
    activation_s: float = 2.0
    cycles: int = 3
    delay_s: float = 0.0

    name = "square"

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
        """Reference strain at time t (s)."""
        tc = t - self.delay_s
        if tc < -EDGE_S or tc >= self.cycles * self.period_s - EDGE_S:
            return self.high
        return self.low if math.fmod(max(tc, 0.0), self.period_s) < self.activation_s - EDGE_S else self.high

    def ref_array(self, t: np.ndarray) -> np.ndarray:
        """``ref`` at each of the times ``t`` (the same IEEE operations, element-wise)."""
        tc = t - self.delay_s
        low = np.fmod(np.maximum(tc, 0.0), self.period_s) < self.activation_s - EDGE_S
        out = np.where(low, self.low, self.high)
        out[(tc < -EDGE_S) | (tc >= self.cycles * self.period_s - EDGE_S)] = self.high
        return out


@dataclass(frozen=True)
class ConstantReference(Protocol):
    value: float = 0.03
    duration_s: float = 60.0

    name = "hold"

    def ref(self, t: float) -> float:
        return self.value

    def ref_array(self, t: np.ndarray) -> np.ndarray:
        return np.full(len(t), self.value)


def _wire_track(**options):
    from orca_ctrl.scenes.wire_track import WireTrackProtocol, validate_params

    return WireTrackProtocol(validate_params(options))


def _estimator_test():
    from orca_ctrl.scenes.wire_track import (
        ESTIMATOR_TEST,
        WireTrackProtocol,
        validate_params,
    )

    return WireTrackProtocol(validate_params(ESTIMATOR_TEST), estimator_test=True)


def _gripper_grasp():
    from orca_ctrl.scenes.gripper_grasp import GripperGraspProtocol

    return GripperGraspProtocol()


SCENES = {
    "wire-track": _wire_track,
    "wire-track-small": lambda: _wire_track(low=1.0, high=1.2),
    "estimator-test": _estimator_test,
    "hold": lambda: ConstantReference(),
    "gripper-grasp": _gripper_grasp,
}


def make_protocol(name: str) -> Protocol:
    try:
        factory = SCENES[name]
    except KeyError:
        raise ValueError(f"scene = {name!r}: allowed one of: {', '.join(sorted(SCENES))}") from None
    return factory()
