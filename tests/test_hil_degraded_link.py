"""A fault that arrives while the supply link is degraded, on the HIL rig: the loop still takes
the safe state in the tick of detection, the supply's output goes off as soon as the
instrument takes a command, and the run reports whether the instrument confirmed it -- true
once a link that came back has confirmed it (while the service runs on, not only at its
end), false while it cannot answer.  The virtual supply records its own output switching,
in loop time, before the rig is stopped."""

from __future__ import annotations

import math
import threading
import time

import pytest
from helpers import GENEROUS_SAFETY

from orca_ctrl.config import config_from_dict
from orca_ctrl.factory import make_controller, make_estimator, u_limit
from orca_ctrl.hil import build_hil_rig
from orca_ctrl.protocols import make_protocol
from orca_ctrl.runtime.loop import ControlLoop, Injection
from orca_ctrl.runtime.records import RecordRing
from orca_ctrl.runtime.safety import Safety

pytestmark = pytest.mark.timeout(120)

INJECT_AT_S = 0.5  # the deadline streak: 31 late ticks from here, a fault ~0.4 s later
STREAK = 30
TIMEOUT_S = 0.5  # rig.supply_timeout_s


class Run:
    """The default service on the HIL rig, the deadline kind injected; ``degrade(loop, rig)``
    runs in a thread beside it and spoils the supply link."""

    def __init__(self, degrade, duration_s: float):
        safety = {**GENEROUS_SAFETY, "missed_deadline_streak": STREAK}
        cfg = config_from_dict(
            {
                "rig": {"kind": "hil", "supply_timeout_s": TIMEOUT_S},
                "telemetry": {"enabled": False},
                "logging": {"enabled": False},
                "safety": safety,
            }
        )
        self.rig = rig = build_hil_rig(cfg)
        self.loop = loop = ControlLoop(
            rig,
            make_estimator(cfg),
            make_controller(cfg),
            Safety(cfg.safety, u_max=u_limit(cfg), period_s=1.0 / cfg.loop.rate_hz),
            make_protocol("wire-track").ref,
            rate_hz=cfg.loop.rate_hz,
            pace="realtime",
            ring=RecordRing(4096),
            injections=[Injection("deadline", INJECT_AT_S)],
        )
        inst = rig.server.instrument
        hook = inst.on_output
        self.switched: list[tuple[float, bool]] = []

        def on_output(V, I, enabled):
            hook(V, I, enabled)
            if not self.switched or self.switched[-1][1] != enabled:
                self.switched.append((loop.t, enabled))

        inst.on_output = on_output
        self.done = threading.Event()
        loop.warm()
        rig.start()
        th = threading.Thread(target=degrade, args=(self,), daemon=True)
        try:
            th.start()
            self.res = loop.run(duration_s)
            self.on_before_stop = inst.output(1)[2]
            self.confirmed_before_stop = rig.health()["output_off_confirmed"]
            self.retries = rig.hw.worker.stats().get("off_retries", 0)
        finally:
            self.done.set()
            t0 = time.monotonic()
            rig.stop()
            self.stop_s = time.monotonic() - t0
            th.join(5.0)
        self.confirmed_after_stop = rig.health()["output_off_confirmed"]

    def at(self, t: float) -> None:
        """Wait (in the degrading thread) for loop time ``t``."""
        while self.loop.t < t and not self.done.is_set():
            time.sleep(0.002)

    def offs(self) -> list[float]:
        return [t for t, on in self.switched if not on and t >= INJECT_AT_S]

    def check_safe_state(self, faults: tuple[str, ...] = ("deadline_streak",)) -> dict:
        assert self.res.faults, "no fault"
        first = self.res.faults[0]
        assert first["fault"] in faults, first
        assert self.res.safe_state["reached"] and self.res.safe_state["ticks_after_detection"] <= 2
        assert any(on and t < INJECT_AT_S for t, on in self.switched), f"never heated: {self.switched}"
        return first


def test_a_fault_while_a_readback_is_pending_switches_off_and_is_confirmed_once_the_supply_answers_again():
    # the supply stops answering just before the deadline fault: its readback query is pending
    # when the fault is taken, and the worker's own off attempts (at the query's timeout, after
    # the resync, and safe_off's two tries) all meet the silence; it answers again at 3.2 s
    mute_from, mute_until = INJECT_AT_S + 0.2, 3.2

    def degrade(run):
        run.at(mute_from)
        run.rig.server.instrument.fault("timeout")
        run.at(mute_until)
        run.rig.server.instrument.fault("clear")

    run = Run(degrade, duration_s=mute_until + 1.5)
    first = run.check_safe_state()
    assert mute_from <= first["t"] < mute_from + TIMEOUT_S  # while the readback was pending
    # the off is a set command (no reply needed): the instrument takes it when the pending
    # query has timed out, before the resync
    offs = run.offs()
    assert offs and offs[0] <= mute_from + TIMEOUT_S + 0.2, run.switched
    assert not run.on_before_stop
    # confirmed by a retry once the supply answered, before the service was stopped
    assert run.confirmed_before_stop is True
    assert run.confirmed_after_stop is True
    assert run.retries >= 1


