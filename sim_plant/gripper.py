"""The reduced model of the Orca gripper (rig.md, scenes.md gripper-grasp).

Owns: the device description (``GripperDevice``, validated, with the calibrated
defaults), the plant (``GripperPlant``: the NiTiCu6 wire in its silicone body, free
stroke then one-sided contact with the fixtures, current drive, leads in series), the
load-cell channel (5 Hz RC low-pass, NI-9223 quantisation), each device's constant
current (the 1 N in 6 s search), the source's protocol with its 10 Hz P force loop,
the release criterion and its threshold sensitivity, and the device's maximum force.

Reduced model (docs/gripper.md):
- the wire: the SMA model of ``physics/sma.py`` (same NiTiCu6 parameters);
- the body: a spring-back on the wire, ``sigma_pre + K_b (eps_pre - eps)``, its bias
  and stiffness scaled per matrix from the measured tensile figures (E and the stress
  at 100 %, through a Mooney-Rivlin law at the body's working strain);
- the jaws travel freely until the wire has shortened by ``stroke``, then touch the
  fixtures: a one-sided contact of stiffness ``K_c``; the force is the contact's,
  ``F = g A0 K_c max(0, eps_c - eps)`` >= 0;
- heat: the radial finite-volume model of ``physics/thermal.py`` (wire + body as a
  cylinder of equivalent thickness: volume and surface from that geometry), the surface
  cooled by free convection (Churchill-Chu, horizontal cylinder) plus radiation at its
  own temperature; nothing about h is fitted;
- leads: a series resistance taking ``lead_loss_fraction`` (9.5 %) of the electrical
  power at the cold wire's resistance; in current drive they change the supply
  voltage and energy, not the wire's heating.

The plain device is calibrated (``sim_plant.gripper_calibration``); the graphene
device changes the matrix only: k, c and density (thermal) and E, stress at 100 %
(the body's spring-back), all from the measured table of physics.md.
"""

from __future__ import annotations

import functools
import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from .actuator import Actuator
from .materials import MATRICES, MECHANICS
from .physics import gripper_kernels as GK
from .physics import layout as L
from .physics import plant_kernels as K
from .physics.sma import M_f_star, resistance, sma_init
from .physics.thermal import radial_mesh
from .plant import fill_truth

GripperMatrix = Literal["plain", "gnp5"]

# Both devices take their matrix from the same measured table (physics.md, GNP 0 and
# 5 wt %), so the prediction plain -> gnp5 is the measured effect of the filler and not
# partly the difference between a measurement and the source's rounded model value.
MATRIX_MATERIAL = {"plain": "gnp0", "gnp5": "gnp5"}

# Protocol constants of the source (rig.md, scenes.md)
F_TARGET_N = 1.0  # N, grasp force
T_TO_TARGET_S = 6.0  # s, constant-current phase chosen to take this long (each device)
HOLD_S = 6.0  # s, holding at 1 N
K_P_A_PER_N = 60.0  # A/N, the source's proportional force gain
SUPPLY_PERIOD_S = 0.1  # s, the source's LabVIEW loop updated the supply at 10 Hz
LOAD_CELL_FC_HZ = 5.0  # Hz, RC low-pass of the Burster 9243 amplifier
ADC_QUANTUM_N = 20.0 / 65536 / 0.030  # N, one NI-9223 step (16 bit, +-10 V) at 30 mV/N
# Release: the filtered, quantised reading below one ADC step, i.e. the reading shows
# zero (the filtered force below half a step, 5.1 mN): "zero force" as a rig can see it.
RELEASE_THRESHOLD_N = ADC_QUANTUM_N
T_MAX_FORCE_C = 90.0  # degC, top of the spring measurements' thermal cycles (rig.md)
T_CONTACT_S = 2.0  # s, the source's jaws closed on the fixtures about 2 s into the grasp
H_NOMINAL_DT_K = 20.0  # K, surface excess at which ``GripperDevice.h`` quotes the correlation


