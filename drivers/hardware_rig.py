"""The ``hardware`` rig: a CPX400DP (through its I/O worker) and a load-cell reader.

Owns the mapping from the instruments' newest values to the loop's sample slots,
staleness and validity, the hand-over of set points, the safe state and the
counters.  The same class is the HIL rig (``kind="hil"``): a TCP resource on the
virtual CPX400DP and a virtual load cell with the reader's small interface.

Threading contract (drivers/interface.py): ``read``, ``write``, ``advance`` and
``safe_state`` are called from the loop thread and never block; ``start`` and
``stop`` block (owner thread, outside the loop).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from drivers.cpx400dp import CPX400DP, I_MAX, OCP_RANGE, OVP_RANGE, V_MAX, SupplyWorker, open_cpx400dp
from drivers.interface import (
    DRIVE_CURRENT,
    DRIVE_VOLTAGE,
    S_AGE,
    S_FORCE,
    S_I,
    S_STRAIN,
    S_T,
    S_V,
    S_VALID,
    RigFault,
)
from drivers.ni_daq import CH_FORCE, CH_SHUNT, CH_VOLTAGE, DaqConfig, LoadCellSource, NiDaqLoadCell
from drivers.transport import SetpointRangeError, strict_range


class HardwareRig:
    """CPX400DP + load cell behind ``drivers.interface.Rig``.

    Current drive (default): the supply's voltage set point is ``compliance_V`` and
    ``write(u)`` commands the current, u in [0, max_current_A] A.  Voltage drive:
    the current set point is ``current_limit_A`` and u in [0, max_voltage_V] V.
    OVP/OCP (``ovp_V``, ``ocp_A``) are programmed before the output is enabled and
    must lie above every value the loop may command.

    ``vi_source``: ``"daq"`` takes V and I from the load-cell reader's hardware-timed
    shunt and voltage channels (fresher), falling back to the supply readback when
    they are NaN; ``"supply"`` always uses the supply readback.
    """

    def __init__(
        self,
        supply: CPX400DP,
        daq: LoadCellSource,
        *,
        kind: str = "hardware",
        drive: int = DRIVE_CURRENT,
        ovp_V: float = 12.0,
        ocp_A: float = 3.0,
        compliance_V: float = 10.0,
        max_current_A: float = 2.5,
        current_limit_A: float = 2.5,
        max_voltage_V: float = 10.0,
        poll_hz: float = 10.0,
        sync_every: int = 4,
        supply_stale_s: float = 0.5,
        daq_stale_s: float = 0.1,
        vi_source: str = "daq",
        tare_samples: int = 0,
        force_range_N: tuple[float, float] = (-50.0, 250.0),
        first_sample_timeout_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if kind not in ("hardware", "hil"):
            raise SetpointRangeError(f"kind: {kind!r}; allowed values hardware, hil")
        if drive not in (DRIVE_CURRENT, DRIVE_VOLTAGE):
            raise SetpointRangeError(f"drive: {drive!r}; allowed values DRIVE_CURRENT, DRIVE_VOLTAGE")
        if vi_source not in ("daq", "supply"):
            raise SetpointRangeError(f"vi_source: {vi_source!r}; allowed values daq, supply")
        self.ovp_V = strict_range("ovp_V", ovp_V, *OVP_RANGE, "V")
        self.ocp_A = strict_range("ocp_A", ocp_A, *OCP_RANGE, "A")
        # Strictly below the trip points: a commanded value must never trip the supply.
        below_ovp = min(V_MAX, math.nextafter(self.ovp_V, 0.0))
        below_ocp = min(I_MAX, math.nextafter(self.ocp_A, 0.0))
        if drive == DRIVE_CURRENT:
            self.v_set = strict_range("compliance_V", compliance_V, 0.0, below_ovp, "V")
            self.u_max = strict_range("max_current_A", max_current_A, 0.0, below_ocp, "A")
            self.i_set0, self.v_set0 = 0.0, self.v_set
        else:
            self.i_set0 = strict_range("current_limit_A", current_limit_A, 0.0, below_ocp, "A")
            self.u_max = strict_range("max_voltage_V", max_voltage_V, 0.0, below_ovp, "V")
            self.v_set0 = 0.0
        strict_range("poll_hz", poll_hz, 0.1, 1000.0, "Hz")
        # The readback cannot be fresher than one poll period: a shorter timeout would
        # flag every sample stale.
        self.supply_stale_s = strict_range("supply_stale_s", supply_stale_s, 2.0 / poll_hz, 60.0, "s")
        self.daq_stale_s = strict_range("daq_stale_s", daq_stale_s, 1e-3, 60.0, "s")
        self.tare_samples = int(strict_range("tare_samples", tare_samples, 0, 1e6, "samples"))
        lo, hi = force_range_N
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise SetpointRangeError(f"force_range_N: {force_range_N!r}; need finite lo < hi (N)")
        self.force_lo, self.force_hi = float(lo), float(hi)
        self.first_sample_timeout_s = first_sample_timeout_s
        self.kind = kind
        self.drive = drive
        self.supply = supply
        self.daq = daq
        self.clock = clock
        self.poll_hz = poll_hz
        self.sync_every = sync_every
        self.vi_from_daq = vi_source == "daq"
        self.worker: SupplyWorker | None = None
        self.started = False
        self._stopped = False
        self.safe_requested = False
        self.reads = 0
        self.invalid_reads = 0
        self.stale_supply = 0
        self.stale_daq = 0
        self.writes = 0

    @classmethod
    def from_resource(
        cls, resource: str, daq: LoadCellSource, *, timeout_s: float = 0.5, channel: int = 1, **kw: Any
    ) -> "HardwareRig":
        """From a VISA resource: ``ASRL/dev/ttyACM0::INSTR`` or ``TCPIP0::<host>::9221::SOCKET``."""
        return cls(open_cpx400dp(resource, channel=channel, timeout_s=timeout_s), daq, **kw)

    # lifecycle -------------------------------------------------------------------
    def start(self) -> None:
        """Start the DAQ (and tare), program and enable the supply, start the worker.

        Blocks until both sources have produced a sample (up to first_sample_timeout_s),
        so that the first tick reads a valid sample.  Any failure: everything stopped,
        output off, error raised.
        """
        if self.started:
            return
        self._stopped = False
        try:
            self.daq.start()
            if self.tare_samples:
                self.daq.tare(self.tare_samples)
            self.supply.start(ovp_V=self.ovp_V, ocp_A=self.ocp_A, voltage_V=self.v_set0, current_A=self.i_set0)
            self.worker = SupplyWorker(
                self.supply,
                drive=self.drive,
                max_setpoint=self.u_max,
                poll_hz=self.poll_hz,
                sync_every=self.sync_every,
                clock=self.clock,
            )
            self.worker.start()
            t_end = time.monotonic() + self.first_sample_timeout_s
            while self.worker.latest() is None or self.daq.latest() is None:
                if self.fault:
                    raise RigFault(f"{self.kind} rig: {self.fault}")
                if time.monotonic() > t_end:
                    raise RigFault(
                        f"{self.kind} rig: no first sample within {self.first_sample_timeout_s:g} s "
                        f"(supply readback: {self.worker.latest() is not None}, "
                        f"load cell: {self.daq.latest() is not None})"
                    )
                time.sleep(0.002)
        except BaseException:
            self.stop()
            raise
        self.started = True

    def stop(self) -> None:
        """Output off, worker ended, instruments released.  Idempotent, never raises."""
        if self._stopped:
            return
        self._stopped = True
        self.started = False
        if self.worker is not None:
            self.worker.request_off()
            self.worker.stop()
        self.supply.stop()  # switches off again and unlocks, on the owner thread
        try:
            self.daq.stop()
        except Exception:
            pass

    def __enter__(self) -> "HardwareRig":
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # loop side -------------------------------------------------------------------
    @property
    def fault(self) -> str | None:
        w = self.worker
        if w is not None and w.fault:
            return f"supply: {w.fault}"
        if self.daq.fault:
            return f"load cell: {self.daq.fault}"
        return None

    def read(self, out: np.ndarray) -> None:
        """Newest force, V, I with age and validity; never blocks."""
        now = self.clock()
        valid = True
        w = self.worker
        rb = w.latest() if w is not None else None
        lc = self.daq.latest()
        if lc is None:
            force = Vd = Id = math.nan
            t_lc = -math.inf
            valid = False
        else:
            force, Vd, Id, t_lc = lc.force_N, lc.voltage_V, lc.current_A, lc.t
            if not lc.valid:
                valid = False
        # staleness clears S_VALID and is reported as the sample's age: the safety's stale
        # check (which runs before the validity check) words it as stale
        age_lc = now - t_lc
        stale_age = 0.0
        if age_lc > self.daq_stale_s:
            self.stale_daq += 1
            stale_age = age_lc
            valid = False
        if rb is None:
            Vs = Is = math.nan
            age_rb = math.inf
            valid = False
        else:
            Vs, Is = rb.V, rb.I
            age_rb = now - rb.t
            if age_rb > self.supply_stale_s:
                self.stale_supply += 1
                # the supply readback is polled at a few Hz: its own limit, scaled to the
                # sample's (so the safety's stale_s judges it)
                stale_age = max(stale_age, self.daq_stale_s + (age_rb - self.supply_stale_s))
                valid = False
        if self.vi_from_daq and Vd == Vd and Id == Id:  # x == x: not NaN, without a call
            V, I = Vd, Id
            # Every reported value comes from the load-cell block: its age is the sample's.
            # The supply readback (polled at a few Hz) still gates validity above.
            age = age_lc
        else:
            V, I = Vs, Is
            age = age_lc if age_lc > age_rb else age_rb
        if not (self.force_lo <= force <= self.force_hi):  # also catches NaN
            valid = False
        if w is None or w.fault is not None or self.daq.fault is not None:
            valid = False
        out[S_T] = t_lc if lc is not None else now
        out[S_FORCE] = force
        out[S_V] = V
        out[S_I] = I
        out[S_STRAIN] = math.nan
        out[S_AGE] = age if age > stale_age else stale_age
        out[S_VALID] = 1.0 if valid else 0.0
        self.reads += 1
        if not valid:
            self.invalid_reads += 1
        fault = self.fault
        if fault is None and rb is not None and age_rb > self.supply_stale_s:
            # the worker is stuck in a query (a supply that stopped answering, a lost link):
            # a fault naming what it waits for, before the timeout and resync end it
            cmd = self.supply.in_flight
            if cmd is not None:
                waiting = f"; waiting {time.monotonic() - self.supply.in_flight_since:.2f} s for the reply to {cmd!r}"
            elif self.supply.resyncing:
                # between queries, reopening the link after a failed one: that failure is the cause
                waiting = f"; resynchronising the link after: {self.supply.last_error}"
            else:
                waiting = ""
            fault = f"supply: no readback for {age_rb:.2f} s (> {self.supply_stale_s:g} s){waiting}"
        if fault is not None:
            # an instrument that failed (timeout, garbage, lost link, trip) is a rig fault with
            # its own words, not an invalid reading: the sample above is filled all the same
            raise RigFault(f"{self.kind} rig: {fault}")

    def write(self, u: float) -> None:
        """Hand ``u`` (A or V per ``drive``) to the worker; never blocks.

        Out of [0, u_max] raises SetpointRangeError (a RigFault: the loop goes safe).
        After safe_state the request is ignored: the rig stays safe until restarted.
        """
        w = self.worker
        if w is None:
            raise RigFault(f"{self.kind} rig: write before start")
        if self.safe_requested:
            return
        w.set(u)
        self.writes += 1

    def advance(self, t: float, dt: float) -> None:
        """Real instruments advance by themselves."""

    def safe_state(self) -> None:
        """Output off as soon as the worker can send it; never blocks, never raises."""
        self.safe_requested = True
        w = self.worker
        if w is not None:
            try:
                w.request_off()
            except Exception:
                pass

    @property
    def output_off_confirmed(self) -> bool | None:
        """Whether the instrument confirmed its output off (None: not asked): the latest
        ``safe_off``'s outcome -- the worker's (and its retries'), or after ``stop`` the
        driver's own off at the stop, so a supply that answers again before the end is
        reported off, and one that stopped answering after its off is not."""
        w = self.worker
        mine = w.output_off_confirmed if w is not None else None
        last = getattr(self.supply, "off_confirmed", None) if self._stopped else None
        return last if last is not None else mine

    def health(self) -> dict:
        w = self.worker
        ws = w.stats() if w is not None else {}
        return {
            "kind": self.kind,
            "supply_idn": self.supply.idn,
            "supply_commands": ws.get("commands", 0),
            "supply_errors": ws.get("errors", self.supply.errors),
            "supply": ws,
            "load_cell": self.daq.health(),
            "reads": self.reads,
            "invalid_reads": self.invalid_reads,
            "stale_supply": self.stale_supply,
            "stale_load_cell": self.stale_daq,
            "writes": self.writes,
            "safe_requested": self.safe_requested,
            "output_off_confirmed": self.output_off_confirmed,
            "fault": self.fault,
        }


# Builder used by orca_ctrl.rigs for ``rig.kind = "hardware"`` ------------------------
# Protection limits sit this far above the configured maxima: a commanded maximum must
# never trip the supply, but a runaway output must.
PROTECTION_MARGIN = 0.05  # relative
PROTECTION_MARGIN_V = 0.1  # V, absolute floor of the OVP margin
PROTECTION_MARGIN_A = 0.05  # A, absolute floor of the OCP margin


def daq_config_from(rig_cfg: Any, stale_s: float) -> DaqConfig:
    """DaqConfig from ``rig.daq_rate_hz`` and ``rig.daq_channels`` ({name, physical, scale, offset}).

    Scales are engineering units per volt (N/V, A/V, V/V); offsets are units at 0 V.
    No channels given: the rig of rig.md (cDAQ1Mod1 ai0..ai2, 30 mV/N, 200 mOhm, 1:1).
    """
    rate = float(rig_cfg.daq_rate_hz)
    # Blocks of ~10 ms: fresh enough for a 200 Hz loop, few enough reads for the GIL.
    chunk = max(1, int(round(rate * 0.01)))
    kw: dict[str, Any] = dict(
        rate_hz=rate,
        chunk=chunk,
        read_timeout_s=max(0.1, 4.0 * chunk / rate),
        lowpass_hz=min(20.0, rate / 4.0),
        stale_s=stale_s,
    )
    chans = {c.name: c for c in rig_cfg.daq_channels}
    bad = set(chans) - {"force", "current", "voltage"}
    if bad:
        raise SetpointRangeError(
            f"rig.daq_channels: {sorted(bad)} not measured by the NI-9223 load-cell "
            f"reader; allowed names force, current, voltage"
        )
    for name, field, ch_field in (
        ("force", "force_V_per_N", "force_channel"),
        ("current", "shunt_ohm", "shunt_channel"),
        ("voltage", "voltage_ratio", "voltage_channel"),
    ):
        c = chans.get(name)
        if c is None:
            continue
        scale = float(c.scale)
        if not math.isfinite(scale) or scale <= 0:
            raise SetpointRangeError(f"rig.daq_channels[{name}].scale: {scale!r}; allowed range (0, inf) units/V")
        kw[ch_field] = c.physical
        kw[field] = scale if name == "voltage" else 1.0 / scale
    return DaqConfig(**kw)


def make_rig(cfg: Any, *, daq: LoadCellSource | None = None) -> HardwareRig:
    """The ``hardware`` rig from an OrcaConfig (duck-typed: drivers does not import orca_ctrl).

    Uses rig.supply_resource/supply_channel/supply_timeout_s, rig.daq_*, controller.drive
    and its saturation (V_sat or I_max) as the command range, safety.max_voltage_V and
    max_current_A as compliance and current limit, OVP/OCP 5 % above them, and
    safety.stale_s for the load cell, safety.force_min_N/force_max_N as the plausible force
    range.  Nothing is opened until ``start()``.
    """
    r, s, c = cfg.rig, cfg.safety, cfg.controller
    ovp = s.max_voltage_V * (1 + PROTECTION_MARGIN)
    ovp = max(ovp, s.max_voltage_V + PROTECTION_MARGIN_V)
    ocp = s.max_current_A * (1 + PROTECTION_MARGIN)
    ocp = max(ocp, s.max_current_A + PROTECTION_MARGIN_A)
    if daq is None:
        dcfg = daq_config_from(r, float(s.stale_s))
        lc = NiDaqLoadCell(dcfg)
        for ch, name in ((CH_FORCE, "force"), (CH_SHUNT, "current"), (CH_VOLTAGE, "voltage")):
            for dc in r.daq_channels:
                if dc.name == name and dc.offset:
                    # units at 0 V -> the input voltage that reads as zero
                    lc.set_offset_V(ch, -float(dc.offset) / float(dc.scale))
        daq = lc
    current = c.drive == "current"
    return HardwareRig.from_resource(
        r.supply_resource,
        daq,
        timeout_s=float(r.supply_timeout_s),
        channel=int(r.supply_channel),
        kind="hardware",
        drive=DRIVE_CURRENT if current else DRIVE_VOLTAGE,
        ovp_V=ovp,
        ocp_A=ocp,
        compliance_V=float(s.max_voltage_V),
        max_current_A=float(c.I_max),
        current_limit_A=float(s.max_current_A),
        max_voltage_V=float(c.V_sat),
        daq_stale_s=float(s.stale_s),
        # the plausible force range of the safety section (the reading the service judges)
        force_range_N=(float(s.force_min_N), float(s.force_max_N)),
    )
