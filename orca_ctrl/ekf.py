"""Extended Kalman filter kernels over the 8-state SMA actuator model (control.md §1).

State x (``orca_ctrl.interfaces.X_*``): T1, T2 (degC), xi_S, xi_T, eps, R_el (Ohm),
sigma (MPa), h (W/(m^2 K)); beyond them, as an option, factors on the wire's C_A and
resistivities (N_XA, W_WIRE below: the wire learnt).  The process model ``f`` is one step of the lumped plant
built from the physics kernels of ``sim_plant.physics`` (never a second copy):
resistance -> Joule power (voltage or current drive) -> latent heat -> ``lumped_step``
-> ``sma_advance_in_zone`` in the zone chosen by ``orca_ctrl.zone_selector``; sigma and
h are random walks.  The SMA zone memory, the previous-step values and the low-passed
dxi/dt live in the SMA state vector ``s`` beside the filter (deterministic auxiliary
state, not estimated).

R_el is "the wire resistance during the step just taken": the value the Joule power
of that step used, i.e. exactly what the supply's readback V/I measures over the same
period.  It is computed from (eps, xi), so f's column for R_el is zero (skipped).

Everything is plain float64 arrays, preallocated by the wrapper
(``orca_ctrl.estimator``); no kernel allocates per step.  Layout:

- ``W`` (NW, N_XA) workspace: P, F, a scratch matrix, x, f(x), perturbed x, K, P H', H,
  Q diagonals (still and transforming), finite-difference steps, the linear test model (F_lin, B_lin);
- ``S`` (3, N_SW) SMA state: row 0 persistent, rows 1-2 scratch for the f evaluations;
  beyond the SMA state (from ``S_CELLS``) the radial model's cell temperatures, then (from
  ``S_PEFF``) each evaluation's own parameters when the filter learns the wire;
- ``c`` (N_C) configuration (measurement kind, R, gate, ranges ...), measurement
  parameters from ``C_MP`` on;
- ``k`` (N_K) counters and health.

Numerically stable forms: the covariance update is the Joseph form
(I - K H) P (I - K H)' + K R K' (a sum of PSD terms, robust to round-off and to a
sub-optimal gain), evaluated in O(n^2) for a scalar measurement and symmetrised.
"""

from __future__ import annotations

import math

import numpy as np

from drivers.interface import S_FORCE, S_I, S_STRAIN, S_V, S_VALID
from orca_ctrl.interfaces import (
    N_X,
    X_EPS,
    X_H,
    X_R_EL,
    X_SIGMA,
    X_T1,
    X_T2,
    X_XI_S,
    X_XI_T,
)
from orca_ctrl.zone_selector import select_zone
from sim_plant.physics.electrothermal import filter_xidot, joule, latent_source
from sim_plant.physics.jit import inline_kernel, kernel
from sim_plant.physics.layout import (
    N_P,
    N_S,
    P_L0,
    P_RHO_A,
    P_RHO_M,
    S_EPS,
    S_M_EPS,
    S_M_XI_S,
    S_M_XI_T,
    S_SIG_PREV,
    S_T1_PREV,
    S_XI_S,
    S_XI_T,
    S_ZONE,
)
from sim_plant.physics.sma import (
    modulus,
    resistance,
    sma_advance,
    sma_advance_in_zone,
    strain,
    strain_partials,
)
from sim_plant.physics.thermal import lumped_step, radial_means, radial_step

# Small helpers called 8 times per tick are inlined at numba-IR level: a plain call
# into a separately cached kernel measured ~100 ns each here (vs ~30 ns inlined).
# The physics kernel itself, compiled once more from the *same* Python function (no
# second copy of the model), inlined into f.
_sma_advance_in_zone = inline_kernel(sma_advance_in_zone.py_func)
_sma_advance = inline_kernel(sma_advance.py_func)

# who decides the zone of f (c[C_ZONE_MODE])
ZONE_MODEL = 0  # f's own predicted state, by the plant's rule (sma_advance: classify_zone
# on the sub-stepped path, memory reset, band-end completion): f is the plant
ZONE_SELECTOR = 1  # the source's selector (zone_selector: 50 Hz low-pass, 0.1 s hold) hands f its zone
ZONE_MODE_NAMES = ("model", "selector")
# which zone ekf_update returns, the controller's gain-scheduling zone (c[C_CTL_ZONE])
CTL_ZONE_MODEL = 0  # the zone f used (the filter's model zone)
CTL_ZONE_SELECTOR = 1  # the filtered, held selector on the estimate (run beside f in ZONE_MODEL)
CTL_ZONE_NAMES = ("model", "selector")
# f's zone argument meaning "decide it from the state as the plant does"
ZONE_OWN = -1

# process models
MODEL_SMA = 0  # the lumped SMA actuator (the service)
MODEL_LINEAR = 1  # x' = F_lin x + B_lin u (tests: the EKF equals a textbook KF)

# measurement kernels (c[C_KIND])
MEAS_STRAIN = 0  # y = eps, from sample[S_STRAIN]
MEAS_RESISTANCE = 1  # y = V/I = R_el + R_leads, from sample[S_V], sample[S_I]
MEAS_FORCE = 2  # y = force_model(x, mp), from sample[S_FORCE] (gripper hook)
MEAS_NAMES = ("strain", "resistance", "force")

from sim_plant.physics.electrothermal import DRIVE_CURRENT, DRIVE_VOLTAGE  # noqa: F401  (one definition)

# the filter's strain (c[C_EPS_RULE])
EPS_STATE = 0  # a state of its own, corrected by the reading; the zone memory takes it at a zone entry
EPS_ANCHOR = 1  # as EPS_STATE, and the memory re-anchored on it every step (the model predicts increments)
EPS_LAW = 2  # the constitutive law's strain at the estimated (T1, sigma, xi) from the zone memory (default)
EPS_RULE_NAMES = ("state", "anchor", "law")

JAC_FORWARD = 0  # forward differences, one extra f evaluation per column not known zero (default)
JAC_CENTRAL = 1  # central differences, two per such column (accuracy checks)

