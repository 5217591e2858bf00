"""Actuator description as validated data (pydantic): wire, sheath, environment.

Everything a plant or the estimator needs is here; ``to_params`` packs it into
the kernels' parameter vector.  Out-of-range values raise with the field name and
the allowed range; nothing is clamped.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from .materials import MATRICES
from .physics import layout as L
from .physics.derived import fill

MatrixName = Literal["plain", "modified", "gnp0", "gnp2", "gnp3", "gnp5", "gnp10"]


class SMAParams(BaseModel):
    """NiTiCu6 wire, heat treated 460 degC / 350 s: fitted constitutive parameters."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    M_f: float = Field(32.1, ge=-50, le=150, description="degC, martensite finish")
    M_s: float = Field(47.0, ge=-50, le=150, description="degC, martensite start")
    A_s: float = Field(49.4, ge=-50, le=150, description="degC, austenite start")
    A_f: float = Field(56.6, ge=-50, le=150, description="degC, austenite finish")
    C_A: float = Field(7.4, gt=0.5, le=30, description="MPa/degC")
    C_M: float = Field(6.7, gt=0.5, le=30, description="MPa/degC")
    sigma_s_cr: float = Field(36.7, ge=0, le=500, description="MPa")
    sigma_f_cr: float = Field(136.7, ge=0, le=800, description="MPa")
    eps_L: float = Field(0.03953, ge=0, le=0.1, description="maximum recoverable strain")
    D_A: float = Field(37000.0, gt=1000, le=200000, description="MPa")
    D_M: float = Field(12500.0, gt=1000, le=200000, description="MPa")
    Theta: float = Field(1.2, ge=-10, le=10, description="MPa/degC")
    chi: float = Field(0.8, ge=0, le=1, description="two-way fraction")
    L_h: float = Field(16180.0, ge=0, le=1e5, description="J/kg (16.18 J/g)")
    rho_A: float = Field(1.0e-6, gt=1e-8, le=1e-4, description="Ohm m")
    rho_M: float = Field(0.8e-6, gt=1e-8, le=1e-4, description="Ohm m")
    nu: float = Field(0.33, ge=0, le=0.5)
    density: float = Field(6450.0, gt=1000, le=20000, description="kg/m^3")
    c: float = Field(836.8, gt=100, le=5000, description="J/(kg K)")
    k_A: float = Field(18.0, gt=0.1, le=500, description="W/(m K)")
    k_M: float = Field(8.6, gt=0.1, le=500, description="W/(m K)")

    @model_validator(mode="after")
    def _ordered(self):
        if not self.M_f < self.M_s:
            raise ValueError(f"M_f ({self.M_f}) must be below M_s ({self.M_s})")
        if not self.A_s < self.A_f:
            raise ValueError(f"A_s ({self.A_s}) must be below A_f ({self.A_f})")
        if not self.sigma_s_cr < self.sigma_f_cr:
            raise ValueError(f"sigma_s_cr ({self.sigma_s_cr}) must be below sigma_f_cr ({self.sigma_f_cr})")
        return self


