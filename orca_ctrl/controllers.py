"""Controllers (control.md §2-3 and the gripper's force loop): compiled kernels with
thin wrappers implementing ``orca_ctrl.interfaces.Controller``.

- Standard PI (``spi``): e = ref - eps, V = clamp(K_P e + I, u_min, u_sat),
  I = clamp(I + K_I e dt, 0, I_clamp), integral reset on every reference change,
  heating only.
- Variable PI (``vpi``): the same saturation and integral rules with gains chosen
  per controller zone (F_H, F_C, A, M, A_H, M_H, A_100), latched zones as
  reset-dominant flip-flops, and the A_H direct temperature action.
- Proportional force controller (``force``): u = clamp(u0 + K_p (F_ref - F),
  u_min, u_sat), recomputed every ``every`` ticks (10 Hz on the rig) and held.

Decisions (docs/control.md):

- Feedback: the filter's strain estimate x_hat[X_EPS] by default ("through the
  filter"; the only choice with self-sensing resistance); ``feedback="measurement"``
  uses the measured y when it is finite.
- The integral accumulates K_I e dt with the gain of the zone it is in (a gain
  switch between integrating zones never makes the output jump through the
  integral).  In the zones whose K_I is 0 (A_H, A_100) the integral term is 0, as
  control.md's I = K_I * integral(e) reads; it restarts from 0 on leaving them.
  (``integral_in_KI0_zones="frozen"`` keeps it instead: measured worse, the frozen
  0.6 V of zone A keeps heating through A_H -- docs/control.md.)
- Latch rule (the resolved ambiguity of control.md §3): a latch belongs to the
  segment of its direction; A_H may set only while the last reference step went
  down (contraction), M_H only while it went up (extension).  Before the first
  step the direction is that of the first reference against the wire's strain.
- Evaluation order per tick: reference change (integral and A_H/M_H reset), then
  resets, then sets, then the zone; a flip-flop whose set and reset hold at once
  stays reset.  Priority: M_H, A_H, M, A_100, A, F_H/F_C.
- A_H action: gap = T1 - (M_s* + T_AH).  Above gap_sat = K_TC / u_sat the output is
  clamp(K_P e + I + K_TC / gap, u_min, u_sat).  At or below gap_sat -- where the law
  alone saturates, is singular (gap = 0) or negative (gap < 0) -- the output is u_sat
  regardless of the error: the wire is about to start its martensitic
  transformation, and letting go would lose the contracted position.
- A_100's gain -250/sigma uses sigma floored at ``sigma_floor`` MPa (1 MPa): a
  filter-estimated sigma near 0 must not make the gain infinite.
- The only clamp is the named output saturation [u_min, u_sat]; saturated ticks are
  counted.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

# the controllers' settings are the [controller] section's schema: one class, every default once
from orca_ctrl.controller_settings import ControllerSettings, volts_per_unit
from orca_ctrl.interfaces import (
    CONTROLLER_ZONE_NAMES,
    CZ_A,
    CZ_A100,
    CZ_AH,
    CZ_FC,
    CZ_FH,
    CZ_M,
    CZ_MH,
    X_EPS,
    X_SIGMA,
    X_T1,
    X_T2,
    X_XI_S,
    X_XI_T,
)
from orca_ctrl.validation import ConfigError, validated
from sim_plant.physics.holding import holding_action
from sim_plant.physics.jit import kernel
from sim_plant.physics.sma import M_s_star_of

KIND_SPI = 0
KIND_VPI = 1
KIND_FORCE = 2
KIND_NAMES = ("spi", "vpi", "force")

# parameters cp
CP_KIND = 0
CP_U_SAT = 1  # V (or A): output saturation
CP_U_MIN = 2  # V (or A): lowest output (0: heating only; > 0: resistance probe)
CP_I_CLAMP = 3  # V: integral clamp [0, I_clamp]
CP_KP = 4  # standard PI
CP_KI = 5
CP_FB = 6  # 0 estimate, 1 measurement
CP_K_TC = 7  # V degC, A_H law
CP_T_AH = 8  # degC
CP_K_H = 9  # A_H set threshold on e (0)
CP_XI_A100 = 10  # A_100 set threshold on xi (1e-6)
CP_M_S = 11  # degC, from the actuator (M_s* of the A_H law)
CP_SIG_S_CR = 12  # MPa
CP_C_M = 13  # MPa/degC
CP_SIG_FLOOR = 14  # MPa, floor of sigma in A_100's gain
CP_KP_FORCE = 15  # force controller gain, u per N
CP_U0_FORCE = 16  # force controller bias, u
CP_EVERY = 17  # force controller: update every n ticks
CP_GAINS = 18  # 7 zones x (K_P, K_I): the variable PI table
N_CP = CP_GAINS + 14
# the table entries that are formulas (A_100: num / sigma; M_H: k (T_ref - T2))
CP_A100_NUM = CP_GAINS + 2 * CZ_A100
CP_MH_K = CP_GAINS + 2 * CZ_MH
CP_MH_T = N_CP  # degC, reference temperature of the M_H gain (90)
CP_KI0_CLEARS = N_CP + 1  # 1: in a zone with K_I = 0 the integral term is 0 (else frozen)
N_CP_ALL = N_CP + 2

# state cs
CS_I = 0  # integral term, V
CS_REF = 1  # last reference (NaN before the first)
CS_DIR = 2  # +1 last step went up (extension), -1 down (contraction)
CS_AH = 3
CS_MH = 4
CS_A100 = 5
CS_CZ = 6  # controller zone
CS_SAT = 7  # saturated ticks
CS_TICK = 8
CS_U = 9  # last output
CS_E = 10  # last error
CS_KP = 11  # gains in use (diagnostics)
CS_KI = 12
N_CS = 13

VPI_GAINS = {  # control.md §3 (K_P V per unit strain, K_I V/s per unit strain)
    CZ_FH: (-4000.0, -40.0),
    CZ_FC: (-4000.0, -40.0),
    CZ_A: (-6000.0, -300.0),
    CZ_M: (-4000.0, -40.0),
    CZ_AH: (-500.0, 0.0),
    CZ_A100: (-250.0, 0.0),
    CZ_MH: (-200.0, -80.0),
}


@kernel
def _saturate(v, cp, cs):
    if v > cp[CP_U_SAT]:
        cs[CS_SAT] += 1.0
        return cp[CP_U_SAT]
    if v < cp[CP_U_MIN]:
        return cp[CP_U_MIN]
    return v


@kernel
def M_s_star_cp(sigma, cp):
    return M_s_star_of(sigma, cp[CP_M_S], cp[CP_SIG_S_CR], cp[CP_C_M])


@kernel
def vpi_zone(e, zone, xi, cs, cp):
    """Latches and controller zone of the variable PI (after the reference-change
    handling).  Returns the controller zone and updates the latches in cs."""
    z25 = zone >= 2  # model zones 2, 3, 4, 5', 5'', 5''' (codes 2..7)
    # resets (reset-dominant)
    if z25:
        cs[CS_AH] = 0.0
    if zone == 1:
        cs[CS_MH] = 0.0
    # sets
    ah = cs[CS_AH] != 0.0
    mh = cs[CS_MH] != 0.0
    a100 = cs[CS_A100] != 0.0
    if zone == 1 and not ah and not mh and not a100 and e > cp[CP_K_H] and cs[CS_DIR] < 0.0:
        cs[CS_AH] = 1.0  # in A, over-contracted, while contracting
    if z25 and e <= 0.0 and not ah and cs[CS_DIR] > 0.0:
        cs[CS_MH] = 1.0  # in M, extended to the reference, while extending
    if xi < cp[CP_XI_A100]:
        cs[CS_A100] = 1.0
    if z25 and cs[CS_MH] == 0.0:  # controller zone M resets A_100
        cs[CS_A100] = 0.0
    if cs[CS_MH] != 0.0:
        return CZ_MH
    if cs[CS_AH] != 0.0:
        return CZ_AH
    if z25:
        return CZ_M
    if cs[CS_A100] != 0.0:
        return CZ_A100
    if zone == 1:
        return CZ_A
    if e < 0.0:
        return CZ_FH
    return CZ_FC


@kernel
def controller_update(ref, y, x, zone, dt, cp, cs):
    """One controller tick; returns the command (V, or A in current drive)."""
    kind = int(cp[CP_KIND])
    cs[CS_TICK] += 1.0
    if cp[CP_FB] != 0.0 and math.isfinite(y):
        fb = y
    else:
        fb = x[X_EPS]
    if kind == KIND_FORCE:
        # y is the measured force (N); recomputed every CP_EVERY ticks, held between
        n = int(cp[CP_EVERY])
        if n <= 1 or (int(cs[CS_TICK]) - 1) % n == 0 or not math.isfinite(cs[CS_U]):
            if math.isfinite(y):
                e = ref - y
                cs[CS_E] = e
                cs[CS_U] = _saturate(cp[CP_U0_FORCE] + cp[CP_KP_FORCE] * e, cp, cs)
            elif not math.isfinite(cs[CS_U]):
                cs[CS_U] = cp[CP_U_MIN]
        cs[CS_CZ] = CZ_FH if cs[CS_E] > 0.0 else CZ_FC
        return cs[CS_U]
    e = ref - fb
    cs[CS_E] = e
    if ref != cs[CS_REF]:
        # every reference change: integral reset; A_H / M_H reset; new direction
        if math.isfinite(cs[CS_REF]):
            cs[CS_DIR] = 1.0 if ref > cs[CS_REF] else -1.0
        else:
            cs[CS_DIR] = 1.0 if e > 0.0 else -1.0
        cs[CS_REF] = ref
        cs[CS_I] = 0.0
        cs[CS_AH] = 0.0
        cs[CS_MH] = 0.0
    if kind == KIND_SPI:
        K_P = cp[CP_KP]
        K_I = cp[CP_KI]
        cz = CZ_FH if e < 0.0 else CZ_FC
    else:
        xi = x[X_XI_S] + x[X_XI_T]
        cz = vpi_zone(e, zone, xi, cs, cp)
        K_P = cp[CP_GAINS + 2 * cz]
        K_I = cp[CP_GAINS + 2 * cz + 1]
        if cz == CZ_A100:
            K_P = cp[CP_A100_NUM] / max(x[X_SIGMA], cp[CP_SIG_FLOOR])
        elif cz == CZ_MH:
            K_P = cp[CP_MH_K] * (cp[CP_MH_T] - x[X_T2])
    cs[CS_CZ] = cz
    cs[CS_KP] = K_P
    cs[CS_KI] = K_I
    if K_I == 0.0 and cp[CP_KI0_CLEARS] != 0.0:
        I = 0.0  # a zone without integral action has no integral term
    else:
        I = cs[CS_I] + K_I * e * dt
    if I < 0.0:
        I = 0.0
    elif I > cp[CP_I_CLAMP]:
        I = cp[CP_I_CLAMP]
    cs[CS_I] = I
    v = K_P * e + I
    if kind == KIND_VPI and cz == CZ_AH:
        gap = x[X_T1] - (M_s_star_cp(x[X_SIGMA], cp) + cp[CP_T_AH])
        saturated, action = holding_action(gap, cp[CP_K_TC], cp[CP_U_SAT])
        if saturated:
            cs[CS_SAT] += 1.0
            cs[CS_U] = action  # at/below the threshold: drive hard (u_sat)
            return cs[CS_U]
        v += action
    cs[CS_U] = _saturate(v, cp, cs)
    return cs[CS_U]


@kernel
def controller_reset(cs):
    for i in range(cs.shape[0]):
        cs[i] = 0.0
    cs[CS_REF] = np.nan
    cs[CS_U] = np.nan
    cs[CS_CZ] = CZ_FC


class CompiledController:
    """Controller protocol over ``controller_update``."""

    def __init__(
        self, settings: ControllerSettings | None = None, M_s: float = 47.0, sigma_s_cr: float = 36.7, C_M: float = 6.7
    ):
        self.settings = st = settings or ControllerSettings()
        if st.kind not in KIND_NAMES:
            raise ConfigError(
                f"controller.kind = {st.kind!r}: allowed one of: {', '.join(map(repr, KIND_NAMES))} for a "
                "compiled controller (the plain PI is orca_ctrl.passthrough.PIController)"
            )
        cp = np.zeros(N_CP_ALL)
        cp[CP_KIND] = KIND_NAMES.index(st.kind)
        cp[CP_U_SAT] = st.limit
        cp[CP_U_MIN] = st.u_min
        per_volt = st.per_volt  # V-denominated settings -> units of the output
        cp[CP_I_CLAMP] = st.I_clamp * per_volt
        cp[CP_KP] = st.K_P * per_volt
        cp[CP_KI] = st.K_I * per_volt
        cp[CP_FB] = 1.0 if st.feedback == "measurement" else 0.0
        cp[CP_K_TC] = st.K_TC * per_volt
        cp[CP_T_AH] = st.T_AH
        cp[CP_K_H] = st.K_H
        cp[CP_XI_A100] = st.xi_A100
        cp[CP_M_S] = M_s
        cp[CP_SIG_S_CR] = sigma_s_cr
        cp[CP_C_M] = C_M
        cp[CP_SIG_FLOOR] = st.sigma_floor
        cp[CP_KP_FORCE] = st.K_p_force
        cp[CP_U0_FORCE] = st.u0_force
        cp[CP_EVERY] = st.force_every
        cp[CP_MH_T] = st.MH_T_ref
        cp[CP_KI0_CLEARS] = 1.0 if st.integral_in_KI0_zones == "cleared" else 0.0
        gains = dict(VPI_GAINS)
        for name, g in (st.gains or {}).items():
            gains[CONTROLLER_ZONE_NAMES.index(name)] = g
        for cz, (kp, ki) in gains.items():
            cp[CP_GAINS + 2 * cz] = kp * per_volt
            cp[CP_GAINS + 2 * cz + 1] = ki * per_volt
        self.cp = cp
        self.cs = np.zeros(N_CS)
        self._kernel = controller_update
        self._entry = None  # controller_update's entry point, bound to one state vector
        self._entry_x = None
        self.reset()

    @property
    def controller_zone(self) -> int:
        return int(self.cs[CS_CZ])

    def reset(self) -> None:
        controller_reset(self.cs)

    def update(self, ref: float, y: float, x_hat: np.ndarray, zone: int, dt: float) -> float:
        # for the estimator's own state vector (the loop passes the same one every tick) the
        # kernel's entry point skips numba's type dispatch (it takes zone as an integer)
        if x_hat is self._entry_x:
            return self._entry(ref, y, x_hat, zone, dt, self.cp, self.cs)
        return self._bind(x_hat)(ref, y, x_hat, zone, dt, self.cp, self.cs)

    def _bind(self, x_hat):
        """The kernel for ``x_hat``: its entry point (remembered) when ``x_hat`` is a float64
        state vector, else the dispatcher (which type-checks every call)."""
        if isinstance(x_hat, np.ndarray) and x_hat.dtype == np.float64 and x_hat.ndim == 1 and x_hat.flags.c_contiguous:
            from sim_plant.physics.jit import compiled_entry

            self._entry = compiled_entry(self._kernel, 0.0, 0.0, x_hat, 0, 0.0, self.cp, self.cs)
            self._entry_x = x_hat
            return self._entry
        return self._kernel

    def compiled_stage(self) -> tuple | None:
        """(cp, cs) of ``controller_update`` for the compiled tick (orca_ctrl.tick_kernel); None
        if ``update`` is wrapped or overridden (the stage-by-stage tick then runs it)."""
        if "update" in vars(self) or type(self).update is not CompiledController.update:
            return None
        return (self.cp, self.cs) if self._kernel is controller_update else None

    @property
    def integral(self) -> float:
        return float(self.cs[CS_I])

    def latches(self) -> dict:
        cs = self.cs
        return {"A_H": bool(cs[CS_AH]), "M_H": bool(cs[CS_MH]), "A_100": bool(cs[CS_A100])}

    def stats(self) -> dict:
        return {
            "kind": self.settings.kind,
            "saturated_ticks": int(self.cs[CS_SAT]),
            "controller_zone": CONTROLLER_ZONE_NAMES[self.controller_zone],
            **self.latches(),
        }

    def warm(self) -> None:
        saved = self.cs.copy()
        x = np.zeros(8)
        x[X_SIGMA] = 200.0
        x[X_T1] = 80.0
        x[X_T2] = 40.0
        for z in (0, 1, 2):
            self.update(0.01, 0.02, x, z, 0.005)
        self.cs[:] = saved


def settings_from_config(cfg: Any) -> ControllerSettings:
    """The ``[controller]`` section (the controllers' own schema) with the fields the service
    sets (``controller_settings.WIRED``): the output limit of the drive and its volts per unit."""
    c = cfg.controller
    if c.kind not in ("spi", "vpi"):
        raise ConfigError(f"controller.kind = {c.kind!r}: allowed one of 'spi', 'vpi' here")
    wired = {"u_sat": c.limit, "volts_per_unit": volts_per_unit(cfg)}
    return validated(ControllerSettings, {**c.model_dump(), **wired}, "controller")


def make_controller(cfg: Any = None, actuator: Any = None) -> CompiledController:
    """Build a controller from an ``OrcaConfig`` (controller section), a dict of
    ``ControllerSettings`` fields, or ``ControllerSettings``.  ``actuator`` (an
    ``sim_plant.actuator.Actuator``) supplies M_s, sigma_s_cr and C_M for M_s*.
    Raises ValueError (a ConfigError) naming the field and its allowed range."""
    if cfg is None:
        st = ControllerSettings()
    elif isinstance(cfg, ControllerSettings):
        st = cfg
    elif isinstance(cfg, dict):
        st = validated(ControllerSettings, dict(cfg), "controller")
    elif hasattr(cfg, "controller"):
        st = settings_from_config(cfg)
    else:
        raise TypeError(
            f"make_controller: cfg must be OrcaConfig, dict or ControllerSettings (got {type(cfg).__name__})"
        )
    if actuator is not None:
        w = actuator.wire
        return CompiledController(st, M_s=w.M_s, sigma_s_cr=w.sigma_s_cr, C_M=w.C_M)
    return CompiledController(st)