PREDICT_EKF = 0  # x = f(x), P = F P F' + Q (linearised)
# unscented: 2 n + 1 sigma points (n the states carried) through f (scaled, c[C_UKF_ALPHA], beta 2, kappa 0)
PREDICT_UKF = 1
PREDICT_NAMES = ("ekf", "ukf")

# The wire's parameters the filter may learn as states of its own, beyond the public N_X
# (EKFSettings.learn_wire_sd; off by default): factors on the nominal values, 1 for the nominal
# wire, the j-th one at N_X + j scaling the parameter W[W_WIRE, j] names (P_C_A, or P_RHO_A for
# both resistivities).  They are constants of the rig (no process noise), learnt from their
# initial uncertainty as sigma and h are.  A transformation whose model is 10 % off is otherwise
# taken up by the temperatures' process noise (docs/control.md §6.4 "Off the nominal wire").
N_WIRE_MAX = 2
# a learnt factor is kept within these (a bound, counted as the state bounds are): a wire more than
# half off its nominal is another wire, and f must not see a negative slope or resistivity
WIRE_FACTOR_MIN = 0.5
WIRE_FACTOR_MAX = 1.5
N_XA = N_X + N_WIRE_MAX  # the kernel's state width; W[W_MODEL, 3] says how many the filter carries

# workspace rows of W (each N_XA wide)
W_P = 0  # rows 0..N_XA-1: covariance
W_F = W_P + N_XA  # Jacobian of f
W_A = W_F + N_XA  # scratch matrix
W_X = W_A + N_XA  # estimate
W_XB = W_X + 1  # f(x) (and f(x - d) scratch for central differences)
W_XP = W_X + 2  # perturbed x
W_FX = W_X + 3  # f(perturbed x)
W_K = W_X + 4  # gain
W_PH = W_X + 5  # P H'
W_H = W_X + 6  # measurement Jacobian
W_Q = W_X + 7  # process noise diagonal (state units^2 per step)
W_FD = W_X + 8  # finite-difference steps (0: column known to be zero)
W_T = W_X + 9  # [0:2] thermal node scratch, [2] y, [3] R of the current reading
W_BLIN = W_X + 10  # linear model input vector
W_FLIN = W_X + 11  # N_XA rows: linear model matrix
# the process model: [0] s, its longest step (the plant's: 5 ms); [1] radial cells (0: lumped), [2]
# of them in the wire; [3] the states carried (N_X and the learnt wire's factors, see n_states)
W_MODEL = W_FLIN + N_XA
W_UL = W_MODEL + 1  # N_XA rows: unscented predict, Cholesky factor of P
W_US = W_UL + N_XA  # 2 N_XA + 1 rows: unscented predict, the propagated sigma points
W_PMIN = W_US + 2 * N_XA + 1  # variance floor per state (0: none), see joseph_update
# the radial thermal model's mesh (thermal.radial_mesh; W[W_MODEL, 1] cells, 0: lumped)
W_RF = W_PMIN + 1  # cell faces, m
W_RH = W_RF + 1  # rows W_RH, W_RH + 1: the half-cells' log factors
W_RV = W_RH + 2  # cell areas per unit length, m^2
W_RW = W_RV + 1  # rows W_RW..W_RW + 3: the tridiagonal solve's scratch
W_QX = W_RW + 4  # process noise diagonal over a step in which the fractions move (see q_row)
W_PLIFT = W_QX + 1  # variance a reading's full update is lifted back to, per state (0: none), see joseph_update
W_WIRE = W_PLIFT + 1  # the parameter (P_*) each learnt wire factor scales
W_QM = W_WIRE + 1  # process noise diagonal the readings' misfit moves a step's noise to (see misfit_row)
W_QB = W_QM + 1  # scratch: a step's noise blended towards W_QM
NW = W_QB + 1

# The radial model's cells: faces (n + 1 of them) fit a workspace row.  Their temperatures ride
# in S beyond the SMA state, carried by f like the zone memory (deterministic, not estimated):
# the estimated T1 and T2 are their volume means (the plant's T1, T2), and a correction of T1 or
# T2 shifts the wire's or the sheath's cells by the same amount, keeping the profile's shape.
N_CELLS_MAX = N_X - 1
S_CELLS = N_S
# beyond the cells, the parameters of this f evaluation (the learnt wire's; written by f_eval, not
# carried from step to step)
S_PEFF = S_CELLS + N_CELLS_MAX
N_SW = S_PEFF + N_P

# rows of S
S_PERSIST = 0
S_BASE = 1
S_PERT = 2

