"""The loop owner: fast-pace determinism, deadline accounting on a scripted clock, skip-ahead,
faults -> safe state within two ticks, and SIGTERM during a real subprocess run."""

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from clocks import ScriptedClock

from drivers.interface import S_STRAIN
from orca_ctrl.config import config_from_dict
from orca_ctrl.passthrough import PassthroughEstimator, PIController
from orca_ctrl.protocols import SquareReference
from orca_ctrl.runtime.loop import ControlLoop, parse_injections
from orca_ctrl.runtime.records import COL, RecordRing
from orca_ctrl.runtime.runlog import read_events, read_ticks
from orca_ctrl.runtime.safety import Safety
from orca_ctrl.runtime.service import make_controller, make_estimator
from sim_plant.rig import SimRig, make_sim_rig

ROOT = Path(__file__).resolve().parents[1]


class FakePlant:
    """A first-order stand-in: strain relaxes towards 5.5 % minus 1 % per volt (tests only)."""

    drive = "voltage"

    def __init__(self, dt=0.005):
        self.dt = dt
        self.reset()

    def reset(self, T0=25.0):
        self.t, self.eps, self.V, self.I, self.T1 = 0.0, 0.0555, 0.0, 0.0, T0

    def step(self, u):
        self.V, self.I = u, u / 0.3
        target = 0.0555 - 0.01 * u
        self.eps += (target - self.eps) * self.dt / 0.5
        self.T1 += (25.0 + 20.0 * u - self.T1) * self.dt / 2.0
        self.t += self.dt

    def truth(self, out):
        out[:] = (self.T1, self.T1, 1.0, 0.0, self.eps, 0.3, 200.0, 15.0)


def build(cfg=None, plant=None, clock=None, injections=None, ring=4096):
    cfg = cfg or config_from_dict({"loop": {"pace": "fast"}})
    rig = SimRig(plant or FakePlant(), noise_strain_std=cfg.plant.noise_strain_std, seed=cfg.plant.seed)
    est = PassthroughEstimator()
    ctl = PIController()
    safety = Safety(cfg.safety, u_max=cfg.controller.V_sat)
    loop = ControlLoop(
        rig,
        est,
        ctl,
        safety,
        SquareReference().ref,
        pace="fast",
        ring=RecordRing(ring),
        injections=parse_injections(injections),
        clock=clock,
    )
    loop.warm()
    rig.start()
    return loop, rig


def rows(loop):
    n = loop.ring.written
    assert n <= loop.ring.capacity
    return loop.ring.buf[:n]


# Realtime tests pin the stand-in estimator/controller so they test the loop, not the EKF
# (which is exercised by the fast-pace CLI test and its own tests).
STANDIN = '[estimator]\nkind = "passthrough"\n[controller]\nkind = "pi"\n'


def _compiled_kernels() -> dict:
    """Every numba dispatcher of the project's modules -> (signatures, cache hits, cache misses):
    what a first call changes (a compile, or a load from the on-disk cache)."""
    from numba.core.registry import CPUDispatcher

    out = {}
    for name, mod in list(sys.modules.items()):
        if mod is None or not name.startswith(("orca_ctrl", "sim_plant", "drivers")):
            continue
        for attr, obj in list(vars(mod).items()):
            if isinstance(obj, CPUDispatcher):
                st = obj.stats
                out[f"{name}.{attr}"] = (
                    len(obj.signatures),
                    sum(st.cache_hits.values()),
                    sum(st.cache_misses.values()),
                )
    return out


