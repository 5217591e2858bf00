"""wire-cycles: the periodic steady state against a closed form, its detection, the
sustainable period, energy balance at the steady state, and the CLI."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq, fsolve

from sim_plant.actuator import Actuator, SMAParams
from sim_plant.scenes.wire_cycles import SteadyStateDetector, wire_cycles

V = 2.0
P_FIXED = 20.0


# -- a linear case: the two-node lumped model with a wire whose resistance, strain and
# latent heat do not change (rho_M = rho_A, eps_L = 0, Theta = 0, D_M = D_A, L_h = 0).
# Joule power is then a constant V^2/R during activation and the plant is a linear
# first-order system x' = A x + b u(t), periodically forced: its periodic steady state
# is the fixed point of the period map, in closed form given the activation time.

LINEAR_WIRE = SMAParams(L_h=0.0, rho_M=1.0e-6, rho_A=1.0e-6, eps_L=0.0, Theta=0.0, D_M=37000.0, D_A=37000.0)
LINEAR = Actuator(thickness_mm=1.0, wire=LINEAR_WIRE)


def _linear_system(a: Actuator):
    """A (1/s), b (K/s per W into the wire), P0 (W) from physics.md §3-4, written out here."""
    w = a.wire
    r1, t_M = a.r1, a.thickness_mm * 1e-3
    r2, r_h = r1 + t_M, r1 + t_M / 2
    eps = a.sigma / w.D_A  # elastic only: no transformation strain
    L = a.length_mm * 1e-3 * (1 + eps)
    A0 = math.pi * r1**2
    R = a.length_mm * 1e-3 * (1 + eps) / (A0 * (1 - w.nu * eps) ** 2) * w.rho_A
    P0 = V**2 / R
    R_t1 = (a.R_c / (2 * math.pi * r1) + math.log(r_h / r1) / (2 * math.pi * a.k_m)) / L
    R_t2 = (math.log(r2 / r_h) / (2 * math.pi * a.k_m) + 1 / (2 * math.pi * r2 * a.h)) / L
    C1 = w.density * A0 * a.length_mm * 1e-3 * w.c
    C2 = a.density_m * math.pi * (r2**2 - r1**2) * a.length_mm * 1e-3 * a.c_m
    A = np.array([[-1 / (C1 * R_t1), 1 / (C1 * R_t1)], [1 / (C2 * R_t1), -1 / (C2 * R_t1) - 1 / (C2 * R_t2)]])
    b = np.array([1 / C1, 0.0])
    return A, b, P0


def _flow(A, b, P0):
    """x(t) from x0 under constant power P (0 or P0): x is the excess over ambient."""
    Ainv = np.linalg.inv(A)

    def heat(x0, t):
        E = expm(A * t)
        return E @ x0 + Ainv @ (E - np.eye(2)) @ (b * P0)

    def cool(x0, t):
        return expm(A * t) @ x0

    return heat, cool


def test_fixed_period_steady_state_matches_the_closed_form():
    a = LINEAR
    A, b, P0 = _linear_system(a)
    heat, cool = _flow(A, b, P0)
    Af, Mf, T_amb = a.A_f_star - a.T_amb, a.M_f_star - a.T_amb, a.T_amb

    def x0_of(tau):  # fixed point of x0 -> cool(heat(x0, tau), P - tau), linear in x0
        M = expm(A * P_FIXED)
        return np.linalg.solve(np.eye(2) - M, cool(heat(np.zeros(2), tau), P_FIXED - tau))

    tau = brentq(lambda t: heat(x0_of(t), t)[0] - Af, 1e-3, P_FIXED - 1e-3, xtol=1e-12)
    x0 = x0_of(tau)
    x_tau = heat(x0, tau)
    delta = brentq(lambda t: cool(x_tau, t)[0] - Mf, 1e-6, P_FIXED - tau, xtol=1e-12)
    ts = np.linspace(0, P_FIXED - tau, 20001)
    T2_max = max(max(heat(x0, t)[1] for t in np.linspace(0, tau, 201)), max(cool(x_tau, t)[1] for t in ts)) + T_amb

    r = wire_cycles(a, 0.0, P_FIXED, model="lumped", dt=1e-3, tol_C=1e-4)
    assert r["model"] == "lumped" and r["converged"] and r["sustainable"] is True
    assert r["energy_per_cycle_J"] == pytest.approx(P0 * tau, rel=2e-3)
    assert r["activation_time_s"] == pytest.approx(tau, abs=5e-3)
    assert r["deactivation_time_s"] == pytest.approx(delta, rel=2e-3)
    assert r["T1_start_C"] == pytest.approx(x0[0] + T_amb, abs=5e-3)
    assert r["T2_start_C"] == pytest.approx(x0[1] + T_amb, abs=5e-3)
    assert r["T2_max_C"] == pytest.approx(T2_max, abs=5e-3)
    # the first cycle, from ambient, is far from it: the detection had something to find
    assert r["first"]["energy_per_cycle_J"] > 1.1 * P0 * tau
    assert r["cycles_to_steady"] > 5
    assert r["state_change_C"] <= 1e-4 and r["state_to_go_C"] <= 1e-4


def test_back_to_back_steady_state_matches_the_closed_form():
    """Back to back a cycle starts at T1 = M_f* and ends when T1 returns to it: unknowns
    T2 at the start, the activation time tau and the deactivation time delta."""
    a = LINEAR
    A, b, P0 = _linear_system(a)
    heat, cool = _flow(A, b, P0)
    Af, Mf = a.A_f_star - a.T_amb, a.M_f_star - a.T_amb

    def eqs(z):
        T2_0, tau, delta = z
        x_tau = heat(np.array([Mf, T2_0]), tau)
        x_end = cool(x_tau, delta)
        return [x_tau[0] - Af, x_end[0] - Mf, x_end[1] - T2_0]

    T2_0, tau, delta = fsolve(eqs, [10.0, 1.0, 10.0], xtol=1e-12)
    assert np.allclose(eqs([T2_0, tau, delta]), 0.0, atol=1e-9)

    r = wire_cycles(a, 0.0, 0.0, model="lumped", dt=1e-3, tol_C=1e-4)
    assert r["converged"] and r["sustainable"] is True and r["period_mode"] == "back-to-back"
    assert r["T1_start_C"] == pytest.approx(a.M_f_star, abs=2e-3)
    assert r["T2_start_C"] == pytest.approx(T2_0 + a.T_amb, abs=5e-3)
    assert r["activation_time_s"] == pytest.approx(tau, rel=2e-3)
    assert r["deactivation_time_s"] == pytest.approx(delta, rel=2e-3)
    assert r["min_period_s"] == pytest.approx(tau + delta, rel=2e-3)
    assert r["max_cycle_rate_per_min"] == pytest.approx(60 / (tau + delta), rel=2e-3)
    assert r["energy_per_cycle_J"] == pytest.approx(P0 * tau, rel=2e-3)


def test_detector_extrapolates_a_geometric_approach_exactly():
    rho, c, tol = 0.97, 5.0, 1e-3
    det = SteadyStateDetector(tol)
    k_found = None
    for k in range(2000):
        if det.update(np.array([1.0 + c * rho**k, 2.0])):
            k_found = k
            break
    assert k_found is not None
    # the distance still to go is c rho^k: the detector's estimate is exact for a geometric series
    assert det.to_go == pytest.approx(c * rho**k_found, rel=1e-9)
    assert c * rho**k_found <= tol < c * rho ** (k_found - 1)
    # a change below the tolerance alone is not enough while the approach is slow
    assert c * rho ** (k_found - 1) * (1 - rho) < tol


def test_detector_rejects_a_nonpositive_tolerance():
    with pytest.raises(ValueError, match="tol_C"):
        SteadyStateDetector(0.0)


FAST = {"dt": 0.02, "n_sheath": 12}


def test_back_to_back_period_is_the_shortest_sustainable_one():
    a = Actuator(thickness_mm=2.0)
    b2b = wire_cycles(a, 6.0, 0.0, **FAST)
    p_min = b2b["min_period_s"]
    assert b2b["converged"] and p_min > 6.0 + b2b["activation_time_s"]
    longer = wire_cycles(a, 6.0, 1.1 * p_min, **FAST)
    shorter = wire_cycles(a, 6.0, 0.9 * p_min, **FAST)
    assert longer["converged"] and longer["sustainable"] is True
    assert longer["min_period_s"] <= 1.1 * p_min
    assert shorter["converged"] and shorter["sustainable"] is False
    assert shorter["deactivation_time_s"] is None and shorter["completed"] is False
    # held, the steady cycle travels nearly the first cycle's stroke (it re-extends at M_f*, not at
    # 25 degC); not held, the wire never re-extends that far
    assert 0.9 * longer["first"]["stroke"] < longer["stroke"] < longer["first"]["stroke"]
    assert shorter["stroke"] < 0.95 * longer["stroke"]


def test_energy_balance_of_the_steady_cycle():
    """At the periodic steady state the heat stored returns to where it was: the electrical
    energy of a cycle leaves to the air (latent heat cancels over a whole cycle)."""
    r = wire_cycles(Actuator(thickness_mm=4.0), 6.0, 25.0, tol_C=1e-3, **FAST)
    assert r["converged"] and r["sustainable"]
    assert r["heat_to_air_J"] == pytest.approx(r["energy_per_cycle_J"], rel=2e-3)
    first = r["first"]
    assert first["heat_to_air_J"] < 0.5 * first["energy_per_cycle_J"]  # the first cycle stores most


def test_bad_inputs_name_the_field():
    for kw, field in (
        ({"period_s": -1.0}, "period_s"),
        ({"period_s": 0.05}, "period_s"),
        ({"period_s": 20.0, "hold_s": 700.0}, "hold_s"),
        ({"period_s": 20.0, "t0": 99.0}, "t0"),
    ):
        kw = {"hold_s": 0.0, **kw}
        with pytest.raises(ValueError, match=field):
            wire_cycles(Actuator(thickness_mm=2.0), **kw)


def _cli(*args: str) -> subprocess.CompletedProcess:
    code = "import sys; from orca_ctrl.cli import main; sys.argv[0] = 'orca-ctrl'; main()"
    return subprocess.run([sys.executable, "-c", code, *args], check=False, capture_output=True, text=True, timeout=120)


def test_cli_json_reports_every_cycle_and_the_steady_state():
    r = _cli(
        "scene",
        "wire-cycles",
        "--period",
        "30",
        "--hold-s",
        "6",
        "--thickness-mm",
        "2",
        "--dt",
        "0.02",
        "--n-sheath",
        "12",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    for k in ("energy_per_cycle_J", "T2_max_C", "deactivation_time_s", "cycles_to_steady", "sustainable"):
        assert k in d, k
    assert len(d["cycles"]) == d["cycles_to_steady"] == d["cycles_run"]
    for c in d["cycles"]:
        assert {"energy_per_cycle_J", "T2_max_C", "deactivation_time_s", "completed"} <= set(c)
    assert d["cycles"][-1]["energy_per_cycle_J"] == d["energy_per_cycle_J"]
    direct = wire_cycles(Actuator(thickness_mm=2.0), 6.0, 30.0, dt=0.02, n_sheath=12)
    assert d["energy_per_cycle_J"] == pytest.approx(direct["energy_per_cycle_J"], rel=1e-12)
    assert d["sustainable"] is direct["sustainable"]
    b2b = _cli(
        "scene",
        "wire-cycles",
        "--period",
        "min",
        "--hold-s",
        "0",
        "--thickness-mm",
        "2",
        "--dt",
        "0.02",
        "--n-sheath",
        "12",
        "--json",
    )
    assert b2b.returncode == 0, b2b.stderr
    assert json.loads(b2b.stdout)["period_mode"] == "back-to-back"


@pytest.mark.parametrize(
    "args, expect",
    [
        (("--period", "-3"), "--period"),
        (("--period", "soon"), "--period"),
        (("--period", "20", "--rc", "0.5"), "--rc"),
        (("--period", "20", "--tol-C", "0"), "--tol-C"),
    ],
)
def test_cli_bad_input_exits_2(args, expect):
    r = _cli("scene", "wire-cycles", "--hold-s", "0", *args, "--json")
    assert r.returncode == 2, r.stderr
    assert expect in r.stderr and r.stdout == ""


def test_back_to_back_that_never_cools_to_M_f_is_not_sustainable():
    """An ambient above M_f*: the wire can never finish its martensitic transformation, so no
    period is sustainable; the run stops after the first cycle and says so."""
    base = Actuator(thickness_mm=2.0)
    a = Actuator(thickness_mm=2.0, T_amb=base.M_f_star + 2.0)
    r = wire_cycles(a, 0.0, 0.0, cycle_t_max=120.0, **FAST)
    assert r["sustainable"] is False and r["converged"] is False
    assert r["cycles_run"] == 1 and r["cycles_to_steady"] is None
    assert r["completed"] is False and r["deactivation_time_s"] is None
    assert r["min_period_s"] is None and r["max_cycle_rate_per_min"] is None
    assert r["period_s"] == pytest.approx(120.0, abs=FAST["dt"])
    # the same actuator at the ordinary ambient cools and is sustainable back to back
    ok = wire_cycles(base, 0.0, 0.0, **FAST)
    assert ok["sustainable"] is True and ok["converged"] is True


def test_detector_state_carries_the_transformation_not_only_the_temperatures():
    """A settled temperature field over a martensite fraction that still creeps is not a
    periodic steady state: the detector must keep cycling (a T-only detector would stop)."""
    from sim_plant.physics.layout import P_A_F, P_A_S, P_EPS_L, S_EPS, S_XI_S, S_XI_T
    from sim_plant.plant import WirePlant
    from sim_plant.scenes.wire_cycles import cycle_state

    plant = WirePlant(Actuator(thickness_mm=2.0), model="radial", dt=0.02, n_sheath=12)
    plant.reset()
    span = plant.p[P_A_F] - plant.p[P_A_S]
    x0 = cycle_state(plant)
    assert x0.size == plant.T.size + 3
    assert x0[plant.T.size :] == pytest.approx(
        [plant.s[S_XI_S] * span, plant.s[S_XI_T] * span, plant.s[S_EPS] / plant.p[P_EPS_L] * span], rel=1e-12
    )
    tol = 0.01
    t_only, full = SteadyStateDetector(tol), SteadyStateDetector(tol)
    xi0 = plant.s[S_XI_S]
    stopped_t, stopped_full = None, None
    for k in range(200):
        plant.s[S_XI_S] = xi0 - 0.05 * (1 - 0.9**k)  # creeps by 0.5 % of a fraction per cycle, late on
        if t_only.update(plant.T.copy()) and stopped_t is None:
            stopped_t = k
        if full.update(cycle_state(plant)) and stopped_full is None:
            stopped_full = k
    assert stopped_t == 1  # the temperatures never move
    # the fraction's remaining drift 0.05 * 0.9^k, in degC of transformation, is below tol only late on
    k_expect = next(k for k in range(1, 200) if 0.05 * 0.9**k * span <= tol)
    assert stopped_full == k_expect


# -- limits at their edges: at the limit accepted, one ulp (or one count) beyond refused -----

EDGE_FAST = {"dt": 0.01, "n_sheath": 4, "max_cycles": 1, "t_max": 1.0, "per_cycle": False}
_A2 = Actuator(thickness_mm=2.0)
BELOW, ABOVE = -math.inf, math.inf
# field, limit, direction outside, the other settings of the call
EDGES = [
    ("period_s", 0.1, BELOW, {"hold_s": 0.0}),
    ("period_s", 3600.0, ABOVE, {"hold_s": 0.0}),
    ("hold_s", 0.0, BELOW, {"period_s": 20.0}),
    ("hold_s", 600.0, ABOVE, {"period_s": 0.0}),
    ("t0", -20.0, BELOW, {"hold_s": 0.0, "period_s": 20.0}),
    ("t0", 80.0, ABOVE, {"hold_s": 0.0, "period_s": 20.0}),
    ("tol_C", 10.0, ABOVE, {"hold_s": 0.0, "period_s": 20.0}),
]


@pytest.mark.parametrize("field, limit, out, other", EDGES)
def test_limits_at_just_inside_and_just_outside(field, limit, out, other):
    inside = np.nextafter(limit, -out)
    for v in (limit, inside):
        r = wire_cycles(_A2, **{**other, field: float(v)}, **EDGE_FAST)
        assert r["cycles_run"] == 1
    with pytest.raises(ValueError, match=rf"^{field}: .*\[|^{field}: .*\]"):
        wire_cycles(_A2, **{**other, field: float(np.nextafter(limit, out))}, **EDGE_FAST)


def test_open_and_counted_limits():
    # tol_C is open at 0: the smallest positive value is a tolerance, 0 is not
    assert wire_cycles(_A2, 0.0, 20.0, tol_C=float(np.nextafter(0.0, 1.0)), **EDGE_FAST)["cycles_run"] == 1
    with pytest.raises(ValueError, match=r"^tol_C: must be in \(0, 10\] degC"):
        wire_cycles(_A2, 0.0, 20.0, tol_C=0.0, **EDGE_FAST)
    # a fixed period just above 0 is neither back to back nor a period of at least 0.1 s
    with pytest.raises(ValueError, match=r"^period_s: .*\[0\.1, 3600\]"):
        wire_cycles(_A2, 0.0, float(np.nextafter(0.0, 1.0)), **EDGE_FAST)
    fast = {k: v for k, v in EDGE_FAST.items() if k != "max_cycles"}
    for n in (1, 2, 99_999, 100_000):
        assert wire_cycles(_A2, 0.0, 20.0, max_cycles=n, **fast)["cycles_run"] == 1  # t_max ends it
    for n in (0, 100_001):
        with pytest.raises(ValueError, match=r"^max_cycles: must be in \[1, 100000\]"):
            wire_cycles(_A2, 0.0, 20.0, max_cycles=n, **fast)


def _cli_inproc(*args: str):
    from typer.testing import CliRunner

    from orca_ctrl.cli import app

    return CliRunner().invoke(app, ["scene", "wire-cycles", *args])


CLI_FAST = ("--dt", "0.01", "--n-sheath", "4", "--t-max", "1", "--steady-only", "--json")
CLI_EDGES = [  # option, limit, direction outside, range as the message prints it, the other options
    ("--period", 0.1, BELOW, "[0.1, 3600]", ("--hold-s", "0")),
    ("--period", 3600.0, ABOVE, "[0.1, 3600]", ("--hold-s", "0")),
    ("--hold-s", 0.0, BELOW, "[0, 600]", ("--period", "20")),
    ("--hold-s", 600.0, ABOVE, "[0, 600]", ("--period", "min")),
    ("--t0", -20.0, BELOW, "[-20, 80]", ("--period", "20", "--hold-s", "0")),
    ("--t0", 80.0, ABOVE, "[-20, 80]", ("--period", "20", "--hold-s", "0")),
    ("--tol-C", 10.0, ABOVE, "(0, 10]", ("--period", "20", "--hold-s", "0")),
    ("--max-cycles", 1, BELOW, "[1, 100000]", ("--period", "20", "--hold-s", "0")),
    ("--max-cycles", 100_000, ABOVE, "[1, 100000]", ("--period", "20", "--hold-s", "0")),
]


@pytest.mark.parametrize("opt, limit, out, rng, other", CLI_EDGES)
def test_cli_limits_exit_2_naming_the_option_and_range(opt, limit, out, rng, other):
    if isinstance(limit, int):
        ok, bad = (limit, limit - int(math.copysign(1, out))), limit + int(math.copysign(1, out))
    else:
        ok, bad = (limit, float(np.nextafter(limit, -out))), float(np.nextafter(limit, out))
    fast = CLI_FAST if opt == "--max-cycles" else ("--max-cycles", "1", *CLI_FAST)
    for v in ok:
        r = _cli_inproc(*other, opt, repr(v), *fast)
        assert r.exit_code == 0, (v, r.output)
        assert json.loads(r.stdout)["cycles_run"] == 1  # at --t-max 1 or --max-cycles 1
    r = _cli_inproc(*other, opt, repr(bad), *fast)
    assert r.exit_code == 2, (bad, r.output)
    assert opt in r.stderr and rng in r.stderr and r.stdout == ""
