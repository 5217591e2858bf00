"""What a protocol is to the loop: the reference (and phases) as a function of time and
the latest record, a stop condition, and metrics computed from the tick records.

A protocol never ticks: the loop owner (``orca_ctrl.runtime.loop.ControlLoop``) calls it.
Time-only protocols (``feedback = False``) give ``ref(t)`` as a pure function of t, so the
compiled tick can evaluate a segment's references ahead (``ref_array`` vectorised, the
same IEEE operations).  Feedback protocols (``feedback = True``) are asked tick by tick:
the reference with the record of the tick before (``reference(t, row)``, ``row`` a COLUMNS
row or None before the first tick), the phase's output with this tick's reading
(``command(t, sample)``: open loop, or NaN for the controller), and whether the run ends
with this tick's record (``finished(row)``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.interface import S_STRAIN


class Protocol:
    """Base of every protocol: override what the protocol needs."""

    name = "protocol"
    duration_s: float = 60.0
    feedback = False
    # the sample slot the controller is fed and the record's ``y`` holds (drivers.interface S_*)
    measurement_slot = S_STRAIN

    def ref(self, t: float) -> float:
        """The reference at loop time ``t`` (s), for a time-only protocol."""
        raise NotImplementedError

    def reference(self, t: float, row: np.ndarray | None) -> float:
        """The reference of the tick at ``t`` given the record of the tick before."""
        return self.ref(t)

    def command(self, t: float, sample: np.ndarray) -> float:
        """A feedback protocol's phases on this tick's reading (``sample``, drivers.interface
        S_* slots): the open-loop output (V or A) of the tick at ``t``, or NaN where the
        controller decides.  Safety and the safe state apply either way."""
        return math.nan

    def finished(self, row: np.ndarray) -> bool:
        """Whether the run ends after the tick recorded in ``row`` (besides the duration)."""
        return False

    def metrics(self, rows: np.ndarray, context: dict | None = None) -> dict | None:
        """The protocol's metrics from every tick record of the run (COLUMNS rows), or None.
        ``context``: what the records do not hold (the estimator's and controller's counters
        under ``estimator`` / ``controller``, the plant model used under ``plant_model``)."""
        return None

    # streaming metrics, for runs longer than the ring keeps: ``stream`` is called (fast pace)
    # with every batch of at most ``stream_ticks`` new records, oldest first; 0: no stream
    stream_ticks = 0

    def stream(self, rows: np.ndarray, estimator) -> None:
        """Fold a batch of new tick records (COLUMNS rows) into the protocol's running metrics;
        ``estimator`` as it stands after the batch's last tick (its covariance, its counters)."""

    def config_overrides(self) -> dict:
        """Configuration the protocol needs (nested dict, as a TOML file would set it)."""
        return {}

    # what a protocol needs beyond the configuration (the gripper: its plant, its force loop);
    # None / {}: the configured part
    def build_rig(self, cfg):
        """The rig for ``cfg`` where the protocol needs its own plant (sim, hil), else None."""
        return

    def build_controller(self, cfg, estimator):
        """The protocol's controller, or None for the configured one."""
        return

    def estimator_overrides(self, cfg) -> dict:
        """EKFSettings fields the protocol sets on top of the configuration's."""
        return {}


class TimeReference(Protocol):
    """A plain function of time as a protocol (tests, ad-hoc references)."""

    name = "reference"

    def __init__(self, fn: Callable[[float], float], duration_s: float = 60.0):
        self._fn = fn
        self.duration_s = duration_s

    def ref(self, t: float) -> float:
        return self._fn(t)


def as_protocol(obj) -> Protocol:
    """A Protocol as is; a callable t -> reference wrapped in :class:`TimeReference`."""
    if isinstance(obj, Protocol):
        return obj
    if callable(obj):
        return TimeReference(obj)
    raise TypeError(f"protocol: expected a Protocol or a callable t -> reference, got {type(obj).__name__}")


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