# configuration c
C_MODEL = 0  # MODEL_*
C_KIND = 1  # MEAS_*
C_DRIVE = 2  # DRIVE_*
C_R = 3  # measurement noise variance (strain^2, Ohm^2 floor, N^2)
C_GATE = 4  # NIS gate (chi-square, 1 dof)
C_GATE_CONSEC = 5  # this many consecutive gated readings, then the next is taken
C_Y_MIN = 6  # plausible range of a reading (outside: rejected)
C_Y_MAX = 7
C_I_MIN = 8  # A, resistance: below this current there is no reading
C_SIGMA_V = 9  # V, resistance: readback noise std of V
C_SIGMA_I = 10  # A, resistance: readback noise std of I
C_H_MIN = 11  # W/(m^2 K), lower bound of h (h > 0)
C_NIS_TAU = 12  # s, time constant of the NIS average (health)
C_NIS_DIVERGE = 13  # NIS average above this: diverged
C_JAC = 14  # JAC_*
C_BOUNDS = 15  # 1: apply the state bounds (SMA model)
C_EPS_RULE = 16  # EPS_*: what the filter's strain is (see f_sma)
C_ZONE_MODE = 17  # ZONE_MODEL / ZONE_SELECTOR
C_CTL_ZONE = 18  # CTL_ZONE_MODEL / CTL_ZONE_SELECTOR
C_PREDICT = 19  # PREDICT_EKF / PREDICT_UKF
C_JAC_EVERY = 20  # the Jacobian is recomputed every this many ticks and at every zone change (<= 1: every tick)
C_UKF_ALPHA = 21  # unscented spread alpha (points at +-alpha sqrt(n) columns of chol P), (0, 1]
C_FD_SPREAD = 22  # T1's FD step: this many standard deviations, the way T1 moves (0: W_FD's)
C_BIAS_TAU = 23  # s, time constant of the mean normalised innovation (health)
C_BIAS_DIVERGE = 24  # that mean beyond this on C_BIAS_SIDE's side: diverged (0: not checked)
C_MP = 25  # measurement parameters from here (N_MP of them)
N_MP = 16
C_BIAS_SIDE = C_MP + N_MP  # BIAS_*: the sign of the mean C_BIAS_DIVERGE bounds
# the size of the mean normalised innovation (K_BIAS) at which a step's noise starts to move towards
# W_QM, and at which it is W_QM (C_MISFIT_FULL 0: never, the step's row as it is)
C_MISFIT_FROM = C_BIAS_SIDE + 1
C_MISFIT_FULL = C_MISFIT_FROM + 1
C_MISFIT_RELEASE = C_MISFIT_FULL + 1  # s, the weight on W_QM falls back by 1 over this (0: follows the mean)
N_C = C_MISFIT_RELEASE + 1
# the bound on the mean normalised innovation acts on its size, or on one sign only: a misfit
# whose sign tells the dangerous case from a harmless one (a reading above the prediction)
BIAS_BOTH = 0
BIAS_POSITIVE = 1
BIAS_NEGATIVE = 2
BIAS_SIDE_NAMES = ("both", "positive", "negative")  # index = BIAS_*

# counters and health k
K_UPDATES = 0  # calls
K_CORRECTED = 1  # readings folded in
K_REJECTED = 2  # NaN / invalid / out-of-range readings (predict only)
K_NO_SIGNAL = 3  # resistance with too little current to read (predict only)
K_GATED = 4  # readings refused by the innovation gate
K_REACQUIRED = 5  # readings taken after C_GATE_CONSEC consecutive gated ones
K_CONSEC_GATED = 6
K_BOUND_HITS = 7  # state bounds applied
K_NIS = 8  # NIS of the last reading
K_NIS_AVG = 9  # exponential average of NIS
K_DIVERGED = 10  # 1.0 while unhealthy (non-finite, P not positive, NIS average or innovation mean high)
K_DIVERGED_TICKS = 11
K_INNOV = 12  # last innovation
K_ZONE = 13  # zone used by the last prediction
K_BAD_DT = 14  # ticks skipped for a period outside (0, DT_MAX] s
K_CTL_ZONE = 15  # zone returned by the last tick (the controller's)
K_ZONE_CHANGES = 16  # changes of the returned zone
K_JAC_AGE = 17  # ticks since the Jacobian was last computed
K_JAC_EVALS = 18  # Jacobians computed
K_UKF_FALLBACK = 19  # unscented predictions replaced by the linearised one (P not positive definite)
K_JAC_XI = 20  # 1.0 if the step of the last Jacobian transformed (xi changed), else 0.0
K_BIAS = 21  # exponential average of the normalised innovation nu / sqrt(S) (signed)
K_MISFIT = 22  # the weight a step's noise gives W_QM, in [0, 1] (see misfit_weight)
N_K = 23

# s, the longest period the filter predicts over: the slowest loop (loop.rate_hz = 1 Hz) with a
# tick up to one period late; a longer gap is a stall (the missed-deadline streak's business)
DT_MAX = 2.0
# s, the period the process noise Q (W[W_Q]) is given for
DT_Q = 0.005


@inline_kernel
def f_sma(x, u, drive, zone, dt, s, p, W, xo, eps_rule):
    """The plant advanced over ``dt`` from state x with input u (V or A) held, in steps of
    at most about W[W_MODEL, 0] s (the plant's own step: the nearest whole number of them,
    at least one), in ``zone`` or, with ``zone`` = ZONE_OWN, in the zones the plant's own
    rule finds along each step (``sma_advance``: the very update the plant makes).  The
    thermal model is the lumped one, or with W[W_MODEL, 1] > 0 the radial one on the mesh
    in W's rows W_RF.. (its cells in ``s`` from S_CELLS; W[W_MODEL, 2] of them in the wire).

    ``s`` is a scratch copy of the SMA state (zone memory etc.); it is advanced in
    place.  Writes f(x) to ``xo``; its R_el is the resistance of the last step (what a
    V/I readback over that step measures).
    """
    step = W[W_MODEL, 0]
    ncell = int(W[W_MODEL, 1])
    n_wire = int(W[W_MODEL, 2])
    T = W[W_T]
    T1 = x[X_T1]
    sig = x[X_SIGMA]
    xi0 = x[X_XI_S] + x[X_XI_T]
    eps = x[X_EPS]
    s[S_XI_S] = x[X_XI_S]
    s[S_XI_T] = x[X_XI_T]
    s[S_T1_PREV] = T1
    s[S_SIG_PREV] = sig
    if eps_rule == EPS_LAW:
        # The plant's strain is its law at its own (T1, sigma, xi) from its memory: the
        # incremental law keeps the total law eps = (sigma - Theta (T1 - T_ref)) / D(xi)
        # + eps_L xi_S,eff invariant from a consistent start.  A strain of the filter's own
        # would let corrections detach it from (T1, sigma, xi) along a direction no reading
        # sees (the memory carries the offset on); the law keeps the filter on the plant's
        # invariant, and f does not depend on x[eps] at all.
        s[S_EPS] = strain(T1, sig, s, p)
    else:
        s[S_EPS] = eps
    # Re-anchor the zone memory's strain so that the incremental law returns the
    # filter's strain at the current point: corrections of eps persist, and the model
    # predicts the *change* of strain over the step (eps_next = eps + increment).
    if eps_rule == EPS_ANCHOR:
        m0 = strain(T1, sig, s, p)
        s[S_M_EPS] += (eps - m0) * modulus(xi0, p) / modulus(s[S_M_XI_S] + s[S_M_XI_T], p)
    n = 1
    if step > 0.0:
        n = max(1, int(dt / step + 0.5))
    h_dt = dt / n
    T[0] = T1
    T[1] = x[X_T2]
    if ncell > 0:
        cells = s[S_CELLS : S_CELLS + ncell]
        vol = W[W_RV]
        m1, m2 = radial_means(cells, n_wire, vol)
        for j in range(ncell):
            cells[j] += (T1 - m1) if j < n_wire else (x[X_T2] - m2)
    R = 0.0
    for _ in range(n):
        xi_b = s[S_XI_S] + s[S_XI_T]
        eps_b = s[S_EPS]
        R = resistance(eps_b, xi_b, p)
        _, P_in = joule(u, drive, R, p)
        Q_lat = latent_source(s, p)
        L_b = p[P_L0] * (1.0 + eps_b)
        if ncell > 0:
            radial_step(
                cells, P_in + Q_lat, xi_b, x[X_H], L_b, h_dt, n_wire, W[W_RF], W[W_RH : W_RH + 2], vol,
                W[W_RW : W_RW + 4], p,
            )  # fmt: skip
            T[0], T[1] = radial_means(cells, n_wire, vol)
        else:
            lumped_step(T, P_in + Q_lat, x[X_H], L_b, h_dt, p)
        if zone == ZONE_OWN:
            _sma_advance(T[0], sig, s, p)
        else:
            _sma_advance_in_zone(zone, T[0], sig, s, p)
        filter_xidot(s, xi_b, s[S_XI_S] + s[S_XI_T], h_dt, p)  # the plant's 5 Hz low-pass of dxi/dt
    xo[X_T1] = T[0]
    xo[X_T2] = T[1]
    xo[X_XI_S] = s[S_XI_S]
    xo[X_XI_T] = s[S_XI_T]
    xo[X_EPS] = s[S_EPS]
    xo[X_R_EL] = R
    xo[X_SIGMA] = sig
    xo[X_H] = x[X_H]