class GripperDevice(BaseModel):
    """The Orca device on its rig; defaults are the calibrated plain device.

    Calibrated on the plain device (``python -m sim_plant.gripper_calibration``):
    ``g`` (maximum force 1.5 N), ``stroke`` (jaws on the fixtures 2 s into the grasp),
    ``body_thickness_mm`` and ``exposed_area`` (zero force 88 s and full reset 175 s
    after power off); each device's current comes from the 1 N / 6 s target.  Derived:
    h (free convection + radiation at the surface temperature), the body's stiffness
    and bias on the wire (the matrix's tensile figures and the geometry; the
    ``*_plain_*`` fields override them for sensitivity studies).  Chosen, not fitted
    (the figures do not identify them; their effect is in docs/gripper.md):
    ``K_contact_MPa``, ``body_strain``, ``emissivity``, ``wire_length_mm`` (in current
    drive it scales energy and voltage only), ``R_c`` (the reference actuator's), the
    lead loss (rig.md).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    matrix: GripperMatrix = Field("plain", description="body material: plain Ecoflex 00-30 or with 5 wt % GNP")
    wire_length_mm: float = Field(60.0, ge=10.0, le=500.0, description="mm, active wire length (arch + tails)")
    diameter_mm: float = Field(0.65, ge=0.1, le=2.0, description="mm, wire diameter (NiTiCu6, 0.65 mm)")
    body_thickness_mm: float = Field(
        1.751336, ge=0.5, le=15.0, description="mm, equivalent body thickness around the wire (calibrated)"
    )
    h_fixed: float | None = Field(
        None, ge=1.0, le=100.0, description="W/(m^2 K), a fixed h instead of the correlation (checks only)"
    )
    exposed_area: float = Field(
        0.3702067, gt=0.0, le=1.0, description="share of the equivalent cylinder's surface open to the air (calibrated)"
    )
    emissivity: float = Field(0.9, ge=0.0, le=1.0, description="silicone surface, thermal infrared (chosen)")
    R_c: float = Field(1.5e-3, ge=1e-5, le=0.07, description="K m^2/W, wire/body contact resistance")
    K_body_plain_MPa: float | None = Field(
        None,
        ge=0.0,
        le=50000.0,
        description="MPa per unit strain, the plain body's spring-back seen by the "
        "wire; None: from the law and the geometry (bending estimate)",
    )
    sigma_pre_plain_MPa: float | None = Field(
        None,
        ge=0.0,
        le=30.0,
        description="MPa, the plain body's bias on the cold wire; None: from "
        "the law and the geometry (bending estimate)",
    )
    body_strain: float = Field(
        0.25, ge=0.0, le=1.0, description="the body's outer-fibre strain on the cold, open device (chosen)"
    )
    K_contact_MPa: float = Field(
        4000.0, ge=50.0, le=50000.0, description="MPa per unit strain, fixtures + jaw tips seen by the wire (chosen)"
    )
    stroke: float = Field(
        0.00226578,
        ge=0.0,
        le=0.03,
        description="wire strain recovered in free travel before the jaws touch (calibrated)",
    )
    g: float = Field(
        0.03953023, gt=0.0, le=1.0, description="gripping force per contact force of the wire (calibrated)"
    )
    lead_loss_fraction: float = Field(
        0.095, ge=0.0, lt=0.5, description="share of the electrical power lost in the leads (rig.md)"
    )
    T_amb: float = Field(25.0, ge=-10.0, le=50.0, description="degC, ambient")
    fixture_gap_mm: float = Field(
        8.0, ge=8.0, le=8.0, description="mm, jaw gap set by the fixtures; the calibration holds for 8 mm only"
    )
    n_wire: int = Field(4, ge=1, le=32, description="radial cells in the wire")
    n_body: int = Field(24, ge=2, le=256, description="radial cells in the body")
    dt: float = Field(0.005, ge=1e-4, le=0.02, description="s, plant step")

    @model_validator(mode="after")
    def _bias_below_detwinning(self):
        if not self.sigma_pre_MPa < 36.7:
            raise ValueError(
                f"sigma_pre_plain_MPa / body_strain: the {self.matrix} body's bias is "
                f"{self.sigma_pre_MPa:.2f} MPa; allowed below sigma_s_cr = 36.7 MPa (the cold wire "
                "must stay twinned)"
            )
        return self

    @property
    def material(self):
        return MATRICES[MATRIX_MATERIAL[self.matrix]]

    @property
    def mechanics(self):
        return MECHANICS[MATRIX_MATERIAL[self.matrix]]

    def _law(self, name: str) -> tuple[float, float]:
        """(stress, tangent) MPa of matrix ``name``'s Mooney-Rivlin law at ``body_strain``."""
        m = MECHANICS[name]
        C = GK.mooney_rivlin_from_table(m.E, m.sigma_100)
        return GK.mooney_rivlin_stress(self.body_strain, *C), GK.mooney_rivlin_tangent(self.body_strain, *C)

    @property
    def bending_ratio(self) -> float:
        """(r2/r1)^4 - 1: the body's bending stiffness over the wire's, for a coaxial body."""
        return ((0.5 * self.diameter_mm + self.body_thickness_mm) / (0.5 * self.diameter_mm)) ** 4 - 1.0

    @property
    def sigma_pre_MPa(self) -> float:
        """MPa, this matrix's bias on the cold wire.  From the geometry: a coaxial body bent
        with the wire carries the moment of its law at the outer-fibre strain e0, which the
        wire balances at its surface stress, sigma_pre = s(e0) ((r2/r1)^4 - 1) r1/r2; or the
        plain override scaled by the laws' stress ratio."""
        s_m, _ = self._law(MATRIX_MATERIAL[self.matrix])
        if self.sigma_pre_plain_MPa is None:
            r = (0.5 * self.diameter_mm) / (0.5 * self.diameter_mm + self.body_thickness_mm)
            return s_m * self.bending_ratio * r
        s_0, E_0 = self._law("gnp0")
        ratio = s_m / s_0 if s_0 > 0.0 else self._law(MATRIX_MATERIAL[self.matrix])[1] / E_0
        return self.sigma_pre_plain_MPa * ratio

    @property
    def K_body_MPa(self) -> float:
        """MPa per unit strain, this matrix's spring-back stiffness seen by the wire: the law's
        tangent at e0 times the bending ratio, or the plain override scaled by the tangent ratio."""
        _, E_m = self._law(MATRIX_MATERIAL[self.matrix])
        if self.K_body_plain_MPa is None:
            return E_m * self.bending_ratio
        return self.K_body_plain_MPa * E_m / self._law("gnp0")[1]

    @property
    def A0(self) -> float:
        """m^2, wire cross-section."""
        return math.pi * (0.5e-3 * self.diameter_mm) ** 2

    @property
    def D_out(self) -> float:
        """m, outer diameter of the body's equivalent cylinder."""
        return 1e-3 * (self.diameter_mm + 2.0 * self.body_thickness_mm)

    def h_at(self, T_surface: float) -> float:
        """W/(m^2 K), the coefficient on the exposed surface at ``T_surface`` (correlation, or ``h_fixed``)."""
        if self.h_fixed is not None:
            return float(self.h_fixed)
        return float(GK.h_natural(float(T_surface), self.T_amb, self.D_out, self.emissivity))

    def h_eff_at(self, T_surface: float) -> float:
        """W/(m^2 K), per unit of the whole cylinder surface (the plant's boundary): exposed share x h."""
        return self.exposed_area * self.h_at(T_surface)

    @property
    def h(self) -> float:
        """W/(m^2 K), a representative boundary value (per unit of the whole cylinder surface,
        the plant's ``h``): the exposed share of the correlation at a surface 20 K above
        ambient (the plant evaluates it at its surface temperature every step)."""
        return self.h_eff_at(self.T_amb + H_NOMINAL_DT_K)

    def actuator(self, R_leads: float = 0.0) -> Actuator:
        return Actuator(
            length_mm=self.wire_length_mm,
            diameter_mm=self.diameter_mm,
            thickness_mm=self.body_thickness_mm,
            R_c=self.R_c,
            h=self.h,
            T_amb=self.T_amb,
            sigma=self.sigma_pre_MPa,
            matrix=MATRIX_MATERIAL[self.matrix],
            R_leads=R_leads,
        )

    def with_matrix(self, matrix: str) -> GripperDevice:
        """The same device with another body material: the no-refit prediction."""
        return GripperDevice(**{**self.model_dump(), "matrix": matrix})


