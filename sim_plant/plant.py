"""The simulated plant: a sheathed SMA wire stepped by the loop or by a scene.

``WirePlant`` owns the state arrays and calls the kernels of ``sim_plant.physics``;
the same kernels serve the estimator.  ``model`` is "lumped" (two nodes) or
"radial" (finite volumes, ``n_wire`` + ``n_sheath`` cells).
"""

from __future__ import annotations

import numpy as np

from .actuator import Actuator
from .physics import layout as L
from .physics import plant_kernels as K
from .physics.sma import sma_init
from .physics.thermal import radial_mesh


def fill_truth(out: np.ndarray, q: np.ndarray, s: np.ndarray) -> None:
    """out[0:8] = T1, T2, xi_S, xi_T, eps, R_el, sigma, h (orca_ctrl.interfaces order)
    from a plant's quantities ``q`` and SMA state ``s``."""
    out[0] = q[K.Q_T1]
    out[1] = q[K.Q_T2]
    out[2] = s[L.S_XI_S]
    out[3] = s[L.S_XI_T]
    out[4] = s[L.S_EPS]
    out[5] = q[K.Q_R_EL]
    out[6] = q[K.Q_SIGMA]
    out[7] = q[K.Q_H]


SIGMA_MAX_MPA = 600.0  # the highest wire stress the plant takes


