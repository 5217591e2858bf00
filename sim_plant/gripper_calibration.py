"""Calibration of the reduced Orca gripper on the plain device (scenes.md gripper-grasp).

Run ``python -m sim_plant.gripper_calibration`` (add ``--json`` for one JSON object,
``--sensitivity`` for the gnp5 prediction under other choices of the unfitted parameters).

Targets, from the source's plain-matrix device, and what each one fits:
1. 1 N in 6 s at constant current: the current, found for every parameter set
   (``calibrated_current``), not a model parameter;
2. maximum force about 1.5 N (the blocked force of a quasi-static 25 -> 90 degC cycle,
   the spring measurements of rig.md): ``g``, in closed form (F is proportional to g);
3. jaws closed on the fixtures about 2 s into the grasp: ``stroke``, the wire strain
   recovered in free travel;
4. zero force 88 s after power off (the load cell's filtered, quantised reading below
   one ADC step) and 5. full reset (T1 <= M_f*) about 175 s after power off, in the
   source's protocol (6 s P hold at 1 N, K_p = 60 A/N, 10 Hz): the body's equivalent
   thickness (its volume and surface, hence how much heat it stores and how fast it
   sheds it) and the plain body's spring-back stiffness ``K_body_plain_MPa`` (the
   stress at which the wire transforms back, hence the temperature of the release).
3-5 are one least-squares fit (scipy ``least_squares``) with 2 re-derived at every
evaluation.  The surface's h is not fitted: it is the free-convection correlation
plus radiation at the surface temperature.

Chosen, not fitted (the figures cannot identify them; ``--sensitivity`` shows what
they do to the gnp5 prediction): the contact stiffness ``K_contact_MPa``, the plain
body's bias ``sigma_pre_plain_MPa``, the body's working strain ``body_strain`` (where
the matrix law is read per matrix), the emissivity, the wire length (energy and voltage
only), R_c (reference value).

The fitted values are stored by hand as the defaults of ``GripperDevice``;
``tests/test_gripper.py`` checks that the defaults reproduce the targets.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

from scipy.optimize import least_squares

from .gripper import GripperDevice, calibrated_current, max_force, source_protocol

TARGETS = {"time_to_target_s": 6.0, "max_force_N": 1.5, "contact_time_s": 2.0, "release_time_s": 88.0,
           "reset_time_s": 175.0}
FITTED = ("g", "stroke", "body_thickness_mm", "exposed_area")
FIT_X = ("stroke", "body_thickness_mm", "exposed_area")
FIT_BOUNDS = ((0.0005, 0.6, 0.05), (0.025, 12.0, 1.0))
MISS_S = 1000.0     # s, what a run that never releases / resets within its window counts as


def g_for_max_force(base: GripperDevice, F_max: float = TARGETS["max_force_N"]) -> float:
    """g such that the quasi-static maximum force is ``F_max`` (F is linear in g)."""
    unit = GripperDevice(**{**base.model_dump(), "g": 1.0})
    return F_max / max_force(unit)["max_force_N"]


def evaluate(device: GripperDevice, I: float | None = None) -> dict:
    """Every calibration figure of ``device`` at current ``I`` (default: its own, 1 N in 6 s)."""
    I = calibrated_current(device) if I is None else I
    r = source_protocol(device, I)
    return {"current_A": I, "time_to_target_s": r["time_to_target_s"], "contact_time_s": r["contact_time_s"],
            "max_force_N": max_force(device)["max_force_N"], "release_time_s": r["release_time_s"],
            "contact_lost_s": r["contact_lost_s"], "reset_time_s": r["reset_time_s"],
            "holding_rms_error_N": r["holding_rms_error_N"], "energy_J": r["energy_J"],
            "peak_force_N": r["peak_force_N"], "at_power_off": r["at_power_off"]}


def _device(base: GripperDevice, x) -> GripperDevice:
    d = GripperDevice(**{**base.model_dump(), **{k: float(v) for k, v in zip(FIT_X, x)}})
    return GripperDevice(**{**d.model_dump(), "g": g_for_max_force(d)})


def fit(base: GripperDevice | None = None, x0=None, verbose: bool = False) -> dict:
    """Least squares of (stroke, thickness, K_body_plain) on (contact 2 s, release 88 s,
    reset 175 s), with g (maximum force) and the current (1 N in 6 s) re-derived each time."""
    base = base or GripperDevice()
    x0 = x0 or tuple(getattr(base, k) for k in FIT_X)
    calls = []

    def residuals(x):
        d = _device(base, x)
        try:
            e = evaluate(d)
        except ValueError:           # no current reaches 1 N in 6 s: a large, finite miss
            return [10.0, 10.0, 10.0]
        tc = e["contact_time_s"] if e["contact_time_s"] is not None else MISS_S
        rel = e["release_time_s"] if e["release_time_s"] is not None else MISS_S
        rst = e["reset_time_s"] if e["reset_time_s"] is not None else MISS_S
        calls.append((*map(float, x), e["current_A"], tc, rel, rst))
        if verbose:
            print(f"  stroke {x[0]:.5f}  t_body {x[1]:.4f} mm  exposed {x[2]:.4f}  g {d.g:.5f}  "
                  f"I {e['current_A']:.4f} A  contact {tc:.2f} s  release {rel:.2f} s  reset {rst:.2f} s",
                  file=sys.stderr)
        return [(tc - TARGETS["contact_time_s"]) / TARGETS["contact_time_s"],
                (rel - TARGETS["release_time_s"]) / TARGETS["release_time_s"],
                (rst - TARGETS["reset_time_s"]) / TARGETS["reset_time_s"]]

    sol = least_squares(residuals, x0, bounds=FIT_BOUNDS, diff_step=0.02, xtol=1e-4, x_scale="jac")
    fitted = _device(base, sol.x)
    return {"device": fitted, **{k: getattr(fitted, k) for k in FITTED},
            "evaluations": len(calls), "success": bool(sol.success), "cost": float(sol.cost),
            "residuals": [float(v) for v in sol.fun]}


CHOICES = (("K_contact_MPa", (2000.0, 8000.0)), ("sigma_pre_plain_MPa", (0.0, 20.0)),
           ("emissivity", (0.8, 0.95)))


def sensitivity(base: GripperDevice | None = None, verbose: bool = False) -> list[dict]:
    """The gnp5 prediction under other choices: the body's working strain (no refit: the
    plain device does not depend on it), and the other unfitted choices (plain refit)."""
    base = base or GripperDevice()
    rows = []
    for e0 in (0.0, 0.25, 1.0):
        d = GripperDevice(**{**base.model_dump(), "body_strain": e0})
        rows.append({"choice": "body_strain", "value": e0, "refit": False, "device": d,
                     "gnp5": evaluate(d.with_matrix("gnp5"))})
    for name, values in CHOICES:
        for v in values:
            f = fit(GripperDevice(**{**base.model_dump(), name: v}), verbose=verbose)
            d = f["device"]
            rows.append({"choice": name, "value": v, "refit": True, "device": d, "plain": evaluate(d),
                         "gnp5": evaluate(d.with_matrix("gnp5"))})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_plant.gripper_calibration", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--sensitivity", action="store_true", help="also the gnp5 prediction under other choices")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    f = fit(verbose=not a.quiet)
    achieved = evaluate(f["device"])
    defaults = evaluate(GripperDevice())
    out = {"targets": TARGETS,
           "fitted": {k: f[k] for k in FITTED},
           "chosen": {k: getattr(f["device"], k) for k in ("K_contact_MPa", "sigma_pre_plain_MPa", "body_strain",
                                                             "emissivity", "wire_length_mm", "R_c",
                                                             "lead_loss_fraction")},
           "achieved": achieved, "stored_defaults": {k: getattr(GripperDevice(), k) for k in FITTED},
           "stored_defaults_achieved": defaults, "evaluations": f["evaluations"], "success": f["success"],
           "residuals": f["residuals"]}
    if a.sensitivity:
        out["sensitivity"] = [{k: v for k, v in r.items() if k != "device"} for r in sensitivity(verbose=not a.quiet)]
    out["wall_s"] = time.perf_counter() - t0
    if a.json:
        print(json.dumps(out, default=lambda o: None if isinstance(o, float) and not math.isfinite(o) else str(o)))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