class GripperPlant:
    """The gripper plant: wire + body, free stroke then one-sided contact, current drive."""

    drive = "current"

    def __init__(
        self,
        device: GripperDevice | None = None,
        release_threshold_N: float = RELEASE_THRESHOLD_N,
        adc_quantum_N: float = ADC_QUANTUM_N,
    ):
        self.device = device or GripperDevice()
        d = self.device
        if not (0.0 <= adc_quantum_N <= 0.1):
            raise ValueError(f"adc_quantum_N: {adc_quantum_N!r} N; allowed range [0, 0.1] N")
        if not (0.0 < release_threshold_N <= 1.0):
            raise ValueError(f"release_threshold_N: {release_threshold_N!r} N; allowed range (0, 1] N")
        self.dt = d.dt
        act = d.actuator()
        p0 = act.to_params()
        eps_cold = d.sigma_pre_MPa / act.wire.D_M + act.wire.eps_L * act.wire.chi
        R_cold = float(resistance(eps_cold, 1.0, p0))
        # leads take lead_loss_fraction of the power at the cold wire: R_l / (R_l + R_w) = f
        self.R_leads = d.lead_loss_fraction / (1.0 - d.lead_loss_fraction) * R_cold
        self.actuator = d.actuator(self.R_leads)
        self.p = self.actuator.to_params()
        self.n_wire = d.n_wire
        self.faces, self.halves, self.vol = radial_mesh(self.p, d.n_wire, d.n_body)
        n = d.n_wire + d.n_body
        self.T = np.empty(n)
        self.work = np.empty((4, n))
        self.s = np.zeros(L.N_S)
        self.s_tmp = np.zeros(L.N_S)
        self.q = np.zeros(K.N_Q)
        self.gq = np.zeros(GK.N_GQ)
        self.gp = np.zeros(GK.N_GP)
        self.gp[GK.GP_K_B] = d.K_body_MPa
        self.gp[GK.GP_SIG_PRE] = d.sigma_pre_MPa
        self.gp[GK.GP_G] = d.g
        self.gp[GK.GP_A0] = d.A0
        self.gp[GK.GP_TOL] = 1e-6
        self.gp[GK.GP_K_C] = d.K_contact_MPa
        self.gp[GK.GP_EMISS] = d.emissivity
        self.gp[GK.GP_AREA_FRAC] = d.exposed_area
        self.gp[GK.GP_H_FIXED] = d.h_fixed or 0.0
        self.gp[GK.GP_CELL_A] = 2.0 * math.pi * LOAD_CELL_FC_HZ * d.dt
        self.gp[GK.GP_ADC_Q] = adc_quantum_N
        self.gp[GK.GP_THRESH] = release_threshold_N
        self.reset()

    # -- lifecycle ---------------------------------------------------------------
    def reset(self, T0: float | None = None) -> None:
        """Cold start: uniform T0 (default ambient), wire fully twinned under the body's bias,
        jaws open (not in contact)."""
        d = self.device
        T0 = d.T_amb if T0 is None else float(T0)
        if not (-10.0 <= T0 <= 40.0):
            raise ValueError(f"T0: {T0} degC; allowed range [-10, 40] degC (the cold, martensitic start)")
        self.T[:] = T0
        self.q[:] = 0.0
        self.gq[:] = 0.0
        self.gq[GK.GQ_T_CONTACT] = math.nan
        self.q[K.Q_SIGMA] = d.sigma_pre_MPa
        self.q[K.Q_T1] = self.q[K.Q_T2] = T0
        sma_init(T0, d.sigma_pre_MPa, 0.0, 1.0, self.s, self.p)
        self.gp[GK.GP_EPS_PRE] = self.s[L.S_EPS]
        self.gp[GK.GP_EPS_C] = self.s[L.S_EPS] - d.stroke
        h, T_s = GK.surface_h(self.T, self.faces, self.halves, self.gp, self.p)
        self.q[K.Q_H] = h
        self.gq[GK.GQ_T_S] = T_s
        self.q[K.Q_R_EL] = self.R_el

    def warm(self) -> None:
        """Compile (or load) every kernel on a copy of the state."""
        saved = (self.T.copy(), self.s.copy(), self.q.copy(), self.gq.copy())
        self.step(0.0)
        self.run(np.zeros(2))
        out = np.empty(6)
        GK.run_release(
            self.dt,
            *self._kernel_args,
            out,
        )
        GK.run_to_force(
            0.0,
            1.0,
            self.dt,
            *self._kernel_args,
        )
        GK.rc_lowpass(0.0, 0.0, 0.1)
        GK.quantise(0.0, ADC_QUANTUM_N)
        self.T[:], self.s[:], self.q[:], self.gq[:] = saved

    def _check_current(self, I: float) -> float:
        I = float(I)
        if not (0.0 <= I <= 20.0):  # also rejects NaN
            raise ValueError(f"I: {I!r} A; allowed range [0, 20] A (CPX400DP output)")
        return I

    def step(self, I: float) -> None:
        """Advance ``dt`` with supply current ``I`` (A)."""
        GK.gripper_step(
            self._check_current(I),
            *self._kernel_args,
        )

    def run(self, u_seq: np.ndarray) -> np.ndarray:
        """Step through currents ``u_seq`` in one compiled loop; returns rec (n, 11):
        t, F, T1, T2, xi, sigma, eps, T_surface, h, F_cell (filtered), reading (quantised)."""
        u_seq = np.ascontiguousarray(u_seq, dtype=np.float64)
        if u_seq.size and (not np.all(np.isfinite(u_seq)) or u_seq.min() < 0.0 or u_seq.max() > 20.0):
            raise ValueError("u_seq: currents must be finite and in [0, 20] A")
        rec = np.empty((u_seq.shape[0], GK.N_REC))
        GK.gripper_run(
            u_seq,
            *self._kernel_args,
            rec,
        )
        return rec

    def run_to_force(self, I: float, F_target: float = F_TARGET_N, t_max: float = 60.0) -> float:
        """Constant current until the true force reaches ``F_target``; time (s) or NaN."""
        return float(
            GK.run_to_force(
                self._check_current(I),
                float(F_target),
                float(t_max),
                *self._kernel_args,
            )
        )

    def release(self, t_max: float = 600.0) -> dict:
        """Power off until released (reading below the threshold), contact lost and the
        martensitic transformation complete (or ``t_max``)."""
        out = np.empty(6)
        GK.run_release(
            float(t_max),
            *self._kernel_args,
            out,
        )
        nan2none = lambda v: None if not math.isfinite(v) else float(v)
        return {
            "release_time_s": nan2none(out[0]),
            "reset_time_s": nan2none(out[1]),
            "F_end_N": float(out[2]),
            "F_min_N": float(out[3]),
            "xi_at_reset": nan2none(out[4]),
            "contact_lost_s": nan2none(out[5]),
        }

    # -- readouts ------------------------------------------------------------------
    t = property(lambda self: float(self.q[K.Q_T]))
    F = property(lambda self: float(self.gq[GK.GQ_F]))
    F_cell = property(lambda self: float(self.gq[GK.GQ_F_CELL]))
    T1 = property(lambda self: float(self.q[K.Q_T1]))
    T2 = property(lambda self: float(self.q[K.Q_T2]))
    T_surface = property(lambda self: float(self.gq[GK.GQ_T_S]))
    sigma = property(lambda self: float(self.q[K.Q_SIGMA]))
    eps = property(lambda self: float(self.s[L.S_EPS]))
    xi_S = property(lambda self: float(self.s[L.S_XI_S]))
    xi_T = property(lambda self: float(self.s[L.S_XI_T]))
    xi = property(lambda self: float(self.s[L.S_XI_S] + self.s[L.S_XI_T]))
    zone = property(lambda self: int(self.s[L.S_ZONE]))
    I = property(lambda self: float(self.q[K.Q_I]))
    V = property(lambda self: float(self.q[K.Q_V]))
    P_in = property(lambda self: float(self.q[K.Q_P]))
    h = property(lambda self: float(self.q[K.Q_H]))
    energy_wire = property(lambda self: float(self.q[K.Q_E_EL]))
    energy_leads = property(lambda self: float(self.gq[GK.GQ_E_LEADS]))
    energy_supply = property(lambda self: float(self.q[K.Q_E_EL] + self.gq[GK.GQ_E_LEADS]))
    energy_latent = property(lambda self: float(self.q[K.Q_E_LAT]))
    energy_air = property(lambda self: float(self.q[K.Q_E_AIR]))
    eps_pre = property(lambda self: float(self.gp[GK.GP_EPS_PRE]))
    eps_c = property(lambda self: float(self.gp[GK.GP_EPS_C]))
    release_threshold_N = property(lambda self: float(self.gp[GK.GP_THRESH]))

    @property
    def t_contact(self) -> float | None:
        """s, when the jaws first touched the fixtures since reset (None before)."""
        v = float(self.gq[GK.GQ_T_CONTACT])
        return v if math.isfinite(v) else None

    @property
    def reading(self) -> float:
        """N, the load cell's filtered force as the DAQ quantises it (noise free)."""
        return float(GK.quantise(self.gq[GK.GQ_F_CELL], self.gp[GK.GP_ADC_Q]))

    @property
    def released(self) -> bool:
        """The release criterion on ``reading`` (below ``release_threshold_N``)."""
        return bool(GK.released(self.reading, self.gp[GK.GP_THRESH]))

    @property
    def _kernel_args(self) -> tuple:
        """The step and state arrays every gripper kernel takes, in its order (read at each
        call: reset fills some arrays anew)."""
        return (
            self.dt,
            self.T,
            self.s,
            self.s_tmp,
            self.q,
            self.gq,
            self.gp,
            self.n_wire,
            self.faces,
            self.halves,
            self.vol,
            self.work,
            self.p,
        )

    @property
    def R_el(self) -> float:
        """Ohm, wire resistance now."""
        return float(resistance(self.eps, self.xi, self.p))

    @property
    def R_load(self) -> float:
        """Ohm, what the supply sees: wire + leads."""
        return self.R_el + self.R_leads

    @property
    def M_f_star(self) -> float:
        return float(M_f_star(self.sigma, self.p))

    # -- the force map, for observers and controllers ---------------------------------
    @property
    def gA(self) -> float:
        """N per MPa of contact stress."""
        return self.device.g * self.device.A0 * 1e6

    def force_hook(self) -> list[float]:
        """Coefficients mp of the estimator's affine force hook, F = mp[0] + sum_j mp[1+j] x_j
        (orca_ctrl.interfaces state order: T1, T2, xi_S, xi_T, eps, R_el, sigma, h): the
        wire's stress above what the body takes at its strain,
        F = gA (sigma - sigma_pre - K_b (eps_pre - eps)); exact for this plant in contact
        and out of it (out of contact the wire stress is the body's: F = 0)."""
        d, gA = self.device, self.gA
        mp = [0.0] * 9
        mp[0] = -gA * (d.sigma_pre_MPa + d.K_body_MPa * self.eps_pre)
        mp[1 + 4] = gA * d.K_body_MPa
        mp[1 + 6] = gA
        return mp

    def eps_at_force(self, F: float) -> float:
        """Wire strain at gripping force F >= 0 (in contact): eps_c - F / (gA K_c)."""
        return self.eps_c - F / (self.gA * self.device.K_contact_MPa)

    def eps_at_sigma(self, sigma: float) -> float:
        """Wire strain the body and fixtures impose at wire stress sigma (inverse of the spring)."""
        d = self.device
        sig_c = d.sigma_pre_MPa + d.K_body_MPa * (self.eps_pre - self.eps_c)
        if sigma <= sig_c:
            return self.eps_pre - (sigma - d.sigma_pre_MPa) / d.K_body_MPa if d.K_body_MPa > 0 else self.eps_c
        return self.eps_c - (sigma - sig_c) / (d.K_body_MPa + d.K_contact_MPa)

    def truth(self, out: np.ndarray) -> None:
        """out[0:8] = T1, T2, xi_S, xi_T, eps, R_el, sigma, h (orca_ctrl.interfaces order)."""
        fill_truth(out, self.q, self.s)

    def capacities(self) -> np.ndarray:
        """J/K per radial cell (for energy checks)."""
        p = self.p
        rc = np.where(np.arange(self.T.size) < self.n_wire, p[L.P_DENS_W] * p[L.P_C_W], p[L.P_DENS_MAT] * p[L.P_C_MAT])
        return rc * self.vol * p[L.P_L0]

    def stored_heat(self) -> float:
        """J, sensible heat above ambient in wire and body."""
        return float(np.dot(self.capacities(), self.T - self.device.T_amb))


