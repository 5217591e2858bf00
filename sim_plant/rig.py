"""The ``sim`` rig: the simulated plant behind drivers.interface.Rig.

``write`` stores the command, ``advance`` steps the plant one plant step past the
tick, ``read`` first catches the plant up to the loop time with the command held
(zero-order hold, so a late tick does not lose plant time) and then fills the
sample: the true strain delayed by ``delay_ticks`` plus seeded Gaussian noise, the
supply voltage and current, a timestamp and the validity flag.  Fault hooks
(``inject``, the kinds in ``SIM_FAULTS``) make the strain reading NaN, spiked or stale,
open or short the wire (the plant then carries no current and the supply's readback shows
what an open or a short shows), or make ``read`` raise RigFault.  Each is a flag the read
and advance kernels take (the IO_* slots and the R_* state), so the compiled tick meets
them exactly as the Python tick does.
The plant is the truth (the real actuator); parameter mismatch against the
filter is applied by whoever builds the actuator (``orca_ctrl.config``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drivers.interface import (
    DRIVE_CURRENT,
    DRIVE_VOLTAGE,
    IO_AGE,
    IO_N_HIST,
    IO_NAN,
    IO_NOISE_I,
    IO_ORIGIN,
    IO_PERIOD,
    IO_RIGFAULT,
    IO_SAFE,
    IO_STALE,
    IO_STEPS,
    IO_U,
    N_IO,
    N_SAMPLE,
    N_TRUTH,
    S_AGE,
    S_I,
    S_STRAIN,
    S_T,
    S_V,
    S_VALID,
    TR_E,
    TR_F,
    TR_ZONE,
    RigFault,
)

_NOISE_BLOCK = 4096
# the read kernel's state, one array so the kernel takes few arguments (numba's dispatch
# costs about 0.06 µs per array): delay-line index, plant time origin, the last sample
# (for the stale hook), the truth at the last read (drivers.interface TR_* slots), then the
# delay line, then three noise blocks: strain, V readback, I readback
R_IDX, R_ORIGIN = 0, 1
# fault hooks the kernels see: strain added to every reading, the wire's state (LOAD_*), the
# supply's set point the advance held (for an open or shorted wire's readback), the supply's
# current limit (voltage drive) and compliance voltage (current drive), the drive
R_SPIKE, R_LOAD, R_U_SET, R_I_LIMIT, R_V_COMPLIANCE, R_DRIVE_I = 2, 3, 4, 5, 6, 7
R_FROZEN = 8
LOAD_OK, LOAD_OPEN, LOAD_SHORT = 0.0, 1.0, 2.0
R_SHORT_OHM = 1e-6  # a short at the supply's terminals (as the virtual CPX400DP's)
SPIKE_STRAIN = 1.0  # reading_spike: the strain reading jumps by this and stays

# What the simulated rig suffers (``SimRig.inject``): its sensor's and its wire's faults (it
# has no supply instrument to lose).  "nan", "stale" and "rigfault": the loop's older names.
SIM_FAULTS = {
    "reading_nan": "the strain reading is NaN",
    "reading_spike": f"the strain reading jumps by {SPIKE_STRAIN:g} (out of range) and stays there",
    "reading_stale": "the strain reading freezes at its last value (its age grows)",
    "open_wire": "the wire opens: no current whatever the set point (the supply's voltage at the taps)",
    "shorted_wire": "the wire is shorted at the supply: about zero volts at the current limit "
    "(voltage drive) or the set current (current drive); the wire itself carries none",
    "rigfault": "the rig raises RigFault on read",
    "nan": "= reading_nan",
    "stale": "= reading_stale",
}
R_TRUTH = R_FROZEN + N_SAMPLE
R_HIST = R_TRUTH + N_TRUTH
# the rig's mutable state as the compiled tick sees it: drivers.interface IO_* slots


class SimRig:
    kind = "sim"
    fault_kinds = tuple(SIM_FAULTS)  # the names ``inject`` takes (for --inject)
    model_choice: str | None = None  # the plant's thermal model, where the rig built it
    model_reason = ""

    def __init__(
        self,
        plant,
        noise_strain_std: float = 0.0,
        delay_ticks: int = 0,
        seed: int = 0,
        T0: float = 25.0,
        drive: int | None = None,
        period_s: float | None = None,
        noise_V_std: float = 0.0,
        noise_I_std: float = 0.0,
        current_limit_A: float = 10.0,
        compliance_V: float = 5.0,
    ):
        """``period_s``: the loop's tick period (default: the plant's step).  ``advance`` brings
        the plant to the next tick's time, so the plant keeps the loop's time whatever the
        ratio of the two (a 1 kHz loop over a 5 ms plant steps it every fifth tick).
        ``noise_V_std`` / ``noise_I_std``: Gaussian noise on the supply's V and I readback
        (V, A), drawn after the strain noise of each block (zero: not drawn).
        ``current_limit_A`` / ``compliance_V``: the supply's current limit in voltage drive and
        its compliance voltage in current drive, what a shorted or open wire's readback shows."""
        for name, v in (
            ("noise_strain_std", noise_strain_std),
            ("noise_V_std", noise_V_std),
            ("noise_I_std", noise_I_std),
        ):
            if not (v >= 0.0 and math.isfinite(v)):
                raise ValueError(f"{name} = {v!r}: allowed range [0, inf)")
        self.noise_V_std = float(noise_V_std)
        self.noise_I_std = float(noise_I_std)
        if delay_ticks < 0:
            raise ValueError(f"delay_ticks = {delay_ticks!r}: allowed range [0, inf)")
        self.plant = plant
        self.period_s = float(plant.dt if period_s is None else period_s)
        if not (self.period_s > 0.0 and math.isfinite(self.period_s)):
            raise ValueError(f"period_s = {period_s!r}: allowed range (0, inf) s")
        self.noise_strain_std = float(noise_strain_std)
        self.delay_ticks = int(delay_ticks)
        self.seed = seed
        self.T0 = T0
        if drive is None:
            drive = DRIVE_CURRENT if getattr(plant, "drive", "voltage") == "current" else DRIVE_VOLTAGE
        self.drive = drive
        self._rng = np.random.default_rng(seed)
        n_hist = self.delay_ticks + 1
        self._rs = np.zeros(R_HIST + n_hist + 3 * _NOISE_BLOCK)
        for name, v in (("current_limit_A", current_limit_A), ("compliance_V", compliance_V)):
            if not (v > 0.0 and math.isfinite(v)):
                raise ValueError(f"{name} = {v!r}: allowed range (0, inf)")
        self._rs[R_I_LIMIT] = current_limit_A
        self._rs[R_V_COMPLIANCE] = compliance_V
        self._rs[R_DRIVE_I] = 1.0 if drive == DRIVE_CURRENT else 0.0
        self._n_hist = n_hist
        # Noise drawn in blocks so read() does not call the generator every tick.
        n0 = R_HIST + n_hist
        self._noise = self._rs[n0 : n0 + _NOISE_BLOCK]
        self._noise_V = self._rs[n0 + _NOISE_BLOCK : n0 + 2 * _NOISE_BLOCK]
        self._noise_I = self._rs[n0 + 2 * _NOISE_BLOCK :]
        self._noise_i = len(self._noise)
        self._hist = self._rs[R_HIST : R_HIST + n_hist]
        self._hist_i = 0
        self.u = 0.0
        self.safe = True
        self.started = False
        self.reads = 0
        self.steps = 0
        self._nan = False
        self._stale = False
        self._rigfault = False
        self._frozen = self._rs[R_FROZEN:R_TRUTH]
        self._t_origin = 0.0
        self._truth = self._rs[R_TRUTH:R_HIST]  # true state at the instant of the last read
        self._truth[:] = np.nan
        self._injected = False
        self._ps = getattr(plant, "s", None)
        self._pq = getattr(plant, "q", None)
        self._age = self.delay_ticks * self.period_s  # the delay line moves one entry a read (a tick)
        self._read_out = None  # the sample buffer the read entry point is bound to
        self._read_ep = None
        self._advance_ep = None
        self._advance_args = None
        self._io = np.zeros(N_IO)
        try:
            from sim_plant.plant import WirePlant

            self._fast = isinstance(plant, WirePlant)
            # advance's one-kernel step only where step() is WirePlant's own (not overridden)
            self._fast_step = self._fast and type(plant).step is WirePlant.step
        except ImportError:
            self._fast = self._fast_step = False

    # -- lifecycle ---------------------------------------------------------------
    def start(self) -> None:
        self.plant.reset(T0=self.T0)
        self._t_origin = float(self.plant.t)
        self._hist[:] = self.plant.eps
        self._rs[R_IDX] = 0.0
        self._rs[R_ORIGIN] = self._t_origin
        self._rs[R_U_SET] = 0.0
        self._refill()  # first noise block now, not in the first tick
        self._ps = getattr(self.plant, "s", None)  # the plant's state arrays, for the read kernel
        self._pq = getattr(self.plant, "q", None)
        self.u = 0.0
        self.safe = False
        self.started = True

    def warm(self) -> None:
        """Compile/load the plant's kernels, and bind the compiled entry points of the read
        kernel and (for WirePlant's own step) the advance kernel."""
        w = getattr(self.plant, "warm", None)
        if callable(w):
            w()
        if self._fast:
            from drivers.interface import new_sample

            p = self.plant
            self._read_ep = compiled_entry(read_kernel, new_sample(), p.s, p.q, self._rs, 0, False, 0.0, 1)
        if self._fast_step:
            p = self.plant
            # the plant's own arrays (fixed for its lifetime: reset writes into them)
            self._advance_args = (
                p.drive_code,
                p.dt,
                p.model_code,
                p.T,
                p.s,
                p.q,
                p.n_wire,
                p.faces,
                p.halves,
                p.vol,
                p.work,
                p.p,
            )
            self._advance_ep = compiled_entry(advance_kernel, 0.0, 0.0, 0.0, 0.0, self._rs, *self._advance_args)

    def arm(self) -> None:
        self.safe = False

    def safe_state(self) -> None:
        self.u = 0.0
        self.safe = True

    def stop(self) -> None:
        self.safe_state()
        self.started = False

    def health(self) -> dict:
        return {
            "kind": self.kind,
            "u": self.u,
            "safe": self.safe,
            "reads": self.reads,
            "steps": self.steps,
            "plant_t_s": float(self.plant.t),
            "injected": {
                "nan": self._nan,
                "stale": self._stale,
                "rigfault": self._rigfault,
                "spike": bool(self._rs[R_SPIKE] != 0.0),
                "open_wire": bool(self._rs[R_LOAD] == LOAD_OPEN),
                "shorted_wire": bool(self._rs[R_LOAD] == LOAD_SHORT),
            },
        }

    # -- fault hooks ---------------------------------------------------------------
    def inject(self, kind: str, on: bool = True) -> None:
        self._set_injection(kind, on)
        self._injected = self._nan or self._stale or self._rigfault

    def _set_injection(self, kind: str, on: bool) -> None:
        if kind in ("nan", "reading_nan"):
            self._nan = on
        elif kind in ("stale", "reading_stale"):
            self._stale = on
        elif kind == "rigfault":
            self._rigfault = on
        elif kind == "reading_spike":
            self._rs[R_SPIKE] = SPIKE_STRAIN if on else 0.0
        elif kind in ("open_wire", "shorted_wire"):
            self._rs[R_LOAD] = (LOAD_OPEN if kind == "open_wire" else LOAD_SHORT) if on else LOAD_OK
        else:
            raise ValueError(f"inject kind {kind!r}: allowed one of: {', '.join(SIM_FAULTS)}")

    # -- the loop's calls --------------------------------------------------------------
    def _refill(self) -> None:
        # strain first: with no readback noise the strain draws are those of a rig without it
        for block, std in (
            (self._noise, self.noise_strain_std),
            (self._noise_V, self.noise_V_std),
            (self._noise_I, self.noise_I_std),
        ):
            if std > 0.0:
                block[:] = self._rng.normal(0.0, std, len(block))
        self._noise_i = 0

    def _bind_read(self, out: np.ndarray):
        """The read kernel for ``out``: its entry point once ``out`` is known to be the sample
        type it was compiled for (the loop passes the same buffer every tick)."""
        if (
            self._read_ep is not None
            and isinstance(out, np.ndarray)
            and out.dtype == np.float64
            and out.ndim == 1
            and out.flags.c_contiguous
            and out.shape[0] == N_SAMPLE
        ):
            self._read_out = out
            return self._read_ep
        return read_kernel

    def read(self, out: np.ndarray) -> None:
        self.reads += 1
        if self._fast and not self._injected:
            # WirePlant: one compiled call instead of a dozen numpy scalar accesses.
            if self._noise_i >= _NOISE_BLOCK:
                self._refill()
            k = self._read_ep if out is self._read_out else self._bind_read(out)
            k(out, self._ps, self._pq, self._rs, self._noise_i, False, self._age, self._n_hist)
            self._noise_i += 1
            return
        if self._rigfault:
            raise RigFault(self.lockstep_fault())
        if self._stale:
            if self._fast:
                stale_kernel(out, self._rs, self.plant.q, self._t_origin)
            else:
                out[:] = self._frozen
                out[S_AGE] = (self.plant.t - self._t_origin) - self._frozen[S_T]
            return
        if self._fast:
            # WirePlant: one compiled call instead of a dozen numpy scalar accesses.
            if self._noise_i >= len(self._noise):
                self._refill()
            read_kernel(out, self.plant.s, self.plant.q, self._rs, self._noise_i, self._nan, self._age, self._n_hist)
            self._noise_i += 1
            return
        p = self.plant
        # delay line of true strain, one entry per read (= per tick)
        self._hist[self._hist_i] = p.eps
        self._hist_i = (self._hist_i + 1) % len(self._hist)
        eps_delayed = self._hist[self._hist_i]  # oldest entry = delay_ticks ago
        if self._noise_i >= _NOISE_BLOCK:
            self._refill()
        i = self._noise_i
        self._noise_i += 1
        out[S_T] = p.t - self._t_origin
        out[S_STRAIN] = math.nan if self._nan else eps_delayed + self._noise[i] + self._rs[R_SPIKE]
        V, I = supply_readback(p.V, p.I, self._rs)
        out[S_V] = V + self._noise_V[i]
        out[S_I] = I + self._noise_I[i]
        out[S_AGE] = self._age
        out[S_VALID] = 1.0
        self._frozen[:] = out
        p.truth(self._truth[:8])
        self._truth[TR_ZONE] = float(getattr(p, "zone", math.nan))
        self._truth[TR_E] = float(getattr(p, "energy_in", math.nan))
        self._truth[TR_F] = math.nan

    def write(self, u: float) -> None:
        self.u = 0.0 if self.safe else float(u)

    def advance(self, t: float, dt: float) -> None:
        if self._advance_ep is not None:
            # WirePlant: catch-up and step in one compiled call (the Python catch-up test and
            # plant.step's 13-argument dispatch cost more than the lumped step itself)
            self.steps += self._advance_ep(self.u, t, self._t_origin, self.period_s, self._rs, *self._advance_args)
            return
        # the command held (zero-order hold) until the plant reaches the next tick's time,
        # within half a plant step: a late tick is caught up, a plant step longer than the
        # period is taken only on the ticks where it falls due
        p = self.plant
        target = t + self.period_s - 0.5 * p.dt
        u = wire_drive(self.u, self._rs)
        while p.t - self._t_origin < target:
            p.step(u)
            self.steps += 1

    # -- the compiled tick's view (orca_ctrl.runtime.tick) ------------------------------
    def lockstep(self, binding: bool = False) -> tuple[np.ndarray, tuple, int] | None:
        """(io, kernel arrays, ticks available) for the compiled tick, or None where read and
        advance are not the compiled WirePlant ones (another plant, an overridden step, before
        ``warm``, an injected fault, read/write/advance wrapped or overridden).  ``io`` (IO_*) carries this rig's state into the kernel;
        hand it back with :meth:`lockstep_done`.  Ticks available: draws left in the noise
        block (a segment must not run past it).  ``binding``: only to bind the kernel (before
        ``start``): no noise is drawn, the state is not to be stepped."""
        if self._advance_ep is None or self._read_ep is None:
            return None
        cls = type(self)
        if any(name in vars(self) for name in ("read", "write", "advance")) or not (
            cls.read is SimRig.read and cls.write is SimRig.write and cls.advance is SimRig.advance
        ):
            return None  # a wrapped or overridden read/write/advance: the stage-by-stage tick runs it
        if not binding:
            if not self.started:
                return None
            if self._noise_i >= _NOISE_BLOCK:
                self._refill()
        io = self._io
        io[IO_U] = self.u
        io[IO_SAFE] = 1.0 if self.safe else 0.0
        io[IO_ORIGIN] = self._t_origin
        io[IO_NOISE_I] = self._noise_i
        io[IO_AGE] = self._age
        io[IO_N_HIST] = self._n_hist
        io[IO_STEPS] = 0.0
        io[IO_PERIOD] = self.period_s
        io[IO_NAN] = 1.0 if self._nan else 0.0
        io[IO_STALE] = 1.0 if self._stale else 0.0
        io[IO_RIGFAULT] = 1.0 if self._rigfault else 0.0
        return io, (self._rs, *self._advance_args), max(_NOISE_BLOCK - self._noise_i, 0)

    def lockstep_fault(self) -> str:
        return "sim rig: injected fault"

    def lockstep_done(self, ticks: int) -> None:
        """Take back the state the compiled tick advanced over ``ticks`` ticks."""
        io = self._io
        self.u = float(io[IO_U])
        self.safe = bool(io[IO_SAFE] != 0.0)
        self._noise_i = int(io[IO_NOISE_I])
        self.steps += int(io[IO_STEPS])
        self.reads += ticks

    def truth(self, out: np.ndarray) -> None:
        """The plant's true state at the instant of the last reading (pairs with the estimate)."""
        n = len(out)  # the state's eight, or every N_TRUTH slot
        if self._fast:
            out[:] = self._truth[:n]
        else:
            self.plant.truth(out[:8])
            out[8:] = self._truth[8:n]

    def truth_view(self) -> np.ndarray | None:
        """The rig's own truth buffer (updated by every read), for the loop's record without a copy."""
        return self._truth if self._fast else None