class WirePlant:
    def __init__(
        self,
        actuator: Actuator | None = None,
        model: str = "lumped",
        dt: float = 0.005,
        drive: str = "voltage",
        n_wire: int = 4,
        n_sheath: int = 32,
    ):
        if model not in ("lumped", "radial"):
            raise ValueError(f"model: must be 'lumped' or 'radial' (got {model!r})")
        if drive not in ("voltage", "current"):
            raise ValueError(f"drive: must be 'voltage' or 'current' (got {drive!r})")
        if not (1e-5 <= dt <= 0.1):
            raise ValueError(f"dt: must be in [1e-5, 0.1] s (got {dt})")
        if model == "radial" and not (1 <= n_wire <= 64 and 1 <= n_sheath <= 512):
            raise ValueError(f"n_wire in [1, 64] and n_sheath in [1, 512] (got {n_wire}, {n_sheath})")
        self.actuator = actuator or Actuator()
        self.model = model
        self.model_code = K.MODEL_RADIAL if model == "radial" else K.MODEL_LUMPED
        self.drive = drive
        self.drive_code = K.DRIVE_CURRENT if drive == "current" else K.DRIVE_VOLTAGE
        self.dt = float(dt)
        self.p = self.actuator.to_params()
        if model == "radial":
            self.n_wire = int(n_wire)
            self.faces, self.halves, self.vol = radial_mesh(self.p, n_wire, n_sheath)
            n = n_wire + n_sheath
        else:
            self.n_wire = 1
            self.faces = self.vol = np.ones(2)
            self.halves = np.ones((2, 2))
            n = 2
        self.T = np.empty(n)
        self.work = np.empty((4, n))
        self.s = np.zeros(L.N_S)
        self.q = np.zeros(K.N_Q)
        self.reset()

    # -- lifecycle ---------------------------------------------------------
    def reset(
        self,
        T0: float | None = None,
        sigma: float | None = None,
        h: float | None = None,
        xi_S: float | None = None,
        xi_T: float = 0.0,
    ) -> None:
        """Uniform temperature T0 (default T_amb).  Default fractions: fully
        detwinned martensite when cold under load (sigma >= sigma_s_cr), twinned
        when cold and unloaded, austenite above A_f*."""
        a = self.actuator
        T0 = a.T_amb if T0 is None else float(T0)
        sigma = a.sigma if sigma is None else float(sigma)
        self.T[:] = T0
        self.q[:] = 0.0
        self.q[K.Q_SIGMA] = sigma
        self.q[K.Q_H] = a.h if h is None else float(h)
        self.q[K.Q_T1] = self.q[K.Q_T2] = T0
        if xi_S is None:
            A_f_star = a.wire.A_f + sigma / a.wire.C_A
            if T0 >= A_f_star:
                xi_S, xi_T = 0.0, 0.0
            elif sigma >= a.wire.sigma_s_cr:
                xi_S, xi_T = 1.0, 0.0
            else:
                xi_S, xi_T = 0.0, 1.0
        sma_init(T0, sigma, xi_S, xi_T, self.s, self.p)
        self.q[K.Q_R_EL] = self.R_el

    def warm(self) -> None:
        """Compile (or load from cache) every kernel the plant uses."""
        saved = (self.T.copy(), self.s.copy(), self.q.copy())
        self.step(0.0)
        self.T[:], self.s[:], self.q[:] = saved

    def step(self, u: float) -> None:
        """Advance ``dt`` with supply voltage (or current, per ``drive``) ``u``."""
        K.plant_step(
            float(u),
            self.drive_code,
            self.dt,
            self.model_code,
            self.T,
            self.s,
            self.q,
            self.n_wire,
            self.faces,
            self.halves,
            self.vol,
            self.work,
            self.p,
        )

    def run(self, u_seq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step through ``u_seq`` in one compiled loop; returns T1, T2, eps per step."""
        u_seq = np.ascontiguousarray(u_seq, dtype=np.float64)
        n = u_seq.shape[0]
        T1, T2, eps = np.empty(n), np.empty(n), np.empty(n)
        K.plant_run(
            u_seq,
            self.drive_code,
            self.dt,
            self.model_code,
            self.T,
            self.s,
            self.q,
            self.n_wire,
            self.faces,
            self.halves,
            self.vol,
            self.work,
            self.p,
            T1,
            T2,
            eps,
        )
        return T1, T2, eps

    # -- externals -----------------------------------------------------------
    def set_sigma(self, sigma: float) -> None:
        if not (0.0 <= sigma <= SIGMA_MAX_MPA):
            raise ValueError(f"sigma: must be in [0, {SIGMA_MAX_MPA:g}] MPa (got {sigma})")
        self.q[K.Q_SIGMA] = sigma

    def set_h(self, h: float) -> None:
        if not (1.0 <= h <= 200.0):
            raise ValueError(f"h: must be in [1, 200] W/(m^2 K) (got {h})")
        self.q[K.Q_H] = h

    # -- readouts ------------------------------------------------------------
    t = property(lambda self: self.q[K.Q_T])
    T1 = property(lambda self: self.q[K.Q_T1])
    T2 = property(lambda self: self.q[K.Q_T2])
    xi_S = property(lambda self: self.s[L.S_XI_S])
    xi_T = property(lambda self: self.s[L.S_XI_T])
    xi = property(lambda self: self.s[L.S_XI_S] + self.s[L.S_XI_T])
    eps = property(lambda self: self.s[L.S_EPS])
    zone = property(lambda self: int(self.s[L.S_ZONE]))
    sigma = property(lambda self: self.q[K.Q_SIGMA])
    h = property(lambda self: self.q[K.Q_H])
    P_in = property(lambda self: self.q[K.Q_P])
    V = property(lambda self: self.q[K.Q_V])
    I = property(lambda self: self.q[K.Q_I])
    energy_in = property(lambda self: self.q[K.Q_E_EL])

    @property
    def R_el(self) -> float:
        from .physics.sma import resistance

        return float(resistance(self.eps, self.xi, self.p))

    @property
    def length_m(self) -> float:
        return self.actuator.length_mm * 1e-3 * (1.0 + self.eps)

    def truth(self, out: np.ndarray) -> None:
        """out[0:8] = T1, T2, xi_S, xi_T, eps, R_el, sigma, h (orca_ctrl.interfaces order)."""
        fill_truth(out, self.q, self.s)

    def capacities(self) -> np.ndarray:
        """J/K per thermal node/cell (for energy checks)."""
        p = self.p
        if self.model == "lumped":
            from .physics.thermal import lumped_capacities

            return np.array(lumped_capacities(p))
        rc = np.where(np.arange(self.T.size) < self.n_wire, p[L.P_DENS_W] * p[L.P_C_W], p[L.P_DENS_MAT] * p[L.P_C_MAT])
        return rc * self.vol * p[L.P_L0]