@pytest.mark.parametrize("kinds", [("passthrough", "pi"), ("ekf", "spi")])
def test_fast_pace_is_deterministic_with_the_real_plant(kinds):
    cfg = config_from_dict(
        {
            "loop": {"pace": "fast"},
            "plant": {"noise_strain_std": 5e-5, "seed": 3},
            "estimator": {"kind": kinds[0]},
            "controller": {"kind": kinds[1]},
        }
    )
    runs = []
    for _ in range(2):
        rig = make_sim_rig(cfg)
        loop = ControlLoop(
            rig,
            make_estimator(cfg),
            make_controller(cfg),
            Safety(cfg.safety, u_max=2.0),
            SquareReference().ref,
            pace="fast",
            ring=RecordRing(2048),
        )
        loop.warm()
        warmed = _compiled_kernels()
        rig.start()
        res = loop.run(10.0)
        assert res.stats["ticks"] == 2000 and res.stats["missed_deadlines"] == 0
        # warm-up worked: no kernel compiled or loaded from the cache during the run (a first call
        # costs 0.6-5 ms here, as much as a busy shared host's scheduling can: not told by a clock)
        after = _compiled_kernels()
        assert {k: v for k, v in after.items() if warmed.get(k) != v} == {}
        assert loop.stats.compute[0] < 0.1, loop.stats.stage[0]  # a compile: hundreds of ms
        runs.append(rows(loop).copy())
    a, b = runs
    cols = [COL[c] for c in ("t", "ref", "y", "u", "eps", "true_T1", "true_eps")]
    np.testing.assert_array_equal(a[:, cols], b[:, cols])
    # the dt passed to the stages is exactly the period in fast pace, and t advances by it
    assert np.allclose(np.diff(a[:, COL["t"]]), 0.005)
    # the controller actually acted: heated to contract, reached the 1 % band
    assert a[:, COL["u"]].max() == pytest.approx(2.0)
    assert a[300:400, COL["true_eps"]].mean() == pytest.approx(0.01, abs=0.002)
    assert not res.faults  # passthrough and the real EKF + SPI alike


def test_deadline_accounting_and_skip_ahead_on_a_scripted_clock():
    period = 0.005
    # tick 10 starts 0.4 periods late (not missed), tick 20 2.5 periods late (missed, skips 2 slots),
    # tick 30 0.99 period late (not missed), tick 40 1.01 periods late (missed, skips 1 slot).
    clock = ScriptedClock({10: 0.4 * period, 20: 2.5 * period, 30: 0.99 * period, 40: 1.01 * period})
    loop, _ = build(clock=clock)
    res = loop.run(1.0)  # 200 slots
    st = res.stats
    assert st["missed_deadlines"] == 2
    assert st["skipped_ticks"] == 3
    assert st["ticks"] == 200 - 3  # skipped slots are not burst through
    lat = loop.stats.lateness[: st["ticks"]] / period
    assert lat[10] == pytest.approx(0.4) and lat[20] == pytest.approx(2.5)
    # after the skip the schedule is realigned on the original grid: the next tick is on time,
    # half a period after the late one (no burst of catch-up ticks)
    assert lat[21] == pytest.approx(0.0, abs=1e-9)
    assert np.count_nonzero(lat > 1.0) == 2
    assert st["lateness_us_max"] == pytest.approx(2.5 * period * 1e6)
    # the measured period is what the stages got: the late tick saw a 3.5-period gap, then 0.5
    t = rows(loop)[:, COL["t"]]
    assert (t[20] - t[19]) / period == pytest.approx(3.5)
    assert (t[21] - t[20]) / period == pytest.approx(0.5)


def test_missed_deadline_streak_is_a_fault():
    cfg = config_from_dict({"loop": {"pace": "fast"}, "safety": {"missed_deadline_streak": 5}})
    period = 0.005
    clock = ScriptedClock({i: 1.5 * period for i in range(50, 60)})
    loop, rig = build(cfg=cfg, clock=clock)
    res = loop.run(1.0)
    assert [f["fault"] for f in res.faults] == ["deadline_streak"]
    assert res.safe_state == {"reached": True, "ticks_after_detection": 0}
    assert rig.safe and rig.u == 0.0