class LoadCellChannel:
    """The force channel as the source measured it: Burster amplifier with a 5 Hz RC
    low-pass (first order, backward Euler: stable at any step), sampled by the DAQ;
    ``reading`` quantises like the NI-9223 (the same kernels as the plant's channel)."""

    def __init__(self, fc_hz: float = LOAD_CELL_FC_HZ, dt: float = 0.005, adc_quantum_N: float = ADC_QUANTUM_N):
        if not (0.01 <= fc_hz <= 1000.0):
            raise ValueError(f"fc_hz: {fc_hz!r} Hz; allowed range [0.01, 1000] Hz")
        if not (0.0 <= adc_quantum_N <= 0.1):
            raise ValueError(f"adc_quantum_N: {adc_quantum_N!r} N; allowed range [0, 0.1] N")
        self.a = 2.0 * math.pi * fc_hz * dt
        self.q = float(adc_quantum_N)
        self.y = 0.0

    def reset(self, y: float = 0.0) -> None:
        self.y = float(y)

    def update(self, F: float) -> float:
        self.y = float(GK.rc_lowpass(self.y, float(F), self.a))
        return self.y

    @property
    def reading(self) -> float:
        return float(GK.quantise(self.y, self.q))


def reading_of(F_filtered: float, adc_quantum_N: float = ADC_QUANTUM_N) -> float:
    """N, the DAQ's quantised reading of a filtered force."""
    return float(GK.quantise(float(F_filtered), adc_quantum_N))