class PlantTruthRig:
    """A rig (the gripper's sim rig, or a HIL rig whose twin is a gripper plant) whose truth is
    its plant's at the instant of each reading, in every drivers.interface TR_* slot: the
    state, the zone, the supply's energy (leads included) and the true force.  Everything
    else is the wrapped rig's."""

    def __init__(self, rig, plant):
        self._rig = rig
        self._plant = plant
        self._truth = np.full(N_TRUTH, np.nan)

    def __getattr__(self, name):
        return getattr(self._rig, name)

    def read(self, out: np.ndarray) -> None:
        self._rig.read(out)
        p, tr = self._plant, self._truth
        p.truth(tr[:8])
        tr[TR_ZONE] = float(p.s[_P_ZONE])
        tr[TR_E] = float(p.energy_supply)
        tr[TR_F] = float(p.F)

    def truth(self, out: np.ndarray) -> None:
        out[:] = self._truth[: len(out)]

    def truth_view(self) -> np.ndarray:
        """The truth buffer (updated by every read), for the loop's record without a copy."""
        return self._truth


def make_sim_rig(cfg, plant_factory=None) -> SimRig:
    """Build the sim rig from an OrcaConfig; ``plant_factory(cfg)`` overrides the plant (tests)."""
    model = None
    if plant_factory is not None:
        plant = plant_factory(cfg)
    else:
        plant = make_plant(cfg)
        model = choose_model(cfg)
    p = cfg.plant
    rig = SimRig(
        plant,
        noise_strain_std=p.noise_strain_std,
        delay_ticks=p.delay_ticks,
        seed=p.seed,
        period_s=1.0 / cfg.loop.rate_hz,
        T0=p.T0_C,
        noise_V_std=p.noise_V_std,
        noise_I_std=p.noise_I_std,
        current_limit_A=0.95 * cfg.safety.max_current_A,
        compliance_V=0.9 * cfg.safety.max_voltage_V,
    )
    if model is not None:
        rig.model_choice, rig.model_reason = model
    return rig


