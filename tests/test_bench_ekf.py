"""``bench ekf`` times the work the loop does: its compiled-tick path gives the same
estimates and commands as the stage-by-stage wrappers, bit for bit."""

import numpy as np

from drivers.interface import S_STRAIN, S_VALID, new_sample
from orca_ctrl.bench.ekf import _compiled_ticks, _record
from orca_ctrl.controllers import CS_U, make_controller
from orca_ctrl.estimator import make_estimator


def test_the_timed_compiled_tick_is_the_wrapped_tick_bit_for_bit():
    u_prev, y, ref = _record(20.0)
    n = 1500  # through the first contraction and its zone changes
    u_prev, y, ref = u_prev[:n], y[:n], ref[:n]
    a, b = make_estimator({}), make_estimator({})
    ca, cb = make_controller({"kind": "vpi"}), make_controller({"kind": "vpi"})
    smp = new_sample()
    smp[S_VALID] = 1.0
    xs, us = [], []
    for j in range(n):
        smp[S_STRAIN] = y[j]
        a.update(u_prev[j], smp, 0.005)
        us.append(ca.update(ref[j], y[j], a.x, a.zone, 0.005))
        xs.append(a.x.copy())
    smp2 = new_sample()
    smp2[S_VALID] = 1.0
    out = np.empty(n)
    _compiled_ticks(u_prev, y, ref, smp2, b.W, b.S, b.p, b.c, b.k, b.zs, b.zp, cb.cp, cb.cs, out)
    assert np.array_equal(b.x, xs[-1]) and np.array_equal(b.P, a.P)
    assert cb.cs[CS_U] == us[-1]
    assert b.stats()["zone_changes"] == a.stats()["zone_changes"] > 0
    assert np.all(out > 0.0) and np.all(out < 1.0)  # seconds per tick, read from the clock
