"""NI cDAQ-9174 + NI-9223 load-cell reader over nidaqmx.

Owns the hardware-timed continuous acquisition of three channels (force from the
Burster 9243 amplifier, shunt voltage, wire voltage), their scaling (30 mV/N,
200 mOhm shunt, optional divider on the voltage channel), tare, a first-order
low-pass, stale detection, and the handling of DAQmx buffer overflow (-200279) and
read timeout (-200284).  A reader thread keeps the newest filtered sample.

The nidaqmx boundary is injected (``task_factory``, ``reader_factory``) so that all of
this runs in tests without NI hardware or the NI-DAQmx runtime; without the runtime
``nidaqmx`` imports fine but raises ``DaqNotFoundError`` (a subclass of
``nidaqmx.errors.Error``, not of ``DaqError``) on first use, which becomes
``DaqRuntimeMissing`` with an install hint.

Threading contract: ``start``/``tare``/``stop`` from the owner thread; ``latest``,
``is_stale``, ``health`` and ``fault`` from any thread, never blocking (the newest
sample is published by swapping one reference).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

import numpy as np

from drivers.transport import DriverError, SetpointRangeError, strict_range

ERR_OVERFLOW = -200279  # DAQmx: input buffer overwritten (reader fell behind)
ERR_TIMEOUT = -200284  # DAQmx: requested samples not yet available

CH_FORCE, CH_SHUNT, CH_VOLTAGE = 0, 1, 2


class DaqError(DriverError):
    """An acquisition failure (the rig goes to the safe state)."""


class DaqRuntimeMissing(DaqError):
    """The NI-DAQmx runtime (driver) is not installed on this machine."""


RUNTIME_HINT = (
    "NI-DAQmx runtime not found: the nidaqmx Python package is installed but the NI-DAQmx "
    "driver is not. Install NI-DAQmx from ni.com (Linux: the ni-daqmx package from NI's "
    "repository; `python -m nidaqmx installdriver` on supported systems), then check the "
    "chassis with `orca-ctrl instruments`. Simulated NI devices need the runtime too; "
    "use --rig sim or --rig hil without it."
)


class LoadCellReading(NamedTuple):
    """Newest filtered sample."""

    t: float  # s, loop clock when the block holding it was read
    force_N: float  # N, tared and low-passed
    current_A: float  # A, shunt voltage / shunt resistance
    voltage_V: float  # V, wire voltage (after the divider ratio)
    valid: bool  # False: NaN or saturated input in the block


class LoadCellSource(Protocol):
    """The small interface the rig needs (also met by sim_plant.virtual.load_cell)."""

    fault: str | None

    def start(self) -> None: ...
    def stop(self) -> None: ...
    def latest(self) -> LoadCellReading | None: ...
    def health(self) -> dict: ...


@dataclass(frozen=True)
class DaqConfig:
    """Acquisition and scaling.  Every field is range-checked at construction."""

    device: str = "cDAQ1Mod1"  # NI-9223 module name in NI MAX
    force_channel: str = "ai0"
    shunt_channel: str = "ai1"
    voltage_channel: str = "ai2"
    rate_hz: float = 1000.0  # Hz, sample clock, [1, 1e6] (NI-9223: up to 1 MS/s/ch)
    chunk: int = 10  # samples per channel per read, [1, 100000]
    input_range_V: float = 10.0  # V, +-range of the NI-9223, (0, 10]
    force_V_per_N: float = 0.030  # V/N, load cell + amplifier gain (0.03 mV per mN)
    shunt_ohm: float = 0.200  # ohm, current shunt
    voltage_ratio: float = 1.0  # V at the wire per V at the input (divider), [1, 1000]
    lowpass_hz: float | None = 20.0  # Hz, first-order low-pass cut-off, None: off
    stale_s: float = 0.1  # s, a sample older than this is stale
    read_timeout_s: float = 0.1  # s, per read; must exceed chunk / rate_hz
    max_overflow_restarts: int = 3  # consecutive overflows before giving up

    def __post_init__(self) -> None:
        strict_range("rate_hz", self.rate_hz, 1.0, 1e6, "Hz")
        strict_range("chunk", self.chunk, 1, 100000, "samples")
        strict_range("input_range_V", self.input_range_V, 1e-3, 10.0, "V")
        strict_range("force_V_per_N", self.force_V_per_N, 1e-6, 10.0, "V/N")
        strict_range("shunt_ohm", self.shunt_ohm, 1e-4, 1e3, "ohm")
        strict_range("voltage_ratio", self.voltage_ratio, 1.0, 1000.0, "V/V")
        if self.lowpass_hz is not None:
            strict_range("lowpass_hz", self.lowpass_hz, 1e-3, self.rate_hz / 2, "Hz")
        strict_range("stale_s", self.stale_s, 1e-3, 60.0, "s")
        strict_range("read_timeout_s", self.read_timeout_s, self.chunk / self.rate_hz, 60.0, "s")
        strict_range("max_overflow_restarts", self.max_overflow_restarts, 0, 1000, "restarts")

    def physical_channel(self, ch: str) -> str:
        """``ai0`` -> ``<device>/ai0``; a full name (``cDAQ1Mod2/ai3``) is used as given."""
        return ch if "/" in ch else f"{self.device}/{ch}"


class LowPass:
    """First-order low-pass per channel, discretised exactly for the sample rate.

    ``alpha = 1 - exp(-2 pi fc / fs)`` (step-invariant form of an RC filter): stable
    for any cut-off, unlike the Euler form ``2 pi fc / fs`` which overshoots above fs/2pi.
    """

    def __init__(self, n: int, fc_hz: float | None, fs_hz: float) -> None:
        self.alpha = 1.0 if fc_hz is None else 1.0 - math.exp(-2.0 * math.pi * fc_hz / fs_hz)
        self.y = np.full(n, np.nan)

    def reset(self) -> None:
        self.y[:] = np.nan

    def run(self, x: np.ndarray) -> np.ndarray:
        """Filter a (channels, samples) block in place order; returns the last output per channel."""
        a = self.alpha
        y = self.y
        for k in range(x.shape[1]):
            col = x[:, k]
            # First sample seeds the state: no slow rise from zero after start or restart.
            np.copyto(y, col, where=np.isnan(y))
            y += a * (col - y)
        return y


def _default_task_factory() -> Any:
    import nidaqmx

    return nidaqmx.Task()


def _default_reader_factory(task: Any) -> Any:
    from nidaqmx.stream_readers import AnalogMultiChannelReader

    return AnalogMultiChannelReader(task.in_stream)


def _is_runtime_missing(e: BaseException) -> bool:
    try:
        from nidaqmx.errors import DaqNotFoundError
    except ImportError:  # pragma: no cover - nidaqmx is a dependency
        return False
    return isinstance(e, DaqNotFoundError)


def _error_code(e: BaseException) -> int | None:
    code = getattr(e, "error_code", None)
    return int(code) if code is not None else None


class NiDaqLoadCell:
    """Force, shunt current and wire voltage from an NI-9223, read by its own thread."""

    def __init__(
        self,
        config: DaqConfig | None = None,
        *,
        task_factory: Callable[[], Any] | None = None,
        reader_factory: Callable[[Any], Any] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config or DaqConfig()
        self._task_factory = task_factory or _default_task_factory
        self._reader_factory = reader_factory or _default_reader_factory
        self.clock = clock
        c = self.config
        self._buf = np.zeros((3, c.chunk))  # preallocated read target
        self._scaled = np.zeros((3, c.chunk))
        self._gain = np.array([1.0 / c.force_V_per_N, 1.0 / c.shunt_ohm, c.voltage_ratio])
        self._offset_V = np.zeros(3)  # tare, in input volts
        self._lp = LowPass(3, c.lowpass_hz, c.rate_hz)
        self._task: Any = None
        self._reader: Any = None
        self._latest: LoadCellReading | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._tare_n = 0
        self._tare_sum = 0.0
        self._tare_count = 0
        self._tare_done = threading.Event()
        self.fault: str | None = None
        self.reads = 0
        self.samples = 0
        self.timeouts = 0
        self.overflows = 0
        self.restarts = 0
        self.invalid_blocks = 0
        self._overflow_streak = 0

    # setup ---------------------------------------------------------------------
    def open(self) -> None:
        """Create the task: three voltage channels, continuous hardware-timed clock."""
        if self._task is not None:
            return
        c = self.config
        try:
            task = self._task_factory()
        except Exception as e:
            raise self._translate(e, "creating the DAQmx task") from e
        self._task = task
        try:
            for ch in (c.force_channel, c.shunt_channel, c.voltage_channel):
                task.ai_channels.add_ai_voltage_chan(
                    c.physical_channel(ch), min_val=-c.input_range_V, max_val=c.input_range_V
                )
            from nidaqmx.constants import AcquisitionType

            # Buffer of 2 s: the reader may stall that long (GC, host hiccup) before -200279.
            task.timing.cfg_samp_clk_timing(
                c.rate_hz, sample_mode=AcquisitionType.CONTINUOUS, samps_per_chan=max(int(2 * c.rate_hz), 2 * c.chunk)
            )
            self._reader = self._reader_factory(task)
        except Exception as e:
            self._close_task()
            raise self._translate(e, f"configuring {c.device}") from e

    def _translate(self, e: BaseException, what: str) -> DaqError:
        if isinstance(e, DaqError):
            return e
        if _is_runtime_missing(e):
            return DaqRuntimeMissing(f"{RUNTIME_HINT} (while {what}: {e})")
        code = _error_code(e)
        suffix = f" (DAQmx error {code})" if code is not None else ""
        return DaqError(f"NI-DAQmx {self.config.device}: {what}: {e}".strip() + suffix)

    def start(self) -> None:
        """Open, start the task and the reader thread (may block briefly; not in the loop)."""
        if self._thread is not None:
            return
        self.open()
        try:
            self._task.start()
        except Exception as e:
            self._close_task()
            raise self._translate(e, "starting the task") from e
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="ni-daq-reader", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and release the task.  Idempotent, never raises."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(self.config.read_timeout_s * 4 + 1.0)
        self._thread = None
        self._close_task()

    def _close_task(self) -> None:
        task, self._task, self._reader = self._task, None, None
        if task is None:
            return
        for op in ("stop", "close"):
            try:
                getattr(task, op)()
            except Exception:
                pass  # releasing a broken task must not mask the fault being handled

    # tare ---------------------------------------------------------------------
    def tare(self, n_samples: int = 200, timeout_s: float = 5.0) -> float:
        """Zero the force channel on the mean of the next ``n_samples`` raw samples.

        Blocks (owner thread, before the loop runs) until done; returns the offset in V.
        n_samples: [1, 1e6]; raises DaqError on timeout.
        """
        n = int(strict_range("n_samples", n_samples, 1, 1e6, "samples"))
        self._tare_done.clear()
        self._tare_sum, self._tare_count = 0.0, 0
        self._tare_n = n
        if not self._tare_done.wait(timeout_s):
            self._tare_n = 0
            raise DaqError(
                f"tare: fewer than {n} samples in {timeout_s:g} s ({self.fault or 'acquisition not running'})"
            )
        return float(self._offset_V[CH_FORCE])

    def set_tare(self, offset_V: float) -> None:
        """Set the force-channel zero directly (V at the input, [-10, 10])."""
        self.set_offset_V(CH_FORCE, offset_V)

    def set_offset_V(self, channel: int, offset_V: float) -> None:
        """Input voltage that reads as zero on channel 0 (force), 1 (shunt) or 2 (voltage); [-10, 10] V."""
        if channel not in (CH_FORCE, CH_SHUNT, CH_VOLTAGE):
            raise SetpointRangeError(f"channel: {channel!r}; allowed values 0 (force), 1 (shunt), 2 (voltage)")
        self._offset_V[channel] = strict_range("offset_V", offset_V, -10.0, 10.0, "V")

    # the reader -----------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set() and self.fault is None:
            self.read_once()

    def read_once(self) -> int:
        """One blocking read of ``chunk`` samples per channel and its processing.

        Returns the samples per channel processed (0 on timeout or overflow).
        """
        c = self.config
        reader = self._reader
        if reader is None:
            self._set_fault("acquisition not open")
            return 0
        try:
            n = reader.read_many_sample(self._buf, number_of_samples_per_channel=c.chunk, timeout=c.read_timeout_s)
        except Exception as e:
            code = _error_code(e)
            if code == ERR_TIMEOUT:
                # No data this time: not a fault by itself; staleness decides.
                self.timeouts += 1
                return 0
            if code == ERR_OVERFLOW:
                self._on_overflow()
                return 0
            self._set_fault(str(self._translate(e, "reading")))
            return 0
        self._overflow_streak = 0
        n = int(n) if n is not None else c.chunk
        self.process(self._buf[:, :n], self.clock())
        return n

    def _on_overflow(self) -> None:
        """The DAQmx buffer was overwritten: data lost, the task has stopped.  Restart it."""
        self.overflows += 1
        self._overflow_streak += 1
        if self._overflow_streak > self.config.max_overflow_restarts:
            self._set_fault(
                f"NI-DAQmx {self.config.device}: buffer overflow (DAQmx error {ERR_OVERFLOW}) "
                f"{self._overflow_streak} times in a row; the reader cannot keep up"
            )
            return
        # The gap breaks filter continuity: restart it from the next sample.
        self._lp.reset()
        try:
            self._task.stop()
            self._task.start()
            self.restarts += 1
        except Exception as e:
            self._set_fault(str(self._translate(e, "restarting after overflow")))

    def _set_fault(self, msg: str) -> None:
        if self.fault is None:
            self.fault = msg
        prev = self._latest
        if prev is not None and prev.valid:
            self._latest = prev._replace(valid=False)

    def process(self, block: np.ndarray, t: float) -> LoadCellReading:
        """Scale, tare, filter a (3, n) block of input volts; publish the newest sample."""
        c = self.config
        n = block.shape[1]
        lim = 0.999 * c.input_range_V
        valid = bool(np.all(np.isfinite(block))) and bool(np.all(np.abs(block) < lim))
        if self._tare_n:
            f = block[CH_FORCE]
            take = min(n, self._tare_n - self._tare_count)
            self._tare_sum += float(f[:take].sum())
            self._tare_count += take
            if self._tare_count >= self._tare_n:
                self._offset_V[CH_FORCE] = self._tare_sum / self._tare_count
                self._tare_n = 0
                self._lp.reset()
                self._tare_done.set()
        out = self._scaled[:, :n]
        np.subtract(block, self._offset_V[:, None], out=out)
        out *= self._gain[:, None]
        if not valid:
            self.invalid_blocks += 1
            # Keep NaN out of the filter state: it would poison every later sample.
            np.nan_to_num(out, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        y = self._lp.run(out)
        self.reads += 1
        self.samples += n
        r = LoadCellReading(t, float(y[CH_FORCE]), float(y[CH_SHUNT]), float(y[CH_VOLTAGE]), valid)
        self._latest = r
        return r

    # loop side ----------------------------------------------------------------
    def latest(self) -> LoadCellReading | None:
        return self._latest

    def is_stale(self, now: float) -> bool:
        r = self._latest
        return r is None or now - r.t > self.config.stale_s

    def health(self) -> dict:
        r = self._latest
        return {
            "device": self.config.device,
            "reads": self.reads,
            "samples": self.samples,
            "timeouts": self.timeouts,
            "overflows": self.overflows,
            "restarts": self.restarts,
            "invalid_blocks": self.invalid_blocks,
            "fault": self.fault,
            "tare_V": float(self._offset_V[CH_FORCE]),
            "age_s": None if r is None else self.clock() - r.t,
        }


def list_ni_devices() -> tuple[bool, list[dict], str | None]:
    """(runtime present, devices, message) via nidaqmx.system.System.local()."""
    try:
        import nidaqmx.system

        system = nidaqmx.system.System.local()
        devices = []
        for d in system.devices:
            info: dict = {"name": d.name}
            for attr in ("product_type", "serial_num"):
                try:
                    info[attr] = getattr(d, attr)
                except Exception as e:  # some attributes need the device present
                    info[attr] = None
                    info.setdefault("errors", []).append(f"{attr}: {e}")
            devices.append(info)
        return True, devices, None if devices else "NI-DAQmx runtime found, but no NI devices"
    except Exception as e:
        if _is_runtime_missing(e):
            return False, [], RUNTIME_HINT
        return False, [], f"NI-DAQmx: {type(e).__name__}: {e}"


__all__ = [
    "DaqConfig",
    "NiDaqLoadCell",
    "LoadCellReading",
    "LoadCellSource",
    "LowPass",
    "DaqError",
    "DaqRuntimeMissing",
    "ERR_OVERFLOW",
    "ERR_TIMEOUT",
    "RUNTIME_HINT",
    "list_ni_devices",
    "SetpointRangeError",
]