from sim_plant.physics.jit import compiled_entry, inline_kernel, kernel
from sim_plant.physics.layout import S_EPS as _P_EPS
from sim_plant.physics.layout import S_XI_S as _P_XI_S
from sim_plant.physics.layout import S_XI_T as _P_XI_T
from sim_plant.physics.layout import S_ZONE as _P_ZONE
from sim_plant.physics.plant_kernels import Q_E_EL as _Q_E_EL
from sim_plant.physics.plant_kernels import Q_H as _Q_H
from sim_plant.physics.plant_kernels import Q_I as _Q_I
from sim_plant.physics.plant_kernels import Q_R_EL as _Q_R_EL
from sim_plant.physics.plant_kernels import Q_SIGMA as _Q_SIGMA
from sim_plant.physics.plant_kernels import Q_T as _Q_T
from sim_plant.physics.plant_kernels import Q_T1 as _Q_T1
from sim_plant.physics.plant_kernels import Q_T2 as _Q_T2
from sim_plant.physics.plant_kernels import Q_V as _Q_V
from sim_plant.physics.plant_kernels import plant_step as _plant_step


@njit(cache=True)
def read_kernel(out, s, q, rs, noise_i, nan_flag, age, n_hist):  # pragma: no cover
    """Fill a sample from the plant's state arrays (delayed true strain + noise, V and I +
    readback noise) and the plant's truth at the same instant (drivers.interface TR_*
    slots).  ``rs``: the R_* layout."""
    kst = rs[R_IDX : R_ORIGIN + 1]
    frozen = rs[R_FROZEN:R_TRUTH]
    truth = rs[R_TRUTH:R_HIST]
    hist = rs[R_HIST : R_HIST + n_hist]
    n0 = R_HIST + n_hist
    noise = rs[n0 : n0 + _NOISE_BLOCK]
    noise_V = rs[n0 + _NOISE_BLOCK : n0 + 2 * _NOISE_BLOCK]
    noise_I = rs[n0 + 2 * _NOISE_BLOCK : n0 + 3 * _NOISE_BLOCK]
    truth[0] = q[_Q_T1]
    truth[1] = q[_Q_T2]
    truth[2] = s[_P_XI_S]
    truth[3] = s[_P_XI_T]
    truth[4] = s[_P_EPS]
    truth[5] = q[_Q_R_EL]
    truth[6] = q[_Q_SIGMA]
    truth[7] = q[_Q_H]
    truth[TR_ZONE] = s[_P_ZONE]
    truth[TR_E] = q[_Q_E_EL]
    truth[TR_F] = np.nan
    i = int(kst[0])
    hist[i] = s[_P_EPS]
    i = (i + 1) % hist.shape[0]
    kst[0] = i
    out[S_T] = q[_Q_T] - kst[1]
    out[S_STRAIN] = np.nan if nan_flag else hist[i] + noise[noise_i] + rs[R_SPIKE]
    V, I = supply_readback(q[_Q_V], q[_Q_I], rs)
    out[S_V] = V + noise_V[noise_i]
    out[S_I] = I + noise_I[noise_i]
    out[S_AGE] = age
    out[S_VALID] = 1.0
    for k in range(out.shape[0]):
        frozen[k] = out[k]


