"""The estimator the loop calls: a thin Python wrapper over the EKF kernels.

``EKFEstimator`` implements ``orca_ctrl.interfaces.Estimator``: it takes validated
settings (``EKFSettings``, the ``[estimator]`` section's schema in
``orca_ctrl.estimator_settings``), allocates every array once, and each ``update`` is one
call of the compiled ``ekf_update`` (zone selection + predict + gated Joseph update +
bounds + health).  ``make_estimator(cfg)`` accepts the service configuration
(``orca_ctrl.config.OrcaConfig``), a plain dict, or ``EKFSettings``.

Initial state: T1 = T2 = T0, fractions (xi_S0, xi_T0) (cold loaded wire: fully
detwinned martensite), strain from the total constitutive law at sigma0 via
``sim_plant.physics.sma.sma_init`` -- not a configured strain: a strain consistent
with the filter's own sigma0 is what lets the first strain readings correct sigma.
"""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from orca_ctrl import ekf as E
from orca_ctrl import zone_selector as Z
from orca_ctrl.config import SafetyConfig
from orca_ctrl.controller_settings import ControllerSettings
from orca_ctrl.estimator_settings import MAX_MEASUREMENT_PARAMS, MAX_RADIAL_CELLS, EstimatorSettings
from orca_ctrl.interfaces import (
    N_X,
    X_EPS,
    X_H,
    X_R_EL,
    X_SIGMA,
    X_T1,
    X_T2,
    X_XI_S,
    X_XI_T,
)
from orca_ctrl.validation import ConfigError, validated
from sim_plant.actuator import Actuator
from sim_plant.physics import layout as L
from sim_plant.physics.sma import resistance, sma_init
from sim_plant.physics.thermal import radial_mesh
from sim_plant.plant import WirePlant

