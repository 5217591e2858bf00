"""A virtual load cell with the interface of ``drivers.ni_daq.NiDaqLoadCell``.

Owns nothing physical: it samples ``force()``, ``current()`` and ``voltage()``
callables (backed by the simulated plant in HIL), at most ``rate_hz``, with optional
Gaussian noise of the given standard deviations, tare, and a ``freeze()`` switch that
stops the samples (a stuck acquisition) so staleness handling can be rehearsed.

Sampling happens on demand in ``latest()`` (sample-and-hold at ``rate_hz``), not in
a thread: a Python thread waking at the sample rate would compete with the loop for
the GIL (runtime.md), and the readings are identical.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from drivers.ni_daq import LoadCellReading


def _nan() -> float:
    return math.nan


class VirtualLoadCell:
    """``start/stop/latest/health/fault/tare`` like the NI reader; values from callables."""

    def __init__(
        self,
        force: Callable[[], float],
        current: Callable[[], float] | None = None,
        voltage: Callable[[], float] | None = None,
        *,
        rate_hz: float = 1000.0,
        noise_force_N: float = 0.0,
        noise_current_A: float = 0.0,
        noise_voltage_V: float = 0.0,
        stale_s: float = 0.1,
        seed: int | None = 0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 1.0 <= rate_hz <= 1e6:
            raise ValueError(f"rate_hz: {rate_hz!r} Hz; allowed range [1, 1e6] Hz")
        for name, v in (
            ("noise_force_N", noise_force_N),
            ("noise_current_A", noise_current_A),
            ("noise_voltage_V", noise_voltage_V),
        ):
            if not 0.0 <= v <= 1e3:
                raise ValueError(f"{name}: {v!r}; allowed range [0, 1000]")
        if not 1e-3 <= stale_s <= 60.0:
            raise ValueError(f"stale_s: {stale_s!r} s; allowed range [0.001, 60] s")
        self._f, self._i, self._v = force, current or _nan, voltage or _nan
        self.period = 1.0 / rate_hz
        self.sigma = np.array([noise_force_N, noise_current_A, noise_voltage_V])
        self.stale_s = stale_s
        self.clock = clock
        self._rng = np.random.default_rng(seed)
        self._noise = np.zeros(3)
        self.offset_N = 0.0
        self.fault: str | None = None
        self._running = False
        self._frozen = False
        self._latest: LoadCellReading | None = None
        self.samples = 0

    def start(self) -> None:
        self._running = True

    def stop(self) -> None:
        self._running = False

    def freeze(self, frozen: bool = True) -> None:
        """Stop (or resume) producing samples: the last one ages and goes stale."""
        self._frozen = frozen

    def tare(self, n_samples: int = 50, timeout_s: float = 5.0) -> float:
        """Zero on the mean of ``n_samples`` fresh samples; returns the offset in N."""
        acc = 0.0
        for _ in range(int(n_samples)):
            acc += self._f() + (self._rng.normal(0.0, self.sigma[0]) if self.sigma[0] else 0.0)
        self.offset_N = acc / int(n_samples)
        return self.offset_N

    def _sample(self, t: float) -> LoadCellReading:
        if self.sigma.any():
            self._rng.standard_normal(out=self._noise)
            self._noise *= self.sigma
        F = self._f() - self.offset_N + self._noise[0]
        I = self._i() + self._noise[1]
        V = self._v() + self._noise[2]
        valid = math.isfinite(F)
        self.samples += 1
        return LoadCellReading(t, F, I, V, valid)

    def latest(self) -> LoadCellReading | None:
        if not self._running or self._frozen:
            return self._latest
        now = self.clock()
        r = self._latest
        if r is None or now - r.t >= self.period:
            r = self._latest = self._sample(now)
        return r

    def is_stale(self, now: float) -> bool:
        r = self._latest
        return r is None or now - r.t > self.stale_s

    def health(self) -> dict:
        r = self._latest
        return {
            "device": "virtual",
            "samples": self.samples,
            "fault": self.fault,
            "frozen": self._frozen,
            "tare_N": self.offset_N,
            "age_s": None if r is None else self.clock() - r.t,
        }