def is_released(reading: float, threshold_N: float = RELEASE_THRESHOLD_N) -> bool:
    """The release criterion: the load cell's filtered, quantised reading below ``threshold_N``."""
    return bool(GK.released(float(reading), threshold_N))


def max_force(device: GripperDevice, T_max: float = T_MAX_FORCE_C, dT_C: float = 0.05) -> dict:
    """The device's maximum force on the fixtures: quasi-static heating of the wire from
    ambient to ``T_max`` (the spring measurements' 25-90 degC cycles), then back to ambient.

    Returns max_force_N, the force at T_max, the force back at ambient (0: the jaws leave
    the fixtures, a one-sided contact cannot pull) and the largest wire stress."""
    if not (device.T_amb < T_max <= 150.0):
        raise ValueError(f"T_max: {T_max!r} degC; allowed range (T_amb, 150] degC")
    if not (1e-3 <= dT_C <= 1.0):
        raise ValueError(f"dT_C: {dT_C!r} degC; allowed range [0.001, 1] degC per point")
    plant = GripperPlant(device)
    up = np.arange(device.T_amb, T_max + 1e-9, dT_C)
    path = np.concatenate((up, up[::-1]))
    out = np.empty((path.size, 4))
    GK.quasi_static(path, plant.s, plant.s_tmp, plant.gp, plant.p, out)
    return {
        "max_force_N": float(out[:, 0].max()),
        "force_at_T_max_N": float(out[up.size - 1, 0]),
        "force_after_cycle_N": float(out[-1, 0]),
        "sigma_max_MPa": float(out[:, 1].max()),
        "_path": path,
        "_out": out,
    }