# Per-step (5 ms) process noise, state units^2, chosen by the Q study over a set of scenes
# (docs/control.md §6.4: the drift of the hour over three seeds and of the day with both
# controllers, the radial truth's hold error, the convergence from a wrong start on two
# protocols, the source's estimator test, the NEES of three scenes).
Q_STRAIN_UNSHAPED = (1e-3, 1e-4, 1e-9, 1e-9, 1e-10, 1e-12, 0.0, 0.0)  # the one Q
# The noise over a step in which the predicted fractions move (ekf.q_row; Q_diag_transforming).
# Inside a transformation the strain sees T1 through the fractions, so noise there is followed
# into T1 and, at the transformation's stop, kept by the one-way acceptance (the ratchet); where
# the fractions are still the strain does not see T1 and the noise is what T1's variance carries.
# On strain a tenth of T1's noise and 3 % of T2's where they move, T2's 30 % where they are still:
# the default scene inside its NEES band on two sets of 10 seeds (docs/control.md §6.4 "Off the
# nominal wire").  Alone, that Q trips the health flag on a wire 10 % off its nominal C_A or
# resistivity, where one Q runs through: it trusts the transformation's model, and C_A and the
# resistivities are that model.  The misfit's noise below gives such a wire the one Q back.
Q_STRAIN_STILL = (Q_STRAIN_UNSHAPED[0], Q_STRAIN_UNSHAPED[1] * 0.3) + Q_STRAIN_UNSHAPED[2:]
Q_STRAIN_TRANSFORMING = (Q_STRAIN_UNSHAPED[0] * 0.1, Q_STRAIN_UNSHAPED[1] * 0.03) + Q_STRAIN_UNSHAPED[2:]
DEFAULT_Q = {
    # strain is measured and is the law's strain at (T1, sigma, xi): the fractions follow from
    # the zone formulas and need almost no process noise.  sigma and h are constants of the rig,
    # learnt from their initial uncertainty (P0) as unknown constants are: any random walk given
    # them lets the weakly observed T1-sigma direction drift (linearly in time, faster with more)
    "strain": Q_STRAIN_STILL,
    # V/I sees the fractions through the resistivity: they must be free to follow it
    "resistance": (1e-3, 1e-4, 1e-7, 1e-7, 1e-10, 1e-12, 2e-4, 2e-5),
    "force": (1e-3, 1e-4, 1e-9, 1e-9, 1e-10, 1e-12, 2e-4, 2e-5),
}
DEFAULT_Q_TRANSFORMING = {**DEFAULT_Q, "strain": Q_STRAIN_TRANSFORMING}
# The noise a step moves to where the readings keep falling on one side of the prediction
# (ekf.misfit_weight, misfit_row; Q_misfit_diag, Q_misfit_mean, Q_misfit_release_s).  On strain the
# one Q, from a running mean misfit of 0.1 (twice the largest the default scene's hour reaches on
# its twin, 0.05) to 0.2 (the one Q's own largest over the thirteen off-nominal wires), held and
# released over 600 s (a wire off its nominal stays off; without the hold the weight fell with the
# mean between two transformations and the next one tripped the flag: docs/control.md §6.4 "The
# misfit's noise").  None for the other readings (their one Q is their Q).
DEFAULT_Q_MISFIT: dict[str, tuple[float, ...] | None] = {"strain": Q_STRAIN_UNSHAPED, "resistance": None, "force": None}
DEFAULT_Q_MISFIT_MEAN = {"strain": (0.1, 0.2), "resistance": (0.0, 0.0), "force": (0.0, 0.0)}
DEFAULT_Q_MISFIT_RELEASE_S = {"strain": 600.0, "resistance": 0.0, "force": 0.0}
# The filter on the radial model keeps one Q on strain whatever the lumped filter's shaping: with
# the shaped candidate on its own three scenes (the radial truth) the weak-convection one went over
# its band (8.7) and the default one from 2.5 to 6.5 (docs/control.md §6.4).
RADIAL_Q = {"strain": Q_STRAIN_UNSHAPED}
# The variance below which a reading no longer lowers a state's (ekf.joseph_update; 0: none).
# sigma's error does not shrink as 1/t with the filter's information: the transformations'
# kinks, linearised, leave an offset of a few tenths of an MPa, so without a floor its variance
# falls far below its error (NEES in the thousands).  Held at sd 0.25 MPa it is consistent
# (docs/control.md §6.4).  h keeps an offset of its own where the convection is weak (-0.3
# W/(m^2 K) at h 5, every seed): without a floor or a lift its e²/P grows linearly, 2 in the
# first ten minutes to 25 in the last of an hour; h is lifted (DEFAULT_P_LIFT), not floored.
#
# CONSIDER, a floor above any variance a fraction in [0, 1] can have (1/4), makes a state a consider
# state: no reading moves it, its uncertainty still enters every gain.  An option for xi_T on strain
# (P_floor_diag[3]), measured and not the default (docs/control.md §1 "xi_T as a consider state").
# Inside a stress-induced transformation the zone formulas set xi_T from the zone memory alone, so
# a correction of it is undone at the next step or, where the one-way acceptance holds the
# fractions, kept: a ratchet, behind 3-10 degC T1 transients over the hour of weak convection, which
# the option removes.  It loses where the readings must correct the fractions: from a wrong sigma
# (the memory f transforms from is wrong, and xi_T with it: later convergence on the source's
# protocol), and where the truth's xi_S ratchets on a temperature dip the linearisation misses
# (the filter's stochastic twin), a misfit the default parks in xi_T and the option in T1.
CONSIDER = 1.0
DEFAULT_P_FLOOR = {
    "strain": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0625, 0.0),
    "resistance": (0.0,) * N_X,
    "force": (0.0,) * N_X,
}
# The variance a reading's full update is lifted back to (ekf.joseph_update; 0: none): the state
# keeps its whole gain, and process noise is added where the update took its variance below the
# lift.  h on strain, at the variance its floor had (sd 0.32 W/(m^2 K)): from a wrong start h's
# variance reaches that value before its error does, and a floor then gives h the gain 0 and holds
# the error (0.76 W/(m^2 K) on the source's protocol from sigma0 180 / h0 5); lifted, h keeps
# learning (0.24) and the hour of weak convection stays consistent (docs/control.md §6.4 "h lifted").
DEFAULT_P_LIFT = {
    "strain": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1),
    "resistance": (0.0,) * N_X,
    "force": (0.0,) * N_X,
}
# T1's Jacobian step in standard deviations of T1 (ekf.fd_columns), the way T1 moves: a kink
# (a transformation's start or end) within T1's uncertainty is then in the linearisation, where
# the fixed 1e-3 degC step saw it only on the tick that crossed it.  Chosen on the consistency
# scenes (docs/control.md §6.4: 1.0-1.5 measured); self-sensing keeps the fixed step (its sigma
# error doubled with 1.25 on the default scene), the force reading was not re-chosen.
DEFAULT_FD_SPREAD = {"strain": 1.25, "resistance": 0.0, "force": 0.0}
# The filter as it was before T1's step spanned the kinks (the studies' comparison row): the same
# Q, no floor nor lift, a fixed T1 step, no bound on the innovations' mean.
PREVIOUS_STRAIN_FILTER = {
    "Q_diag": Q_STRAIN_UNSHAPED,
    "P_floor_diag": (0.0,) * N_X,
    "P_lift_diag": (0.0,) * N_X,
    "fd_spread_T1": 0.0,
    "bias_diverge": 0.0,
}
# The floor option of that filter (sigma sd 0.25 MPa, h sd 0.71): inside or near the band on two
# scenes of three, at the cost of the temperature estimate's transients (docs/control.md §6.4).
CONSISTENT_P_FLOOR = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0625, 0.5)

