"""The fast pace's cheap call paths (compiled entry points bound to the loop's own buffers,
the sim rig's one-kernel advance) give exactly what the type-checked dispatcher paths give,
and anything else still goes through the dispatcher."""

import numpy as np

from drivers.interface import S_AGE, S_I, S_STRAIN, S_T, S_V, S_VALID, new_sample
from orca_ctrl.config import config_from_dict
from orca_ctrl.runtime.safety import F_DIVERGED, Safety
from orca_ctrl.runtime.service import make_controller, make_estimator
from sim_plant.rig import make_sim_rig

CFG = config_from_dict(
    {"loop": {"pace": "fast"}, "plant": {"model": "lumped", "noise_strain_std": 5e-5, "delay_ticks": 2, "seed": 4}}
)


def _drive(rig, sample, ticks=300, late_at=150):
    """Read/write/advance like the loop, one tick 20 ms late; returns samples and truths."""
    out, truth, t = [], np.zeros(8), 0.0
    for k in range(ticks):
        if k == late_at:
            t += 0.02
        rig.read(sample)
        rig.truth(truth)
        out.append(np.concatenate([sample, truth]))
        rig.write(1.5 if k < 200 else 0.0)
        rig.advance(t, 0.005)
        t += 0.005
    return np.array(out)


def test_warmed_sim_rig_matches_the_python_paths_exactly():
    fast, slow = make_sim_rig(CFG), make_sim_rig(CFG)
    fast.warm()  # binds the compiled entry points
    for r in (fast, slow):
        r.start()
        r.arm()
    a = _drive(fast, new_sample())
    b = _drive(slow, new_sample())
    np.testing.assert_array_equal(a, b)
    assert fast.steps == slow.steps == 300 + 4 and fast.reads == slow.reads


def test_a_foreign_sample_buffer_goes_through_the_dispatcher():
    rig = make_sim_rig(CFG)
    rig.warm()
    rig.start()
    s1 = new_sample()
    rig.read(s1)
    assert rig._read_out is s1
    strided = np.zeros((len(s1), 2))[:, 0]  # not the type the entry point was bound to
    rig.read(strided)
    assert rig._read_out is s1 and np.isfinite(strided[S_STRAIN])


def test_estimator_controller_safety_same_on_bound_and_foreign_buffers():
    runs = []
    for foreign in (False, True):
        est, ctl = make_estimator(CFG), make_controller(CFG)
        saf = Safety(CFG.safety, u_max=2.0)
        own = new_sample()
        other = np.zeros((len(own), 3))[:, 1]  # strided: dispatcher path every tick
        rec = []
        for k in range(200):
            s = other if foreign else own
            s[:] = own
            s[S_T], s[S_VALID], s[S_STRAIN], s[S_AGE], s[S_V], s[S_I] = k * 0.005, 1.0, 0.05 - 1e-4 * k, 0.0, 1.0, 3.0
            est.update(1.0, s, 0.005)
            x = est.x if not foreign else est.x.copy()
            u = ctl.update(0.03, s[S_STRAIN], x, est.zone, 0.005)
            code = saf.check(k * 0.005, s, x, u, 0, 0.005, est)
            rec.append(np.concatenate([est.x, [u, est.zone, ctl.controller_zone, code]]))
        runs.append(np.array(rec))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_divergence_poll_uses_the_cheap_flag_and_words_the_fault_from_stats():
    from orca_ctrl import ekf as E

    est = make_estimator(CFG)
    saf = Safety(CFG.safety, u_max=2.0)
    s = new_sample()
    s[S_T], s[S_VALID], s[S_STRAIN], s[S_AGE], s[S_V], s[S_I] = 0.0, 1.0, 0.05, 0.0, 0.0, 0.0
    assert not est.diverged()
    est.k[E.K_DIVERGED] = 1.0
    assert est.diverged() and est.stats()["diverged"]
    codes = [saf.check(k * 0.005, s, est.x, 0.0, 0, 0.005, est) for k in range(20)]
    assert codes[:19] == [0] * 19 and codes[19] == F_DIVERGED  # polled every 20th tick, as before
    assert "estimator reports divergence" in saf.detail and "'diverged': True" in saf.detail