@pytest.mark.parametrize(
    "kind,expect",
    [
        ("nan", "invalid_reading"),
        ("stale", "stale"),
        ("overtemp", "overtemp_T1"),
        ("rigfault", "rig_fault"),
        ("deadline", "deadline_streak"),
    ],
)
def test_injected_faults_reach_the_safe_state_within_two_ticks(kind, expect):
    cfg = config_from_dict({"loop": {"pace": "fast"}})
    loop, rig = build(cfg=cfg, plant=None, injections=[f"{kind}@1.0"])
    res = loop.run(3.0)
    assert [f["fault"] for f in res.faults] == [expect]
    f = res.faults[0]
    assert res.safe_state["reached"] and res.safe_state["ticks_after_detection"] <= 2
    # detection itself is prompt: within the configured streak (+ the deadline injection's own streak)
    onset = int(round(1.0 / 0.005))
    stale_ticks_by_age = int(round(cfg.safety.stale_s / 0.005)) + 1
    budget = {
        "nan": cfg.safety.stale_ticks,
        "stale": stale_ticks_by_age + cfg.safety.stale_ticks,
        "deadline": cfg.safety.missed_deadline_streak,
    }.get(kind, 0)
    assert onset <= f["tick"] <= onset + budget + 2
    r = rows(loop)
    after = r[r[:, COL["tick"]] >= f["tick"] + 2]
    assert len(after) > 100
    assert np.all(after[:, COL["u"]] == 0.0) and np.all(after[:, COL["armed"]] == 0.0)
    assert rig.safe and rig.u == 0.0  # and it stays safe: nothing re-armed it
    kinds = [e["kind"] for e in loop.events.history]
    assert "fault" in kinds and "safe_state" in kinds and kinds[-1] == "stopped"


def test_rearm_after_a_transient_fault():
    # the default safety configuration: the V/I (open-wire) check sees the plant stepped
    # through all four runs, as loop time goes on from one run to the next
    loop, rig = build(injections=["rigfault@0.5"])
    loop.run(1.0)
    assert not loop.armed
    # an arm while the condition is still present is refused ...
    loop.commands.append({"kind": "arm"})
    loop.run(0.1)
    assert not loop.armed
    assert any(e["kind"] == "command_rejected" for e in loop.events.history)
    # ... once it has cleared (one healthy tick), arm works
    rig.inject("rigfault", False)
    loop.run(0.1)
    loop.commands.append({"kind": "arm"})
    start = loop.ring.written
    loop.run(1.0)
    assert loop.armed
    assert any(e["kind"] == "armed" for e in loop.events.history)
    second = loop.ring.buf[start : loop.ring.written]
    assert np.all(second[:, COL["armed"]] == 1.0) and second[:, COL["u"]].max() > 0.0
    assert rig.safe and rig.u == 0.0  # the end of the run switched it off again


@pytest.mark.parametrize("compiled", [False, True])
def test_loop_time_goes_on_across_runs(compiled):
    """A second run continues the first one's loop time, tick numbers and schedule: one
    period after the first run's last tick, as if it had not paused."""
    cfg = config_from_dict({"loop": {"pace": "fast", "compiled_tick": compiled}})
    rig = make_sim_rig(cfg)
    loop = ControlLoop(
        rig,
        make_estimator(cfg),
        make_controller(cfg),
        Safety(cfg.safety, u_max=cfg.controller.V_sat, period_s=0.005),
        SquareReference().ref,
        pace="fast",
        ring=RecordRing(4096),
        compiled_tick=compiled,
    )
    loop.warm()
    rig.start()
    first = loop.run(1.0)
    n1 = loop.ring.written
    rig.arm()  # the end of a run switched the output off
    second = loop.run(1.0)
    rec = rows(loop)
    assert (loop.compiled_segments > 0) == compiled
    assert first.faults == [] and second.faults == [] and loop.armed
    assert n1 == 200 and len(rec) == 400 and second.stats["ticks"] == 400
    t, tick = rec[:, COL["t"]], rec[:, COL["tick"]]
    assert t[n1] > t[n1 - 1]  # fails if the second run starts its time at 0 again
    assert t[n1] - t[n1 - 1] == pytest.approx(0.005, abs=1e-12)
    assert np.array_equal(tick, np.arange(400))
    assert np.allclose(np.diff(t), 0.005, atol=1e-12)
    started = [e["t"] for e in loop.events.history if e["kind"] == "started"]
    assert started == [0.0, pytest.approx(1.0, abs=1e-9)]
    # the sim plant followed the loop: its time is the loop's, the wire heated in both runs
    assert rig.plant.t == pytest.approx(t[-1] + 0.005, abs=1e-9)


