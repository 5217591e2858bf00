"""``bench estimator`` and the estimator studies published in docs/control.md.

Every study runs the wire-track scene (``orca_ctrl.scenes.wire_track``: the truth is the
plant, the filter sees only the noisy measurement) or, where it needs the filter's
covariance every tick, the same tick order written out here with the scene's own
``build`` and ``reference``.

- ``twin``: the filter's model = the plant's, no noise, correct start: the estimate
  equals the truth to round-off (both controllers, strain and resistance sensing).
"""
from __future__ import annotations

import numpy as np

from orca_ctrl.interfaces import STATE_NAMES

# the default scene: the service's square reference (1-3 %, 20 s period, 2 s contracted)
SCENE = {"low": 1.0, "high": 3.0, "period": 20.0, "activation": 2.0}
# per-state floor of the relative error (state units): T1, T2, xi_S, xi_T, eps, R_el, sigma, h
_SCALE = np.array([1.0, 1.0, 1.0, 1.0, 1e-2, 0.1, 1.0, 1.0])


def _err(d: np.ndarray) -> dict:
    a = np.abs(d)
    return {"mean": float(a.mean()), "max": float(a.max())} if a.size else {"mean": None, "max": None}


def twin_case(controller: str, sensing: str, duration_s: float, **estimator_overrides) -> dict:
    """One noise-free run of the default scene, filter started at the truth."""
    from orca_ctrl.scenes.wire_track import run_wire_track

    opts = dict(SCENE, controller=controller, sensing=sensing, cycles=max(1, round(duration_s / SCENE["period"])),
                noise=0.0, noise_V=0.0, noise_I=0.0)
    run = run_wire_track(opts, estimator_overrides)
    d = run.x_hat - run.truth
    rel = np.abs(d) / np.maximum(np.abs(run.truth), _SCALE)
    off = np.nonzero(rel.max(axis=1) > 1e-12)[0]
    st = run.estimator_stats
    return {"controller": controller, "sensing": sensing, "duration_s": float(run.t[-1] + run.t[1] - run.t[0]),
            "max_rel_error": float(rel.max()),
            "max_abs_error": {STATE_NAMES[i]: float(np.abs(d[:, i]).max()) for i in range(d.shape[1])},
            "first_departure_s": float(run.t[off[0]]) if off.size else None,
            "zone_mismatch_ticks": int(np.count_nonzero(run.zone_est != run.zone_true)),
            "zone_changes": int(np.count_nonzero(np.diff(run.zone_true.astype(int)))),
            "gated": st["gated"], "rejected": st["rejected"], "diverged": st["diverged"]}


def twin(duration_s: float = 3600.0) -> list[dict]:
    return [twin_case(c, s, duration_s) for c in ("spi", "vpi") for s in ("strain", "resistance")]