class Actuator(BaseModel):
    """The sheathed wire and its surroundings; defaults are the reference actuator."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    length_mm: float = Field(100.0, ge=5, le=2000, description="mm, wire length L0")
    diameter_mm: float = Field(0.65, ge=0.05, le=3.0, description="mm, wire diameter")
    thickness_mm: float = Field(1.0, ge=0.1, le=30.0, description="mm, sheath thickness t_M (design range 1-15)")
    R_c: float = Field(1.5e-3, ge=1e-6, le=0.1, description="K m^2/W, contact resistance (design range 1e-5 to 7e-2)")
    h: float = Field(15.0, ge=1.0, le=200.0, description="W/(m^2 K), convection (5 still to 35 moving air)")
    T_amb: float = Field(25.0, ge=-20.0, le=60.0, description="degC, ambient")
    sigma: float = Field(200.0, ge=0.0, le=600.0, description="MPa, wire stress")
    matrix: MatrixName = Field("plain", description="matrix material (physics.md table)")
    k_matrix: float | None = Field(None, ge=0.05, le=5.0, description="W/(m K), overrides the material's k")
    c_matrix: float | None = Field(None, ge=100, le=5000, description="J/(kg K), overrides the material's c")
    density_matrix: float | None = Field(None, ge=100, le=5000, description="kg/m^3, overrides the material's density")
    R_leads: float = Field(0.0, ge=0.0, le=5.0, description="Ohm, series lead resistance")
    wire: SMAParams = Field(default_factory=SMAParams)
    xidot_cutoff_Hz: float = Field(5.0, gt=0.01, le=1000, description="Hz, low-pass of dxi/dt in the heat balance")
    substep_dT: float = Field(0.5, gt=0.0, le=10.0, description="degC, largest T1 change per SMA sub-step")
    substep_dsigma: float = Field(5.0, gt=0.0, le=100.0, description="MPa, largest stress change per SMA sub-step")

    @property
    def k_m(self) -> float:
        return self.k_matrix if self.k_matrix is not None else MATRICES[self.matrix].k

    @property
    def c_m(self) -> float:
        return self.c_matrix if self.c_matrix is not None else MATRICES[self.matrix].c

    @property
    def density_m(self) -> float:
        return self.density_matrix if self.density_matrix is not None else MATRICES[self.matrix].density

    @property
    def r1(self) -> float:
        return 0.5e-3 * self.diameter_mm

    def biot(self) -> float:
        """h t_M / k_m: the lumped model is valid while this is << 1."""
        return self.h * self.thickness_mm * 1e-3 / self.k_m

    def to_params(self) -> np.ndarray:
        w = self.wire
        p = np.zeros(L.N_P)
        p[L.P_M_F], p[L.P_M_S], p[L.P_A_S], p[L.P_A_F] = w.M_f, w.M_s, w.A_s, w.A_f
        p[L.P_C_A], p[L.P_C_M] = w.C_A, w.C_M
        p[L.P_SIG_S_CR], p[L.P_SIG_F_CR] = w.sigma_s_cr, w.sigma_f_cr
        p[L.P_EPS_L], p[L.P_D_A], p[L.P_D_M], p[L.P_THETA] = w.eps_L, w.D_A, w.D_M, w.Theta
        p[L.P_CHI], p[L.P_L_H] = w.chi, w.L_h
        p[L.P_RHO_A], p[L.P_RHO_M], p[L.P_NU] = w.rho_A, w.rho_M, w.nu
        p[L.P_DENS_W], p[L.P_C_W], p[L.P_K_A], p[L.P_K_M] = w.density, w.c, w.k_A, w.k_M
        p[L.P_R1] = self.r1
        p[L.P_L0] = self.length_mm * 1e-3
        p[L.P_K_MAT], p[L.P_C_MAT], p[L.P_DENS_MAT] = self.k_m, self.c_m, self.density_m
        p[L.P_T_M] = self.thickness_mm * 1e-3
        p[L.P_R_C] = self.R_c
        p[L.P_T_AMB] = self.T_amb
        p[L.P_XIDOT_FC] = self.xidot_cutoff_Hz
        p[L.P_SUB_DT] = self.substep_dT
        p[L.P_SUB_DSIG] = self.substep_dsigma
        p[L.P_R_LEADS] = self.R_leads
        return fill(p)

    # Derived values at the actuator's stress (physics.md §6 "worth testing").
    @property
    def A_f_star(self) -> float:
        return self.wire.A_f + self.sigma / self.wire.C_A

    @property
    def M_s_star(self) -> float:
        w = self.wire
        return w.M_s + (self.sigma - w.sigma_s_cr) / w.C_M if self.sigma > w.sigma_s_cr else w.M_s

    @property
    def M_f_star(self) -> float:
        w = self.wire
        return w.M_s + (self.sigma - w.sigma_f_cr) / w.C_M if self.sigma > w.sigma_f_cr else w.M_f

    @property
    def wire_mass_kg(self) -> float:
        return self.wire.density * math.pi * self.r1**2 * self.length_mm * 1e-3
