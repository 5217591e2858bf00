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


def make_pi_controller(cfg: OrcaConfig) -> PIController:
    c = cfg.controller
    return PIController(K_P=c.K_P, K_I=c.K_I, u_sat=u_limit(cfg), I_clamp=c.I_clamp)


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
