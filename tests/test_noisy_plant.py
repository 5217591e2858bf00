"""The lumped plant with temperature process noise (sim_plant.noisy_plant): without noise it is
the lumped plant bit for bit; each step adds exactly sd * N(0, 1) to T1 and T2 (the draws of its
seed, none used up by warm()); the range of q; and the service runs it stage by stage (its step
is Python)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_plant.noisy_plant import NoisyWirePlant
from sim_plant.physics import plant_kernels as K
from sim_plant.plant import WirePlant


def _heat(plant, steps=400, u=6.0):
    for _ in range(steps):
        plant.step(u)
    return plant


def test_without_noise_it_is_the_lumped_plant_bit_for_bit():
    a = _heat(WirePlant())
    b = _heat(NoisyWirePlant(q_T1=0.0, q_T2=0.0, seed=3))
    np.testing.assert_array_equal(a.T, b.T)
    np.testing.assert_array_equal(a.s, b.s)
    np.testing.assert_array_equal(a.q, b.q)


def test_each_step_adds_sd_times_its_seeds_draws_to_t1_and_t2_only():
    q1, q2 = 1e-3, 1e-4
    noisy = NoisyWirePlant(q_T1=q1, q_T2=q2, seed=7)
    noisy.warm()  # uses no draws
    _heat(noisy, 100)
    plain = WirePlant()
    plain.T[:], plain.s[:], plain.q[:] = noisy.T, noisy.s, noisy.q
    draws = np.random.default_rng(7).standard_normal(2 * 101)[-2:]  # the 101st step's pair
    noisy.step(6.0)
    plain.step(6.0)
    np.testing.assert_array_equal(noisy.s, plain.s)  # the step itself is the lumped one
    assert noisy.T[0] - plain.T[0] == pytest.approx(np.sqrt(q1) * draws[0], rel=1e-9, abs=1e-15)
    assert noisy.T[1] - plain.T[1] == pytest.approx(np.sqrt(q2) * draws[1], rel=1e-9, abs=1e-15)
    assert (noisy.q[K.Q_T1], noisy.q[K.Q_T2]) == (noisy.T[0], noisy.T[1])  # the truth reads them


def test_q_range_names_the_field():
    for ok in (0.0, 1.0):
        NoisyWirePlant(q_T1=ok, q_T2=ok, seed=0)
    for name in ("q_T1", "q_T2"):
        for bad in (-1e-9, 1.0 + 1e-9):
            kw = {"q_T1": 0.0, "q_T2": 0.0, name: bad}
            with pytest.raises(ValueError, match=rf"{name}: must be in \[0, 1\]"):
                NoisyWirePlant(seed=0, **kw)


def test_the_service_runs_it_stage_by_stage():
    from orca_ctrl.config import load_config
    from orca_ctrl.loop import run_service

    cfg = load_config(None, {"telemetry": {"enabled": False}, "logging": {"enabled": False}, "loop": {"pace": "fast"}})
    plain = run_service(cfg, duration_s=2.0, telemetry=False, install_signals=False)
    noisy = run_service(
        cfg,
        duration_s=2.0,
        telemetry=False,
        install_signals=False,
        plant_factory=lambda c: NoisyWirePlant(q_T1=1e-3, q_T2=1e-4, seed=1),
    )
    assert plain["tick"] == "compiled" and noisy["tick"] == "stages"
    assert noisy["ticks"] == plain["ticks"] == 400 and noisy["faults"] == []


def test_the_compiled_run_without_noise_is_refused():
    with pytest.raises(NotImplementedError, match="adds no noise"):
        NoisyWirePlant(q_T1=1e-3, q_T2=0.0, seed=0).run(np.zeros(3))


def test_shaped_noise_follows_the_plants_fractions():
    """With ``q_transforming`` a step in which the plant's fractions moved takes that variance and
    a still step the other (one pair of draws per step either way, as the filter's Q is shaped)."""
    q_still, q_moving = (0.0, 0.0), (1e-3, 1e-4)
    noisy = NoisyWirePlant(q_T1=q_still[0], q_T2=q_still[1], q_transforming=q_moving, seed=5)
    plain = WirePlant()
    rng = np.random.default_rng(5)
    seen = {True: 0, False: 0}
    for _ in range(1200):  # at 1 V the wire transforms over ~900 of its first 2000 steps
        plain.T[:], plain.s[:], plain.q[:] = noisy.T, noisy.s, noisy.q
        xi = noisy.xi
        noisy.step(1.0)
        plain.step(1.0)
        w = rng.standard_normal(2)
        moved = noisy.xi != xi
        sd = np.sqrt(q_moving if moved else q_still)
        np.testing.assert_allclose(noisy.T - plain.T, sd * w, rtol=1e-9, atol=1e-15)
        seen[moved] += 1
    assert seen[True] > 50 and seen[False] > 50, seen  # both kinds of step were exercised


def test_q_transforming_range_names_the_field():
    NoisyWirePlant(q_T1=0.0, q_T2=0.0, q_transforming=(1.0, 0.0), seed=0)
    for i in (0, 1):
        for bad in (-1e-9, 1.0 + 1e-9):
            qx = [0.0, 0.0]
            qx[i] = bad
            with pytest.raises(ValueError, match=rf"q_transforming\[{i}\]: must be in \[0, 1\]"):
                NoisyWirePlant(q_T1=0.0, q_T2=0.0, q_transforming=tuple(qx), seed=0)
