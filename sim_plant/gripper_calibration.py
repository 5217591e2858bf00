"""Calibration of the reduced Orca gripper on the plain device (scenes.md gripper-grasp).

Run ``python -m sim_plant.gripper_calibration`` (add ``--json`` for one JSON object,
``--sensitivity`` to refit with other choices of the unfitted parameters).

Targets, from the source's plain-matrix device:
1. 1 N in 6 s at constant current - by construction: the current is found by
   bisection for every parameter set (``calibrated_current``);
2. maximum force about 1.5 N - the blocked force of a quasi-static 25 -> 90 degC
   cycle (the spring measurements of rig.md); F is proportional to ``g``, so ``g``
   follows in closed form from a run with g = 1;
3. zero force 88 s after power off, and 4. full reset (martensitic transformation
   complete, T1 <= M_f*) about 175 s after power off, both in the source's protocol
   (6 s P hold at 1 N with K_p = 60 A/N, 10 Hz) - fitted by least squares over the
   equivalent body thickness and the effective convection coefficient.

Chosen, not fitted (the four figures cannot identify them): the spring stiffness
``K_s`` (4000 MPa, i.e. 1 % of blocked recovery raises the wire stress by 40 MPa)
and the bias ``sigma_pre`` (25 MPa, below sigma_s_cr so the cold wire stays
twinned), the wire length (60 mm, energy/voltage only), R_c (reference value).
``--sensitivity`` refits with other K_s and sigma_pre and shows what the choice
does to the gnp5 prediction.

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

TARGETS = {"time_to_target_s": 6.0, "max_force_N": 1.5, "release_time_s": 88.0, "reset_time_s": 175.0}
FITTED = ("g", "body_thickness_mm", "h")


def g_for_max_force(base: GripperDevice, F_max: float = TARGETS["max_force_N"]) -> float:
    """g such that the quasi-static maximum force is ``F_max`` (F is linear in g)."""
    unit = GripperDevice(**{**base.model_dump(), "g": 1.0})
    return F_max / max_force(unit)["max_force_N"]


def evaluate(device: GripperDevice) -> dict:
    """Every calibration figure of ``device`` (current by bisection, then the protocol)."""
    I = calibrated_current(device)
    r = source_protocol(device, I)
    return {"current_A": I, "time_to_target_s": r["time_to_target_s"],
            "max_force_N": max_force(device)["max_force_N"], "release_time_s": r["release_time_s"],
            "reset_time_s": r["reset_time_s"], "holding_rms_error_N": r["holding_rms_error_N"],
            "energy_J": r["energy_J"], "min_force_after_release_N": r["min_force_after_release_N"]}


def fit(base: GripperDevice | None = None, x0: tuple[float, float] | None = None, verbose: bool = False) -> dict:
    """Fit g (closed form), then body thickness and h (least squares on release/reset)."""
    base = base or GripperDevice()
    g = g_for_max_force(base)
    x0 = x0 or (base.body_thickness_mm, base.h)
    calls = []

    def residuals(x):
        d = GripperDevice(**{**base.model_dump(), "g": g, "body_thickness_mm": float(x[0]), "h": float(x[1])})
        I = calibrated_current(d)
        r = source_protocol(d, I)
        # a run that never releases within the window counts as 1000 s (a large, finite miss)
        rel = r["release_time_s"] if r["release_time_s"] is not None else 1000.0
        rst = r["reset_time_s"] if r["reset_time_s"] is not None else 1000.0
        calls.append((float(x[0]), float(x[1]), I, rel, rst))
        if verbose:
            print(f"  t_body {x[0]:.5f} mm  h {x[1]:.5f}  I {I:.4f} A  release {rel:.2f} s  reset {rst:.2f} s",
                  file=sys.stderr)
        return [(rel - TARGETS["release_time_s"]) / TARGETS["release_time_s"],
                (rst - TARGETS["reset_time_s"]) / TARGETS["reset_time_s"]]

    sol = least_squares(residuals, x0, bounds=([0.5, 1.0], [15.0, 50.0]), diff_step=0.02, xtol=1e-4)
    fitted = GripperDevice(**{**base.model_dump(), "g": g, "body_thickness_mm": float(sol.x[0]),
                              "h": float(sol.x[1])})
    return {"device": fitted, "g": g, "body_thickness_mm": float(sol.x[0]), "h": float(sol.x[1]),
            "evaluations": len(calls), "success": bool(sol.success), "cost": float(sol.cost)}


def sensitivity(verbose: bool = False) -> list[dict]:
    """Refit with other choices of the unfitted K_s and sigma_pre; gnp5 predicted each time."""
    rows = []
    for K_s, sp in ((4000.0, 25.0), (2000.0, 25.0), (8000.0, 25.0), (4000.0, 10.0)):
        base = GripperDevice(K_s_MPa=K_s, sigma_pre_MPa=sp)
        f = fit(base, verbose=verbose)
        plain = evaluate(f["device"])
        gnp5_dev = f["device"].with_matrix("gnp5")
        r5 = source_protocol(gnp5_dev, plain["current_A"])
        rows.append({"K_s_MPa": K_s, "sigma_pre_MPa": sp, "g": f["g"], "body_thickness_mm": f["body_thickness_mm"],
                     "h": f["h"], "plain": plain,
                     "gnp5": {"time_to_target_s": r5["time_to_target_s"], "release_time_s": r5["release_time_s"],
                              "reset_time_s": r5["reset_time_s"], "energy_J": r5["energy_J"]}})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim_plant.gripper_calibration", description=__doc__.split("\n")[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--sensitivity", action="store_true", help="also refit with other K_s / sigma_pre")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    f = fit(verbose=not a.quiet)
    achieved = evaluate(f["device"])
    defaults = evaluate(GripperDevice())
    out = {"targets": TARGETS,
           "fitted": {k: f[k] for k in FITTED},
           "chosen": {k: getattr(f["device"], k) for k in ("K_s_MPa", "sigma_pre_MPa", "wire_length_mm", "R_c",
                                                             "lead_loss_fraction")},
           "achieved": achieved, "stored_defaults": {k: getattr(GripperDevice(), k) for k in FITTED},
           "stored_defaults_achieved": defaults, "evaluations": f["evaluations"], "success": f["success"]}
    if a.sensitivity:
        out["sensitivity"] = sensitivity(verbose=not a.quiet)
    out["wall_s"] = time.perf_counter() - t0
    if a.json:
        print(json.dumps(out, default=lambda o: None if isinstance(o, float) and not math.isfinite(o) else str(o)))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
