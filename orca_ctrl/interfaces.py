"""Narrow contracts between the loop owner and the estimator / controller.

Both are called from the loop thread once per tick with the measured period
``dt``; neither may block, allocate per tick, or do I/O.

Estimated state layout (control.md §1), indices into ``Estimator.x``:
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

X_T1, X_T2, X_XI_S, X_XI_T, X_EPS, X_R_EL, X_SIGMA, X_H = range(8)
N_X = 8
STATE_NAMES = ("T1", "T2", "xi_S", "xi_T", "eps", "R_el", "sigma", "h")

# Model zones (physics.md §1): 0..4 as written; zone 5 split by path.
ZONE_5_COOL_LOAD = 5  # 5'   cooling and loading
ZONE_5_HEAT_LOAD = 6  # 5''  heating and loading
ZONE_5_COOL_UNLOAD = 7  # 5''' cooling and unloading
ZONE_NAMES = ("0", "1", "2", "3", "4", "5'", "5''", "5'''")

# Controller zones (control.md §3).
CZ_FH, CZ_FC, CZ_A, CZ_M, CZ_AH, CZ_MH, CZ_A100 = range(7)
CONTROLLER_ZONE_NAMES = ("F_H", "F_C", "A", "M", "A_H", "M_H", "A_100")


class Estimator(Protocol):
    x: np.ndarray  # (N_X,) current estimate
    zone: int  # model zone chosen by the zone selector

    def reset(self) -> None:
        """Back to the configured initial state and covariance."""

    def update(self, u: float, sample: np.ndarray, dt: float) -> None:
        """Predict over ``dt`` with input ``u`` (the command applied during the last
        period), then correct with ``sample`` (drivers.interface S_* slots).  An invalid
        or out-of-range reading is rejected and counted, never folded in."""

    def stats(self) -> dict:
        """Counters: updates, rejected, gated, and health flags."""


class Controller(Protocol):
    controller_zone: int

    def reset(self) -> None:
        """Clear integrators and latches."""

    def update(self, ref: float, y: float, x_hat: np.ndarray, zone: int, dt: float) -> float:
        """Return the command (V or A), saturated to the configured limits."""
