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
   thickness (its volume per length of wire) and the share of its cylinder's surface
   that is open to the air (``exposed_area``: the surface per length of wire), hence
   how much heat the body stores and how fast it sheds it.
3-5 are one least-squares fit (scipy ``least_squares``) with 2 re-derived at every
evaluation.  The surface's h is not fitted: it is the free-convection correlation
plus radiation at the surface temperature.

Derived, not fitted: the body's stiffness and bias on the wire, from the matrix's law
(Mooney-Rivlin through E and the stress at 100 %) and the geometry (a coaxial body bent
with the wire); h, from the correlation.  Chosen, not fitted (the figures cannot
identify them; ``--sensitivity`` refits with other values and shows what they do to the
gnp5 prediction): the contact stiffness ``K_contact_MPa``, the body's outer-fibre
strain on the cold device ``body_strain``, the emissivity, the wire length (energy and
voltage only), R_c (reference value).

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

from .gripper import (
    ADC_QUANTUM_N,
    GripperDevice,
    calibrated_current,
    device_current,
    max_force,
    source_protocol,
)

TARGETS = {
    "time_to_target_s": 6.0,
    "max_force_N": 1.5,
    "contact_time_s": 2.0,
    "release_time_s": 88.0,
    "reset_time_s": 175.0,
}
FITTED = ("g", "stroke", "body_thickness_mm", "exposed_area")
FIT_X = ("stroke", "body_thickness_mm", "exposed_area")
FIT_BOUNDS = ((0.0005, 0.6, 0.05), (0.025, 3.5, 1.0))
MISS_S = 1000.0  # s, what a run that never releases / resets within its window counts as


def g_for_max_force(base: GripperDevice, F_max: float = TARGETS["max_force_N"]) -> float:
    """g such that the quasi-static maximum force is ``F_max`` (F is linear in g)."""
    unit = GripperDevice(**{**base.model_dump(), "g": 1.0})
    return F_max / max_force(unit)["max_force_N"]


def evaluate(device: GripperDevice, I: float | None = None) -> dict:
    """Every calibration figure of ``device`` at current ``I`` (default: its own, 1 N in 6 s)."""
    I = calibrated_current(device) if I is None else I
    r = source_protocol(device, I)
    return {
        "current_A": I,
        "time_to_target_s": r["time_to_target_s"],
        "contact_time_s": r["contact_time_s"],
        "max_force_N": max_force(device)["max_force_N"],
        "release_time_s": r["release_time_s"],
        "contact_lost_s": r["contact_lost_s"],
        "reset_time_s": r["reset_time_s"],
        "holding_rms_error_N": r["holding_rms_error_N"],
        "energy_J": r["energy_J"],
        "peak_force_N": r["peak_force_N"],
        "at_power_off": r["at_power_off"],
    }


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
        try:
            d = _device(base, x)
            e = evaluate(d)
        except ValueError:  # an invalid device, or no current reaches 1 N in 6 s: a large, finite miss
            return [10.0, 10.0, 10.0]
        tc = e["contact_time_s"] if e["contact_time_s"] is not None else MISS_S
        rel = e["release_time_s"] if e["release_time_s"] is not None else MISS_S
        rst = e["reset_time_s"] if e["reset_time_s"] is not None else MISS_S
        calls.append((*map(float, x), e["current_A"], tc, rel, rst))
        if verbose:
            print(
                f"  stroke {x[0]:.5f}  t_body {x[1]:.4f} mm  exposed {x[2]:.4f}  g {d.g:.5f}  "
                f"I {e['current_A']:.4f} A  contact {tc:.2f} s  release {rel:.2f} s  reset {rst:.2f} s",
                file=sys.stderr,
            )
        return [
            (tc - TARGETS["contact_time_s"]) / TARGETS["contact_time_s"],
            (rel - TARGETS["release_time_s"]) / TARGETS["release_time_s"],
            (rst - TARGETS["reset_time_s"]) / TARGETS["reset_time_s"],
        ]

    sol = least_squares(residuals, x0, bounds=FIT_BOUNDS, diff_step=0.02, xtol=1e-4, x_scale="jac")
    fitted = _device(base, sol.x)
    return {
        "device": fitted,
        **{k: getattr(fitted, k) for k in FITTED},
        "evaluations": len(calls),
        "success": bool(sol.success),
        "cost": float(sol.cost),
        "residuals": [float(v) for v in sol.fun],
    }