# The health flag's bound on the running mean of nu / sqrt(S) (ekf._bias_average; 0: not checked)
# and the sign it bounds.  On strain, +0.4 above 0 (docs/control.md §1 "Innovation bias"): a load
# raised mid-run, which the held sigma cannot follow, puts the readings above the prediction and the
# true wire above the estimate (T1 7.5 degC at +15 %, 10 at +30 %), and moves the 5-s mean past
# +0.4 within half a second at any size of rise from +15 %; every run measured that it must not
# flag stays at or below +0.26 on that side (the filter's own stochastic twin, with one Q; with the
# default's misfit noise +0.22, the off-nominal wires).  A bound on the
# size would not separate them: the radial filter's day reaches -1.00 in a ratchet transient, its
# estimate above the truth (the safe side).  On self-sensing, -0.45 below 0: a wire whose
# resistivities are 10 % below the filter's reads below the prediction, and with no check the
# true wire ran 250 degC above its estimate (the readings' calibration is the sensor's); the mean
# passes -0.45 at 0.53 s, the true wire then 8 degC above.  Every self-sensing run measured that
# it must not flag stays above -0.41 (C_A 10 % high, the estimate above the truth), the controller
# tables unchanged with it (docs/control.md §6.7 "Self-sensing").  The force reading: not
# measured, off.
DEFAULT_BIAS_DIVERGE = {"strain": 0.4, "resistance": 0.45, "force": 0.0}
DEFAULT_BIAS_SIDE = {"strain": "positive", "resistance": "negative", "force": "both"}
DEFAULT_P0 = (1.0, 1.0, 1e-8, 1e-8, 1e-8, 1e-8, 400.0, 100.0)
# Jacobian steps (state units); R_el's column is known to be zero (f recomputes R).
DEFAULT_FD = (1e-3, 1e-3, 1e-5, 1e-5, 1e-6, 0.0, 1e-2, 1e-3)
# the Jacobian step of a learnt wire factor (plain fraction of the nominal)
_WIRE_FD = 1e-4
# the wire's parameters the filter may learn (learn_wire_sd's keys) -> the parameter each factor
# scales (ekf.W_WIRE; P_RHO_A stands for both resistivities)
WIRE_PARAMS = {"C_A": L.P_C_A, "resistivities": L.P_RHO_A}
DEFAULT_RANGES = {"strain": (-0.01, 0.09), "resistance": (0.01, 100.0), "force": (-100.0, 100.0)}
DEFAULT_R = {"strain": 2.5e-9, "resistance": 1e-10, "force": 1e-4}


# The filter's settings are the [estimator] section's schema: one class, every default once.
EKFSettings = EstimatorSettings
if E.N_MP != MAX_MEASUREMENT_PARAMS:  # the schema's bound on measurement_params is the kernel's
    raise ImportError(f"orca_ctrl.ekf.N_MP = {E.N_MP} != estimator_settings.MAX_MEASUREMENT_PARAMS")
if E.N_CELLS_MAX != MAX_RADIAL_CELLS:
    raise ImportError(f"orca_ctrl.ekf.N_CELLS_MAX = {E.N_CELLS_MAX} != estimator_settings.MAX_RADIAL_CELLS")

# what the filter takes for a field the service sets (estimator_settings.WIRED) where it is
# unset, a filter built without a configuration: the owner's own default, stated there once
_PLANT_STEP_S = inspect.signature(WirePlant).parameters["dt"].default  # the sim plant's step
_CURRENT_MIN_A = SafetyConfig.model_fields["current_min_A"].default  # the safety check's floor
_DRIVE = ControllerSettings.model_fields["drive"].default


# The filter's heat transfer where the settings leave it unset, per rig kind: the sim plant's default
# model on the simulated rigs (the filter is its twin there); on the hardware rig the radial model,
# whose truth a wire in a real sheath is (docs/control.md §6.4: each filter is consistent on its own
# kind of truth and over-confident on the other's).  A filter built without a configuration: lumped.
DEFAULT_THERMAL_MODEL = {"sim": "lumped", "hil": "lumped", "hardware": "radial", None: "lumped"}


# The filter on the radial model (its default mesh, 1 + 6 cells) as settings overrides: the studies'
# named point beside the default
RADIAL_FILTER = {"thermal_model": "radial"}


def thermal_model(st: EKFSettings) -> str:
    """The filter's heat transfer: the settings' or, unset, lumped (the rig's default is set by
    ``make_estimator`` from the configuration)."""
    return st.thermal_model or DEFAULT_THERMAL_MODEL[None]


def p_floor(st: EKFSettings) -> tuple[float, ...]:
    """The variance floor per state: the settings' or the measurement kind's default."""
    return st.P_floor_diag if st.P_floor_diag is not None else DEFAULT_P_FLOOR[st.measurement]