@inline_kernel
def n_states(W):
    """The states the filter carries: the public N_X, and the learnt wire's factors W[W_MODEL, 3]
    counts beyond them (never fewer than N_X: a zeroed workspace is the eight-state filter's, so
    the health and positive-definiteness checks never pass on an empty matrix)."""
    n = int(W[W_MODEL, 3])
    return n if n > N_X else N_X


@inline_kernel
def f_linear(x, u, W, xo):
    n = n_states(W)
    for i in range(n):
        acc = W[W_BLIN, i] * u
        for j in range(n):
            acc += W[W_FLIN + i, j] * x[j]
        xo[i] = acc


@inline_kernel
def f_eval(model, x, u, drive, zone, dt, s, p, W, xo, eps_rule):
    if model == MODEL_LINEAR:
        f_linear(x, u, W, xo)
    else:
        n = n_states(W)
        q = p
        if n > N_X:
            # the wire of this estimate: its parameters scaled by the learnt factors (the same
            # array type as p, so f is compiled once here)
            q = s[S_PEFF : S_PEFF + N_P]
            for i in range(N_P):
                q[i] = p[i]
            for j in range(N_X, n):
                i = int(W[W_WIRE, j - N_X])
                q[i] = p[i] * x[j]
                if i == P_RHO_A:
                    q[P_RHO_M] = p[P_RHO_M] * x[j]
        f_sma(x, u, drive, zone, dt, s, q, W, xo, eps_rule)
        for j in range(N_X, n):
            xo[j] = x[j]


@inline_kernel
def copy_row(S, dst, src):
    # explicit loop: a slice assignment within one array may take a temporary copy; the
    # parameters beyond S_PEFF are each evaluation's own (f_eval writes them)
    for i in range(S_PEFF):
        S[dst, i] = S[src, i]


@kernel
def f_base(model, u, drive, zone, dt, W, S, p, eps_rule):
    """W[W_XB] = f(W[W_X]); S[S_BASE] the SMA state after the step."""
    copy_row(S, S_BASE, S_PERSIST)
    f_eval(model, W[W_X], u, drive, zone, dt, S[S_BASE], p, W, W[W_XB], eps_rule)


@kernel
def fd_columns(model, u, drive, zone, dt, W, S, p, central, eps_rule, spread=0.0):
    """F = df/dx by finite differences about W[W_X] (W[W_XB] = f(x) already)."""
    n = n_states(W)
    x = W[W_X]
    xb = W[W_XB]
    xp = W[W_XP]
    fx = W[W_FX]
    for j in range(n):
        d = W[W_FD, j]
        if j == X_T1 and spread > 0.0 and d != 0.0:
            # T1 decides where a transformation starts and ends (one-sided kinks of f): a
            # step of `spread` standard deviations, the way T1 moves, puts a kink that lies
            # within T1's uncertainty into the slope, where a tiny step sees it only on the
            # tick that crosses it (and the strain's innovations then pile up until it does)
            d = max(d, spread * math.sqrt(max(W[W_P + j, j], 0.0)))
            if xb[X_T1] < x[X_T1]:
                d = -d
        if d == 0.0:
            for i in range(n):
                W[W_F + i, j] = 0.0
            continue
        for i in range(n):
            xp[i] = x[i]
        xp[j] = x[j] + d
        copy_row(S, S_PERT, S_PERSIST)
        f_eval(model, xp, u, drive, zone, dt, S[S_PERT], p, W, fx, eps_rule)
        if central:
            # f(x - d) into the K row (free until the update)
            xm = W[W_K]
            xp[j] = x[j] - d
            copy_row(S, S_PERT, S_PERSIST)
            f_eval(model, xp, u, drive, zone, dt, S[S_PERT], p, W, xm, eps_rule)
            for i in range(n):
                W[W_F + i, j] = (fx[i] - xm[i]) / (2.0 * d)
        else:
            for i in range(n):
                W[W_F + i, j] = (fx[i] - xb[i]) / d


