"""The simplest baseline a configuration can name: a pass-through estimator and the standard PI
(``estimator.kind = 'passthrough'``, ``controller.kind = 'pi'``; the stage-by-stage tick runs them).

``PassthroughEstimator`` copies the measured strain into ``x[X_EPS]`` and keeps
everything else at the configured initial values (it estimates nothing).
``PIController`` is control.md §2 exactly: e = ref - y, V = clamp(K_P e + I, 0, V_sat),
I = clamp(K_I ∫e dt, 0, I_clamp), integral reset on every change of the reference.
Both are allocation-free per tick.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.interface import S_STRAIN, S_VALID
from orca_ctrl.interfaces import CZ_FC, CZ_FH, N_X, X_EPS, X_H, X_R_EL, X_SIGMA, X_T1, X_T2, X_XI_S, X_XI_T


class PassthroughEstimator:
    """Estimator protocol: strain measured, the rest constant from the configuration."""

    def __init__(
        self,
        T0: float = 25.0,
        eps0: float = 0.0555,
        sigma0: float = 200.0,
        h0: float = 15.0,
        R_el0: float = float("nan"),
    ):
        self._x0 = np.zeros(N_X)
        self._x0[X_T1] = T0
        self._x0[X_T2] = T0
        self._x0[X_XI_S] = 1.0
        self._x0[X_XI_T] = 0.0
        self._x0[X_EPS] = eps0
        self._x0[X_R_EL] = R_el0
        self._x0[X_SIGMA] = sigma0
        self._x0[X_H] = h0
        self.x = self._x0.copy()
        self.zone = 0
        self._updates = 0
        self._rejected = 0

    def reset(self) -> None:
        self.x[:] = self._x0
        self.zone = 0
        self._updates = 0
        self._rejected = 0

    def update(self, u: float, sample: np.ndarray, dt: float) -> None:
        self._updates += 1
        y = sample[S_STRAIN]
        if sample[S_VALID] != 1.0 or not math.isfinite(y):
            self._rejected += 1
            return
        self.x[X_EPS] = y

    def stats(self) -> dict:
        return {
            "kind": "passthrough",
            "updates": self._updates,
            "rejected": self._rejected,
            "gated": 0,
            "diverged": False,
        }


class PIController:
    """Controller protocol: standard PI of control.md §2 (heating only)."""

    def __init__(self, K_P: float = -2000.0, K_I: float = -40.0, u_sat: float = 2.0, I_clamp: float = 0.6):
        if u_sat <= 0.0:
            raise ValueError(f"u_sat = {u_sat!r} must be > 0")
        self.K_P = float(K_P)
        self.K_I = float(K_I)
        self.u_sat = float(u_sat)
        self.I_clamp = float(I_clamp)
        self.controller_zone = CZ_FC
        self.saturated_ticks = 0  # the one deliberate clamp, counted (style.md habit 2)
        self.reset()

    def reset(self) -> None:
        self.I = 0.0
        self._ref = float("nan")
        self.controller_zone = CZ_FC

    def update(self, ref: float, y: float, x_hat: np.ndarray, zone: int, dt: float) -> float:
        if ref != self._ref:  # reference change: integral reset (control.md §2)
            self._ref = ref
            self.I = 0.0
        if not math.isfinite(y):
            y = x_hat[X_EPS]
        e = ref - y
        I = self.I + self.K_I * e * dt
        self.I = min(max(I, 0.0), self.I_clamp)
        v = self.K_P * e + self.I
        self.controller_zone = CZ_FH if e < 0.0 else CZ_FC
        if v > self.u_sat:
            self.saturated_ticks += 1
            return self.u_sat
        if v < 0.0:
            return 0.0
        return v

    def stats(self) -> dict:
        return {"kind": "pi", "saturated_ticks": self.saturated_ticks}