def p_lift(st: EKFSettings) -> tuple[float, ...]:
    """The variance a reading's full update is lifted back to, per state: the settings' or the
    measurement kind's default."""
    return st.P_lift_diag if st.P_lift_diag is not None else DEFAULT_P_LIFT[st.measurement]


def fd_spread(st: EKFSettings) -> float:
    """T1's Jacobian step in its standard deviations: the settings' or the kind's default."""
    return st.fd_spread_T1 if st.fd_spread_T1 is not None else DEFAULT_FD_SPREAD[st.measurement]


def bias_diverge(st: EKFSettings) -> float:
    """The health flag's bound on the mean normalised innovation: the settings' or the kind's."""
    return st.bias_diverge if st.bias_diverge is not None else DEFAULT_BIAS_DIVERGE[st.measurement]


def bias_side(st: EKFSettings) -> str:
    """The sign of the mean normalised innovation the bound applies to: the settings' or the kind's."""
    return st.bias_side if st.bias_side is not None else DEFAULT_BIAS_SIDE[st.measurement]


def _tuned_q(st: EKFSettings, lumped: dict) -> tuple[float, ...]:
    """The tuned default of the measurement kind: the radial filter's one Q where it has its own,
    else the lumped filter's from ``lumped`` (DEFAULT_Q or DEFAULT_Q_TRANSFORMING)."""
    if thermal_model(st) == "radial" and st.measurement in RADIAL_Q:
        return RADIAL_Q[st.measurement]
    return lumped[st.measurement]


def q_diag(st: EKFSettings) -> tuple[float, ...]:
    """The process noise diagonal while the fractions are still: the settings' or the tuned
    default of the measurement kind and thermal model."""
    return st.Q_diag if st.Q_diag is not None else _tuned_q(st, DEFAULT_Q)


def q_diag_transforming(st: EKFSettings) -> tuple[float, ...]:
    """The process noise over a step in which the fractions move: the settings', else the
    settings' Q_diag (a Q given alone is the Q of every step), else the tuned default."""
    if st.Q_diag_transforming is not None:
        return st.Q_diag_transforming
    return st.Q_diag if st.Q_diag is not None else _tuned_q(st, DEFAULT_Q_TRANSFORMING)


def q_misfit(st: EKFSettings) -> tuple[float, ...]:
    """The noise a step moves to where the readings' mean misfit passes Q_misfit_mean: the settings',
    else the kind's default, else the kind's one tuned Q."""
    if st.Q_misfit_diag is not None:
        return st.Q_misfit_diag
    default = DEFAULT_Q_MISFIT[st.measurement]
    return default if default is not None else _tuned_q(st, DEFAULT_Q)


def q_misfit_mean(st: EKFSettings) -> tuple[float, float]:
    """(from, full) of the mean misfit's blend ((0, 0): off): the settings', else off where the
    settings give a Q of their own (a Q given is the Q of every step, as for Q_diag_transforming),
    else the kind's default."""
    if st.Q_misfit_mean is not None:
        return st.Q_misfit_mean
    if st.Q_diag is not None or st.Q_diag_transforming is not None:
        return (0.0, 0.0)
    if thermal_model(st) == "radial" and st.measurement in RADIAL_Q:
        return (0.0, 0.0)  # the radial filter's one Q is its Q
    return DEFAULT_Q_MISFIT_MEAN[st.measurement]


def q_misfit_release_s(st: EKFSettings) -> float:
    """s over which the misfit's held weight falls back by its whole: the settings' or the kind's."""
    return st.Q_misfit_release_s if st.Q_misfit_release_s is not None else DEFAULT_Q_MISFIT_RELEASE_S[st.measurement]


def reading_range(st: EKFSettings) -> tuple[float, float]:
    """(lowest, highest) plausible reading: the settings' or the measurement kind's default."""
    lo, hi = DEFAULT_RANGES[st.measurement]
    return (lo if st.y_min is None else st.y_min, hi if st.y_max is None else st.y_max)


def _checked(st: EKFSettings) -> EKFSettings:
    """``st``, its reading range checked with the kind's default filled in."""
    lo, hi = reading_range(st)
    if not lo < hi:
        raise ConfigError(f"estimator: y_min ({lo}) must be below y_max ({hi})")
    return st