@kernel
def fd_jacobian(model, u, drive, zone, dt, W, S, p, central, eps_rule, spread=0.0):
    """F = df/dx by finite differences about W[W_X]; W[W_XB] = f(x) and S[S_BASE]
    the SMA state after the unperturbed step."""
    f_base(model, u, drive, zone, dt, W, S, p, eps_rule)
    fd_columns(model, u, drive, zone, dt, W, S, p, central, eps_rule, spread)


@kernel
def cholesky_rows(W, r0, L0):
    """Lower Cholesky factor of the matrix in rows r0.. into rows L0..; False if not
    positive definite (over the states carried)."""
    n = n_states(W)
    for i in range(n):
        for j in range(n):
            W[L0 + i, j] = 0.0
    for j in range(n):
        d = W[r0 + j, j]
        for l in range(j):
            d -= W[L0 + j, l] * W[L0 + j, l]
        if not (d > 0.0):
            return False
        d = math.sqrt(d)
        W[L0 + j, j] = d
        for i in range(j + 1, n):
            v = W[r0 + i, j]
            for l in range(j):
                v -= W[L0 + i, l] * W[L0 + j, l]
            W[L0 + i, j] = v / d
    return True


@kernel
def ukf_predict(model, u, drive, zone, dt, W, S, p, eps_rule, q_scale, alpha, health_k):
    """Scaled unscented prediction (beta 2, kappa 0: the points at +-alpha sqrt(n) columns
    of chol P, weights 1/(2 n alpha^2), the centre 1 - 1/alpha^2 in the mean and
    3 - alpha^2 - 1/alpha^2 in the covariance).  Each point runs f
    from the same zone memory; the memory carried on is that of the centre's step (S_BASE,
    as in the linearised filter).  Returns False (nothing changed but S_BASE / W_XB) if P
    is not positive definite."""
    n = n_states(W)
    f_base(model, u, drive, zone, dt, W, S, p, eps_rule)
    if not cholesky_rows(W, W_P, W_UL):
        return False
    x = W[W_X]
    xi_prior = x[X_XI_S] + x[X_XI_T]
    xp = W[W_XP]
    g = alpha * math.sqrt(float(n))
    for i in range(n):
        W[W_US, i] = W[W_XB, i]
    for k in range(2 * n):
        col = k % n
        sgn = 1.0 if k < n else -1.0
        for i in range(n):
            xp[i] = x[i] + sgn * g * W[W_UL + i, col]
        copy_row(S, S_PERT, S_PERSIST)
        f_eval(model, xp, u, drive, zone, dt, S[S_PERT], p, W, W[W_US + 1 + k], eps_rule)
    wi = 1.0 / (2.0 * n * alpha * alpha)
    w0m = 1.0 - 1.0 / (alpha * alpha)
    w0c = w0m + 3.0 - alpha * alpha
    for i in range(n):
        # the mean from differences to the centre (the weights sum to one): no cancellation
        # of the large centre weight at small alpha
        acc = 0.0
        for k in range(2 * n):
            acc += W[W_US + 1 + k, i] - W[W_US, i]
        x[i] = W[W_US, i] + acc * wi
    # the noise of a step in which the predicted mean's fractions moved (q_row's rule, on the mean)
    qr = misfit_row(W, W_QX if model == MODEL_SMA and x[X_XI_S] + x[X_XI_T] != xi_prior else W_Q, health_k)
    for i in range(n):
        for j in range(i, n):
            d0i = W[W_US, i] - x[i]
            d0j = W[W_US, j] - x[j]
            acc = w0c * d0i * d0j
            for k in range(2 * n):
                acc += wi * (W[W_US + 1 + k, i] - x[i]) * (W[W_US + 1 + k, j] - x[j])
            W[W_P + i, j] = acc
            W[W_P + j, i] = acc
        W[W_P + i, i] += W[qr, i] * q_scale
    return True


@kernel
def symmetrise(W, r0):
    if n_states(W) == N_X:  # the eight-state filter: trip counts known to the compiler
        _symmetrise(W, r0, N_X)
    else:
        _symmetrise(W, r0, n_states(W))


@inline_kernel
def _symmetrise(W, r0, n):
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (W[r0 + i, j] + W[r0 + j, i])
            W[r0 + i, j] = v
            W[r0 + j, i] = v


@kernel
def q_row(model, W):
    """The row of W whose process noise the step from W[W_X] to W[W_XB] takes: W_QX if the
    fractions moved over it (a transformation advanced), else W_Q."""
    if model == MODEL_SMA and W[W_XB, X_XI_S] + W[W_XB, X_XI_T] != W[W_X, X_XI_S] + W[W_X, X_XI_T]:
        return W_QX
    return W_Q


@inline_kernel
def misfit_weight(dt, c, k):
    """K_MISFIT, the weight a step's noise gives W_QM: 0 while the readings' running mean misfit
    |K_BIAS| stays below C_MISFIT_FROM, rising linearly to 1 at C_MISFIT_FULL, and held after the
    mean falls back, released at 1/C_MISFIT_RELEASE per second (0: no hold).  A filter tuned for its
    model keeps that tuning while the readings agree with it, and takes the robust noise where they
    keep falling on one side of its prediction (a wire off its nominal, a misfit that stays)."""
    if not c[C_MISFIT_FULL] > 0.0:
        k[K_MISFIT] = 0.0
        return
    a = (abs(k[K_BIAS]) - c[C_MISFIT_FROM]) / (c[C_MISFIT_FULL] - c[C_MISFIT_FROM])
    a = min(max(a, 0.0), 1.0)
    held = 0.0
    if c[C_MISFIT_RELEASE] > 0.0:
        held = k[K_MISFIT] - dt / c[C_MISFIT_RELEASE]
    k[K_MISFIT] = max(a, held)