def test_a_supply_that_never_answers_again_is_off_but_reported_unconfirmed():
    def degrade(run):
        run.at(INJECT_AT_S + 0.2)
        run.rig.server.instrument.fault("timeout")

    run = Run(degrade, duration_s=3.0)
    run.check_safe_state()
    offs = run.offs()
    assert offs and offs[0] <= INJECT_AT_S + 0.2 + TIMEOUT_S + 0.2, run.switched
    assert not run.on_before_stop
    # OP1 0 was taken, OP1? never answered: honestly unconfirmed, before the stop and after it
    assert run.confirmed_before_stop is False
    assert run.confirmed_after_stop is False
    assert run.stop_s < 3 * TIMEOUT_S + 4.0  # a retry under way does not hold the stop up


def test_a_supply_link_lost_before_the_fault_and_back_later_is_switched_off_while_the_service_runs():
    # the connection drops and the supply stops listening (a pulled cable) just before the
    # deadline fault, so no off can reach it; then it listens again on the same port (the
    # cable back): its output is still on, at the last set point, until the worker's retry
    # reaches it -- not only when the service ends
    lost_at, back_at = INJECT_AT_S + 0.2, 2.0

    def degrade(run):
        srv = run.rig.server
        port = srv.port
        run.at(lost_at)
        srv.kill()
        run.at(back_at)
        srv._port = port
        srv.start()

    run = Run(degrade, duration_s=back_at + 2.5)
    # the deadline streak, or the lost link where the worker meets it first
    first = run.check_safe_state(("deadline_streak", "rig_fault"))
    assert first["t"] < back_at
    offs = run.offs()
    assert offs, f"the output stayed on after the supply came back: {run.switched}"
    assert back_at <= offs[0] <= back_at + 1.0 + 3 * TIMEOUT_S, run.switched
    assert not run.on_before_stop
    assert run.confirmed_before_stop is True
    assert run.retries >= 1


def test_a_readback_gap_while_the_link_resynchronises_names_the_failure_that_started_it():
    # a garbled reply, then the resync's *IDN? unanswered: for the resync's timeout the worker
    # is between queries, and the readback's age (not a pending query) is what faults first
    from drivers.hardware_rig import HardwareRig
    from drivers.interface import RigFault, new_sample
    from sim_plant.virtual.cpx400dp_server import VirtualSupplyServer
    from sim_plant.virtual.load_cell import VirtualLoadCell

    with VirtualSupplyServer(lambda: 2.0, port=0) as srv:
        inst = srv.instrument
        cell = VirtualLoadCell(lambda: 0.0, lambda: inst.output()[1], lambda: inst.output()[0], rate_hz=1000)
        rig = HardwareRig.from_resource(srv.resource, cell, kind="hil", timeout_s=0.8, poll_hz=50.0, supply_stale_s=0.2)
        out = new_sample()
        with rig:
            rig.write(0.5)
            rig.read(out)
            inst.inject("garbage", b"12.0Q\r\n")
            inst.inject("mute")
            t_end = time.monotonic() + 3.0
            with pytest.raises(RigFault) as e:
                while time.monotonic() < t_end:
                    rig.read(out)
                    time.sleep(0.005)
        msg = str(e.value)
        assert "no readback for" in msg and "resynchronising the link after" in msg, msg
        assert "unexpected reply '12.0Q'" in msg, msg


@pytest.mark.parametrize(
    "timeout_s, gap_s",
    [
        (0.2, 0.5),
        (math.nextafter(0.5, 0.0), 0.5),
        (0.5, 0.5),
        (math.nextafter(0.5, 1.0), math.nextafter(0.5, 1.0)),
        (2.0, 2.0),
    ],
)
def test_the_readback_gap_that_faults_is_half_a_second_or_the_supply_timeout_where_longer(timeout_s, gap_s):
    from orca_ctrl.hil import build_external_hil_rig

    cfg = config_from_dict({"rig": {"kind": "hil", "supply_timeout_s": timeout_s}})
    assert build_hil_rig(cfg)._kw["supply_stale_s"] == gap_s
    ext = config_from_dict({"rig": {"kind": "hil", "supply_timeout_s": timeout_s, "hil_external": True, "hil_port": 9}})
    assert build_external_hil_rig(ext).hw_kw["supply_stale_s"] == gap_s
