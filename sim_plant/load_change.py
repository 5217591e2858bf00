"""The plant whose wire stress steps once, at a set time: a load changed mid-run.

A filter that learnt its stress in the first seconds and holds it (orca_ctrl.estimator's floor on
sigma) cannot follow such a change; the innovations stay normal because T1 takes the change up,
so the error shows only against the truth.  This plant is that truth.  Its ``step`` is Python
(the rig then runs the stage-by-stage tick, not the compiled one).
"""

from __future__ import annotations

import math

from .actuator import Actuator
from .plant import SIGMA_MAX_MPA, WirePlant


class LoadChangePlant(WirePlant):
    def __init__(
        self,
        actuator: Actuator | None = None,
        *,
        sigma_after: float,
        at_s: float,
        model: str = "lumped",
        dt: float = 0.005,
        drive: str = "voltage",
    ):
        if not (0.0 <= sigma_after <= SIGMA_MAX_MPA):
            raise ValueError(f"sigma_after: must be in [0, {SIGMA_MAX_MPA:g}] MPa (got {sigma_after!r})")
        if not (math.isfinite(at_s) and at_s >= 0.0):
            raise ValueError(f"at_s: must be a finite time >= 0 s (got {at_s!r})")
        self.sigma_after = float(sigma_after)
        self.at_s = float(at_s)
        super().__init__(actuator, model=model, dt=dt, drive=drive)

    def reset(self, *args, **kwargs) -> None:
        self.changed = False
        super().reset(*args, **kwargs)

    def step(self, u: float) -> None:
        # the first step that starts at or after at_s runs under the new load (t is a sum of
        # dt, off the grid by its round-off -- 5e-11 s after 130 s: a millionth of a step's
        # tolerance, so an at_s on the grid is not missed by one step)
        if not self.changed and self.t >= self.at_s - 1e-6 * self.dt:
            self.set_sigma(self.sigma_after)
            self.changed = True
        super().step(u)

    def run(self, u_seq):
        """WirePlant's compiled run would step without the change: refused (step it instead)."""
        raise NotImplementedError("LoadChangePlant.run: the compiled run keeps one load; call step() per step")

    def warm(self) -> None:
        """As WirePlant's (its state restored), and whether the change has happened with it."""
        changed = self.changed
        super().warm()
        self.changed = changed