@inline_kernel
def misfit_row(W, qr, k):
    """The row of the noise a step takes: ``qr`` (q_row's) moved towards W_QM by K_MISFIT (in
    W_QB), or ``qr`` itself at weight 0."""
    a = k[K_MISFIT]
    if a == 0.0:
        return qr
    for i in range(n_states(W)):
        W[W_QB, i] = W[qr, i] + a * (W[W_QM, i] - W[qr, i])
    return W_QB


@kernel
def cov_predict(W, q_scale, qr):
    """P <- F P F' + q_scale diag(W[qr]), symmetrised (generic: any F in W[W_F]).  Only the
    upper triangle of A F' is formed (P is symmetric by construction), and a zero
    entry of F skips its row of work (F is sparse: R_el's column, the random walks)."""
    if n_states(W) == N_X:  # the eight-state filter: trip counts known to the compiler
        _cov_predict(W, q_scale, qr, N_X)
    else:
        _cov_predict(W, q_scale, qr, n_states(W))


@inline_kernel
def _cov_predict(W, q_scale, qr, n):
    for i in range(n):  # A = F P
        for j in range(n):
            W[W_A + i, j] = 0.0
        for l in range(n):
            f = W[W_F + i, l]
            if f != 0.0:
                for j in range(n):
                    W[W_A + i, j] += f * W[W_P + l, j]
    for i in range(n):  # P = A F' + Q, upper triangle, mirrored
        for j in range(i, n):
            acc = 0.0
            for l in range(n):
                acc += W[W_A + i, l] * W[W_F + j, l]
            W[W_P + i, j] = acc
            W[W_P + j, i] = acc
        W[W_P + i, i] += W[qr, i] * q_scale


@kernel
def joseph_update(W, nu, s_inn, Rm):
    """x <- x + K nu, P <- (I - K H) P (I - K H)' + K R K' for a scalar reading.

    W[W_PH] must hold a = P H' and s_inn = H a + R.  The two products with (I - K H)
    are rank-one corrections, so the Joseph form costs O(n^2) here.
    """
    if n_states(W) == N_X:  # the eight-state filter: trip counts known to the compiler
        _joseph_update(W, nu, s_inn, Rm, N_X)
    else:
        _joseph_update(W, nu, s_inn, Rm, n_states(W))


@inline_kernel
def _joseph_update(W, nu, s_inn, Rm, n):
    for i in range(n):
        W[W_K, i] = W[W_PH, i] / s_inn
        # A state with a variance floor takes only the share of the gain that keeps its
        # variance at the floor (partial update): with gain g K_i its variance falls by
        # g (2 - g) a_i^2 / s, so g = 1 - sqrt(1 - r) leaves exactly the floor; once there,
        # g = 0 (a consider state). The Joseph form below stays exact for the reduced gain.
        floor = W[W_PMIN, i]
        if floor > 0.0:
            drop = W[W_PH, i] * W[W_PH, i] / s_inn
            room = W[W_P + i, i] - floor
            if room <= 0.0:  # at or above the floor's reach (a consider state): 0/0 otherwise
                W[W_K, i] = 0.0
            elif drop > room:
                r = room / drop
                W[W_K, i] *= 1.0 - math.sqrt(1.0 - r)
        W[W_X, i] += W[W_K, i] * nu
    # A = (I - K H) P = P - K (H P),  H P = a' (P symmetric)
    for i in range(n):
        for j in range(n):
            W[W_A + i, j] = W[W_P + i, j] - W[W_K, i] * W[W_PH, j]
    # P = A (I - K H)' + K R K' = A - (A H') K' + R K K'
    for i in range(n):
        ah = 0.0
        for l in range(n):
            ah += W[W_A + i, l] * W[W_H, l]
        for j in range(n):
            W[W_P + i, j] = W[W_A + i, j] - ah * W[W_K, j] + Rm * W[W_K, i] * W[W_K, j]
    _symmetrise(W, W_P, n)
    # A lifted state keeps its full gain and has its variance raised back to the lift where the
    # update took it below: process noise added on demand (a positive diagonal term, so P stays
    # positive definite), which keeps the state learning where a floor would hold it.
    for i in range(n):
        lift = W[W_PLIFT, i]
        if W[W_P + i, i] < lift:
            W[W_P + i, i] = lift


@inline_kernel
def force_model(x, mp, H):
    """Gripper force hook: y = force(x), H = dy/dx.  Placeholder kernel until the
    gripper model lands: affine in the state, y = mp[0] + sum_j mp[1 + j] x_j.
    Replace the body (same signature; parameters in mp) for a nonlinear model."""
    y = mp[0]
    for j in range(N_X):
        H[j] = mp[1 + j]
        y += mp[1 + j] * x[j]
    return y


@inline_kernel
def measure(kind, x, c, H, s, p):
    """Predicted reading h(x) of the configured kind; fills H = dh/dx.  ``s``: the SMA state
    (zone memory) the predicted x came with.  The learnt wire's factors are not read: their
    H entries stay 0 (they reach the reading through f, in P)."""
    for j in range(H.shape[0]):
        H[j] = 0.0
    if kind == MEAS_STRAIN:
        if c[C_EPS_RULE] == EPS_LAW:
            # x[eps] is the law's strain at x: the reading sees T1, sigma and the fractions
            H[X_T1], H[X_SIGMA], H[X_XI_S], H[X_XI_T] = strain_partials(x[X_T1], x[X_SIGMA], s, p)
        else:
            H[X_EPS] = 1.0
        return x[X_EPS]
    if kind == MEAS_RESISTANCE:
        H[X_R_EL] = 1.0
        return x[X_R_EL] + c[C_MP]  # mp[0] = series lead resistance, Ohm
    return force_model(x, c[C_MP:], H)