class EKFEstimator:
    """Estimator protocol over ``orca_ctrl.ekf``.  ``x`` is a view of the kernel's
    workspace (always current, never reallocated)."""

    def __init__(
        self, settings: EKFSettings | None = None, actuator: Actuator | None = None, *, model: int = E.MODEL_SMA
    ):
        self.settings = _checked(settings or EKFSettings())
        self.actuator = actuator or Actuator()
        self.model = model
        self.p = self.actuator.to_params()
        self.W, self.S, self.c, self.k = E.new_workspace()
        self.zs = Z.new_state()
        st = self.settings
        self.zp = Z.default_params(
            st.selector_fc_Hz, st.selector_hold_s, st.selector_deadband_T, st.selector_deadband_sigma
        )
        self.x = self.W[E.W_X, :N_X]  # the public state; the learnt wire's factors beyond it
        self._spd_scratch = np.zeros((E.N_XA, E.N_XA))
        self._kernel = E.ekf_update
        self._args = (self.W, self.S, self.p, self.c, self.k, self.zs, self.zp)
        self._entry = None  # ekf_update's entry point, bound to one sample buffer
        self._entry_sample = None
        self.zone = 0
        self._configure()
        self.reset()

    # -- configuration ------------------------------------------------------------
    def _configure(self) -> None:
        st, c = self.settings, self.c
        kind = E.MEAS_NAMES.index(st.measurement)
        c[E.C_MODEL] = self.model
        c[E.C_KIND] = kind
        c[E.C_DRIVE] = E.DRIVE_CURRENT if (st.drive or _DRIVE) == "current" else E.DRIVE_VOLTAGE
        c[E.C_R] = st.R if st.R is not None else DEFAULT_R[st.measurement]
        c[E.C_GATE] = st.innovation_gate
        c[E.C_GATE_CONSEC] = st.gate_consecutive
        c[E.C_Y_MIN], c[E.C_Y_MAX] = reading_range(st)
        c[E.C_I_MIN] = _CURRENT_MIN_A if st.I_min_A is None else st.I_min_A
        c[E.C_SIGMA_V] = st.sigma_V
        c[E.C_SIGMA_I] = st.sigma_I
        c[E.C_H_MIN] = st.h_min
        c[E.C_NIS_TAU] = st.nis_tau_s
        c[E.C_NIS_DIVERGE] = st.nis_diverge
        c[E.C_BIAS_TAU] = st.bias_tau_s
        c[E.C_BIAS_DIVERGE] = bias_diverge(st)
        if c[E.C_BIAS_DIVERGE] > 0.0 and not st.bias_tau_s > 0.0:
            # the settings' own check sees only a bound they set; the kind's default bound needs
            # the mean as much (without a time constant it is not kept, and would never trip)
            raise ValueError(
                f"estimator.bias_tau_s = {st.bias_tau_s!r} with the {st.measurement} reading's bound "
                f"bias_diverge = {c[E.C_BIAS_DIVERGE]:g}: allowed range of bias_tau_s (0, 3600] s with the "
                "check on (bias_diverge = 0 turns it off)"
            )
        c[E.C_BIAS_SIDE] = E.BIAS_SIDE_NAMES.index(bias_side(st))
        c[E.C_MISFIT_FROM], c[E.C_MISFIT_FULL] = q_misfit_mean(st)
        if c[E.C_MISFIT_FULL] > 0.0 and not st.bias_tau_s > 0.0:
            # the kind's default misfit noise reads the same mean: without it the weight would stay
            # 0 and the shaped Q run without the one Q it falls back to
            raise ValueError(
                f"estimator.bias_tau_s = {st.bias_tau_s!r} with the {st.measurement} reading's misfit noise "
                f"Q_misfit_mean = [{c[E.C_MISFIT_FROM]:g}, {c[E.C_MISFIT_FULL]:g}]: allowed range of bias_tau_s "
                "(0, 3600] s with it on (Q_misfit_mean = [0, 0] turns it off)"
            )
        c[E.C_MISFIT_RELEASE] = q_misfit_release_s(st)
        c[E.C_JAC] = E.JAC_CENTRAL if st.jacobian == "central" else E.JAC_FORWARD
        c[E.C_EPS_RULE] = E.EPS_RULE_NAMES.index(st.eps_rule)
        c[E.C_BOUNDS] = 1.0 if self.model == E.MODEL_SMA else 0.0
        c[E.C_ZONE_MODE] = E.ZONE_MODE_NAMES.index(st.zone_mode)
        c[E.C_PREDICT] = E.PREDICT_NAMES.index(st.predict)
        c[E.C_JAC_EVERY] = st.jacobian_every
        c[E.C_UKF_ALPHA] = st.ukf_alpha
        c[E.C_FD_SPREAD] = fd_spread(st)
        # with the selector deciding f's zone, the controller gets that same zone
        c[E.C_CTL_ZONE] = (
            E.CTL_ZONE_SELECTOR if st.zone_mode == "selector" else E.CTL_ZONE_NAMES.index(st.controller_zone)
        )
        mp = list(st.measurement_params)
        if st.measurement == "resistance" and not mp:
            mp = [self.p[L.P_R_LEADS]]
        c[E.C_MP : E.C_MP + len(mp)] = mp

    def _static_rows(self) -> None:
        W = self.W
        st = self.settings
        W[E.W_Q, :N_X] = q_diag(st)
        W[E.W_QX, :N_X] = q_diag_transforming(st)
        W[E.W_QM, :N_X] = q_misfit(st)
        W[E.W_FD, :N_X] = DEFAULT_FD if st.fd_steps is None else st.fd_steps
        W[E.W_PMIN, :N_X] = p_floor(st)
        W[E.W_PLIFT, :N_X] = p_lift(st)
        W[E.W_MODEL, 3] = N_X + len(self.wire_names)
        for j, name in enumerate(self.wire_names):
            W[E.W_WIRE, j] = WIRE_PARAMS[name]
            W[E.W_FD, N_X + j] = _WIRE_FD
            W[E.W_PMIN, N_X + j] = st.learn_wire_floor_sd.get(name, 0.0) ** 2
            W[E.W_PLIFT, N_X + j] = st.learn_wire_lift_sd.get(name, 0.0) ** 2
        if st.eps_rule == "law" and self.model == E.MODEL_SMA:
            W[E.W_FD, X_EPS] = 0.0  # f does not depend on x[eps]: its column is zero
        W[E.W_MODEL, 0] = _PLANT_STEP_S if st.model_step_s is None else st.model_step_s
        if thermal_model(st) == "radial" and self.model == E.MODEL_SMA:
            faces, halves, vol = radial_mesh(self.p, st.radial_wire_cells, st.radial_sheath_cells)
            n = vol.size
            W[E.W_MODEL, 1] = n
            W[E.W_MODEL, 2] = st.radial_wire_cells
            W[E.W_RF, : n + 1] = faces
            W[E.W_RH : E.W_RH + 2, :n] = halves
            W[E.W_RV, :n] = vol

    # -- protocol -------------------------------------------------------------------

    @property
    def P(self) -> np.ndarray:
        return self.W[E.W_P : E.W_P + N_X, :N_X]

    @property
    def wire_names(self) -> tuple[str, ...]:
        """The wire's parameters this filter learns as states (learn_wire_sd's keys, WIRE_PARAMS order)."""
        learn = self.settings.learn_wire_sd or {}
        return tuple(k for k in WIRE_PARAMS if k in learn) if self.model == E.MODEL_SMA else ()

    @property
    def learns_wire(self) -> bool:
        return bool(self.wire_names)

    def wire_factors(self) -> dict[str, tuple[float, float]] | None:
        """{parameter: (factor on the nominal, its sd)} learnt so far; None if none is learnt."""
        if not self.learns_wire:
            return None
        W = self.W
        return {
            name: (float(W[E.W_X, N_X + j]), float(np.sqrt(W[E.W_P + N_X + j, N_X + j])))
            for j, name in enumerate(self.wire_names)
        }

    def reset(self) -> None:
        st = self.settings
        flin = self.W[E.W_FLIN : E.W_FLIN + E.N_XA].copy()
        blin = self.W[E.W_BLIN].copy()
        self.W[:] = 0.0
        self.W[E.W_FLIN : E.W_FLIN + E.N_XA] = flin
        self.W[E.W_BLIN] = blin
        self._static_rows()
        self.S[:] = 0.0
        self.k[:] = 0.0
        Z.selector_reset(self.zs)
        if self.model == E.MODEL_SMA:
            s = self.S[E.S_PERSIST]
            sma_init(st.T0_C, st.sigma0_MPa, st.xi_S0, st.xi_T0, s, self.p)
            x = self.x
            x[X_T1] = x[X_T2] = st.T0_C
            s[E.S_CELLS :] = st.T0_C  # the radial model's cells (unused by the lumped one)
            x[X_XI_S], x[X_XI_T] = st.xi_S0, st.xi_T0
            x[X_EPS] = s[L.S_EPS]
            x[X_R_EL] = resistance(s[L.S_EPS], st.xi_S0 + st.xi_T0, self.p)
            x[X_SIGMA] = st.sigma0_MPa
            x[X_H] = st.h0
        np.fill_diagonal(self.P, DEFAULT_P0 if st.P0_diag is None else st.P0_diag)
        for j, name in enumerate(self.wire_names):
            self.W[E.W_X, N_X + j] = 1.0  # the nominal wire
            self.W[E.W_P + N_X + j, N_X + j] = st.learn_wire_sd[name] ** 2
        self.zone = self._initial_zone()
        self.k[E.K_CTL_ZONE] = self.zone

    def _initial_zone(self) -> int:
        if self.model == E.MODEL_SMA and self.c[E.C_CTL_ZONE] == E.CTL_ZONE_MODEL:
            return int(self.S[E.S_PERSIST, L.S_ZONE])
        return int(self.zs[Z.ZS_ZONE])

    def update(self, u: float, sample: np.ndarray, dt: float) -> None:
        # one compiled call; the arrays are bound once in _args (attribute lookups cost
        # as much as the arithmetic of a small step), and for the loop's own sample buffer
        # the kernel's entry point skips numba's type dispatch
        if sample is self._entry_sample:
            self.zone = self._entry(u, dt, sample, *self._args)
        else:
            self.zone = self._bind(sample)(u, dt, sample, *self._args)

    def _bind(self, sample):
        """The kernel for ``sample``: its entry point (remembered) when ``sample`` is a float64
        sample vector, else the dispatcher (which type-checks every call)."""
        if (
            isinstance(sample, np.ndarray)
            and sample.dtype == np.float64
            and sample.ndim == 1
            and sample.flags.c_contiguous
        ):
            from sim_plant.physics.jit import compiled_entry

            self._entry = compiled_entry(self._kernel, 0.0, 0.0, sample, *self._args)
            self._entry_sample = sample
            return self._entry
        return self._kernel

    def compiled_stage(self) -> tuple | None:
        """The arrays of ``ekf_update`` for the compiled tick (orca_ctrl.tick_kernel), which
        sets ``zone`` afterwards; None if this filter's kernel is another one or ``update`` is
        wrapped or overridden (the stage-by-stage tick then runs it)."""
        if "update" in vars(self) or type(self).update is not EKFEstimator.update:
            return None
        return self._args if self._kernel is E.ekf_update else None

    def is_spd(self) -> bool:
        """Covariance symmetric positive definite (Cholesky in a kernel)."""
        return bool(E.is_spd(self.W, self._spd_scratch))

    def diverged(self) -> bool:
        """``stats()["diverged"]`` without building the dict (Safety polls it)."""
        return bool(self.k[E.K_DIVERGED] != 0.0)

    def _diverged_cause(self) -> str | None:
        """Which of ekf.health's checks the flag stands on (its order), None while healthy."""
        k, c = self.k, self.c
        if k[E.K_DIVERGED] == 0.0:
            return None
        if not (np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.P)) and np.all(np.diag(self.P) > 0.0)):
            return "non-finite state or covariance, or a non-positive variance"
        if k[E.K_NIS_AVG] > c[E.C_NIS_DIVERGE]:
            return f"NIS average {k[E.K_NIS_AVG]:.3g} > {c[E.C_NIS_DIVERGE]:g}"
        if c[E.C_BIAS_DIVERGE] > 0.0 and E._bias_beyond(k[E.K_BIAS], c[E.C_BIAS_DIVERGE], c[E.C_BIAS_SIDE]):
            sign = {E.BIAS_POSITIVE: "+", E.BIAS_NEGATIVE: "-"}.get(int(c[E.C_BIAS_SIDE]), "±")
            return f"innovation mean {k[E.K_BIAS]:+.3g} beyond {sign}{c[E.C_BIAS_DIVERGE]:g}"
        return "flagged at the last update"

    def stats(self) -> dict:
        k = self.k
        return {
            "kind": "ekf",
            "measurement": self.settings.measurement,
            "updates": int(k[E.K_UPDATES]),
            "corrected": int(k[E.K_CORRECTED]),
            "rejected": int(k[E.K_REJECTED]),
            "no_signal": int(k[E.K_NO_SIGNAL]),
            "gated": int(k[E.K_GATED]),
            "reacquired": int(k[E.K_REACQUIRED]),
            "bound_hits": int(k[E.K_BOUND_HITS]),
            "jacobians": int(k[E.K_JAC_EVALS]),
            "ukf_fallbacks": int(k[E.K_UKF_FALLBACK]),
            "bad_dt": int(k[E.K_BAD_DT]),
            "nis_last": float(k[E.K_NIS]),
            "nis_avg": float(k[E.K_NIS_AVG]),
            "innovation_mean": float(k[E.K_BIAS]),
            "misfit_weight": float(k[E.K_MISFIT]),
            "diverged": bool(k[E.K_DIVERGED] != 0.0),
            "diverged_cause": self._diverged_cause(),
            "diverged_ticks": int(k[E.K_DIVERGED_TICKS]),
            "zone": self.zone,
            "zone_changes": int(k[E.K_ZONE_CHANGES]),
            "zone_mode": self.settings.zone_mode,
            **({"wire_factors": self.wire_factors()} if self.learns_wire else {}),
        }

    def warm(self) -> None:
        """Compile (or load) the kernels; leaves no trace."""
        from drivers.interface import S_I, S_STRAIN, S_V, S_VALID, new_sample

        saved = [a.copy() for a in (self.W, self.S, self.k, self.zs)]
        smp = new_sample()
        smp[S_VALID] = 1.0
        smp[S_STRAIN] = self.x[X_EPS]
        smp[S_V], smp[S_I] = 1.0, 3.0
        for _ in range(3):
            self.update(0.5, smp, 0.005)
        self.is_spd()
        for a, b in zip((self.W, self.S, self.k, self.zs), saved):
            a[:] = b
        self.zone = int(self.k[E.K_CTL_ZONE])


