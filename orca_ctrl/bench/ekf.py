"""``bench ekf``: one loop tick (estimator + zone logic + controller) against FilterPy.

All figures are measured side by side in one run, on the same replayed closed-loop
trajectory (a wire-track run, standard PI, strain sensing: inputs and samples are
recorded once and fed to every contender), with compile time excluded (everything
is warmed first).  Each tick is timed on its own with ``perf_counter_ns`` (the
timer's own cost, ~50-100 ns, is included: conservative); medians over the ticks.

- ``orca_tick_us_median``: the estimate and control stages of the loop's compiled tick
  (``orca_ctrl.runtime.tick``, the default service's tick: the simulated rig), i.e.
  ``ekf_update`` + ``controller_update`` called from compiled code and timed there with
  CLOCK_MONOTONIC (two clock reads, ~40 ns, included: conservative);
- ``orca_tick_wrapped_us_median``: ``estimator.update`` + ``controller.update`` through the
  Python wrapper methods, as the stage-by-stage tick calls them (a rig whose read is not
  a compiled kernel: the hardware rigs); each call pays ~0.2-0.4 µs of argument unboxing;
- ``ekf_step_us_median``: the compiled ``ekf_update`` kernel called directly;
- ``filterpy_step_us_median``: FilterPy's ``ExtendedKalmanFilter`` doing the same
  model and maths: f (the same physics kernels, its zone from its own predicted state
  as the filter's default, or the same selector when the filter runs it; called
  from a Python callable), a forward-difference Jacobian built in Python, FilterPy's
  predict (F P F' + Q) and its Joseph-form update with H and R, then the same state
  bounds (not the variance floor: FilterPy's update has no partial update; in the orca
  kernel it is a few comparisons).  (No innovation gate on the FilterPy side: it would only add work.)
- ``speedup`` = filterpy_step_us_median / orca_tick_us_median.

Also the Jacobian's cost and accuracy: forward differences (the filter's choice)
against central differences with steps ten times smaller, relative Frobenius error
over states sampled along the trajectory.
"""

from __future__ import annotations

import os
import time

import numpy as np

from drivers.interface import S_STRAIN, S_VALID, new_sample
from orca_ctrl import ekf as E
from orca_ctrl.controllers import controller_update
from orca_ctrl.interfaces import N_X, X_SIGMA, X_T1
from orca_ctrl.runtime.tick import monotonic_s
from orca_ctrl.zone_selector import select_zone
from sim_plant.physics.jit import kernel


@kernel
def _compiled_ticks(u_prev, y, ref, sample, W, S, p, c, k, zs, zp, cp, cs, out):  # pragma: no cover - compiled
    """The estimate and control stages as ``runtime.tick.run_ticks`` calls them, each tick
    timed from compiled code (s)."""
    x = W[E.W_X]
    for j in range(y.shape[0]):
        sample[S_STRAIN] = y[j]
        w0 = monotonic_s()
        zone = E.ekf_update(u_prev[j], 0.005, sample, W, S, p, c, k, zs, zp)
        controller_update(ref[j], y[j], x, zone, 0.005, cp, cs)
        out[j] = monotonic_s() - w0