@functools.lru_cache(maxsize=64)
def device_current(device: GripperDevice) -> float:
    """The device's own constant current for 1 N in 6 s (cached: the device is frozen)."""
    return calibrated_current(device)


def plain_current(device: GripperDevice | None = None) -> float:
    """The plain device's own current (the gnp5 device at the plain device's supply setting
    is a comparison, not the source's protocol)."""
    d = device or GripperDevice()
    return device_current(d.with_matrix("plain"))


def time_to_force(device: GripperDevice, I: float, F_target: float = F_TARGET_N, t_max: float = 24.0) -> float:
    """s, from the cold start to the true force ``F_target`` at constant current ``I`` (inf if not by t_max)."""
    t = GripperPlant(device).run_to_force(I, F_target, t_max=t_max)
    return math.inf if math.isnan(t) else t


def calibrated_current(
    device: GripperDevice,
    F_target: float = F_TARGET_N,
    t_target: float = T_TO_TARGET_S,
    I_lo: float = 0.5,
    I_hi: float = 15.0,
    tol_A: float = 2e-5,
) -> float:
    """Constant current (A) under which the force reaches ``F_target`` in ``t_target`` s
    from the cold start (the source's choice, per device): bisection on I, the time to
    target being non-increasing in I.  Returns the smallest current found (within
    ``tol_A``) whose time is at most ``t_target``; the time is quantised to ``dt``."""
    plant = GripperPlant(device)

    def t_of(I: float) -> float:
        plant.reset()
        t = plant.run_to_force(I, F_target, t_max=4.0 * t_target)
        return math.inf if math.isnan(t) else t

    if t_of(I_hi) > t_target:
        raise ValueError(f"device cannot reach {F_target} N in {t_target} s below {I_hi} A")
    if t_of(I_lo) <= t_target:
        raise ValueError(f"device reaches {F_target} N in {t_target} s already at {I_lo} A")
    lo, hi = I_lo, I_hi
    while hi - lo > tol_A:
        mid = 0.5 * (lo + hi)
        if t_of(mid) > t_target:
            lo = mid
        else:
            hi = mid
    return hi