CHOICES = (
    ("body_strain", (0.0, 0.5)),
    ("K_body_plain_MPa", (500.0, 2000.0)),
    ("sigma_pre_plain_MPa", (0.0, 15.0)),
    ("K_contact_MPa", (2000.0, 8000.0)),
    ("emissivity", (0.8, 0.95)),
)


def sensitivity(base: GripperDevice | None = None, verbose: bool = False) -> list[dict]:
    """The gnp5 prediction under other choices of the unfitted parameters, the plain device
    refitted each time (its five figures hold for every row)."""
    base = base or GripperDevice()
    rows = [
        {
            "choice": "defaults",
            "value": None,
            "refit": False,
            "device": base,
            "plain": evaluate(base),
            "gnp5": evaluate(base.with_matrix("gnp5")),
        }
    ]
    for name, values in CHOICES:
        for v in values:
            f = fit(GripperDevice(**{**base.model_dump(), name: v}), verbose=verbose)
            d = f["device"]
            rows.append(
                {
                    "choice": name,
                    "value": v,
                    "refit": True,
                    "device": d,
                    "plain": evaluate(d),
                    "gnp5": evaluate(d.with_matrix("gnp5")),
                }
            )
    return rows


# --- the tables of docs/gripper.md (sim_plant's part: the compiled source protocol) ------------
SOURCE = {
    "plain": {
        "time_to_target_s": 6.0,
        "max_force_N": 1.5,
        "contact_time_s": 2.0,
        "release_time_s": 88.0,
        "reset_time_s": 175.0,
    }
}
THRESHOLDS_N = (ADC_QUANTUM_N, 0.02, 0.05, 0.1, 0.2, 0.5)


def _f(v, nd=2):
    return "—" if v is None else f"{v:.{nd}f}"


def _mixed(base: GripperDevice, thermal: str, mechanics: str) -> GripperDevice:
    """The device with the thermal data of matrix ``thermal`` and the spring-back of matrix
    ``mechanics`` (for the attribution table): the overrides are given so that, after the
    thermal matrix's own law ratio scales them, the stiffness and bias are ``mechanics``'s."""
    mech = base.with_matrix(mechanics)
    unit = GripperDevice(
        **{**base.model_dump(), "matrix": thermal, "K_body_plain_MPa": 1.0, "sigma_pre_plain_MPa": 1.0}
    )
    return GripperDevice(
        **{
            **base.model_dump(),
            "matrix": thermal,
            "K_body_plain_MPa": mech.K_body_MPa / unit.K_body_MPa,
            "sigma_pre_plain_MPa": mech.sigma_pre_MPa / unit.sigma_pre_MPa,
        }
    )