def _record(seconds: float = 40.0):
    """Inputs and samples of a closed-loop wire-track run (spi, 1-3 %)."""
    from orca_ctrl.scenes.wire_track import TrackParams, simulate

    run = simulate(TrackParams(controller="spi", cycles=max(1, int(seconds // 20))))
    rng = np.random.default_rng(1)
    y = run.truth[:, 4] + rng.standard_normal(run.t.size) * 5e-5
    u_prev = np.concatenate(([0.0], run.u[:-1]))
    return u_prev, y, run.ref


def _filterpy_filter(est):
    from filterpy.kalman import ExtendedKalmanFilter

    W, S, p, c = est.W.copy(), est.S.copy(), est.p, est.c
    zs, zp = est.zs.copy(), est.zp
    drive = int(c[E.C_DRIVE])
    fd = W[E.W_FD, :N_X].copy()
    Q = np.diag(W[E.W_Q, :N_X])
    QX = np.diag(W[E.W_QX, :N_X])  # over a step in which the fractions move (ekf.q_row)
    R = np.array([[c[E.C_R]]])
    H = np.zeros((1, N_X))
    H[0, 4] = 1.0
    s_persist = S[E.S_PERSIST].copy()
    eps_rule = int(c[E.C_EPS_RULE])
    own = c[E.C_ZONE_MODE] == E.ZONE_MODEL
    spread = c[E.C_FD_SPREAD]

    def f(x, u, zone, s_out):
        """The process model as a Python callable (one compiled physics step)."""
        s_out[:] = s_persist
        xo = np.empty(N_X)
        E.f_eval(E.MODEL_SMA, x, u, drive, zone, 0.005, s_out, p, W, xo, eps_rule)
        return xo

    class PhysicsEKF(ExtendedKalmanFilter):
        def predict_x(self, u=0):
            self.x = self._fx

    ekf = PhysicsEKF(dim_x=N_X, dim_z=1)
    ekf.x = est.x.copy().reshape(N_X, 1)
    ekf.P = est.P.copy()
    ekf.Q = Q
    ekf.R = R
    s_base = np.empty_like(s_persist)
    s_tmp = np.empty_like(s_persist)

    def hj(x):
        return H

    def hx(x):
        return H @ x

    def step(u, y, dt):
        nonlocal s_persist
        x = ekf.x[:, 0]
        zone = E.ZONE_OWN if own else select_zone(x[X_T1], x[X_SIGMA], dt, zs, zp, p)
        fx = f(x, u, zone, s_base)
        F = np.empty((N_X, N_X))
        for j in range(N_X):
            if fd[j] == 0.0:
                F[:, j] = 0.0
                continue
            d = fd[j]
            if j == X_T1 and spread > 0.0:  # T1's step in its standard deviations, the way it moves
                d = max(d, spread * np.sqrt(max(ekf.P[j, j], 0.0)))
                if fx[X_T1] < x[X_T1]:
                    d = -d
            xp = x.copy()
            xp[j] += d
            F[:, j] = (f(xp, u, zone, s_tmp) - fx) / d
        ekf.F = F
        ekf.Q = QX if fx[2] + fx[3] != x[2] + x[3] else Q
        ekf._fx = fx.reshape(N_X, 1)
        ekf.predict()
        s_persist = s_base.copy()
        if np.isfinite(y):
            ekf.update(np.array([[y]]), hj, hx)
        xs = ekf.x[:, 0]
        xs[7] = max(xs[7], c[E.C_H_MIN])
        xs[6] = max(xs[6], 0.0)
        xs[2] = min(max(xs[2], 0.0), 1.0)
        xs[3] = min(max(xs[3], 0.0), 1.0 - xs[2])
        return ekf.x

    return step


def _jacobian_accuracy(est, u_prev, y, n_samples: int = 60) -> dict:
    """Forward (default steps) vs central (steps / 10) on states along the replay."""
    est.reset()
    smp = new_sample()
    smp[S_VALID] = 1.0
    every = max(1, len(y) // n_samples)
    errs, t_fwd, t_cen = [], [], []
    W2, S2 = est.W.copy(), est.S.copy()
    for k in range(len(y)):
        if k % every == every - 1:
            zone = E.ZONE_OWN if est.c[E.C_ZONE_MODE] == E.ZONE_MODEL else est.zone
            for central, out in ((False, t_fwd), (True, t_cen)):
                W2[:] = est.W
                S2[:] = est.S
                if central:
                    W2[E.W_FD] /= 10.0
                t0 = time.perf_counter_ns()
                E.fd_jacobian(E.MODEL_SMA, u_prev[k], 0, zone, 0.005, W2, S2, est.p, central, int(est.c[E.C_EPS_RULE]))
                out.append((time.perf_counter_ns() - t0) / 1000.0)
                if central:
                    Fc = W2[E.W_F : E.W_F + N_X, :N_X].copy()
                else:
                    Ff = W2[E.W_F : E.W_F + N_X, :N_X].copy()
            errs.append(np.linalg.norm(Ff - Fc) / np.linalg.norm(Fc))
        smp[S_STRAIN] = y[k]
        est.update(u_prev[k], smp, 0.005)
    errs = np.array(errs)
    return {
        "jacobian_forward_us_median": float(np.median(t_fwd)),
        "jacobian_central_us_median": float(np.median(t_cen)),
        "jacobian_rel_err_median": float(np.median(errs)),
        "jacobian_rel_err_p95": float(np.percentile(errs, 95)),
        "jacobian_rel_err_max": float(errs.max()),
    }


def bench_ekf(seconds: float = 40.0, filterpy_ticks: int = 2000) -> dict:
    """Medians of one tick (µs), compile excluded; see the module docstring."""
    from orca_ctrl.controllers import make_controller
    from orca_ctrl.estimator import make_estimator

    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core
    except (AttributeError, OSError):
        pass
    u_prev, y, ref = _record(seconds)
    n = len(y)
    est = make_estimator({})
    ctl = make_controller({"kind": "vpi"})
    est.warm()
    ctl.warm()
    smp = new_sample()
    smp[S_VALID] = 1.0
    pc = time.perf_counter_ns

    # 1. the loop's compiled tick (estimate + control stages); warmed on the replay first
    t_comp = np.empty(n)
    for _ in range(2):
        est.reset()
        ctl.reset()
        _compiled_ticks(u_prev, y, ref, smp, est.W, est.S, est.p, est.c, est.k, est.zs, est.zp, ctl.cp, ctl.cs, t_comp)

    # 2. the stage-by-stage tick through the wrappers
    est.reset()
    ctl.reset()
    x = est.x
    t_tick = np.empty(n)
    for k in range(n):
        smp[S_STRAIN] = y[k]
        u = u_prev[k]
        r = ref[k]
        t0 = pc()
        est.update(u, smp, 0.005)
        ctl.update(r, y[k], x, est.zone, 0.005)
        t_tick[k] = pc() - t0

    # 3. the kernel alone
    est.reset()
    W, S, p, c, kk, zs, zp = est.W, est.S, est.p, est.c, est.k, est.zs, est.zp
    kern = E.ekf_update
    t_kern = np.empty(n)
    for k in range(n):
        smp[S_STRAIN] = y[k]
        u = u_prev[k]
        t0 = pc()
        kern(u, 0.005, smp, W, S, p, c, kk, zs, zp)
        t_kern[k] = pc() - t0

    # 4. FilterPy, same model and maths
    est.reset()
    step = _filterpy_filter(est)
    m = min(filterpy_ticks, n)
    step(u_prev[0], y[0], 0.005)  # warm its Python paths
    t_fp = np.empty(m)
    for k in range(m):
        t0 = pc()
        step(u_prev[k], y[k], 0.005)
        t_fp[k] = pc() - t0

    tick = float(np.median(t_comp)) * 1e6
    wrapped = float(np.median(t_tick)) / 1000.0
    kernel_us = float(np.median(t_kern)) / 1000.0
    fp = float(np.median(t_fp)) / 1000.0
    res = {
        "orca_tick_us_median": tick,
        "ekf_step_us_median": kernel_us,
        "filterpy_step_us_median": fp,
        "speedup": fp / tick,
        "speedup_kernel": fp / kernel_us,
        "orca_tick_us_p99": float(np.percentile(t_comp, 99)) * 1e6,
        "orca_tick_wrapped_us_median": wrapped,
        "orca_tick_wrapped_us_p99": float(np.percentile(t_tick, 99)) / 1000.0,
        "speedup_wrapped": fp / wrapped,
        "ticks": int(n),
        "filterpy_ticks": int(m),
    }
    res.update(_jacobian_accuracy(est, u_prev, y))
    return res
