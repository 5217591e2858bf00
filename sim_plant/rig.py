"""The ``sim`` rig: the simulated plant behind drivers.interface.Rig.

``write`` stores the command, ``advance`` steps the plant one plant step past the
tick, ``read`` first catches the plant up to the loop time with the command held
(zero-order hold, so a late tick does not lose plant time) and then fills the
sample: the true strain delayed by ``delay_ticks`` plus seeded Gaussian noise, the
supply voltage and current, a timestamp and the validity flag.  Fault hooks
(``inject``) make readings NaN, stale, or make ``read`` raise RigFault.
The plant is the truth (the real actuator); parameter mismatch against the
filter is applied by whoever builds the actuator (``orca_ctrl.config``).
"""
from __future__ import annotations

import math

import numpy as np

from drivers.interface import (DRIVE_CURRENT, DRIVE_VOLTAGE, S_AGE, S_I, S_STRAIN, S_T, S_V, S_VALID,
                               RigFault)


class SimRig:
    kind = "sim"

    def __init__(self, plant, noise_strain_std: float = 0.0, delay_ticks: int = 0, seed: int = 0,
                 T0: float = 25.0, drive: int | None = None):
        if noise_strain_std < 0.0 or not math.isfinite(noise_strain_std):
            raise ValueError(f"noise_strain_std = {noise_strain_std!r}: allowed range [0, inf)")
        if delay_ticks < 0:
            raise ValueError(f"delay_ticks = {delay_ticks!r}: allowed range [0, inf)")
        self.plant = plant
        self.noise_strain_std = float(noise_strain_std)
        self.delay_ticks = int(delay_ticks)
        self.seed = seed
        self.T0 = T0
        if drive is None:
            drive = DRIVE_CURRENT if getattr(plant, "drive", "voltage") == "current" else DRIVE_VOLTAGE
        self.drive = drive
        self._rng = np.random.default_rng(seed)
        # Noise drawn in blocks so read() does not call the generator every tick.
        self._noise = np.zeros(4096)
        self._noise_i = len(self._noise)
        self._hist = np.zeros(self.delay_ticks + 1)
        self._hist_i = 0
        self.u = 0.0
        self.safe = True
        self.started = False
        self.reads = 0
        self.steps = 0
        self._nan = False
        self._stale = False
        self._rigfault = False
        self._frozen = np.zeros(8)
        self._t_origin = 0.0

    # -- lifecycle ---------------------------------------------------------------
    def start(self) -> None:
        self.plant.reset(T0=self.T0)
        self._t_origin = float(self.plant.t)
        self._hist[:] = self.plant.eps
        self.u = 0.0
        self.safe = False
        self.started = True

    def warm(self) -> None:
        w = getattr(self.plant, "warm", None)
        if callable(w):
            w()

    def arm(self) -> None:
        self.safe = False

    def safe_state(self) -> None:
        self.u = 0.0
        self.safe = True

    def stop(self) -> None:
        self.safe_state()
        self.started = False

    def health(self) -> dict:
        return {"kind": self.kind, "u": self.u, "safe": self.safe, "reads": self.reads, "steps": self.steps,
                "plant_t_s": float(self.plant.t), "injected": {"nan": self._nan, "stale": self._stale,
                                                               "rigfault": self._rigfault}}

    # -- fault hooks ---------------------------------------------------------------
    def inject(self, kind: str, on: bool = True) -> None:
        if kind == "nan":
            self._nan = on
        elif kind == "stale":
            self._stale = on
        elif kind == "rigfault":
            self._rigfault = on
        else:
            raise ValueError(f"inject kind {kind!r}: allowed one of: nan, stale, rigfault")

    # -- the loop's calls --------------------------------------------------------------
    def _noise_draw(self) -> float:
        if self.noise_strain_std == 0.0:
            return 0.0
        if self._noise_i >= len(self._noise):
            self._noise = self._rng.normal(0.0, self.noise_strain_std, len(self._noise))
            self._noise_i = 0
        v = self._noise[self._noise_i]
        self._noise_i += 1
        return v

    def _catch_up(self, t: float) -> None:
        p = self.plant
        half = 0.5 * p.dt
        u = self.u
        while p.t - self._t_origin < t - half:
            p.step(u)
            self.steps += 1

    def read(self, out: np.ndarray) -> None:
        if self._rigfault:
            raise RigFault("sim rig: injected fault")
        self.reads += 1
        if self._stale:
            out[:] = self._frozen
            out[S_AGE] = (self.plant.t - self._t_origin) - self._frozen[S_T]
            return
        p = self.plant
        # delay line of true strain, one entry per read (= per tick)
        self._hist[self._hist_i] = p.eps
        self._hist_i = (self._hist_i + 1) % len(self._hist)
        eps_delayed = self._hist[self._hist_i]   # oldest entry = delay_ticks ago
        out[S_T] = p.t - self._t_origin
        out[S_STRAIN] = math.nan if self._nan else eps_delayed + self._noise_draw()
        out[S_V] = p.V
        out[S_I] = p.I
        out[S_AGE] = self.delay_ticks * p.dt
        out[S_VALID] = 1.0
        self._frozen[:] = out

    def write(self, u: float) -> None:
        self.u = 0.0 if self.safe else float(u)

    def advance(self, t: float, dt: float) -> None:
        self._catch_up(t)
        self.plant.step(self.u)
        self.steps += 1

    def truth(self, out: np.ndarray) -> None:
        self.plant.truth(out)


def make_sim_rig(cfg, plant_factory=None) -> SimRig:
    """Build the sim rig from an OrcaConfig; ``plant_factory(cfg)`` overrides the plant (tests)."""
    if plant_factory is not None:
        plant = plant_factory(cfg)
    else:
        plant = make_plant(cfg)
    p = cfg.plant
    return SimRig(plant, noise_strain_std=p.noise_strain_std, delay_ticks=p.delay_ticks, seed=p.seed,
                  T0=p.T0_C)


def make_plant(cfg):
    """WirePlant from the configuration (true actuator: mismatch factors applied)."""
    import inspect

    from sim_plant.actuator import Actuator
    from sim_plant.plant import WirePlant

    kwargs = _actuator_kwargs(cfg, Actuator)
    actuator = Actuator(**kwargs)
    pk = {"model": cfg.plant.model, "dt": cfg.plant.dt_s, "drive": cfg.controller.drive}
    params = inspect.signature(WirePlant).parameters
    if "n_sheath" in params:
        pk["n_sheath"] = cfg.plant.n_sheath
    return WirePlant(actuator, **pk)


def _actuator_kwargs(cfg, Actuator) -> dict:
    # Layering: sim_plant may not import orca_ctrl, so the mapping is done here on
    # plain attributes of the config object it is handed.
    a = cfg.actuator
    m = cfg.plant.mismatch
    values = {"length_mm": a.length_mm, "diameter_mm": a.diameter_mm, "thickness_mm": a.thickness_mm,
              "R_c": a.R_c * m.R_c_factor, "h": a.h * m.h_factor, "T_amb": a.T_amb,
              "sigma": a.sigma_MPa * m.sigma_factor, "matrix": a.matrix}
    fields = getattr(Actuator, "model_fields", {})
    return {k: v for k, v in values.items() if k in fields}