def make_linear_filter(
    F: np.ndarray,
    B: np.ndarray,
    H: np.ndarray,
    Q_diag,
    R: float,
    x0,
    P0,
    gate: float = 1e12,
    P_floor=None,
    P_lift=None,
) -> EKFEstimator:
    """The same kernels with a linear process model x' = F x + B u and the force hook
    as a linear reading y = H x (from S_FORCE): the textbook-KF special case (with
    ``P_floor``, the partial update of a variance floor; with ``P_lift``, the full update
    lifted back)."""
    st = EKFSettings(
        measurement="force",
        Q_diag=tuple(Q_diag),
        P_floor_diag=None if P_floor is None else tuple(float(v) for v in P_floor),
        P_lift_diag=None if P_lift is None else tuple(float(v) for v in P_lift),
        P0_diag=tuple(np.diag(P0)),
        R=R,
        innovation_gate=gate,
        y_min=-1e300,
        y_max=1e300,
        fd_steps=(1e-3,) * N_X,
        measurement_params=(0.0, *[float(h) for h in H]),
    )
    est = EKFEstimator(st, model=E.MODEL_LINEAR)
    est.W[E.W_FLIN : E.W_FLIN + N_X, :N_X] = F
    est.W[E.W_BLIN, :N_X] = B
    est.reset()
    est.x[:] = x0
    est.P[:] = P0
    return est