@kernel
def read_measurement(kind, sample, c, out):
    """Reading and its noise variance into out[2], out[3].  Returns 0 usable,
    1 rejected (invalid flag, NaN, out of range), 2 no signal (resistance at too
    little current: not an error, just nothing to read)."""
    if sample[S_VALID] != 1.0:
        return 1
    Rm = c[C_R]
    if kind == MEAS_STRAIN:
        y = sample[S_STRAIN]
    elif kind == MEAS_RESISTANCE:
        V = sample[S_V]
        I = sample[S_I]
        if not (math.isfinite(V) and math.isfinite(I)):
            return 1
        if abs(I) < c[C_I_MIN]:
            return 2
        y = V / I
        # propagate the readback noise of V and I to V/I (first order)
        if V != 0.0:
            rv = c[C_SIGMA_V] / V
        else:
            rv = 0.0
        ri = c[C_SIGMA_I] / I
        Rm = Rm + y * y * (rv * rv + ri * ri)
    else:
        y = sample[S_FORCE]
    if not math.isfinite(y) or y < c[C_Y_MIN] or y > c[C_Y_MAX]:
        return 1
    out[2] = y
    out[3] = Rm
    return 0


@kernel
def apply_bounds(x, c, k):
    """h > 0 (>= C_H_MIN), sigma >= 0, 0 <= xi_S, xi_T, xi_S + xi_T <= 1.  Counted."""
    hit = False
    if x[X_H] < c[C_H_MIN]:
        x[X_H] = c[C_H_MIN]
        hit = True
    if x[X_SIGMA] < 0.0:
        x[X_SIGMA] = 0.0
        hit = True
    if x[X_XI_S] < 0.0:
        x[X_XI_S] = 0.0
        hit = True
    elif x[X_XI_S] > 1.0:
        x[X_XI_S] = 1.0
        hit = True
    if x[X_XI_T] < 0.0:
        x[X_XI_T] = 0.0
        hit = True
    elif x[X_XI_T] > 1.0 - x[X_XI_S]:
        x[X_XI_T] = 1.0 - x[X_XI_S]
        hit = True
    if hit:
        k[K_BOUND_HITS] += 1.0


@kernel
def _bias_average(z, dt, c, k):
    """The running mean of the normalised innovation z = nu / sqrt(S) of the readings folded in
    and of the gated ones after the first of a run (both at the gate: a reading the model cannot
    explain twice running is a step, not a spike; isolated one-sided spikes must not read as a
    bias).  A consistent filter's z is zero-mean with unit variance, so its mean over tau holds
    near 0 (sd about sqrt(dt / 2 tau)); a misfit the state keeps absorbing one way -- a model
    that goes on predicting wrong, as after a load change the held sigma cannot follow -- biases
    it while the NIS, z squared, stays near 1."""
    if c[C_BIAS_TAU] > 0.0:
        k[K_BIAS] += (z - k[K_BIAS]) * min(1.0, dt / c[C_BIAS_TAU])


@kernel
def correct(kind, y, Rm, dt, W, S, p, c, k):
    """Gated scalar update with the reading y (variance Rm).  Returns True if folded in."""
    n = n_states(W)
    x = W[W_X]
    hx = measure(kind, x, c, W[W_H], S[S_PERSIST], p)
    s_inn = Rm
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += W[W_P + i, j] * W[W_H, j]
        W[W_PH, i] = acc
        s_inn += W[W_H, i] * acc
    nu = y - hx
    k[K_INNOV] = nu
    if not (s_inn > 0.0) or not math.isfinite(nu):
        k[K_REJECTED] += 1.0
        return False
    nis = nu * nu / s_inn
    k[K_NIS] = nis
    if nis > c[C_GATE]:
        if k[K_CONSEC_GATED] < c[C_GATE_CONSEC]:
            k[K_CONSEC_GATED] += 1.0
            k[K_GATED] += 1.0
            if c[C_NIS_TAU] > 0.0:
                k[K_NIS_AVG] += (c[C_GATE] - k[K_NIS_AVG]) * min(1.0, dt / c[C_NIS_TAU])
            if k[K_CONSEC_GATED] >= 2.0:  # a run of them, not an isolated spike: at the gate
                _bias_average(math.copysign(math.sqrt(c[C_GATE]), nu), dt, c, k)
            return False
        # A persistent innovation is not a spike: take it (re-acquire), clipped to the
        # gate (Huber-type) so a misfit is followed at a bounded rate and can never
        # throw a weakly observed state (T1 through Theta) far off in one step.
        k[K_REACQUIRED] += 1.0
        nu = math.copysign(math.sqrt(c[C_GATE] * s_inn), nu)
        nis = c[C_GATE]
    k[K_CONSEC_GATED] = 0.0
    # health: average NIS over the readings, each clipped at the gate (a gated one
    # counts as the gate) -- isolated spikes move it little, a persistent misfit holds
    # it near the gate; a healthy filter sits near 1 with brief excursions at zone
    # changes
    if c[C_NIS_TAU] > 0.0:
        k[K_NIS_AVG] += (nis - k[K_NIS_AVG]) * min(1.0, dt / c[C_NIS_TAU])
    _bias_average(nu / math.sqrt(s_inn), dt, c, k)
    joseph_update(W, nu, s_inn, Rm)
    k[K_CORRECTED] += 1.0
    return True


@kernel
def _bias_beyond(mean, bound, side):
    """The mean normalised innovation past ``bound`` on ``side`` (BIAS_*), strictly."""
    if side == BIAS_POSITIVE:
        return mean > bound
    if side == BIAS_NEGATIVE:
        return -mean > bound
    return abs(mean) > bound


@kernel
def health(W, c, k):
    ok = True
    n = n_states(W)
    for i in range(n):
        if not math.isfinite(W[W_X, i]) or not (W[W_P + i, i] > 0.0):
            ok = False
        for j in range(n):
            if not math.isfinite(W[W_P + i, j]):
                ok = False
    if k[K_NIS_AVG] > c[C_NIS_DIVERGE]:
        ok = False
    if c[C_BIAS_DIVERGE] > 0.0 and _bias_beyond(k[K_BIAS], c[C_BIAS_DIVERGE], c[C_BIAS_SIDE]):
        ok = False
    if ok:
        k[K_DIVERGED] = 0.0
    else:
        k[K_DIVERGED] = 1.0
        k[K_DIVERGED_TICKS] += 1.0


