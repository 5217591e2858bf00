"""The estimator's one schema: the ``[estimator]`` section of the configuration and the
settings the filter is built from (``orca_ctrl.estimator.EKFSettings`` is this class).

Every default is stated here once.  A few fields are the service's to set, not the file's
(:data:`WIRED`): the filter follows the rest of the configuration there -- the sim plant's
step, the reading check's range and current floor, the controller's drive.  Left unset (a
filter built without a configuration) they take the value the filter's module names.

Pydantic only (no kernels), so the configuration stays light to import.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import ConfigDict, Field, field_validator, model_validator

from orca_ctrl.validation import Section

N_STATE = 8  # the filter's state: T1, T2, xi_S, xi_T, eps, R_el, sigma, h
MAX_MEASUREMENT_PARAMS = 16  # the kernel's measurement-parameter slots (orca_ctrl.ekf.N_MP)
MAX_RADIAL_CELLS = 7  # the radial model's cells the kernel holds (orca_ctrl.ekf.N_CELLS_MAX)

# field -> where the service takes it from; the file may not set these
WIRED = {
    "drive": "controller.drive",
    "model_step_s": "the sim plant's step (plant.dt_s) on the sim and hil rigs",
    "y_min": "safety.strain_min or safety.force_min_N, the reading check's range",
    "y_max": "safety.strain_max or safety.force_max_N, the reading check's range",
    "I_min_A": "safety.current_min_A",
}


class EstimatorSettings(Section):
    """Estimator settings (units in the descriptions; every range enforced)."""

    model_config = ConfigDict(frozen=True)

    kind: Literal["ekf", "passthrough"] = Field(
        "ekf", description="estimator kind (falls back to passthrough if absent)"
    )
    measurement: Literal["strain", "resistance", "force"] = Field(
        "strain",
        description="what the filter reads: strain (S_STRAIN, a strain sensor: sim rig, HIL twin), "
        "resistance (self-sensing y = V/I from S_V/S_I), force (S_FORCE, the load cell of the hardware rig; "
        "through the filter's force hook, ekf.force_model). The safety reading-validity check follows the same "
        "choice",
    )
    Q_diag: tuple[float, ...] | None = Field(
        None,
        min_length=N_STATE,
        max_length=N_STATE,
        description="process noise covariance diagonal, state units² per 5 ms (the filter scales it with the "
        "loop period) (T1,T2,xi_S,xi_T,eps,R_el,sigma,h), over a step in which the fractions are still (and "
        "every step if Q_diag_transforming is unset); unset: the estimator's tuned default for its "
        "measurement kind and thermal model (orca_ctrl.estimator.DEFAULT_Q, RADIAL_Q)",
    )
    Q_diag_transforming: tuple[float, ...] | None = Field(
        None,
        min_length=N_STATE,
        max_length=N_STATE,
        description="process noise covariance diagonal over a step in which the fractions move (a transformation "
        "advances), state units² per 5 ms, as Q_diag; unset: Q_diag if that is set, else the tuned default "
        "(orca_ctrl.estimator.DEFAULT_Q_TRANSFORMING, RADIAL_Q)",
    )
    Q_misfit_diag: tuple[float, ...] | None = Field(
        None,
        min_length=N_STATE,
        max_length=N_STATE,
        description="process noise covariance diagonal, state units² per 5 ms, that a step's noise moves to "
        "where the readings' running mean misfit |nu/sqrt(S)| passes Q_misfit_mean (a wire off the model's "
        "nominal keeps its innovations on one side); unset: the measurement kind's default "
        "(orca_ctrl.estimator.DEFAULT_Q_MISFIT), or where that is none the kind's one tuned Q (DEFAULT_Q)",
    )
    Q_misfit_mean: tuple[float, float] | None = Field(
        None,
        description="[from, full]: the size of the mean normalised innovation (bias_tau_s's running mean) at "
        "which a step's noise starts to move towards Q_misfit_diag and at which it is Q_misfit_diag, 0 <= from "
        "< full <= 5, dimensionless; [0, 0]: off; unset: off where Q_diag or Q_diag_transforming is set (a Q "
        "given is the Q of every step), else the measurement kind's default (orca_ctrl.estimator.DEFAULT_Q_MISFIT_MEAN)",
    )
    Q_misfit_release_s: float | None = Field(
        None,
        ge=0.0,
        le=1e6,
        description="s: once the mean misfit has moved a step's noise towards Q_misfit_diag, the weight is held "
        "and falls back by its whole over this time (0: it follows the mean); unset: the measurement kind's "
        "default (orca_ctrl.estimator.DEFAULT_Q_MISFIT_RELEASE_S)",
    )
    P0_diag: tuple[float, ...] | None = Field(
        None,
        min_length=N_STATE,
        max_length=N_STATE,
        description="initial covariance diagonal, state units²; unset: orca_ctrl.estimator.DEFAULT_P0",
    )
    P_floor_diag: tuple[float, ...] | None = Field(
        None,
        min_length=N_STATE,
        max_length=N_STATE,
        description="variance floor per state, state units² (0: none): a reading lowers a state's variance "
        "no further, its gain cut to what keeps the floor (partial update; at the floor the state is "
        "held, a consider state); unset: the measurement kind's default (orca_ctrl.estimator.DEFAULT_P_FLOOR)",
    )
    P_lift_diag: tuple[float, ...] | None = Field(
        None,
        min_length=N_STATE,
        max_length=N_STATE,
        description="variance per state, state units² (0: none), that a reading's update is lifted back to "
        "where it took the variance below: the state keeps its full gain (process noise added on demand, it "
        "keeps learning); unset: the measurement kind's default (orca_ctrl.estimator.DEFAULT_P_LIFT)",
    )
    learn_wire_sd: dict[Literal["C_A", "resistivities"], float] | None = Field(
        None,
        description="the wire's parameters the filter learns as states of its own (factors on the nominal "
        "values, constants of the rig: no process noise), each with its initial standard deviation in (0, "
        "0.5], plain fraction of the nominal: C_A, resistivities (both, one factor); unset: the nominal "
        "wire's parameters are the model's constants (the default)",
    )
    learn_wire_floor_sd: dict[Literal["C_A", "resistivities"], float] = Field(
        {},
        description="a learnt wire factor's standard deviation floor, as P_floor_diag: a reading lowers its "
        "variance no further (held there), plain fraction in [0, 0.5]; only for a parameter learn_wire_sd learns",
    )
    learn_wire_lift_sd: dict[Literal["C_A", "resistivities"], float] = Field(
        {},
        description="a learnt wire factor's standard deviation a reading's update is lifted back to, as "
        "P_lift_diag (it keeps learning), plain fraction in [0, 0.5]; only for a parameter learn_wire_sd learns",
    )
    R: float | None = Field(
        None,
        gt=0.0,
        le=1e6,
        description="measurement noise variance in the measurement's units squared "
        "(strain: plain fraction², resistance: Ohm² floor added to the propagated readback noise, force: N²); "
        "unset: the kind's default (orca_ctrl.estimator.DEFAULT_R)",
    )
    sigma0_MPa: float = Field(200.0, ge=0.0, le=600.0, description="initial estimate of sigma, MPa")
    h0: float = Field(15.0, gt=0.0, le=1000.0, description="initial estimate of h, W/(m²·K)")
    T0_C: float = Field(25.0, ge=-40.0, le=150.0, description="initial estimate of T1 and T2, °C")
    eps0: float = Field(
        0.0555,
        ge=0.0,
        le=0.1,
        description="initial strain of the pass-through estimator (kind = 'passthrough'), plain "
        "fraction. The EKF does not take it: its initial strain follows from T0_C and "
        "sigma0_MPa through the constitutive law (a strain consistent with its own "
        "sigma0 is what lets the first readings correct sigma)",
    )
    xi_S0: float = Field(1.0, ge=0.0, le=1.0, description="initial detwinned martensite fraction, plain fraction")
    xi_T0: float = Field(0.0, ge=0.0, le=1.0, description="initial twinned martensite fraction, plain fraction")
    innovation_gate: float = Field(
        25.0,
        gt=0.0,
        le=1e300,
        description="normalised innovation squared gate (chi-square, 1 dof; 25 = 5 sigma), dimensionless",
    )
    gate_consecutive: int = Field(
        10, ge=0, le=100000, description="after this many consecutive gated readings the next one is taken, count"
    )
    y_min: float | None = Field(
        None, description="lowest plausible reading; set by the service; unset: the kind's default range"
    )
    y_max: float | None = Field(
        None, description="highest plausible reading; set by the service; unset: the kind's default range"
    )
    I_min_A: float | None = Field(
        None,
        ge=0.0,
        le=20.0,
        description="resistance: minimum current for a reading, A; set by the service; unset: the "
        "safety check's default current_min_A",
    )
    sigma_V: float = Field(1e-3, ge=0.0, le=1.0, description="resistance: readback noise std of V, V")
    sigma_I: float = Field(1e-3, ge=0.0, le=1.0, description="resistance: readback noise std of I, A")
    h_min: float = Field(0.1, gt=0.0, le=100.0, description="lower bound of h, W/(m²·K)")
    nis_tau_s: float = Field(5.0, ge=0.0, le=3600.0, description="time constant of the NIS average, s")
    nis_diverge: float = Field(
        15.0,
        gt=0.0,
        le=1e9,
        description="average NIS (each clipped at the gate) above this flags divergence (healthy: about 1), "
        "dimensionless",
    )
    bias_tau_s: float = Field(
        5.0, ge=0.0, le=3600.0, description="time constant of the mean normalised innovation, s (0: none)"
    )
    bias_diverge: float | None = Field(
        None,
        ge=0.0,
        le=5.0,
        description="the mean normalised innovation nu/sqrt(S) beyond this on the side bias_side names "
        "flags divergence: a one-sided misfit the NIS average does not see (a consistent filter's mean "
        "holds near 0; a load change the held sigma cannot follow biases it); 0: not checked; unset: the "
        "measurement kind's default (orca_ctrl.estimator.DEFAULT_BIAS_DIVERGE), dimensionless",
    )
    bias_side: Literal["both", "positive", "negative"] | None = Field(
        None,
        description="which sign of the mean normalised innovation bias_diverge bounds: both (its size), "
        "positive (readings above the prediction: on strain, a load rise the held sigma does not follow "
        "puts the true wire above the estimate) or negative; unset: the measurement kind's default "
        "(orca_ctrl.estimator.DEFAULT_BIAS_SIDE)",
    )
    eps_rule: Literal["law", "state", "anchor"] = Field(
        "law",
        description="the filter's strain: law = the constitutive law's strain at the estimated "
        "(T1, sigma, xi) from the zone memory, as the plant's is (the reading then corrects those); "
        "state = a state of its own corrected by the reading; anchor = state, with the zone "
        "memory's strain re-anchored on it every step",
    )
    jacobian: Literal["forward", "central"] = Field("forward", description="finite-difference scheme")
    jacobian_every: int = Field(
        1,
        ge=1,
        le=1000,
        description="recompute the Jacobian every this many ticks and at "
        "every change of the model zone (1: every tick), ticks",
    )
    predict: Literal["ekf", "ukf"] = Field(
        "ekf",
        description="ekf: linearised covariance prediction F P F' + Q; ukf: unscented (2n + 1 sigma points through f)",
    )
    ukf_alpha: float = Field(
        1.0,
        gt=0.0,
        le=1.0,
        description="ukf: spread of the sigma points (alpha, at +-alpha sqrt(n) standard deviations)",
    )
    fd_spread_T1: float | None = Field(
        None,
        ge=0.0,
        le=3.0,
        description="T1's finite-difference step as this many of its standard deviations (at least "
        "its fd_steps entry), taken the way T1 moves over the step, so that the Jacobian sees a "
        "transformation's start or end that lies within T1's uncertainty (0: the fixed step); unset: "
        "the measurement kind's default (orca_ctrl.estimator.DEFAULT_FD_SPREAD), sd",
    )
    fd_steps: tuple[float, ...] | None = Field(
        None,
        min_length=N_STATE,
        max_length=N_STATE,
        description="finite-difference steps, state units (0: column known zero); unset: "
        "orca_ctrl.estimator.DEFAULT_FD",
    )
    measurement_params: tuple[float, ...] = Field(
        (),
        max_length=MAX_MEASUREMENT_PARAMS,
        description="force hook parameters (ekf.force_model); resistance: [R_leads] (default: the actuator's)",
    )
    model_step_s: float | None = Field(
        None,
        ge=1e-5,
        le=0.1,
        description="s, the longest step of the process model: a period is predicted in the nearest whole "
        "number of such steps (at least one), as the plant steps its 5 ms through a slower loop's period; "
        "set by the service; unset: the sim plant's default step",
    )
    thermal_model: Literal["lumped", "radial"] | None = Field(
        None,
        description="the process model's heat transfer: lumped = the two nodes of physics.md §4 (the sim "
        "plant's default model); radial = finite volumes (physics.md §5) of radial_wire_cells + "
        "radial_sheath_cells cells, their shape carried, their means the estimated T1, T2; unset: the "
        "rig's (orca_ctrl.estimator.DEFAULT_THERMAL_MODEL: lumped on the sim and hil rigs, the sim "
        "plant's twin; radial on the hardware rig, a real sheath)",
    )
    radial_wire_cells: int = Field(1, ge=1, le=MAX_RADIAL_CELLS - 1, description="radial model: cells in the wire")
    radial_sheath_cells: int = Field(
        6, ge=1, le=MAX_RADIAL_CELLS - 1, description="radial model: cells in the sheath (uniform in r)"
    )
    zone_mode: Literal["model", "selector"] = Field(
        "model",
        description="who decides the filter model's SMA zone: model = its own predicted state by the "
        "plant's rule (f is the plant's step); selector = the source's selector (50 Hz low-pass, 0.1 s hold)",
    )
    controller_zone: Literal["model", "selector"] = Field(
        "model",
        description="the zone handed to the controller: model = the zone f used; selector = the "
        "filtered, held selector on the estimate",
    )
    selector_fc_Hz: float = Field(50.0, ge=0.1, le=1e4, description="zone selector low-pass cut-off, Hz")
    selector_hold_s: float = Field(0.1, ge=0.0, le=10.0, description="minimum hold of a new zone, s")
    selector_deadband_T: float = Field(0.5, ge=0.0, le=1e4, description="deadband of dT1/dt, °C/s")
    selector_deadband_sigma: float = Field(5.0, ge=0.0, le=1e5, description="deadband of dsigma/dt, MPa/s")
    drive: Literal["voltage", "current"] | None = Field(
        None, description="unit of the input u; set by the service; unset: the controller's default drive"
    )

    @field_validator(
        "Q_diag",
        "Q_diag_transforming",
        "Q_misfit_diag",
        "Q_misfit_mean",
        "P0_diag",
        "P_floor_diag",
        "P_lift_diag",
        "fd_steps",
        "measurement_params",
        mode="before",
    )
    @classmethod
    def _sequence(cls, v):
        # a TOML or JSON array arrives as a list; the items stay strictly numbers
        return tuple(v) if isinstance(v, list) else v

    @model_validator(mode="after")
    def _check(self):
        if self.bias_diverge is not None and self.bias_diverge > 0.0 and not self.bias_tau_s > 0.0:
            # the mean is not kept without a time constant: the check would never trip
            raise ValueError(
                f"bias_diverge = {self.bias_diverge!r} needs bias_tau_s > 0 (got {self.bias_tau_s!r}): "
                "allowed range of bias_tau_s (0, 3600] s with the check on"
            )
        if self.Q_misfit_mean is not None:
            lo, hi = self.Q_misfit_mean
            off = lo == 0.0 and hi == 0.0
            if not off and not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi <= 5.0):
                raise ValueError(f"Q_misfit_mean = [{lo!r}, {hi!r}]: allowed 0 <= from < full <= 5 (or [0, 0]: off)")
            if not off and not self.bias_tau_s > 0.0:
                raise ValueError(
                    f"Q_misfit_mean = [{lo!r}, {hi!r}] needs bias_tau_s > 0 (got {self.bias_tau_s!r}): "
                    "allowed range of bias_tau_s (0, 3600] s with the misfit's noise on"
                )
        for name in (
            "Q_diag",
            "Q_diag_transforming",
            "Q_misfit_diag",
            "P0_diag",
            "P_floor_diag",
            "P_lift_diag",
            "fd_steps",
        ):
            for i, v in enumerate(getattr(self, name) or ()):
                if not (math.isfinite(v) and 0.0 <= v < 1e9):
                    raise ValueError(f"{name}[{i}] ({_state_name(i)}) = {v!r}: allowed range [0, 1e9)")
        for name, v in (self.learn_wire_sd or {}).items():
            if not (math.isfinite(v) and 0.0 < v <= 0.5):
                raise ValueError(f"learn_wire_sd.{name} = {v!r}: allowed range (0, 0.5]")
        for field in ("learn_wire_floor_sd", "learn_wire_lift_sd"):
            for name, v in getattr(self, field).items():
                if not (math.isfinite(v) and 0.0 <= v <= 0.5):
                    raise ValueError(f"{field}.{name} = {v!r}: allowed range [0, 0.5]")
                if name not in (self.learn_wire_sd or {}):
                    raise ValueError(f"{field}.{name}: {name} is not learnt (learn_wire_sd has no {name})")
        for i, v in enumerate(self.P0_diag or ()):
            if v <= 0.0:
                raise ValueError(f"P0_diag[{i}] ({_state_name(i)}) = {v!r}: must be > 0")
        if self.radial_wire_cells + self.radial_sheath_cells > MAX_RADIAL_CELLS:
            raise ValueError(
                f"radial_wire_cells + radial_sheath_cells = {self.radial_wire_cells + self.radial_sheath_cells}: "
                f"allowed range [2, {MAX_RADIAL_CELLS}]"
            )
        if self.xi_S0 + self.xi_T0 > 1.0:
            raise ValueError(f"xi_S0 + xi_T0 = {self.xi_S0 + self.xi_T0}: allowed range [0, 1]")
        if self.y_min is not None and self.y_max is not None and not self.y_min < self.y_max:
            raise ValueError(f"y_min ({self.y_min}) must be below y_max ({self.y_max})")
        return self


def _state_name(i: int) -> str:
    from orca_ctrl.interfaces import STATE_NAMES  # only for a message (it imports numpy)

    return STATE_NAMES[i]