def _from_orca_config(cfg: Any) -> tuple[EKFSettings, Actuator]:
    """Filter settings and the filter's Actuator from an ``OrcaConfig``.

    The settings are the ``[estimator]`` section (the filter's own schema) with the fields
    the service sets (``estimator_settings.WIRED``) taken from the rest of the
    configuration: the controller's drive, the safety check's current floor and reading
    range (strain and force; resistance keeps the filter's own), on the simulated rigs
    the plant's step, so the filter's model steps through a period as the plant does, and,
    where the section leaves it unset, the rig's thermal model (DEFAULT_THERMAL_MODEL).
    The Actuator comes from the same fields as the plant's (``sim_plant.rig.actuator_kwargs``
    with ``for_plant=False``: the nominal view, without plant.mismatch), so k_matrix and
    R_leads reach the filter.  ``estimator.eps0`` is not used here (the pass-through
    estimator's): the EKF's initial strain follows from T0 and sigma0 (module docstring).
    """
    from sim_plant.rig import actuator_kwargs, plant_dt

    e, s = cfg.estimator, cfg.safety
    wired: dict[str, Any] = {"drive": cfg.controller.drive, "I_min_A": s.current_min_A}
    if cfg.rig.kind in ("sim", "hil"):
        wired["model_step_s"] = plant_dt(cfg)
    if e.thermal_model is None:
        wired["thermal_model"] = DEFAULT_THERMAL_MODEL[cfg.rig.kind]
    if e.measurement == "strain":
        wired["y_min"], wired["y_max"] = s.strain_min, s.strain_max
    elif e.measurement == "force":
        wired["y_min"], wired["y_max"] = s.force_min_N, s.force_max_N
    settings = validated(EKFSettings, {**e.model_dump(), **wired}, "estimator")
    actuator = validated(Actuator, actuator_kwargs(cfg, for_plant=False), "actuator")
    return settings, actuator


def make_estimator(cfg: Any = None, actuator: Actuator | None = None) -> EKFEstimator:
    """Build the EKF from an ``OrcaConfig``, a dict of ``EKFSettings`` fields (plus an
    optional ``actuator``: an ``Actuator`` or its fields), or ``EKFSettings``.
    Raises ValueError (a ConfigError) naming the field and its allowed range."""
    if cfg is None:
        return EKFEstimator(EKFSettings(), actuator)
    if isinstance(cfg, EKFSettings):
        return EKFEstimator(cfg, actuator)
    if isinstance(cfg, dict):
        data = dict(cfg)
        act = data.pop("actuator", actuator)
        if isinstance(act, dict):
            act = validated(Actuator, act, "actuator")
        return EKFEstimator(validated(EKFSettings, data, "estimator"), act)
    if hasattr(cfg, "estimator") and hasattr(cfg, "actuator"):
        settings, act = _from_orca_config(cfg)
        return EKFEstimator(settings, actuator or act)
    raise TypeError(f"make_estimator: cfg must be OrcaConfig, dict or EKFSettings (got {type(cfg).__name__})")