@kernel
def stale_kernel(out, rs, q, origin):  # pragma: no cover
    """The stale hook: the last sample again, aged to the plant's time (the delay line, the
    noise and the truth stand still)."""
    frozen = rs[R_FROZEN:R_TRUTH]
    for k in range(out.shape[0]):
        out[k] = frozen[k]
    out[S_AGE] = (q[_Q_T] - origin) - frozen[S_T]


@inline_kernel
def supply_readback(V, I, rs):  # pragma: no cover
    """(V, I) the supply reads back: the plant's, or with an open wire no current at the set
    voltage (voltage drive) or the compliance voltage (current drive, while it asks for
    current); with a short the current limit (voltage drive) or the set current through
    R_SHORT_OHM."""
    load = rs[R_LOAD]
    if load == LOAD_OK:
        return V, I
    u = rs[R_U_SET]
    current_drive = rs[R_DRIVE_I] != 0.0
    if load == LOAD_OPEN:
        if current_drive:
            return (rs[R_V_COMPLIANCE] if u > 0.0 else 0.0), 0.0
        return u, 0.0
    I_s = u if current_drive else min(u / R_SHORT_OHM, rs[R_I_LIMIT])
    return I_s * R_SHORT_OHM, I_s


@inline_kernel
def wire_drive(u, rs):  # pragma: no cover
    """The supply's set point ``u`` held for the readback; what the wire carries: nothing
    while it is open or shorted."""
    rs[R_U_SET] = u
    return u if rs[R_LOAD] == LOAD_OK else 0.0