@kernel
def ekf_update(u, dt, sample, W, S, p, c, k, zs, zp):
    """One filter tick: select the zone, predict over dt with input u (the command
    applied during the last period), correct with ``sample`` (drivers S_* slots)."""
    k[K_UPDATES] += 1.0
    x = W[W_X]
    if not (dt > 0.0 and dt <= DT_MAX):
        # a non-positive or absurd period would poison f (rates divide by dt): skip the
        # tick, counted; the estimate and covariance are left as they were
        k[K_BAD_DT] += 1.0
        return int(k[K_CTL_ZONE])
    model = int(c[C_MODEL])
    zone = 0
    ctl_zone = 0
    if model == MODEL_SMA:
        own = c[C_ZONE_MODE] == ZONE_MODEL
        if not own or c[C_CTL_ZONE] == CTL_ZONE_SELECTOR:
            ctl_zone = select_zone(x[X_T1], x[X_SIGMA], dt, zs, zp, p)
        zone = ZONE_OWN if own else ctl_zone
    # predict
    drive = int(c[C_DRIVE])
    eps_rule = int(c[C_EPS_RULE])
    # Q is tuned per DT_Q (the 200 Hz tick): a random walk's variance grows with time, so it
    # scales with the period (exactly 1 at 200 Hz)
    q_scale = dt / DT_Q
    misfit_weight(dt, c, k)
    done = False
    if c[C_PREDICT] == PREDICT_UKF:
        done = ukf_predict(model, u, drive, zone, dt, W, S, p, eps_rule, q_scale, c[C_UKF_ALPHA], k)
        if not done:
            k[K_UKF_FALLBACK] += 1.0
    if not done:
        f_base(model, u, drive, zone, dt, W, S, p, eps_rule)
        # the Jacobian is reused for C_JAC_EVERY ticks unless the step changed zone (a new
        # set of equations) or the transformation started or stopped (the one-way acceptance
        # switches the fractions' rows on or off); always recomputed when C_JAC_EVERY <= 1
        z_end = 0.0
        qr = q_row(model, W)
        moving = 1.0 if qr == W_QX else 0.0
        if model == MODEL_SMA:
            z_end = S[S_BASE, S_ZONE]
        if (
            c[C_JAC_EVERY] <= 1.0
            or k[K_JAC_AGE] + 1.0 >= c[C_JAC_EVERY]
            or k[K_JAC_EVALS] == 0.0
            or z_end != S[S_PERSIST, S_ZONE]
            or moving != k[K_JAC_XI]
        ):
            k[K_JAC_XI] = moving
            fd_columns(model, u, drive, zone, dt, W, S, p, int(c[C_JAC]) == JAC_CENTRAL, eps_rule, c[C_FD_SPREAD])
            k[K_JAC_AGE] = 0.0
            k[K_JAC_EVALS] += 1.0
        else:
            k[K_JAC_AGE] += 1.0
    copy_row(S, S_PERSIST, S_BASE)
    if model == MODEL_SMA:
        if zone == ZONE_OWN:
            zone = int(S[S_PERSIST, S_ZONE])
        if c[C_CTL_ZONE] == CTL_ZONE_MODEL:
            ctl_zone = zone
    k[K_ZONE] = zone
    if ctl_zone != k[K_CTL_ZONE]:
        k[K_ZONE_CHANGES] += 1.0
    k[K_CTL_ZONE] = ctl_zone
    if not done:
        for i in range(n_states(W)):
            x[i] = W[W_XB, i]
        cov_predict(W, q_scale, misfit_row(W, qr, k))
    # correct
    kind = int(c[C_KIND])
    st = read_measurement(kind, sample, c, W[W_T])
    if st == 1:
        k[K_REJECTED] += 1.0
    elif st == 2:
        k[K_NO_SIGNAL] += 1.0
    else:
        correct(kind, W[W_T, 2], W[W_T, 3], dt, W, S, p, c, k)
    if c[C_BOUNDS] != 0.0:
        apply_bounds(x, c, k)
        for j in range(N_X, n_states(W)):
            if x[j] < WIRE_FACTOR_MIN or x[j] > WIRE_FACTOR_MAX:
                x[j] = min(max(x[j], WIRE_FACTOR_MIN), WIRE_FACTOR_MAX)
                k[K_BOUND_HITS] += 1.0
        s = S[S_PERSIST]
        s[S_XI_S] = x[X_XI_S]
        s[S_XI_T] = x[X_XI_T]
        if eps_rule == EPS_LAW:
            x[X_EPS] = strain(x[X_T1], x[X_SIGMA], s, p)
        s[S_EPS] = x[X_EPS]
        s[S_T1_PREV] = x[X_T1]
        s[S_SIG_PREV] = x[X_SIGMA]
    health(W, c, k)
    return ctl_zone


@kernel
def is_spd(W, scratch):
    """Cholesky test of P (W rows W_P..) in ``scratch`` (N_XA, N_XA) over the states carried:
    True if symmetric positive definite."""
    n = n_states(W)
    for i in range(n):
        for j in range(n):
            if W[W_P + i, j] != W[W_P + j, i]:
                return False
            scratch[i, j] = W[W_P + i, j]
    for j in range(n):
        d = scratch[j, j]
        for l in range(j):
            d -= scratch[j, l] * scratch[j, l]
        if not (d > 0.0):
            return False
        d = math.sqrt(d)
        scratch[j, j] = d
        for i in range(j + 1, n):
            v = scratch[i, j]
            for l in range(j):
                v -= scratch[i, l] * scratch[j, l]
            scratch[i, j] = v / d
    return True


def new_workspace() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Allocate (W, S, c, k) once: the filter carries the N_X public states."""
    W = np.zeros((NW, N_XA))
    W[W_MODEL, 3] = N_X
    return W, np.zeros((3, N_SW)), np.zeros(N_C), np.zeros(N_K)
