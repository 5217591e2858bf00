"""The design summary, computed from the results tables: every figure and every ranking in
it is a value of the tables, put into words here, so the text cannot drift from the data.

A finding is our statement, the source's conclusion where it has one, and a verdict that
is computed too (a ranking compared with the source's ranking, a value with the source's
value) with the reason for a disagreement, itself stated from the tables.

Inputs: the wire-cycle table (one activation, hold, deactivation and reset per run, from
25 or 56 degC) and, optionally, the wire-cycles table (the same routine repeated back to
back to its periodic steady state).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..scenes.protocol import T_AH
from ..scenes.wire_cycle import V_ACT
from .grid import REALISTIC_RC

T_COLD, T_WARM = 25.0, 56.0


@dataclass
class Finding:
    title: str
    text: str
    source: str | None = None
    verdict: str | None = None  # "agrees" | "disagrees" | None (no source conclusion)
    why: str | None = None
    values: dict = field(default_factory=dict)  # the figures the text states, for tests

    def markdown(self) -> str:
        out = [f"**{self.title}.** {self.text}"]
        if self.source:
            line = f"*Source:* {self.source}"
            if self.verdict:
                line += f" — **{self.verdict}**" + (f": {self.why}" if self.why else ".")
            out.append(line)
        return "\n\n".join(out)


def g(x: float, nd: int = 3) -> str:
    """A figure as the summary prints it."""
    if x is None or not math.isfinite(x):
        return "–"
    if abs(x) >= 10**nd:
        return f"{x:.0f}"  # 1610, not 1.61e+03
    return f"{x:.{nd}g}"


def _med(a) -> float:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else math.nan


def _max(a) -> float:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else math.nan


def _mean(a) -> float:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else math.nan


def _rng(a) -> tuple[float, float]:
    a = np.asarray(a, float)
    a = a[np.isfinite(a)]
    return (float(a.min()), float(a.max())) if a.size else (math.nan, math.nan)


SAME_REL = 0.01  # two figures within 1 % of the larger are the same to the summary


def _same(a: float, b: float) -> bool:
    return abs(a - b) <= SAME_REL * max(abs(a), abs(b))


def _more(a: float, b: float, more: str, less: str, same: str = "changes nothing") -> str:
    """The word for a against b (within SAME_REL either way is no change)."""
    if not (math.isfinite(a) and math.isfinite(b)) or _same(a, b):
        return same
    return more if a > b else less


def ranking(values: dict[float, float], unit: str, label: str = "mm") -> tuple[list[float], str]:
    """Keys ordered by value (smallest first) and the ranking as text: "<" between
    neighbours that differ, "≈" between neighbours the summary counts as the same."""
    keys = sorted((k for k in values if math.isfinite(values[k])), key=lambda k: values[k])
    text = ""
    for i, k in enumerate(keys):
        if i:
            text += " ≈ " if _same(values[keys[i - 1]], values[k]) else " < "
        text += f"{k:g} {label} ({g(values[k])} {unit})"
    return keys, text


class Tables:
    """Masks and columns of the two tables the findings read."""

    def __init__(self, cyc: dict[str, np.ndarray], cycles: dict[str, np.ndarray] | None = None):
        from ..actuator import Actuator

        self.c = cyc
        self.y = cycles
        ok = np.array([e is None for e in cyc["error"]])
        rc = cyc["rc"]
        self.ok = ok
        self.band = ok & (rc >= REALISTIC_RC[0] * (1 - 1e-9)) & (rc <= REALISTIC_RC[1] * (1 + 1e-9))
        self.cold = ok & (cyc["t0"] == T_COLD)
        self.warm = ok & (cyc["t0"] == T_WARM)
        self.tms = [float(t) for t in np.unique(cyc["thickness_mm"])]
        self.ks = np.unique(cyc["k_matrix"])
        self.rcs = np.unique(rc)
        sig = np.unique(cyc["sigma"])
        if len(sig) != 1:
            raise ValueError(f"summary: one stress per table (got {sig.tolist()})")
        self.act = Actuator(sigma=float(sig[0]))
        self.Mf_star, self.Af_star, self.Mf = self.act.M_f_star, self.act.A_f_star, self.act.wire.M_f
        if cycles is not None:
            okc = np.array([e is None for e in cycles["error"]]) & np.array([v is True for v in cycles["converged"]])
            rcy = cycles["rc"]
            self.y_ok = okc & (cycles["period"] == 0.0)
            self.y_band = self.y_ok & (rcy >= REALISTIC_RC[0] * (1 - 1e-9)) & (rcy <= REALISTIC_RC[1] * (1 + 1e-9))

    def tm(self, t: float) -> np.ndarray:
        return self.c["thickness_mm"] == t


def _plateau(T: Tables) -> Finding:
    c = T.c
    hi = T.ok & (c["rc"] == T.rcs[-1])
    e_c, e_w = c["activation_energy_J"][hi & T.cold], c["activation_energy_J"][hi & T.warm]
    e_c = e_c[np.isfinite(e_c)]
    if e_c.size == 0 or T.rcs[-1] <= REALISTIC_RC[1]:
        return None  # the plateau is a finding about contact far above the band
    mean_c = float(np.mean(e_c))
    cv = float(np.std(e_c) / mean_c)
    lo, hi_ = _rng(e_c)
    agrees = abs(mean_c - 14.0) / 14.0 < 0.1 and cv < 0.01
    return Finding(
        "The insulated-wire plateau",
        f"At the highest contact resistance (R_c = {T.rcs[-1]:g} K m²/W) the activation energy from 25 °C is "
        f"{g(mean_c, 4)} J for every k_m, h, t_M and t_H (range {g(lo, 6)}–{g(hi_, 6)} J, coefficient of "
        f"variation {g(cv, 2)}); "
        f"activation takes {g(_med(c['activation_time_s'][hi & T.cold]))} s (median). The wire heats alone: "
        f"from a 56 °C start the same plateau is {g(_med(e_w))} J.",
        "activation energy flat at about 14 J where the contact resistance is highest",
        "agrees" if agrees else "disagrees",
        None if agrees else f"our plateau is {g(mean_c)} J",
        {"plateau_mean_J": mean_c, "plateau_min_J": lo, "plateau_max_J": hi_, "plateau_warm_J": _med(e_w)},
    )


def _activation(T: Tables) -> Finding:
    c = T.c
    E, ta, T2a = c["activation_energy_J"], c["activation_time_s"], c["T2_after_activation_C"]
    rows = []
    vals = {}
    for t in T.tms:
        m = T.band & T.tm(t)
        vals[t] = (
            _med(E[m & T.cold]),
            _med(ta[m & T.cold]),
            _med(ta[m & T.warm]),
            _med(T2a[m & T.cold]),
            _rng(T2a[m & T.cold])[1],
            _med(E[m & T.warm]),
        )
        rows.append(
            f"{t:g} mm: {g(vals[t][0])} J and {g(vals[t][1])} s from 25 °C, {g(vals[t][5])} J and "
            f"{g(vals[t][2])} s from 56 °C, T2 at the end of activation {g(vals[t][3])} °C "
            f"(at most {g(vals[t][4])} °C)"
        )
    e = [v[0] for v in vals.values()]
    spread = max(e) / min(e) - 1
    lo, hi = _rng(E[T.band & T.cold])
    k0, k1 = T.band & T.cold & (c["k_matrix"] == T.ks[0]), T.band & T.cold & (c["k_matrix"] == T.ks[-1])
    return Finding(
        "Activation in the realistic band",
        f"With R_c {REALISTIC_RC[0]:g}–{REALISTIC_RC[1]:g} K m²/W, activation ({V_ACT:g} V until T1 = A_f* = "
        f"{T.Af_star:.1f} °C) takes {g(lo)}–{g(hi)} J from 25 °C; medians by sheath thickness: "
        + "; ".join(rows)
        + f". The medians of the three thicknesses differ by {100 * spread:.1f} %: the wire "
        f"reaches A_f* before its heat gets far into the sheath, so the sheath mean warms by "
        f"{g(max(v[3] for v in vals.values()) - 25.0, 2)} °C at most (median). A more conductive matrix "
        f"{_more(_med(E[k1]), _med(E[k0]), 'costs more', 'costs less')}: median {g(_med(E[k0]))} J at "
        f"k_m = {T.ks[0]:g} against {g(_med(E[k1]))} J at k_m = {T.ks[-1]:g} W/(m K).",
        values={"band_energy_cold_J": (lo, hi), **{f"act_{t:g}": v for t, v in vals.items()}},
    )


def _interface(T: Tables) -> Finding:
    c = T.c
    keys = ["k_matrix", "h", "hold_s", "thickness_mm", "t0"]
    ref = min(T.rcs, key=lambda r: abs(r - REALISTIC_RC[0]))
    groups: dict[tuple, dict[float, int]] = {}
    for i in np.flatnonzero(T.ok):
        groups.setdefault(tuple(c[a][i] for a in keys), {})[c["rc"][i]] = i
    E = c["activation_energy_J"]
    r = np.array([E[gr[T.rcs[0]]] / E[gr[ref]] for gr in groups.values() if T.rcs[0] in gr and ref in gr])
    if r.size == 0 or ref == T.rcs[0]:
        return None
    by = {}
    for t in T.tms:
        by[t] = _med(
            [
                E[gr[T.rcs[0]]] / E[gr[ref]]
                for key, gr in groups.items()
                if key[3] == t and key[0] == T.ks[-1] and T.rcs[0] in gr and ref in gr
            ]
        )
    worst = int(np.nanargmax(np.where(T.ok, E, np.nan)))
    return Finding(
        "A better interface costs activation energy",
        f"At R_c = {T.rcs[0]:g} the activation energy is higher than at {ref:g} K m²/W in {int((r > 1).sum())} of "
        f"{r.size} matched runs (same k_m, h, t_H, t_M, T_0; median ×{g(_med(r))}, up to ×{g(float(r.max()))}): "
        f"the sheath takes the heat the wire needs. At k_m = {T.ks[-1]:g} W/(m K) the median ratio is "
        + ", ".join(f"×{g(v)} at {t:g} mm" for t, v in by.items())
        + ". The costliest run takes "
        f"{g(E[worst], 4)} J and {g(c['activation_time_s'][worst])} s (k_m {c['k_matrix'][worst]:g}, "
        f"R_c {c['rc'][worst]:g}, t_M {c['thickness_mm'][worst]:g} mm, h {c['h'][worst]:g}, "
        f"T_0 {c['t0'][worst]:g} °C).",
        values={"ratio_median": _med(r), "ratio_max": float(r.max())},
    )


def _holding(T: Tables) -> Finding:
    c = T.c
    H = c["holding_energy_J"]
    holds = [float(h) for h in np.unique(c["hold_s"]) if h > 0]
    if not holds:
        return None
    parts = []
    vals = {}
    for th in holds:
        for t0, m0 in ((T_COLD, T.cold), (T_WARM, T.warm)):
            m = T.band & m0 & (c["hold_s"] == th)
            per_t = {t: _med(H[m & T.tm(t)]) for t in T.tms}
            vals[(th, t0)] = per_t
            parts.append(
                f"t_H = {th:g} s from {t0:g} °C: " + ", ".join(f"{g(v)} J at {t:g} mm" for t, v in per_t.items())
            )
    th = holds[-1]
    m = T.band & T.cold & (c["hold_s"] == th)
    k0, k1 = _med(H[m & (c["k_matrix"] == T.ks[0])]), _med(H[m & (c["k_matrix"] == T.ks[-1])])
    hi_rc = T.ok & T.cold & (c["hold_s"] == th) & (c["rc"] == T.rcs[-1])
    lo_rc = T.ok & T.cold & (c["hold_s"] == th) & (c["rc"] == T.rcs[0])
    return Finding(
        "Holding energy",
        f"Holding T1 just above M_s* + T_AH = {T.act.M_s_star + T_AH:.1f} °C with the A_H law costs, in the realistic "
        "band (medians over k_m and h): "
        + "; ".join(parts)
        + f". Over a {th:g} s hold from 25 °C it "
        + _more(k1, k0, "rises", "falls", "does not change")
        + f" with conductivity ({g(k0)} J at k_m = {T.ks[0]:g}, "
        f"{g(k1)} J at {T.ks[-1]:g} W/(m K)) and "
        + _more(_med(H[lo_rc]), _med(H[hi_rc]), "rises", "falls", "does not change")
        + " with a better "
        f"interface: median {g(_med(H[lo_rc]))} J at R_c = {T.rcs[0]:g} against {g(_med(H[hi_rc]))} J at "
        f"the highest, R_c = {T.rcs[-1]:g}. From 56 °C the hold costs "
        + _more(
            _mean([v for (th_, t0), pt in vals.items() if t0 == T_WARM for v in pt.values()]),
            _mean([v for (th_, t0), pt in vals.items() if t0 == T_COLD for v in pt.values()]),
            "more",
            "less",
            "the same",
        )
        + " than from 25 °C: the warm sheath takes less of the wire's heat.",
        values={"holding": vals},
    )


def _deactivation(T: Tables) -> Finding:
    c = T.c
    D = c["deactivation_time_s"]
    lo_c, hi_c = _rng(D[T.band & T.cold])
    lo_w, hi_w = _rng(D[T.band & T.warm])
    hi = T.ok & T.cold & (c["rc"] == T.rcs[-1])
    k0 = {t: _med(D[T.band & T.cold & T.tm(t) & (c["k_matrix"] == T.ks[0])]) for t in T.tms}
    k1 = {t: _med(D[T.band & T.cold & T.tm(t) & (c["k_matrix"] == T.ks[-1])]) for t in T.tms}
    return Finding(
        "Deactivation times",
        f"Deactivation (power off until T1 = M_f* = {T.Mf_star:.1f} °C) takes {g(lo_c)}–{g(hi_c)} s in the realistic "
        f"band from 25 °C and {g(lo_w)}–{g(hi_w)} s from 56 °C; {g(_rng(D[hi])[0])}–{g(_rng(D[hi])[1])} s at "
        f"the highest contact resistance (R_c = {T.rcs[-1]:g}). Conductivity "
        + (
            "shortens"
            if all(k1[t] < k0[t] for t in T.tms)
            else "lengthens"
            if all(k1[t] > k0[t] for t in T.tms)
            else "changes"
        )
        + f" it (median, k_m {T.ks[0]:g} → {T.ks[-1]:g}: "
        + ", ".join(f"{g(k0[t])} → {g(k1[t])} s at {t:g} mm" for t in T.tms)
        + ").",
        values={"band_cold_s": (lo_c, hi_c), "band_warm_s": (lo_w, hi_w)},
    )


def _reset(T: Tables) -> Finding:
    c = T.c
    R = c["reset_time_s"]
    per_t = {t: _med(R[T.band & T.cold & T.tm(t)]) for t in T.tms}
    k0 = {t: _med(R[T.band & T.cold & T.tm(t) & (c["k_matrix"] == T.ks[0])]) for t in T.tms}
    k1 = {t: _med(R[T.band & T.cold & T.tm(t) & (c["k_matrix"] == T.ks[-1])]) for t in T.tms}
    n_warm_reset = int(np.isfinite(R[T.warm]).sum())
    return Finding(
        "Reset",
        f"The reset step runs on from M_f* down to the reset target T1 = M_f = {T.Mf:g} °C (the martensite finish "
        f"temperature at zero stress), only from a 25 °C start ({n_warm_reset} runs from 56 °C have one). In the "
        "realistic band its median is "
        + ", ".join(f"{g(v)} s at {t:g} mm" for t, v in per_t.items())
        + f"; conductivity (k_m {T.ks[0]:g} → {T.ks[-1]:g}) changes it "
        + ", ".join(f"{g(k0[t])} → {g(k1[t])} s at {t:g} mm" for t in T.tms)
        + ".",
        values={"reset_median_s": per_t},
    )


def _overheating(T: Tables) -> Finding:
    c = T.c
    T2h = c["T2_after_holding_C"]
    hot = T.cold & (T2h >= T.Mf_star)
    n_cold = int(T.cold.sum())
    by_t = {t: int((hot & T.tm(t)).sum()) for t in T.tms}
    rc_hot = c["rc"][hot]
    # which band edge comes closest to overheating: the highest T2 after holding in each edge row
    lo_row = T.cold & np.isclose(c["rc"], REALISTIC_RC[0])
    hi_row = T.cold & np.isclose(c["rc"], REALISTIC_RC[1])
    edge = {t: (_max(T2h[lo_row & T.tm(t)]), _max(T2h[hi_row & T.tm(t)])) for t in T.tms}
    if not all(math.isfinite(x) for v in edge.values() for x in v):
        return None
    closer = (
        "low"
        if all(v[0] >= v[1] for v in edge.values())
        else "high"
        if all(v[1] >= v[0] for v in edge.values())
        else "either"
    )
    band_hot = int((hot & T.band).sum())
    warm_hot = T.warm & (T2h >= T.Mf_star)
    warm_band_hot = int((warm_hot & T.band).sum())
    if not hot.any():
        where = "No run from 25 °C overheats"
    elif band_hot:
        where = "The region reaches into the band"
    elif rc_hot.max() < REALISTIC_RC[0]:
        where = "The region lies below the band"
    elif rc_hot.min() > REALISTIC_RC[1]:
        where = "The region lies above the band"
    else:
        where = "The region lies on both sides of the band"
    if closer == "either":
        edges = (
            f"neither edge comes closest at every thickness, the highest T2 after holding being, at the low "
            f"(R_c {REALISTIC_RC[0]:g}) / high (R_c {REALISTIC_RC[1]:g}) edge, "
            + ", ".join(f"{g(v[0])} / {g(v[1])} °C at {t:g} mm" for t, v in edge.items())
        )
    else:
        i = 0 if closer == "low" else 1
        edges = (
            f"the band's {closer} edge (R_c {REALISTIC_RC[i]:g}) comes closest, its highest T2 after holding "
            "being "
            + ", ".join(f"{g(v[i])} °C at {t:g} mm" for t, v in edge.items())
            + " (the other edge: "
            + ", ".join(g(v[1 - i]) + " °C" for v in edge.values())
            + ")"
        )
    text = (
        f"A run overheats when the sheath mean T2 ends the hold at or above M_f* = {T.Mf_star:.1f} °C: the wire "
        "cannot finish its martensitic transformation until the sheath has cooled. From 25 °C, "
        f"{int(hot.sum())} of {n_cold} runs do ({100 * hot.sum() / max(n_cold, 1):.1f} %), "
        + ", ".join(f"{n} at {t:g} mm" for t, n in by_t.items())
        + (
            f", all at R_c <= {rc_hot.max():g} K m²/W and k_m >= {c['k_matrix'][hot].min():g} W/(m K)"
            if hot.any()
            else ""
        )
        + f"; the highest T2 after holding is {g(_max(T2h[T.cold]))} °C. "
        f"{where}: {edges}; "
        + f"{band_hot} runs in the band overheat from 25 °C. From a 56 °C start, {T.Mf_star - T_WARM:.2f} °C below "
        "M_f*, the hold "
        f"pushes {int(warm_hot.sum())} runs over it, {warm_band_hot} of them in the band."
    )
    return Finding(
        "Overheating",
        text,
        "reports overheating regions on the sheath-temperature maps",
        None,
        None,
        {"hot_cold": int(hot.sum()), "closer_edge": closer, "edge_T2": edge, "band_hot": band_hot},
    )


def _single_cooldown(T: Tables) -> Finding:
    c = T.c
    cd = {
        t: _med(c["deactivation_time_s"][T.band & T.cold & T.tm(t)])
        + _med(c["reset_time_s"][T.band & T.cold & T.tm(t)])
        for t in T.tms
    }
    order, text = ranking(cd, "s")
    return Finding(
        "One activation from 25 °C",
        f"For a single activation from a cold actuator the cool-down (median deactivation + median reset, realistic "
        f"band) ranks {text}. This is the case of a first stroke; it says nothing about repeated cycling, where the "
        "sheath starts warm.",
        values={"order": order, "cooldown_s": cd},
    )


SOURCE_CYCLING = "for repeated cycling thinner is better: from a warm 56 °C start, 4 mm first and 15 mm last"
SOURCE_ORDER = [4.0, 2.0, 15.0]


def _warm_proxy(T: Tables) -> Finding:
    c = T.c
    if not set(SOURCE_ORDER) <= set(T.tms):
        return None  # the source ranked 2, 4 and 15 mm
    d = {t: _med(c["deactivation_time_s"][T.band & T.warm & T.tm(t)]) for t in T.tms}
    order, text = ranking(d, "s")
    agrees = order[0] == SOURCE_ORDER[0] and order[-1] == SOURCE_ORDER[-1]
    return Finding(
        "Repeated cycling, the source's way (a uniform 56 °C start)",
        f"Starting the whole actuator at 56 °C, the median deactivation time in the realistic band ranks {text}.",
        SOURCE_CYCLING,
        "agrees" if agrees else "disagrees",
        None if agrees else "our ranking from 56 °C differs (see the table)",
        {"order": order, "deact_warm_s": d},
    )


def _steady_cycling(T: Tables) -> list[Finding]:
    if T.y is None:
        return []
    y = T.y
    out = []
    C2 = {}
    from ..actuator import Actuator
    from ..physics.layout import P_C2

    for t in T.tms:
        C2[t] = float(Actuator(thickness_mm=t, sigma=T.act.sigma).to_params()[P_C2])
    k_ref = 0.28
    for hold in np.unique(y["hold_s"][T.y_ok]):
        for h in np.unique(y["h"][T.y_ok]):
            m = T.y_band & (y["hold_s"] == hold) & (y["h"] == h)
            per = {t: _med(y["min_period_s"][m & (y["thickness_mm"] == t)]) for t in T.tms}
            en = {t: _med(y["energy_per_cycle_J"][m & (y["thickness_mm"] == t)]) for t in T.tms}
            T2s = {t: _med(y["T2_start_C"][m & (y["thickness_mm"] == t)]) for t in T.tms}
            ncyc = {t: _med(y["cycles_to_steady"][m & (y["thickness_mm"] == t)]) for t in T.tms}
            order, text = ranking(per, "s")
            e_text = ranking(en, "J")[1]
            if not set(SOURCE_ORDER) <= set(order):
                continue
            agrees = order[0] == SOURCE_ORDER[0] and order[-1] == SOURCE_ORDER[-1]
            # why the 56 degC start ranks otherwise: it puts the whole sheath at 56 degC, next to M_f*;
            # cycled, a sheath settles at its own mean temperature at the start of a cycle
            q56 = {t: C2[t] * (T_WARM - T.act.T_amb) for t in T.tms}
            qss = {t: C2[t] * (T2s[t] - T.act.T_amb) for t in T.tms}
            why = None
            if not agrees:
                gap = {t: T_WARM - T2s[t] for t in T.tms}
                t_far = max(gap, key=gap.get)
                t_near = min(gap, key=gap.get)
                why = (
                    f"the 56 °C start puts the whole sheath {T.Mf_star - T_WARM:.2f} °C below M_f*, so the wire "
                    "sheds its heat into a sheath that is everywhere at the transformation, and the thicker the "
                    "sheath the farther that heat has to go. Cycled, a sheath settles at its own temperature: "
                    "its mean at the start of a steady cycle is "
                    + ", ".join(f"{g(T2s[t])} °C at {t:g} mm" for t in T.tms)
                    + f". The 56 °C proxy is {'close' if abs(gap[t_near]) < 1.0 else 'off by ' + g(gap[t_near], 2) + ' °C'} "
                    f"for the {t_near:g} mm sheath and {g(gap[t_far], 2)} °C too warm for the {t_far:g} mm one: it "
                    f"gives the {t_far:g} mm sheath {g(q56[t_far] - qss[t_far])} J more heat than it carries when "
                    "cycled (its capacity and larger outer surface keep it cooler), and so ranks it last where "
                    "the cycling itself ranks it "
                    + ("first" if order[0] == t_far else f"at place {order.index(t_far) + 1}")
                    + "."
                )
            hot = m & (y["T2_max_C"] >= T.Mf_star)
            rcy = y["rc"]
            hot_by = {t: int((hot & (y["thickness_mm"] == t)).sum()) for t in T.tms}
            n_by = {t: int((m & (y["thickness_mm"] == t)).sum()) for t in T.tms}
            edges = {
                lab: {t: int((hot & (y["thickness_mm"] == t) & np.isclose(rcy, v)).sum()) for t in T.tms}
                for lab, v in (("low", REALISTIC_RC[0]), ("high", REALISTIC_RC[1]))
            }
            n_edge = {t: int((m & (y["thickness_mm"] == t) & np.isclose(rcy, REALISTIC_RC[0])).sum()) for t in T.tms}
            hot_text = (
                "; the sheath mean reaches M_f* during the steady cycle in "
                + ", ".join(f"{hot_by[t]} of {n_by[t]} band designs at {t:g} mm" for t in T.tms)
                + " (at the band's low edge R_c "
                + f"{REALISTIC_RC[0]:g}: "
                + ", ".join(f"{edges['low'][t]} of {n_edge[t]}" for t in T.tms)
                + "; at its high edge R_c "
                + f"{REALISTIC_RC[1]:g}: "
                + ", ".join(f"{edges['high'][t]} of {n_edge[t]}" for t in T.tms)
                + ")"
            )
            out.append(
                Finding(
                    f"Repeated cycling at the periodic steady state (t_H = {hold:g} s, h = {h:g} W/(m² K))",
                    f"Cycled back to back until the periodic steady state (the state at the start of a cycle, temperatures "
                    f"and the wire's transformation, changing by at most the sweep's tolerance, --tol-C, from one cycle to the next; median {', '.join(f'{g(ncyc[t])} cycles at {t:g} mm' for t in T.tms)}), "
                    f"the shortest sustainable period in the realistic band ranks {text}, and the energy per cycle "
                    f"{e_text}" + hot_text + ".",
                    SOURCE_CYCLING,
                    "agrees" if agrees else "disagrees",
                    why,
                    {
                        "order": order,
                        "period_s": per,
                        "energy_J": en,
                        "T2_start_C": T2s,
                        "q56_J": q56,
                        "qss_J": qss,
                        "hot_in_band": hot_by,
                        "hot_edges": edges,
                        "hold_s": float(hold),
                        "h": float(h),
                    },
                )
            )
    # the conductive matrix in weak convection (control.md quotes the source)
    h_lo = float(np.min(y["h"][T.y_ok]))
    hold0 = float(np.min(y["hold_s"][T.y_ok]))
    mm = T.y_band & (y["h"] == h_lo) & (y["hold_s"] == hold0)
    ks = np.unique(y["k_matrix"][mm])
    k_lo = float(ks[np.argmin(abs(ks - k_ref))])
    k_hi = float(ks[np.argmin(abs(ks - 0.65))])
    first = {
        t: (
            _med(y["first_deactivation_time_s"][mm & (y["thickness_mm"] == t) & (y["k_matrix"] == k_lo)]),
            _med(y["first_deactivation_time_s"][mm & (y["thickness_mm"] == t) & (y["k_matrix"] == k_hi)]),
        )
        for t in T.tms
    }
    steady = {
        t: (
            _med(y["min_period_s"][mm & (y["thickness_mm"] == t) & (y["k_matrix"] == k_lo)]),
            _med(y["min_period_s"][mm & (y["thickness_mm"] == t) & (y["k_matrix"] == k_hi)]),
        )
        for t in T.tms
    }
    fin = [t for t in T.tms if all(math.isfinite(x) for x in (*first[t], *steady[t]))]
    speeds_first = bool(fin) and all(first[t][1] < first[t][0] for t in fin)
    slows = [t for t in fin if steady[t][1] > steady[t][0]]
    verdict = "agrees" if speeds_first and slows else "disagrees"
    out.append(
        Finding(
            f"A conductive matrix in still air (h = {h_lo:g} W/(m² K), t_H = {hold0:g} s)",
            f"Going from k_m = {k_lo:g} to {k_hi:g} W/(m K) (the grid values nearest the plain and the modified matrix) "
            f"in the realistic band changes the first cycle's deactivation time (from 25 °C) "
            + ", ".join(f"{g(a)} → {g(b)} s at {t:g} mm" for t, (a, b) in first.items())
            + " and the shortest sustainable period at the steady state "
            + ", ".join(f"{g(a)} → {g(b)} s at {t:g} mm" for t, (a, b) in steady.items())
            + ".",
            "a more conductive matrix (k = 0.65) speeds the first actuation but can slow repeated cycles when convection "
            "is weak",
            verdict,
            (
                f"it speeds the first cycle and slows the steady cycling at {', '.join(f'{t:g} mm' for t in slows)}"
                if verdict == "agrees"
                else "in our model the conductive matrix "
                + ("speeds" if speeds_first else "does not speed")
                + " the first cycle and slows the steady cycling at "
                + (", ".join(f"{t:g} mm" for t in slows) or "no thickness")
                + " (medians over designs that reached their steady state"
                + (
                    f"; none at {', '.join(f'{t:g} mm' for t in T.tms if t not in fin)}"
                    if len(fin) < len(T.tms)
                    else ""
                )
                + "): the better-conducting sheath spreads the wire's heat out to its outer surface. The source's remark "
                "comes from its controller tests on a 1 mm sheath (control.md), thinner than any design of this grid."
            ),
            {"first": first, "steady": steady},
        )
    )
    return out


def findings(cyc: dict[str, np.ndarray], cycles: dict[str, np.ndarray] | None = None) -> list[Finding]:
    T = Tables(cyc, cycles)
    out = []
    for f in (
        _plateau,
        _activation,
        _interface,
        _holding,
        _deactivation,
        _reset,
        _overheating,
        _single_cooldown,
        _warm_proxy,
    ):
        out.append(f(T))
    out += _steady_cycling(T)
    # a finding the table cannot support (an axis value it lacks) is left out, never guessed
    return [f for f in out if f is not None]


def thickness_table(cyc: dict[str, np.ndarray]) -> str:
    """Medians in the realistic band by t_M, the start temperature of each column stated."""
    T = Tables(cyc)
    c = T.c
    head = (
        "| t_M [mm] | activation energy from 25 °C [J] | activation time from 25 °C [s] | "
        "activation time from 56 °C [s] | T2 at end of activation from 25 °C [°C] | "
        f"holding energy, t_H {float(np.max(c['hold_s'])):g} s, from 25 °C [J] | deactivation time from 25 °C [s] | "
        "reset time from 25 °C [s] | deactivation time from 56 °C [s] | max T2 after holding from 25 °C [°C] |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for t in T.tms:
        m = T.band & T.tm(t)
        hold_max = c["hold_s"] == np.max(c["hold_s"])
        lines.append(
            f"| {t:g} | {g(_med(c['activation_energy_J'][m & T.cold]))} | {g(_med(c['activation_time_s'][m & T.cold]))} | "
            f"{g(_med(c['activation_time_s'][m & T.warm]))} | {g(_med(c['T2_after_activation_C'][m & T.cold]))} | "
            f"{g(_med(c['holding_energy_J'][m & T.cold & hold_max]))} | "
            f"{g(_med(c['deactivation_time_s'][m & T.cold]))} | {g(_med(c['reset_time_s'][m & T.cold]))} | "
            f"{g(_med(c['deactivation_time_s'][m & T.warm]))} | {g(_max(c['T2_after_holding_C'][m & T.cold]))} |"
        )
    return "\n".join(lines)


def summary_markdown(cyc: dict[str, np.ndarray], cycles: dict[str, np.ndarray] | None = None) -> str:
    n = len(cyc["run_id"])
    failed = int(sum(e is not None for e in cyc["error"]))
    out = [
        f"# Design summary (wire-cycle, {n} runs, {failed} failed"
        + (f"; wire-cycles, {len(cycles['run_id'])} runs" if cycles is not None else "")
        + ")",
        "",
        (
            "Generated from the results tables by `sim_plant.sweep.summary`: every figure and ranking below is "
            "computed from the tables, and so is each verdict against the source's conclusion."
        ),
        "",
        (
            f"Medians in the realistic contact band (R_c {REALISTIC_RC[0]:g}–{REALISTIC_RC[1]:g} K m²/W) over k_m, h "
            "and t_H, by sheath thickness; each column names the start temperature it comes from:"
        ),
        "",
        thickness_table(cyc),
        "",
    ]
    for f in findings(cyc, cycles):
        out += [f.markdown(), ""]
    return "\n".join(out)


def cycles_summary_markdown(cycles: dict[str, np.ndarray]) -> str:
    """A wire-cycles table alone: the thickness ranking at the periodic steady state per duty."""
    ok = np.array([e is None for e in cycles["error"]]) & np.array([v is True for v in cycles["converged"]])
    n = len(cycles["run_id"])
    rc = cycles["rc"]
    band = ok & (rc >= REALISTIC_RC[0] * (1 - 1e-9)) & (rc <= REALISTIC_RC[1] * (1 + 1e-9))
    out = [
        f"# Cycling summary (wire-cycles, {n} runs, {int((~ok).sum())} failed or not steady)",
        "",
        "Generated from the table by `sim_plant.sweep.summary`; every figure below is computed from it.",
        "",
    ]
    keys = sorted(
        {(float(cycles["hold_s"][i]), float(cycles["h"][i]), float(cycles["period"][i])) for i in np.flatnonzero(ok)}
    )
    for hold, h, period in keys:
        m = band & (cycles["hold_s"] == hold) & (cycles["h"] == h) & (cycles["period"] == period)
        tms = [float(t) for t in np.unique(cycles["thickness_mm"][m])]
        col = "min_period_s"
        per = {t: _med(cycles[col][m & (cycles["thickness_mm"] == t)]) for t in tms}
        en = {t: _med(cycles["energy_per_cycle_J"][m & (cycles["thickness_mm"] == t)]) for t in tms}
        mode = "back to back" if period == 0 else f"every {period:g} s"
        out.append(
            f"- t_H = {hold:g} s, h = {h:g} W/(m² K), {mode}, realistic band: activation + hold + "
            f"deactivation of the steady cycle ranks {ranking(per, 's')[1]}; energy per cycle "
            f"{ranking(en, 'J')[1]}."
        )
    return "\n".join(out) + "\n"