def report_markdown(sensitivity_rows: bool = True) -> str:
    """Calibration, the two devices side by side with the source, the release threshold,
    the attribution of the gnp5 difference and the sensitivity to the unfitted choices."""
    d = GripperDevice()
    d5 = d.with_matrix("gnp5")
    ev = {"plain": evaluate(d), "gnp5": evaluate(d5), "gnp5_at_plain_I": evaluate(d5, device_current(d))}
    cal = ev["plain"]
    L = [
        "### Calibration (plain device, stored defaults)",
        "",
        "| quantity | source | model | model / source |",
        "|---|---|---|---|",
    ]
    for k, label in (
        ("time_to_target_s", "time to 1 N at constant current, s (sets the current)"),
        ("contact_time_s", "jaws on the fixtures, s (sets the stroke)"),
        ("max_force_N", "maximum force, 25 -> 90 degC, N (sets g)"),
        ("release_time_s", "zero force after power off, s"),
        ("reset_time_s", "full reset after power off, s"),
    ):
        src, got = SOURCE["plain"][k], cal[k]
        L.append(f"| {label} | {src:g} | {_f(got, 3)} | {_f(None if got is None else got / src, 4)} |")
    L += [
        "",
        f"Plain current {cal['current_A']:.4f} A; at power off T1 {cal['at_power_off']['T1_C']:.1f} degC, "
        f"body mean {cal['at_power_off']['T2_C']:.1f} degC, surface {cal['at_power_off']['T_surface_C']:.1f} degC; "
        f"boundary h {cal['at_power_off']['h']:.2f} W/(m^2 K), Biot number h t / k = "
        f"{cal['at_power_off']['h'] * 1e-3 * d.body_thickness_mm / d.material.k:.3f} (surface-limited).",
        "",
        "| parameter | plain | gnp5 | how |",
        "|---|---|---|---|",
        f"| g (gripping force per contact force of the wire) | {d.g:.5f} | same | fitted: maximum force 1.5 N "
        "(closed form) |",
        f"| free stroke (wire strain before contact) | {d.stroke:.5f} | same | fitted: jaws closed at 2 s |",
        f"| equivalent body thickness, mm | {d.body_thickness_mm:.4f} | same | fitted: release 88 s + reset 175 s |",
        f"| exposed share of the body's surface | {d.exposed_area:.4f} | same | fitted: release 88 s + reset 175 s |",
        f"| h on the exposed surface at 30 / 45 / 60 degC, W/(m^2 K) | {d.h_at(30):.2f} / {d.h_at(45):.2f} / "
        f"{d.h_at(60):.2f} | same | correlation: Churchill-Chu + radiation (eps {d.emissivity:g}), "
        f"D = {1e3 * d.D_out:.2f} mm |",
        f"| body stiffness seen by the wire, MPa | {d.K_body_MPa:.1f} | {d5.K_body_MPa:.1f} | derived: "
        f"Mooney-Rivlin tangent at e0 = {d.body_strain:g} x ((r2/r1)^4 - 1) |",
        f"| body bias on the cold wire, MPa | {d.sigma_pre_MPa:.2f} | {d5.sigma_pre_MPa:.2f} | derived: "
        "Mooney-Rivlin stress at e0 x ((r2/r1)^4 - 1) r1/r2 |",
        f"| body k, W/(m K) / c, J/(kg K) / density, kg/m^3 | {d.material.k:g} / {d.material.c:g} / "
        f"{d.material.density:g} | {d5.material.k:g} / {d5.material.c:g} / {d5.material.density:g} | "
        "physics.md table, 0 and 5 wt % |",
        f"| E / stress at 100 %, MPa | {d.mechanics.E:g} / {d.mechanics.sigma_100:g} | {d5.mechanics.E:g} / "
        f"{d5.mechanics.sigma_100:g} | physics.md table |",
        f"| contact stiffness seen by the wire, MPa | {d.K_contact_MPa:g} | same | chosen |",
        f"| body outer-fibre strain on the cold device e0 | {d.body_strain:g} | same | chosen |",
        f"| emissivity | {d.emissivity:g} | same | chosen (silicone rubber, thermal infrared) |",
        f"| wire length, mm | {d.wire_length_mm:g} | same | chosen (energy and voltage only) |",
        f"| R_c, K m^2/W / lead loss | {d.R_c:g} / {d.lead_loss_fraction:g} | same | physics.md reference / rig.md |",
        "",
    ]
    L += [
        "### Plain and graphene side by side (source protocol: P loop K_p = 60 A/N at 10 Hz)",
        "",
        "| device | current, A | time to 1 N, s | jaws closed, s | energy (grasp + hold), J | release, s "
        "| contact lost, s | reset, s | peak force, N | max force, N |",
        "|---|---|---|---|---|---|---|---|---|---|",
        "| source, plain | chosen for 6 s | 6 | about 2 | — | 88 | — | about 175 | — | about 1.5 |",
    ]
    for key, label in (
        ("plain", "model, plain (own current)"),
        ("gnp5", "model, gnp5 (own current, no refit)"),
        ("gnp5_at_plain_I", "model, gnp5 at the plain current"),
    ):
        e = ev[key]
        L.append(
            f"| {label} | {e['current_A']:.3f} | {_f(e['time_to_target_s'], 3)} | {_f(e['contact_time_s'])} | "
            f"{_f(e['energy_J'])} | {_f(e['release_time_s'])} | {_f(e['contact_lost_s'])} | "
            f"{_f(e['reset_time_s'])} | {_f(e['peak_force_N'], 3)} | {_f(e['max_force_N'], 3)} |"
        )
    L += [
        "| source, gnp5 | chosen for 6 s | 6 | — | higher than plain | faster than plain | — | faster than "
        "plain | — | — |",
        "",
        f"gnp5 / plain at their own currents: current x{ev['gnp5']['current_A'] / cal['current_A']:.3f}, energy "
        f"x{ev['gnp5']['energy_J'] / cal['energy_J']:.3f}, release x"
        f"{ev['gnp5']['release_time_s'] / cal['release_time_s']:.3f}, reset x"
        f"{ev['gnp5']['reset_time_s'] / cal['reset_time_s']:.3f}.",
        "",
    ]
    # attribution
    L += [
        "### Where the gnp5 difference comes from (each at its own current)",
        "",
        "| thermal data (k, c, density) | spring-back (E, stress at 100 %) | current, A | energy, J | "
        "body mean at power off, degC | release, s | reset, s |",
        "|---|---|---|---|---|---|---|",
    ]
    for th, me in (("plain", "plain"), ("gnp5", "plain"), ("plain", "gnp5"), ("gnp5", "gnp5")):
        e = evaluate(_mixed(d, th, me))
        L.append(
            f"| {th} | {me} | {e['current_A']:.3f} | {_f(e['energy_J'])} | {e['at_power_off']['T2_C']:.2f} | "
            f"{_f(e['release_time_s'])} | {_f(e['reset_time_s'])} |"
        )
    L.append("")
    # the correlation over the whole surface
    L += [
        "### The whole equivalent surface exposed (exposed share 1; g and the current re-derived, stroke kept)",
        "",
        "| body thickness, mm | h at 45 degC, W/(m^2 K) | current, A | body mean at power off, degC | release, s "
        "| reset, s |",
        "|---|---|---|---|---|---|",
    ]
    for t in (1.0, 1.5, 2.0, 2.5, 3.0):
        dd = GripperDevice(**{**d.model_dump(), "exposed_area": 1.0, "body_thickness_mm": t})
        dd = GripperDevice(**{**dd.model_dump(), "g": g_for_max_force(dd)})
        e = evaluate(dd)
        L.append(
            f"| {t:g} | {dd.h_at(45.0):.2f} | {e['current_A']:.3f} | {e['at_power_off']['T2_C']:.2f} | "
            f"{_f(e['release_time_s'])} | {_f(e['reset_time_s'])} |"
        )
    L.append("")
    # release threshold
    L += [
        "### Release time against the threshold on the load-cell reading (P loop, own current)",
        "",
        "| threshold, N | " + " | ".join(f"{t:.4g}" for t in THRESHOLDS_N) + " |",
        "|---|" + "---|" * len(THRESHOLDS_N),
    ]
    for m, dev in (("plain", d), ("gnp5", d5)):
        r = source_protocol(dev, device_current(dev), thresholds=THRESHOLDS_N)
        L.append(f"| {m}: release, s | " + " | ".join(_f(t) for _, t in r["release_by_threshold"]) + " |")
    L += [
        "",
        f"The first column, one ADC step ({ADC_QUANTUM_N * 1e3:.2f} mN: the reading shows 0, i.e. the "
        "filtered force below half a step), is the release the model reports.",
        "",
    ]
    if sensitivity_rows:
        L += [
            "### Sensitivity to the unfitted choices (plain refitted each time; gnp5 predicted)",
            "",
            "| choice | value | plain: I, A | plain: release / reset, s | gnp5: I, A | gnp5: energy / plain | "
            "gnp5: release, s | gnp5: reset, s | fitted thickness, mm / exposed share |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for row in sensitivity():
            pl, g5, dv = row["plain"], row["gnp5"], row["device"]
            value = "—" if row["value"] is None else f"{row['value']:g}"
            L.append(
                f"| {row['choice']} | {value} | "
                f"{pl['current_A']:.3f} | {_f(pl['release_time_s'])} / {_f(pl['reset_time_s'])} | "
                f"{g5['current_A']:.3f} | {g5['energy_J'] / pl['energy_J']:.3f} | {_f(g5['release_time_s'])} | "
                f"{_f(g5['reset_time_s'])} | {dv.body_thickness_mm:.3f} / {dv.exposed_area:.3f} |"
            )
        L.append("")
    return "\n".join(L)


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
    out = {
        "targets": TARGETS,
        "fitted": {k: f[k] for k in FITTED},
        "chosen": {
            k: getattr(f["device"], k)
            for k in ("K_contact_MPa", "body_strain", "emissivity", "wire_length_mm", "R_c", "lead_loss_fraction")
        },
        "derived": {k: getattr(f["device"], k) for k in ("K_body_MPa", "sigma_pre_MPa", "h")},
        "achieved": achieved,
        "stored_defaults": {k: getattr(GripperDevice(), k) for k in FITTED},
        "stored_defaults_achieved": defaults,
        "evaluations": f["evaluations"],
        "success": f["success"],
        "residuals": f["residuals"],
    }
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