def release_metrics(rec: np.ndarray, t_off: float, threshold_N: float, M_f_star_of) -> dict:
    """Release and reset from a power-off record of ``GripperPlant.run`` (columns t, F, T1, ...,
    sigma (5), ..., reading (10)): release = first reading below ``threshold_N``, contact
    lost = first true F <= 0, reset = first T1 <= M_f*(sigma); times after ``t_off``."""

    def first(mask):
        i = np.flatnonzero(mask)
        return float(rec[i[0], 0] - t_off) if i.size else None

    return {
        "release_time_s": first(rec[:, 10] < threshold_N),
        "contact_lost_s": first(rec[:, 1] <= 0.0),
        "reset_time_s": first(rec[:, 2] <= M_f_star_of(rec[:, 5])),
    }


def release_time_by_threshold(rec: np.ndarray, t_off: float, thresholds) -> list[tuple[float, float | None]]:
    """(threshold N, release time s) for each threshold, from one power-off record: the
    first instant the filtered, quantised reading is below it."""
    out = []
    for th in thresholds:
        i = np.flatnonzero(rec[:, 10] < float(th))
        out.append((float(th), float(rec[i[0], 0] - t_off) if i.size else None))
    return out


def _M_f_star_array(w):
    """M_f*(sigma) over an array: M_f below sigma_f_cr, M_s + (sigma - sigma_f_cr)/C_M above."""
    return lambda sig: np.where(sig > w.sigma_f_cr, w.M_s + (sig - w.sigma_f_cr) / w.C_M, w.M_f)


def source_protocol(
    device: GripperDevice,
    I_const: float,
    K_p: float = K_P_A_PER_N,
    F_ref: float = F_TARGET_N,
    hold_s: float = HOLD_S,
    supply_period_s: float = SUPPLY_PERIOD_S,
    I_max: float = 10.0,
    t_grasp_max: float = 60.0,
    t_release_max: float = 600.0,
    record_every: int = 4,
    release_threshold_N: float = RELEASE_THRESHOLD_N,
    thresholds=None,
) -> dict:
    """The source's gripper protocol with its LabVIEW P loop (rig.md):

    1. constant current ``I_const`` until the measured force reaches ``F_ref``;
    2. ``hold_s`` of proportional force control, I = K_p (F_ref - F_measured), the
       supply updated every ``supply_period_s`` (zero-order hold between updates),
       saturated to [0, I_max] (the one deliberate clamp: the supply's range; the
       number of saturated updates is reported);
    3. power off until released and the martensitic transformation is complete.

    Metrics on the true force, except the release: the load cell's filtered, quantised
    reading below ``release_threshold_N``; ``thresholds`` adds the release time at each
    of them (same run).  The loop sees the load cell's filtered force.
    """
    if not (0.0 < I_const <= 20.0):
        raise ValueError(f"I_const: {I_const!r} A; allowed range (0, 20] A")
    if not (0.0 <= K_p <= 1000.0):
        raise ValueError(f"K_p: {K_p!r} A/N; allowed range [0, 1000] A/N")
    plant = GripperPlant(device, release_threshold_N=release_threshold_N)
    dt = plant.dt
    ticks = int(round(supply_period_s / dt))
    if ticks < 1 or abs(ticks * dt - supply_period_s) > 1e-9:
        raise ValueError(f"supply_period_s: {supply_period_s!r} s must be a multiple of dt = {dt} s")
    cell = LoadCellChannel(dt=dt)
    recs = []
    # 1. constant current; the source's program stops it on the measured force
    t_target = None
    n_max = int(t_grasp_max / dt)
    k = 0
    while k < n_max:
        plant.step(I_const)
        k += 1
        Fm = cell.update(plant.F)
        if t_target is None and plant.F >= F_ref:
            t_target = plant.t
        if k % record_every == 0:
            recs.append((plant.t, plant.F, Fm, plant.I, plant.V, plant.T1, plant.T2, plant.xi, plant.sigma))
        if Fm >= F_ref:
            break
    if t_target is None and plant.F < F_ref:
        return {"time_to_target_s": None, "reached": False, "contact_time_s": plant.t_contact}
    t_switch = plant.t
    E_grasp = plant.energy_supply
    # 2. P hold at 10 Hz
    err2 = 0.0
    n_err = 0
    saturated = 0
    peak = plant.F
    n_hold = int(round(hold_s / dt))
    I_cmd = 0.0
    for j in range(n_hold):
        if j % ticks == 0:
            I_cmd = K_p * (F_ref - cell.y)
            if I_cmd < 0.0 or I_cmd > I_max:
                saturated += 1
                I_cmd = min(max(I_cmd, 0.0), I_max)
        plant.step(I_cmd)
        Fm = cell.update(plant.F)
        err2 += (plant.F - F_ref) ** 2
        n_err += 1
        peak = max(peak, plant.F)
        if (k + j + 1) % record_every == 0:
            recs.append((plant.t, plant.F, Fm, plant.I, plant.V, plant.T1, plant.T2, plant.xi, plant.sigma))
    E_total = plant.energy_supply
    t_off = plant.t
    state_off = {
        "T1_C": plant.T1,
        "T2_C": plant.T2,
        "T_surface_C": plant.T_surface,
        "h": plant.h,
        "sigma_MPa": plant.sigma,
        "xi": plant.xi,
    }
    # 3. power off, recorded in one compiled run
    rec_rel = plant.run(np.zeros(int(t_release_max / dt)))
    rel = release_metrics(rec_rel, t_off, release_threshold_N, _M_f_star_array(plant.actuator.wire))
    peak = max(peak, float(rec_rel[:, 1].max()))
    for r in rec_rel[::record_every]:
        recs.append((r[0], r[1], r[9], 0.0, 0.0, r[2], r[3], r[4], r[5]))
    out = {
        "time_to_target_s": t_target,
        "contact_time_s": plant.t_contact,
        "switch_time_s": t_switch,
        "holding_rms_error_N": math.sqrt(err2 / max(n_err, 1)),
        "energy_J": E_total,
        "energy_grasp_J": E_grasp,
        "energy_hold_J": E_total - E_grasp,
        "release_time_s": rel["release_time_s"],
        "contact_lost_s": rel["contact_lost_s"],
        "reset_time_s": rel["reset_time_s"],
        "release_threshold_N": release_threshold_N,
        "peak_force_N": peak,
        "min_force_after_release_N": float(rec_rel[:, 1].min()),
        "at_power_off": state_off,
        "saturated_updates": saturated,
        "reached": True,
        "_records": np.array(recs),
    }
    if thresholds is not None:
        out["release_by_threshold"] = release_time_by_threshold(rec_rel, t_off, thresholds)
    return out


