"""The lumped plant with random heat inputs: after every step T1 and T2 each take an
independent N(0, q) increment, the process noise an extended Kalman filter's Q assumes.

A truth drawn from the filter's own stochastic model (its Q on the temperatures) separates what
the filter's linearisation gets wrong from what its model gets wrong: on the deterministic plant
the temperatures' Q is noise the truth does not have, on this one a consistent filter's NEES is
its dimension.  ``q_transforming`` (q_T1, q_T2), if given, is the increment's variance over a
step in which the plant's fractions moved, as the filter's own Q is shaped.  Its ``step`` is
Python (the rig then runs the stage-by-stage tick, not the compiled one); ``q`` is per plant step.
"""

from __future__ import annotations

import math

import numpy as np

from .actuator import Actuator
from .physics import plant_kernels as K
from .plant import WirePlant

Q_MAX = 1.0  # degC^2 per step: far above any temperature noise a filter would assume


class NoisyWirePlant(WirePlant):
    def __init__(
        self,
        actuator: Actuator | None = None,
        *,
        q_T1: float,
        q_T2: float,
        seed: int,
        dt: float = 0.005,
        drive: str = "voltage",
        q_transforming: tuple[float, float] | None = None,
    ):
        qx = (q_T1, q_T2) if q_transforming is None else tuple(q_transforming)
        for name, q in (("q_T1", q_T1), ("q_T2", q_T2), ("q_transforming[0]", qx[0]), ("q_transforming[1]", qx[1])):
            if not (0.0 <= q <= Q_MAX):
                raise ValueError(f"{name}: must be in [0, {Q_MAX:g}] °C² per step (got {q!r})")
        super().__init__(actuator, model="lumped", dt=dt, drive=drive)
        self.sd = (math.sqrt(q_T1), math.sqrt(q_T2))
        self.sd_transforming = (math.sqrt(qx[0]), math.sqrt(qx[1]))
        self._rng = np.random.default_rng(seed)

    def step(self, u: float) -> None:
        xi = self.xi
        super().step(u)
        sd = self.sd_transforming if self.xi != xi else self.sd
        w1, w2 = self._rng.standard_normal(2)
        self.T[0] += sd[0] * w1
        self.T[1] += sd[1] * w2
        self.q[K.Q_T1] = self.T[0]
        self.q[K.Q_T2] = self.T[1]

    def run(self, u_seq: np.ndarray):
        """WirePlant's compiled run would step without the noise: refused (step it instead)."""
        raise NotImplementedError("NoisyWirePlant.run: the compiled run adds no noise; call step() per step")

    def warm(self) -> None:
        """As WirePlant's, without using up noise draws."""
        state = self._rng.bit_generator.state
        super().warm()
        self._rng.bit_generator.state = state