@kernel
def advance_kernel(
    u, t, origin, period, rs, drive, dt, model, T, s, q, n_wire, faces, halves, vol, work, p
):  # pragma: no cover
    """SimRig.advance for a WirePlant: ``u`` held (zero-order hold) until the plant reaches the
    next tick's time ``t + period`` within half a plant step ``dt``; returns the steps taken.
    ``rs``: the read state (the wire's fault hooks: :func:`wire_drive`)."""
    u = wire_drive(u, rs)
    n = 0
    target = t + period - 0.5 * dt
    while q[_Q_T] - origin < target:
        _plant_step(u, drive, dt, model, T, s, q, n_wire, faces, halves, vol, work, p)
        n += 1
    return n


def choose_model(cfg) -> tuple[str, str]:
    """The plant's thermal model and why: the one rule of ``sim_plant.scenes.model_choice``
    (lumped while the sheath is thin and its Biot number small) applied to the true actuator."""
    from sim_plant.actuator import Actuator
    from sim_plant.scenes.model_choice import choose_model as rule

    choice = rule(Actuator(**actuator_kwargs(cfg, for_plant=True)), cfg.plant.model)
    return choice.model, choice.reason


def plant_dt(cfg) -> float:
    """s, the plant's step: ``plant.dt_s``, or unset 5 ms or the loop period if that is shorter."""
    dt = cfg.plant.dt_s
    return float(dt) if dt is not None else min(0.005, 1.0 / cfg.loop.rate_hz)