def test_output_off_on_exit_by_exception():
    loop, rig = build()

    def boom(ref, y, x, zone, dt):
        raise RuntimeError("controller bug")

    loop.controller.update = boom
    with pytest.raises(RuntimeError):
        loop.run(1.0)
    assert rig.safe and rig.u == 0.0


def test_parse_injections_rejects_bad_specs():
    assert parse_injections(["nan@3", "stale@0.5"])[1].at_s == 0.5
    for bad in ("nan", "boom@1", "nan@x", "nan@-1"):
        with pytest.raises(ValueError):
            parse_injections([bad])


def test_sigterm_during_a_subprocess_run_turns_output_off_and_closes_the_log(tmp_path):
    conf = tmp_path / "standin.toml"
    conf.write_text(STANDIN)
    cmd = [
        sys.executable,
        "-m",
        "orca_ctrl",
        "run",
        "--duration",
        "0",
        "--no-zenoh",
        "--json",
        "--log",
        str(tmp_path),
        "--config",
        str(conf),
    ]
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        ticks = None
        while time.monotonic() < deadline:
            found = list(tmp_path.glob("*/ticks.arrows"))
            if found and found[0].stat().st_size > 20_000:
                ticks = found[0]
                break
            time.sleep(0.1)
        assert ticks is not None, "the run never started logging"
        time.sleep(0.5)
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    summary = json.loads(out)
    assert summary["faults"] == [] and summary["safe_state"]["reached"] is True
    assert summary["safe_state"]["ticks_after_detection"] == 0
    run_dir = Path(summary["log_path"])
    tab = read_ticks(run_dir)
    assert tab.num_rows == summary["ticks"] > 100
    # closed cleanly: the stream ends with the end-of-stream marker
    assert ticks.read_bytes()[-8:] == b"\xff\xff\xff\xff\x00\x00\x00\x00"
    last = {c: tab.column(c)[-1].as_py() for c in ("u", "armed")}
    assert last == {"u": 0.0, "armed": 0.0}
    full = json.loads((run_dir / "summary.json").read_text())
    assert full["stop_reason"] == "SIGTERM" and full["rig"]["u"] == 0.0 and full["rig"]["safe"] is True
    kinds = [e["kind"] for e in read_events(run_dir)]
    assert "started" in kinds and "safe_state" in kinds and kinds[-1] == "stopped"


# --- the sim rig ---------------------------------------------------------------------------
def _rig(**kw):
    from sim_plant.plant import WirePlant

    rig = SimRig(WirePlant(), **kw)
    rig.warm()
    rig.start()
    return rig


def test_sim_rig_delay_noise_and_truth():
    from drivers.interface import S_AGE, S_T, S_VALID, new_sample

    exact, delayed, noisy = _rig(), _rig(delay_ticks=3), _rig(noise_strain_std=1e-4, seed=7)
    noisy2 = _rig(noise_strain_std=1e-4, seed=7)
    s, truth = new_sample(), np.zeros(8)
    true_eps, got = [], {"d": [], "n": [], "n2": []}
    for k in range(200):
        t = k * 0.005
        exact.read(s)
        exact.truth(truth)
        true_eps.append(truth[4])
        assert s[S_STRAIN] == truth[4] and s[S_VALID] == 1.0 and s[S_T] == pytest.approx(t)
        for name, r in (("d", delayed), ("n", noisy), ("n2", noisy2)):
            r.read(s)
            got[name].append(s[S_STRAIN])
            assert s[S_AGE] == pytest.approx(0.015 if name == "d" else 0.0)
        for r in (exact, delayed, noisy, noisy2):
            r.write(2.0)
            r.advance(t, 0.005)
    true_eps = np.array(true_eps)
    assert true_eps[-1] < true_eps[0] - 0.01  # 2 V contracts the wire
    np.testing.assert_array_equal(np.array(got["d"])[3:], true_eps[:-3])
    resid = np.array(got["n"]) - true_eps
    assert 0.7e-4 < resid.std() < 1.3e-4
    np.testing.assert_array_equal(got["n"], got["n2"])  # seeded


