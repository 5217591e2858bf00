"""Build the rig named by the configuration: ``sim`` (sim_plant.rig), ``hil`` (orca_ctrl.hil), ``hardware`` (drivers.hardware_rig).

The hardware and HIL builders are imported lazily (they pull in pyvisa/nidaqmx and
are written in parallel); a missing builder is a configuration error (exit 2).
"""
from __future__ import annotations

import importlib

# (module, function) candidates per rig kind, tried in order.
BUILDERS = {
    "hil": (("orca_ctrl.hil", "make_hil_rig"),),
    "hardware": (("drivers.hardware_rig", "make_rig"),),
}


class RigUnavailable(RuntimeError):
    """The requested rig kind has no builder installed (bad configuration, exit 2)."""


def make_rig(cfg, plant_factory=None):
    kind = cfg.rig.kind
    if kind == "sim":
        from sim_plant.rig import make_sim_rig

        return make_sim_rig(cfg, plant_factory)
    tried = []
    for module, func in BUILDERS.get(kind, ()):
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name is not None and not module.startswith(e.name) and e.name != module:
                raise RigUnavailable(f"rig.kind = {kind!r}: {module} needs the missing package {e.name!r}") from None
            tried.append(module)
            continue
        fn = getattr(mod, func, None)
        if fn is None:
            tried.append(f"{module}.{func}")
            continue
        return fn(cfg)
    raise RigUnavailable(f"rig.kind = {kind!r} is not available in this installation (no builder: "
                         f"{', '.join(tried)}); allowed here: 'sim'")