def make_plant(cfg):
    """WirePlant from the configuration (the true actuator: mismatch factors applied)."""
    from sim_plant.actuator import Actuator
    from sim_plant.plant import WirePlant

    actuator = Actuator(**actuator_kwargs(cfg, for_plant=True))
    model, _why = choose_model(cfg)
    return WirePlant(
        actuator,
        model=model,
        dt=plant_dt(cfg),
        drive=cfg.controller.drive,
        n_wire=cfg.plant.n_wire,
        n_sheath=cfg.plant.n_sheath,
    )


def nominal_resistance(cfg) -> float:
    """Ohm at the supply, for current drive's V -> A conversion of the controllers' volt laws:
    the filter's wire (no mismatch) austenitic and unstrained, plus the leads.  The wire's
    resistance moves with strain and phase (rho 1.0 vs 0.8 µOhm m, L0 (1 + eps)) by about a
    tenth around it."""
    from sim_plant.actuator import Actuator
    from sim_plant.physics.layout import P_R_LEADS
    from sim_plant.physics.sma import resistance

    p = Actuator(**actuator_kwargs(cfg, for_plant=False)).to_params()
    return float(resistance(0.0, 0.0, p) + p[P_R_LEADS])


def actuator_kwargs(cfg, for_plant: bool = True) -> dict:
    """Actuator fields from ``cfg.actuator``; with ``for_plant`` the mismatch factors are applied.

    Layering: sim_plant may not import orca_ctrl, so this works on the plain
    attributes of the config object it is handed.
    """
    a = cfg.actuator
    m = cfg.plant.mismatch
    fh, fs, fr = (m.h_factor, m.sigma_factor, m.R_c_factor) if for_plant else (1.0, 1.0, 1.0)
    out = {
        "length_mm": a.length_mm,
        "diameter_mm": a.diameter_mm,
        "thickness_mm": a.thickness_mm,
        "R_c": a.R_c * fr,
        "h": a.h * fh,
        "T_amb": a.T_amb,
        "sigma": a.sigma_MPa * fs,
        "matrix": a.matrix,
        "R_leads": a.R_leads,
    }
    if a.k_matrix is not None:
        out["k_matrix"] = a.k_matrix
    return out
