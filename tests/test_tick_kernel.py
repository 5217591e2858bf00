"""The compiled tick (orca_ctrl.runtime.tick) against the stage-by-stage Python tick: the
same rows bit for bit (timings aside), the same events in the same order, the same faults,
estimator, controller, safety and rig state -- in segments on the virtual clock, one tick
per call on a clock with late and missed ticks, and through a fault and the safe state."""

import math

import numpy as np
import pytest
from clocks import ScriptedClock as JitterClock  # late ticks: one compiled tick per call
from fault_matrix import CAUSES  # the fault each kind must be reported as

from orca_ctrl.config import config_from_dict
from orca_ctrl.loop import run_service
from orca_ctrl.protocols import SquareReference
from orca_ctrl.runtime.clocks import VirtualClock
from orca_ctrl.runtime.injection import NEEDS_LOG, kinds_for
from orca_ctrl.runtime.loop import ControlLoop, parse_injections
from orca_ctrl.runtime.records import COL, COLUMNS, EventBus, RecordRing
from orca_ctrl.runtime.runlog import read_events, read_ticks
from orca_ctrl.runtime.safety import Safety
from orca_ctrl.runtime.service import make_controller, make_estimator
from orca_ctrl.runtime.tick import clock_now
from sim_plant.rig import make_sim_rig

TIMING = {"lateness_us", "compute_us"}
SAME = [COL[c] for c in COLUMNS if c not in TIMING]


def _cfg(**over):
    base = {
        "loop": {"pace": "fast"},
        "plant": {"model": "lumped", "noise_strain_std": 5e-5, "delay_ticks": 1, "seed": 7},
        "controller": {"kind": "vpi"},
    }
    for k, v in over.items():
        base.setdefault(k, {}).update(v)
    return config_from_dict(base)


def _run(cfg, compiled, seconds, clock=None, segment_ticks=200, ring=1 << 15, injections=None):
    rig = make_sim_rig(cfg)
    est, ctl = make_estimator(cfg), make_controller(cfg)
    safety = Safety(cfg.safety, u_max=cfg.controller.V_sat)
    events = EventBus()
    seen = events.subscribe()
    loop = ControlLoop(
        rig,
        est,
        ctl,
        safety,
        SquareReference(cycles=2).ref,
        pace="fast",
        ring=RecordRing(ring),
        events=events,
        clock=clock,
        compiled_tick=compiled,
        segment_ticks=segment_ticks,
        injections=parse_injections(injections),
    )
    loop.warm()
    rig.start()
    res = loop.run(seconds)
    n = loop.ring.written
    assert n <= loop.ring.capacity
    evs = [{k: v for k, v in e.items() if k != "wall"} for e in seen]
    return {
        "rows": loop.ring.buf[:n].copy(),
        "events": evs,
        "res": res,
        "loop": loop,
        "rig": rig,
        "est": est,
        "ctl": ctl,
        "safety": safety,
    }


def _assert_same(a, b):
    assert a["rows"].shape == b["rows"].shape
    np.testing.assert_array_equal(a["rows"][:, SAME], b["rows"][:, SAME])
    assert a["events"] == b["events"]
    assert a["res"].stats["ticks"] == b["res"].stats["ticks"]
    assert a["res"].stats["missed_deadlines"] == b["res"].stats["missed_deadlines"]
    assert a["res"].stats["skipped_ticks"] == b["res"].stats["skipped_ticks"]
    assert a["res"].faults == b["res"].faults and a["res"].safe_state == b["res"].safe_state
    np.testing.assert_array_equal(a["est"].W, b["est"].W)
    np.testing.assert_array_equal(a["est"].k, b["est"].k)
    np.testing.assert_array_equal(a["ctl"].cs, b["ctl"].cs)
    assert a["est"].zone == b["est"].zone
    ra, rb = a["rig"], b["rig"]
    assert (ra.steps, ra.reads, ra.u, ra.safe) == (rb.steps, rb.reads, rb.u, rb.safe)
    np.testing.assert_array_equal(ra.plant.s, rb.plant.s)
    sa, sb = a["safety"], b["safety"]
    assert (sa.last_code, sa.detail, sa.checks, sa.condition_present) == (
        sb.last_code,
        sb.detail,
        sb.checks,
        sb.condition_present,
    )
    for la, lb in ((a["loop"], b["loop"]),):
        assert (la.t, la.u, la.armed) == (lb.t, lb.u, lb.armed)