RECORD_COLUMNS = ("t", "F", "F_measured", "I", "V", "T1", "T2", "xi", "sigma")


class GripperSimRig:
    """The gripper plant behind ``drivers.interface.Rig`` (kind ``sim``), current drive.

    ``read`` gives the load cell's filtered force (S_FORCE), the supply's V and I, and
    the true wire strain (S_STRAIN, for the wire-track scene); ``advance`` steps the
    plant one ``dt`` with the last ``write`` held.  The loop owner calls read ->
    write -> advance once per tick (pace ``fast``: no clock involved).
    """

    kind = "sim"

    def __init__(
        self,
        plant: GripperPlant | None = None,
        T0: float | None = None,
        noise_force_N: float = 0.0,
        adc_quantum_N: float = 0.0,
        seed: int = 0,
    ):
        from drivers.interface import DRIVE_CURRENT

        if not (0.0 <= noise_force_N <= 1.0):
            raise ValueError(f"noise_force_N: {noise_force_N!r} N; allowed range [0, 1] N")
        if not (0.0 <= adc_quantum_N <= 0.1):
            raise ValueError(f"adc_quantum_N: {adc_quantum_N!r} N; allowed range [0, 0.1] N")
        self.plant = plant or GripperPlant()
        self.drive = DRIVE_CURRENT
        self.cell = LoadCellChannel(dt=self.plant.dt)
        self.T0 = T0
        # the NI-9223's 16 bits over +-10 V at 30 mV/N: one step is 0.0102 N (ADC_QUANTUM_N)
        self.noise_force_N = float(noise_force_N)
        self.adc_quantum_N = float(adc_quantum_N)
        self._rng = np.random.default_rng(seed)
        self.u = 0.0
        self.safe = True
        self.reads = 0
        self.steps = 0

    def start(self) -> None:
        self.plant.reset(self.T0)
        self.cell.reset(0.0)
        self.u = 0.0
        self.safe = False

    def read(self, out: np.ndarray) -> None:
        from drivers.interface import S_AGE, S_FORCE, S_I, S_STRAIN, S_T, S_V, S_VALID

        pl = self.plant
        out[S_T] = pl.t
        F = self.cell.y
        if self.noise_force_N > 0.0:
            F += self.noise_force_N * self._rng.standard_normal()
        if self.adc_quantum_N > 0.0:
            F = self.adc_quantum_N * round(F / self.adc_quantum_N)
        out[S_FORCE] = F
        out[S_STRAIN] = pl.eps
        out[S_V] = pl.V
        out[S_I] = pl.I
        out[S_AGE] = 0.0
        out[S_VALID] = 1.0
        self.reads += 1

    def write(self, u: float) -> None:
        u = float(u)
        if not (0.0 <= u <= 20.0):
            raise ValueError(f"u: {u!r} A; allowed range [0, 20] A")
        self.u = 0.0 if self.safe else u

    def advance(self, t: float, dt: float) -> None:
        self.plant.step(self.u)
        self.cell.update(self.plant.F)
        self.steps += 1

    def safe_state(self) -> None:
        self.u = 0.0
        self.safe = True

    def stop(self) -> None:
        self.safe_state()

    def health(self) -> dict:
        return {
            "kind": self.kind,
            "u": self.u,
            "safe": self.safe,
            "reads": self.reads,
            "steps": self.steps,
            "plant_t_s": self.plant.t,
        }

    def truth(self, out: np.ndarray) -> None:
        self.plant.truth(out)
