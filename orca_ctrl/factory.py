"""Build the estimator and controller a configuration names (no fallbacks: a kind that cannot
be built is an error naming the field).

``estimator.kind = 'passthrough'`` and ``controller.kind = 'pi'`` are the plain pass-through
estimator and the standard PI of control.md §2 (``orca_ctrl.passthrough``), kept as the
simplest baseline a bench or test can name; every other kind is the EKF / compiled controller.
"""
from __future__ import annotations

from orca_ctrl.config import OrcaConfig
from orca_ctrl.passthrough import PassthroughEstimator, PIController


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


def make_estimator(cfg: OrcaConfig, notices: list[str] | None = None, overrides: dict | None = None):
    """The configured estimator; ``overrides``: EKFSettings fields (and ``actuator``) set on top
    of the configuration's, validated as one (a scene's own filter settings)."""
    if cfg.estimator.kind == "passthrough":
        if overrides:
            raise ValueError(f"estimator overrides {sorted(overrides)}: allowed only with estimator.kind = 'ekf'")
        return make_passthrough_estimator(cfg)
    from orca_ctrl.estimator import make_estimator as make_ekf

    est = make_ekf(cfg)
    if overrides:
        data = {**est.settings.model_dump(), **overrides}
        est = make_ekf(data, actuator=data.pop("actuator", est.actuator))
    return est


def make_controller(cfg: OrcaConfig, notices: list[str] | None = None):
    """The configured controller, with the filter's actuator (M_s, sigma_s_cr, C_M of its wire)."""
    if cfg.controller.kind == "pi":
        return make_pi_controller(cfg)
    from orca_ctrl.controllers import CompiledController, ControllerSettings
    from orca_ctrl.controllers import make_controller as make_compiled
    from sim_plant.actuator import Actuator
    from sim_plant.rig import actuator_kwargs

    act = Actuator(**actuator_kwargs(cfg, for_plant=False))
    ctl = make_compiled(cfg, actuator=act)
    if cfg.controller.u_min > 0.0:
        try:
            st = ControllerSettings.model_validate({**ctl.settings.model_dump(), "u_min": cfg.controller.u_min})
        except ValueError as e:
            raise ValueError(f"controller.u_min = {cfg.controller.u_min}: {e}") from None
        w = act.wire
        ctl = CompiledController(st, M_s=w.M_s, sigma_s_cr=w.sigma_s_cr, C_M=w.C_M)
    return ctl