def test_segments_on_the_virtual_clock_give_the_stage_by_stage_rows_exactly():
    cfg = _cfg()
    # 64-tick segments: many segment ends inside transformations, zone changes and the
    # noise block's refill (4096 draws) land mid-run
    a = _run(cfg, compiled=True, seconds=40.0, segment_ticks=64)
    b = _run(cfg, compiled=False, seconds=40.0)
    assert a["loop"].compiled_segments > 0 and b["loop"].compiled_segments == 0
    assert a["res"].stats["ticks"] == 8000
    _assert_same(a, b)
    kinds = {e["kind"] for e in a["events"]}
    assert {"zone", "controller_zone"} <= kinds  # the run did change zones
    # the run is a real closed loop: contracted to the 1 % reference, back to 3 %
    eps = a["rows"][:, COL["true_eps"]]
    assert eps[300:400].mean() == pytest.approx(0.01, abs=0.003)
    assert eps[3500:3900].mean() == pytest.approx(0.03, abs=0.003)


def test_one_tick_per_call_on_a_clock_with_late_and_missed_ticks():
    p = 0.005
    late = {50: 0.4 * p, 120: 2.5 * p, 121: 0.2 * p, 300: 1.01 * p, 301: 1.5 * p}
    a = _run(_cfg(), compiled=True, seconds=5.0, clock=JitterClock(late))
    b = _run(_cfg(), compiled=False, seconds=5.0, clock=JitterClock(late))
    assert a["loop"].compiled_segments == a["res"].stats["ticks"]  # every tick its own call
    assert a["res"].stats["missed_deadlines"] == 3
    _assert_same(a, b)
    lat = a["loop"].stats.lateness[: a["res"].stats["ticks"]]
    assert lat[50] == pytest.approx(0.4 * p)


def test_a_fault_in_a_segment_reaches_the_safe_state_in_its_tick_and_is_worded_the_same():
    # T1 limit (80 less the default estimate margin) below the heated wire's estimated
    # temperature: overtemp during the first contraction
    from orca_ctrl.config import SafetyConfig

    margin = SafetyConfig.model_fields["T1_estimate_margin_C"].default
    cfg = _cfg(safety={"max_T1_C": 80.0})
    a = _run(cfg, compiled=True, seconds=10.0)
    b = _run(cfg, compiled=False, seconds=10.0)
    _assert_same(a, b)
    f = a["res"].faults
    assert (
        len(f) == 1 and f[0]["fault"] == "overtemp_T1" and f"+ margin {margin:.1f} °C > max_T1_C 80.0" in f[0]["detail"]
    )
    rows = a["rows"]
    k = f[0]["tick"]
    assert rows[k, COL["armed"]] == 0.0 and rows[k, COL["u"]] == 0.0 and rows[k - 1, COL["armed"]] == 1.0
    assert rows[k, COL["fault"]] > 0 and (rows[k:, COL["u"]] == 0.0).all()
    assert a["res"].safe_state == {"reached": True, "ticks_after_detection": 0}
    kinds = [e["kind"] for e in a["events"]]
    assert kinds.index("fault") < kinds.index("safe_state")


# every kind the sim rig takes but the run log's failure (these in-process runs keep no log)
SIM_KINDS = [k for k in kinds_for("sim") if k not in NEEDS_LOG]


@pytest.mark.parametrize("kind", SIM_KINDS)
def test_every_fault_injection_runs_on_the_compiled_tick_with_the_same_rows(kind):
    """An injected fault (2.0 s into a segment of 200 ticks) on the default path: the compiled
    tick keeps running through it and gives the stage-by-stage rows, events, fault wording,
    safety, estimator and rig state exactly (the sim rig's wire and sensor faults are flags
    both ticks' kernels read; the host stall a jump of the virtual clock)."""
    cfg = _cfg()
    a = _run(cfg, compiled=True, seconds=4.0, injections=[f"{kind}@2.0025"])
    b = _run(cfg, compiled=False, seconds=4.0, injections=[f"{kind}@2.0025"])
    assert b["loop"].compiled_segments == 0
    # through the fault, not stage by stage: two segments before it, more after (a lasting
    # condition ends a segment at every tick)
    assert a["loop"].compiled_segments > 2
    _assert_same(a, b)
    f = a["res"].faults
    assert len(f) == 1 and f[0]["t"] >= 2.0025
    fault, words = CAUSES[{"nan": "reading_nan", "stale": "reading_stale"}.get(kind, kind)]
    assert f[0]["fault"] == fault and words in f[0]["detail"], f[0]
    assert a["res"].safe_state["reached"] and a["res"].safe_state["ticks_after_detection"] == 0
    k = f[0]["tick"]
    assert a["rows"][k, COL["armed"]] == 0.0 and a["rows"][k - 1, COL["armed"]] == 1.0
    assert [e["fault"] for e in a["events"] if e["kind"] == "inject"] == [kind]


