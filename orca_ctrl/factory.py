"""The service's builders, named here for callers outside the runtime
(``orca_ctrl.runtime.service`` owns them; the nominal resistance lives in ``sim_plant.rig``
with the actuator's fields)."""

from orca_ctrl.runtime.service import (
    make_controller,
    make_estimator,
    make_passthrough_estimator,
    make_pi_controller,
    make_rig,
    u_limit,
)
from sim_plant.rig import nominal_resistance

__all__ = [
    "make_controller",
    "make_estimator",
    "make_passthrough_estimator",
    "make_pi_controller",
    "make_rig",
    "nominal_resistance",
    "u_limit",
]
