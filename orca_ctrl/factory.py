"""Pick the estimator and controller for a configuration.

Tries the real ones (``orca_ctrl.estimator.make_estimator`` and
``orca_ctrl.controllers.make_controller``, written in parallel) and falls back to
``orca_ctrl.passthrough`` with a logged notice, so the service runs end to end.
"""
from __future__ import annotations

import importlib
import logging

from orca_ctrl.config import OrcaConfig
from orca_ctrl.passthrough import PassthroughEstimator, PIController

log = logging.getLogger("orca_ctrl.factory")


def _try(module: str, func: str):
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name != module:
            raise
        return None, f"{module} not available"
    fn = getattr(mod, func, None)
    if fn is None:
        return None, f"{module}.{func} not defined"
    return fn, ""


def u_limit(cfg: OrcaConfig) -> float:
    c = cfg.controller
    return c.V_sat if c.drive == "voltage" else c.I_max


def make_passthrough_estimator(cfg: OrcaConfig) -> PassthroughEstimator:
    e = cfg.estimator
    return PassthroughEstimator(T0=e.T0_C, eps0=e.eps0, sigma0=e.sigma0_MPa, h0=e.h0)


def nominal_resistance(cfg: OrcaConfig) -> float:
    """Ohm at the supply, for current drive's V -> A conversion of the controllers' volt laws:
    the filter's wire (no mismatch) austenitic and unstrained, plus the leads.  The wire's
    resistance moves with strain and phase (rho 1.0 vs 0.8 µOhm m, L0 (1 + eps)) by about a
    tenth around it."""
    from sim_plant.actuator import Actuator
    from sim_plant.physics.layout import P_R_LEADS
    from sim_plant.physics.sma import resistance
    from sim_plant.rig import actuator_kwargs

    p = Actuator(**actuator_kwargs(cfg, for_plant=False)).to_params()
    return float(resistance(0.0, 0.0, p) + p[P_R_LEADS])


def make_pi_controller(cfg: OrcaConfig) -> PIController:
    c = cfg.controller
    # the gains and the clamp are in volts (control.md): amps per volt in current drive
    per_volt = 1.0 if c.drive == "voltage" else 1.0 / nominal_resistance(cfg)
    return PIController(K_P=c.K_P * per_volt, K_I=c.K_I * per_volt, u_sat=u_limit(cfg),
                        I_clamp=c.I_clamp * per_volt)


def make_estimator(cfg: OrcaConfig, notices: list[str] | None = None):
    if cfg.estimator.kind != "passthrough":
        fn, why = _try("orca_ctrl.estimator", "make_estimator")
        if fn is not None:
            return fn(cfg)
        msg = f"estimator: {why}; using the pass-through estimator (measured strain only)"
        log.warning(msg)
        if notices is not None:
            notices.append(msg)
    return make_passthrough_estimator(cfg)


def make_controller(cfg: OrcaConfig, notices: list[str] | None = None):
    if cfg.controller.kind != "pi":
        fn, why = _try("orca_ctrl.controllers", "make_controller")
        if fn is not None:
            return fn(cfg)
        msg = f"controller: {why}; using the plain PI of control.md §2"
        log.warning(msg)
        if notices is not None:
            notices.append(msg)
    return make_pi_controller(cfg)