def test_the_stage_by_stage_tick_remains_for_anything_not_compiled():
    cfg = _cfg(estimator={"kind": "passthrough"}, controller={"kind": "pi"})
    from orca_ctrl.runtime import service as factory

    rig = make_sim_rig(cfg)
    loop = ControlLoop(
        rig,
        factory.make_estimator(cfg, []),
        factory.make_controller(cfg, []),
        Safety(cfg.safety, u_max=2.0),
        SquareReference().ref,
        pace="fast",
    )
    loop.warm()
    rig.start()
    loop.run(1.0)
    assert loop.compiled_segments == 0 and loop.stats.ticks == 200


@pytest.mark.parametrize("compiled", [True, False])
def test_service_summary_names_the_tick_and_the_log_holds_every_row(tmp_path, compiled):
    # a log queue (256) shorter than the ring (1024, the telemetry queue): the fast pace drains
    # the log before its own queue would drop, not just before the ring laps
    cfg = config_from_dict(
        {
            "loop": {"pace": "fast", "compiled_tick": compiled},
            "telemetry": {"enabled": False},
            "logging": {"enabled": True, "queue_size": 256, "dir": str(tmp_path)},
        }
    )
    s = run_service(cfg, duration_s=30.0, install_signals=False)
    assert s["tick"] == ("compiled" if compiled else "stages") and s["ticks"] == 6000
    t = read_ticks(s["log_path"])
    assert t.num_rows == 6000 and s["dropped_log"] == 0  # lossless through a 256-row ring
    np.testing.assert_array_equal(t.column("tick").to_numpy(), np.arange(6000))
    evs = read_events(s["log_path"])
    z = [e for e in evs if e["kind"] == "zone"]
    assert z and all(0.0 <= e["t"] < 30.0 for e in z)
    # stage timings are measured in the kernel on perf_counter's clock: positive, below a tick
    st = s["stage_us_p50"]
    assert all(0.0 < v < 5000.0 for v in st.values()), st
    assert s["realtime_factor"] > 1.0 and s["run_wall_s"] >= s["wall_s"]


def test_kernel_clock_is_perf_counter():
    import time

    a = time.perf_counter()
    b = clock_now()
    c = time.perf_counter()
    assert a <= b <= c and math.isfinite(b)


class ArmAt:
    """A command queue that offers one ``arm`` command once the loop time reaches ``at_s``."""

    def __init__(self, at_s):
        self.at_s = at_s
        self.loop = None
        self.sent = False

    def __bool__(self):
        return not self.sent and self.loop is not None and self.loop.t >= self.at_s

    def popleft(self):
        self.sent = True
        return {"kind": "arm"}

    def append(self, item):  # pragma: no cover - the loop only reads
        raise AssertionError("not used")


def _run_with_arm(cfg, compiled, seconds, at_s, segment_ticks=1000):
    rig = make_sim_rig(cfg)
    est, ctl = make_estimator(cfg), make_controller(cfg)
    safety = Safety(cfg.safety, u_max=cfg.controller.V_sat)
    events = EventBus()
    seen = events.subscribe()
    cmds = ArmAt(at_s)
    loop = ControlLoop(
        rig,
        est,
        ctl,
        safety,
        SquareReference(cycles=2).ref,
        pace="fast",
        ring=RecordRing(1 << 15),
        events=events,
        commands=cmds,
        compiled_tick=compiled,
        segment_ticks=segment_ticks,
    )
    cmds.loop = loop
    loop.warm()
    rig.start()
    res = loop.run(seconds)
    evs = [{k: v for k, v in e.items() if k != "wall"} for e in seen]
    return {
        "rows": loop.ring.buf[: loop.ring.written].copy(),
        "events": evs,
        "res": res,
        "loop": loop,
        "rig": rig,
        "est": est,
        "ctl": ctl,
        "safety": safety,
    }


