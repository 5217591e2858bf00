"""orca-ctrl: the controller service (config, estimator, zone logic, controllers, loop, telemetry, CLI)."""

import sim_plant  # noqa: F401  (configures the numba cache before numba is imported)

__version__ = "0.1.0"