def test_sim_rig_catches_up_after_a_late_tick_and_hooks_fault():
    from drivers.interface import S_AGE, RigFault, new_sample

    rig = _rig()
    s = new_sample()
    rig.read(s)
    rig.write(1.0)
    rig.advance(0.0, 0.005)
    rig.read(s)  # nothing to catch up
    steps = rig.steps
    rig.write(1.0)
    rig.advance(0.025, 0.025)  # a tick 20 ms late: the plant is caught up with the held command
    assert rig.steps - steps == 5 and rig.plant.t == pytest.approx(0.030)
    rig.inject("nan")
    rig.read(s)
    assert math.isnan(s[S_STRAIN])
    rig.inject("nan", False)
    rig.inject("stale")
    rig.read(s)
    t_frozen = s[S_AGE]
    rig.write(0.0)
    rig.advance(0.03, 0.005)
    rig.advance(0.035, 0.005)
    rig.read(s)
    assert s[S_AGE] > t_frozen
    rig.inject("rigfault")
    with pytest.raises(RigFault):
        rig.read(s)
    rig.safe_state()
    rig.write(2.0)
    assert rig.u == 0.0  # safe until armed
    rig.arm()
    rig.write(2.0)
    assert rig.u == 2.0
    with pytest.raises(ValueError):
        rig.inject("smoke")


def test_an_injection_after_the_runs_end_is_named_not_silently_dropped(tmp_path, caplog):
    from orca_ctrl.loop import run_service

    cfg = config_from_dict({"loop": {"pace": "fast"}, "telemetry": {"enabled": False}, "logging": {"enabled": False}})
    with caplog.at_level("WARNING", logger="orca_ctrl.service"):
        s = run_service(cfg, duration_s=2.0, injections=["nan@100"], install_signals=False)
    assert not s["faults"]
    assert any("nan@100" in n and "will not fire" in n for n in s["notices"])
    assert "will not fire" in caplog.text


def test_gc_freeze_holds_the_gc_off_for_the_run_and_gives_it_back_on_every_exit(monkeypatch):
    """A loop owner that starts no rig of its own gets the GC pass from run(): the cyclic GC is off
    during the ticks and on again after them, after a set-up that fails before the first tick
    too."""
    import gc

    loop, rig = build()
    loop.gc_freeze = True
    during = []
    ref = loop.ref_fn
    loop.ref_fn = lambda t: during.append(gc.isenabled()) or ref(t)
    loop.run(0.05)
    assert during and not any(during)
    assert gc.isenabled() and gc.get_freeze_count() == 0

    def broken_schedule(now):
        raise RuntimeError("no clock")

    monkeypatch.setattr(loop, "_schedule", broken_schedule)
    with pytest.raises(RuntimeError, match="no clock"):
        loop.run(0.05)
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_two_loops_share_the_process_gc_the_last_to_end_turns_it_back_on():
    import gc

    from orca_ctrl.runtime import heap

    a, _ = build()
    b, _ = build()
    a.gc_freeze = b.gc_freeze = True
    a.settle_heap()
    b.settle_heap()
    b.settle_heap()  # idempotent per loop
    assert heap.holders() == 2 and not gc.isenabled()
    a.release_heap()
    assert not gc.isenabled()  # b still runs
    a.release_heap()  # idempotent: b's hold stays
    assert not gc.isenabled() and heap.holders() == 1
    b.release_heap()
    assert gc.isenabled() and gc.get_freeze_count() == 0 and heap.holders() == 0
    with pytest.raises(RuntimeError, match="without a settle"):
        heap.release()