def test_rearm_after_a_fault_continues_the_same_in_both_ticks():
    # overtemp at the first contraction, re-armed at 8 s once cooled: the safety state the
    # compiled tick holds must be the one Safety resets (streaks, heating time).  Commands are
    # taken between calls, so one tick per call here makes the arm land on the same tick as
    # in the stage-by-stage loop (in segments it lands at the next segment's start)
    cfg = _cfg(safety={"max_T1_C": 80.0})
    a = _run_with_arm(cfg, True, 16.0, 8.0, segment_ticks=1)
    b = _run_with_arm(cfg, False, 16.0, 8.0)
    _assert_same(a, b)
    kinds = [e["kind"] for e in a["events"]]
    assert "armed" in kinds and kinds.count("fault") >= 1
    rows = a["rows"]
    k_arm = next(i for i, e in enumerate(a["events"]) if e["kind"] == "armed")
    t_arm = a["events"][k_arm]["t"]
    after = rows[rows[:, COL["t"]] > t_arm + 0.01]
    assert after[0, COL["armed"]] == 1.0 and after[:, COL["u"]].max() > 0.0  # heating again


def test_in_segments_a_command_waits_for_the_segment_end():
    cfg = _cfg(safety={"max_T1_C": 80.0})
    a = _run_with_arm(cfg, True, 16.0, 8.0, segment_ticks=1000)
    b = _run_with_arm(cfg, False, 16.0, 8.0)
    t_a = next(e for e in a["events"] if e["kind"] == "armed")["t"]
    t_b = next(e for e in b["events"] if e["kind"] == "armed")["t"]
    assert t_b == pytest.approx(8.0, abs=0.005)  # stage by stage: the next tick
    assert 8.0 <= t_a <= 8.0 + 1000 * 0.005 and t_a > t_b  # segments: the next segment's start
    assert a["rows"][int(round(t_a / 0.005)), COL["armed"]] == 1.0


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    controller=st.sampled_from(["spi", "vpi"]),
    drive=st.sampled_from(["voltage", "current"]),
    measurement=st.sampled_from(["strain", "resistance"]),
    noise=st.sampled_from([0.0, 5e-5, 1e-3]),
    delay=st.integers(0, 3),
    h_factor=st.sampled_from([0.5, 1.0, 2.0]),
    seed=st.integers(0, 2**32 - 1),
    segment=st.sampled_from([1, 7, 1000]),
)
def test_compiled_tick_equals_stage_tick_across_configurations(
    controller, drive, measurement, noise, delay, h_factor, seed, segment
):
    cfg = config_from_dict(
        {
            "loop": {"pace": "fast"},
            "plant": {
                "model": "lumped",
                "noise_strain_std": noise,
                "delay_ticks": delay,
                "seed": seed,
                "mismatch": {"h_factor": h_factor},
            },
            "controller": {"kind": controller, "drive": drive},
            "estimator": {"measurement": measurement},
        }
    )
    a = _run(cfg, compiled=True, seconds=6.0, segment_ticks=segment)
    b = _run(cfg, compiled=False, seconds=6.0)
    assert a["loop"].compiled_segments > 0
    _assert_same(a, b)


def _loop(cfg, compiled=True, ring=4096, clock=None, segment_ticks=1000, warm=True):
    rig = make_sim_rig(cfg)
    est, ctl = make_estimator(cfg), make_controller(cfg)
    events = EventBus()
    seen = events.subscribe()
    loop = ControlLoop(
        rig,
        est,
        ctl,
        Safety(cfg.safety, u_max=cfg.controller.V_sat),
        SquareReference().ref,
        pace="fast",
        ring=RecordRing(ring),
        events=events,
        clock=clock,
        compiled_tick=compiled,
        segment_ticks=segment_ticks,
    )
    if warm:
        loop.warm()
    return loop, rig, seen


def test_a_consumer_between_the_kernel_and_the_ring_update_never_gets_overwritten_rows():
    # a 512-row ring, 300-tick segments and a consumer that reads every other segment: right
    # after the kernel returns (at the GIL hand-over), before ``written`` moves, 88 of the 300
    # rows it has not read are already overwritten; it must drop them, not take later ticks'
    # rows for earlier ones (and keep the 212 intact ones)
    loop, rig, _ = _loop(_cfg(), ring=512, segment_ticks=300)
    cur = loop.ring.consumer(512)
    seen_types, checked = [], []
    done_orig = rig.lockstep_done

    def lockstep_done(ticks):
        if len(seen_types) % 2 == 0:
            done_orig(ticks)
            seen_types.append(type(rig.safe))
            return
        rows = cur.take()
        end = cur.pos
        np.testing.assert_array_equal(rows[:, COL["tick"]], np.arange(end - len(rows), end))
        checked.append(len(rows))
        done_orig(ticks)
        seen_types.append(type(rig.safe))

    rig.lockstep_done = lockstep_done
    rig.start()
    loop.run(20.0)
    assert loop.compiled_segments >= 10 and min(checked) > 0 and cur.dropped > 0
    assert 212 in checked
    assert set(seen_types) == {bool}  # the rig's health stays JSON-ready mid-run


class FakeWall(VirtualClock):
    """A wall-clock stand-in (virtual = False) that never really sleeps."""

    virtual = False


class Lossless:
    """A lossless consumer as the run log is: drained inline by the fast pace only."""

    def __init__(self, ring):
        self.cursor = ring.consumer(32)
        self.flushes = 0

    def flush(self):
        self.flushes += 1
        self.cursor.take()


@pytest.mark.parametrize("compiled", [True, False])
def test_in_real_time_the_loop_thread_never_writes_the_log(compiled):
    loop, rig, _ = _loop(_cfg(), compiled=compiled, clock=FakeWall())
    c = Lossless(loop.ring)
    loop.backpressure.append(c)
    rig.start()
    loop.run(2.0)
    assert (loop.compiled_segments > 0) == compiled
    assert c.flushes == 0 and c.cursor.pos == 0  # left to its own thread; the ring drops instead


def test_divergence_fault_is_worded_with_the_zone_of_its_tick():
    cfg = _cfg()
    runs = []
    for compiled in (True, False):
        rig = make_sim_rig(cfg)
        est, ctl = make_estimator(cfg), make_controller(cfg)
        from orca_ctrl import ekf as E

        est.c[E.C_NIS_DIVERGE] = 0.5  # a healthy filter's NIS average trips this soon
        loop = ControlLoop(
            rig,
            est,
            ctl,
            Safety(cfg.safety, u_max=2.0),
            SquareReference().ref,
            pace="fast",
            ring=RecordRing(1 << 14),
            compiled_tick=compiled,
        )
        loop.warm()
        rig.start()
        res = loop.run(5.0)
        runs.append(res.faults)
    a, b = runs
    assert a and a[0]["fault"] == "estimator_diverged" and a == b


def test_warm_binds_the_compiled_tick_before_the_rig_starts():
    loop, rig, _ = _loop(_cfg())
    assert loop._tick_entry is not None  # compiled (or loaded) in warm(), not in run()


def test_a_stop_request_between_segments_is_recorded_as_the_safe_state():
    loop, rig, seen = _loop(_cfg())
    done_orig = rig.lockstep_done
    calls = []

    def lockstep_done(ticks):
        done_orig(ticks)
        calls.append(ticks)
        if len(calls) == 2:
            loop.request_stop("SIGTERM")  # as the signal handler does, between bytecodes

    rig.lockstep_done = lockstep_done
    rig.start()
    res = loop.run(30.0)
    kinds = [e["kind"] for e in seen]
    assert "stop_requested" in kinds and "safe_state" in kinds
    assert res.safe_state["reached"] and res.stop_reason == "SIGTERM" and rig.safe and rig.u == 0.0


@pytest.mark.parametrize("rate, plant_dt", [(1000.0, 0.001), (50.0, 0.005), (200.0, 0.001), (200.0, 0.005), (1.0, 0.1)])
@pytest.mark.parametrize("compiled", [True, False])
def test_the_plant_keeps_the_loop_time_whatever_the_rate(rate, plant_dt, compiled):
    # a 50 Hz loop over a 5 ms plant steps it four times a tick, a 200 Hz loop over a 1 ms plant
    # five: after each tick the plant stands at the next tick's time (one plant step per tick
    # whatever the rate would leave a 50 Hz loop reading a plant 15 ms behind)
    cfg = config_from_dict(
        {
            "loop": {"pace": "fast", "rate_hz": rate, "compiled_tick": compiled},
            "plant": {"dt_s": plant_dt},
            "telemetry": {"enabled": False},
            "logging": {"enabled": False},
        }
    )
    s = run_service(cfg, duration_s=3.0, install_signals=False)
    assert s["ticks"] == round(3.0 * rate)
    assert s["rig"]["plant_t_s"] == pytest.approx(3.0, abs=0.5 * plant_dt + 1e-9)
    assert s["rig"]["steps"] == round(3.0 / plant_dt)
    assert (s["tick"] == "compiled") == compiled


def test_the_plant_may_not_step_slower_than_the_loop():
    from orca_ctrl.config import ConfigError

    with pytest.raises(ConfigError) as e:
        config_from_dict({"loop": {"rate_hz": 1000.0}, "plant": {"dt_s": 0.005}})  # 1 ms ticks, 5 ms plant
    assert "plant.dt_s = 0.005" in str(e.value) and "[1e-05, 0.001]" in str(e.value)
    # unset, the plant's step follows a loop faster than 200 Hz
    from sim_plant.rig import plant_dt

    assert plant_dt(config_from_dict({"loop": {"rate_hz": 1000.0}})) == 0.001
    assert plant_dt(config_from_dict({"loop": {"rate_hz": 50.0}})) == 0.005


def test_the_delay_limit_named_is_the_one_accepted():
    from orca_ctrl.config import ConfigError

    # 6 ticks at 20 Hz are 0.30000000000000004 s: beyond stale_s = 0.3 by rounding, and the
    # safety kernel would call every reading stale; the message must not offer 6
    with pytest.raises(ConfigError, match=r"allowed range \[0, 5\] ticks"):
        config_from_dict({"loop": {"rate_hz": 20.0}, "safety": {"stale_s": 0.3}, "plant": {"delay_ticks": 6}})
    config_from_dict({"loop": {"rate_hz": 20.0}, "safety": {"stale_s": 0.3}, "plant": {"delay_ticks": 5}})


def test_a_slow_loop_over_a_fine_plant_gives_the_same_rows_in_both_ticks():
    cfg = _cfg(loop={"rate_hz": 100.0}, plant={"dt_s": 0.001})  # ten plant steps a tick
    rig_a, rig_b = make_sim_rig(cfg), make_sim_rig(cfg)
    assert rig_a.period_s == 0.01
    runs = []
    for rig, compiled in ((rig_a, True), (rig_b, False)):
        loop = ControlLoop(
            rig,
            make_estimator(cfg),
            make_controller(cfg),
            Safety(cfg.safety, u_max=2.0),
            SquareReference(cycles=1).ref,
            rate_hz=100.0,
            pace="fast",
            ring=RecordRing(1 << 14),
            compiled_tick=compiled,
        )
        loop.warm()
        rig.start()
        loop.run(8.0)
        runs.append(loop.ring.buf[: loop.ring.written].copy())
    np.testing.assert_array_equal(runs[0][:, SAME], runs[1][:, SAME])
    eps = runs[0][:, COL["true_eps"]]
    assert eps[150:200].mean() == pytest.approx(0.01, abs=0.003)  # tracked the 1 % step at 100 Hz


@pytest.mark.parametrize("rate", [20.0, 2000.0])
def test_the_service_tracks_at_the_extremes_of_the_loop_rate(rate):
    # the filter's Q is given per 5 ms and scales with the period: with a per-tick Q the filter
    # diverged at 20 Hz (too little process noise per second) and drove the wire into the T1
    # limit at 2 kHz (ten times too much)
    cfg = config_from_dict(
        {"loop": {"pace": "fast", "rate_hz": rate}, "telemetry": {"enabled": False}, "logging": {"enabled": False}}
    )  # the plant's step follows the rate
    rig = make_sim_rig(cfg)
    loop = ControlLoop(
        rig,
        make_estimator(cfg),
        make_controller(cfg),
        Safety(cfg.safety, u_max=2.0),
        SquareReference().ref,
        rate_hz=rate,
        pace="fast",
        ring=RecordRing(1 << 17),
    )
    loop.warm()
    rig.start()
    res = loop.run(60.0)
    assert not res.faults and not loop.estimator.stats()["diverged"]
    rows = loop.ring.buf[: loop.ring.written]
    t, eps, ref = rows[:, COL["t"]], rows[:, COL["true_eps"]], rows[:, COL["ref"]]
    for lo, hi in ((15.0, 20.0), (35.0, 40.0)):  # holding 3 %
        m = (t > lo) & (t < hi)
        assert np.mean(np.abs(eps[m] - ref[m])) < 5e-4
    # contracted near 1 %: a 20 Hz loop overshoots, to 0.54 % with the filter's strain the law's at
    # its estimated state (0.75 % with a strain state of its own, which follows each reading more
    # closely than the law at the corrected state does at one reading per 50 ms)
    m = (t > 21.5) & (t < 22.0)
    assert np.mean(np.abs(eps[m] - 0.01)) < 5e-3
    assert np.mean(np.abs(rows[:, COL["T1"]] - rows[:, COL["true_T1"]])) < 4.0
