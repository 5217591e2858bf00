"""Design grids: the thesis grid of scenes.md and validated TOML grid files.

A grid is the Cartesian product of parameter axes of one scene.  Axis names are
the CLI option names (``k_matrix``, ``rc``, ``h``, ``hold_s``, ``thickness_mm``,
``t0`` ...).  Ranges come from the objects that consume the values (the
``Actuator`` fields, the scene functions), so a grid file is rejected with the
field and the allowed range before any run starts; nothing is clamped.

Grid file (TOML)::

    scene = "wire-cycle"          # or "wire-cycles", "wire-pulse"
    [grid]
    k_matrix = [0.2, 0.6, 1.0]    # W/(m K); a scalar is a one-value axis
    rc = [1e-3, 4e-3]             # K m^2/W
    thickness_mm = 4

Axes left out take the reference actuator's value (scenes.md).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from pathlib import Path
from typing import Any, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ..actuator import Actuator


def _actuator_range(field: str) -> tuple[float, float]:
    """(lo, hi) of an Actuator field, read from its pydantic constraints so the two never drift."""
    lo, hi = -math.inf, math.inf
    for m in Actuator.model_fields[field].metadata:
        lo = getattr(m, "ge", getattr(m, "gt", lo))
        hi = getattr(m, "le", getattr(m, "lt", hi))
    return float(lo), float(hi)


class Axis:
    """One parameter axis: name (CLI option), unit, allowed range, and the Actuator field it sets."""

    def __init__(
        self, name: str, unit: str, lo: float, hi: float, actuator_field: str | None = None, lo_open: bool = False
    ):
        self.name, self.unit, self.lo, self.hi = name, unit, lo, hi
        self.actuator_field = actuator_field
        self.lo_open = lo_open

    @classmethod
    def of_actuator(cls, name: str, field: str, unit: str) -> Axis:
        lo, hi = _actuator_range(field)
        return cls(name, unit, lo, hi, field)

    def range_text(self) -> str:
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}] {self.unit}"

    def check(self, v: float) -> None:
        ok = (v > self.lo if self.lo_open else v >= self.lo) and v <= self.hi and math.isfinite(v)
        if not ok:
            raise ValueError(f"{v!r} is outside the allowed range {self.range_text()}")


_K = Axis.of_actuator("k_matrix", "k_matrix", "W/(m K)")
_RC = Axis.of_actuator("rc", "R_c", "K m^2/W")
_H = Axis.of_actuator("h", "h", "W/(m^2 K)")
_TM = Axis.of_actuator("thickness_mm", "thickness_mm", "mm")
_SIGMA = Axis.of_actuator("sigma", "sigma", "MPa")
# The ranges wire_cycle / wire_pulse check themselves.
_HOLD = Axis("hold_s", "s", 0.0, 600.0)
_T0 = Axis("t0", "degC", -20.0, 80.0)
_V = Axis("voltage", "V", 0.0, 60.0, lo_open=True)


class _PeriodAxis(Axis):
    """0 (back to back: each cycle starts when the last deactivation ends) or a fixed period."""

    def range_text(self) -> str:
        return f"0 (back to back) or [{self.lo:g}, {self.hi:g}] {self.unit}"

    def check(self, v: float) -> None:
        if not (v == 0.0 or (self.lo <= v <= self.hi and math.isfinite(v))):
            raise ValueError(f"{v!r} is outside the allowed range {self.range_text()}")


_PERIOD = _PeriodAxis("period", "s", 0.1, 3600.0)


def _as_list(v: Any) -> Any:
    return [v] if isinstance(v, (int, float)) and not isinstance(v, bool) else v


class _GridBase(BaseModel):
    """Shared validation: every axis a non-empty list of distinct numbers inside its range."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    scene: ClassVar[str]
    axes: ClassVar[dict[str, Axis]]
    metrics: ClassVar[tuple[str, ...]]
    bool_metrics: ClassVar[tuple[str, ...]] = ()  # metrics stored as booleans (the rest float64)

    @field_validator("*", mode="before")
    @classmethod
    def _scalar_is_axis(cls, v: Any) -> Any:
        return _as_list(v)

    @field_validator("*", mode="after")
    @classmethod
    def _in_range(cls, v: list[float], info) -> list[float]:
        ax = cls.axes[info.field_name]
        if not v:
            raise ValueError(f"needs at least one value in {ax.range_text()}")
        for x in v:
            ax.check(x)
        if len(set(v)) != len(v):
            raise ValueError(f"values must be distinct (got {v})")
        return v

    def axis_names(self) -> list[str]:
        return list(type(self).model_fields)

    def __len__(self) -> int:
        return math.prod(len(getattr(self, n)) for n in self.axis_names())

    def points(self) -> list[dict[str, float]]:
        """Every parameter combination, in axis order (last axis fastest)."""
        names = self.axis_names()
        return [
            dict(zip(names, (float(x) for x in combo)))
            for combo in itertools.product(*(getattr(self, n) for n in names))
        ]


class WireCycleGrid(_GridBase):
    """wire-cycle (scenes.md): defaults are the reference actuator at T_0 = 25 degC, no hold."""

    scene: ClassVar[str] = "wire-cycle"
    axes: ClassVar[dict[str, Axis]] = {a.name: a for a in (_K, _RC, _H, _HOLD, _TM, _T0, _SIGMA)}
    metrics: ClassVar[tuple[str, ...]] = (
        "activation_energy_J",
        "activation_time_s",
        "T2_after_activation_C",
        "holding_energy_J",
        "T2_after_holding_C",
        "deactivation_time_s",
        "T2_after_deactivation_C",
        "reset_time_s",
    )

    k_matrix: list[float] = Field([0.28], description="W/(m K), matrix conductivity k_m")
    rc: list[float] = Field([1.5e-3], description="K m^2/W, contact resistance R_c")
    h: list[float] = Field([15.0], description="W/(m^2 K), convection")
    hold_s: list[float] = Field([0.0], description="s, holding time t_H")
    thickness_mm: list[float] = Field([1.0], description="mm, sheath thickness t_M")
    t0: list[float] = Field([25.0], description="degC, uniform start temperature T_0")
    sigma: list[float] = Field([200.0], description="MPa, wire stress")


class WireCyclesGrid(_GridBase):
    """wire-cycles: the wire-cycle routine repeated until the periodic steady state, from T_amb.
    No T_0 axis: the steady state does not depend on where the cycling started."""

    scene: ClassVar[str] = "wire-cycles"
    axes: ClassVar[dict[str, Axis]] = {a.name: a for a in (_K, _RC, _H, _HOLD, _TM, _SIGMA, _PERIOD)}
    metrics: ClassVar[tuple[str, ...]] = (
        "energy_per_cycle_J",
        "activation_energy_J",
        "holding_energy_J",
        "activation_time_s",
        "deactivation_time_s",
        "T2_max_C",
        "T2_after_activation_C",
        "T2_start_C",
        "period_s",
        "min_period_s",
        "max_cycle_rate_per_min",
        "cycles_to_steady",
        "sustainable",
        "converged",
        "first_energy_per_cycle_J",
        "first_deactivation_time_s",
        "first_T2_max_C",
    )
    bool_metrics: ClassVar[tuple[str, ...]] = ("sustainable", "converged")

    k_matrix: list[float] = Field([0.28], description="W/(m K), matrix conductivity k_m")
    rc: list[float] = Field([1.5e-3], description="K m^2/W, contact resistance R_c")
    h: list[float] = Field([15.0], description="W/(m^2 K), convection")
    hold_s: list[float] = Field([6.0], description="s, holding time t_H")
    thickness_mm: list[float] = Field([4.0], description="mm, sheath thickness t_M")
    sigma: list[float] = Field([200.0], description="MPa, wire stress")
    period: list[float] = Field([0.0], description="s, cycle period; 0 = back to back")


class WirePulseGrid(_GridBase):
    """wire-pulse (scenes.md): open-loop pulse at T_0 = T_amb = 25 degC."""

    scene: ClassVar[str] = "wire-pulse"
    axes: ClassVar[dict[str, Axis]] = {a.name: a for a in (_V, _K, _RC, _H, _TM, _SIGMA)}
    metrics: ClassVar[tuple[str, ...]] = ("actuation_time_s", "max_heating_rate_C_per_s", "energy_J", "cooling_time_s")

    voltage: list[float] = Field([2.0], description="V, pulse voltage")
    k_matrix: list[float] = Field([0.28], description="W/(m K)")
    rc: list[float] = Field([1.5e-3], description="K m^2/W")
    h: list[float] = Field([15.0], description="W/(m^2 K)")
    thickness_mm: list[float] = Field([1.0], description="mm")
    sigma: list[float] = Field([200.0], description="MPa")


SCENE_GRIDS: dict[str, type[_GridBase]] = {
    "wire-cycle": WireCycleGrid,
    "wire-cycles": WireCyclesGrid,
    "wire-pulse": WirePulseGrid,
}
Grid = WireCycleGrid | WireCyclesGrid | WirePulseGrid

# scenes.md design grid: 7 x 16 x 3 x 3 x 3 x 2 = 6048 runs.
THESIS_K = [round(0.2 * i, 10) for i in range(1, 8)]
THESIS_RC = [m * 10.0**e for e in (-5, -4, -3, -2) for m in (1, 2, 4, 7)]
THESIS_RC = [float(f"{x:.3g}") for x in THESIS_RC]  # 7e-05, not 7.000000000000001e-05
REALISTIC_RC = (1e-3, 4e-3)  # scenes.md: the realistic contact band


def thesis_grid() -> WireCycleGrid:
    return WireCycleGrid(
        k_matrix=THESIS_K,
        rc=THESIS_RC,
        h=[5.0, 15.0, 35.0],
        hold_s=[0.0, 6.0, 10.0],
        thickness_mm=[2.0, 4.0, 15.0],
        t0=[25.0, 56.0],
    )


def cycles_grid() -> WireCyclesGrid:
    """The designs of the thesis grid (k_m, R_c, t_M) cycled back to back in still (h = 5) and
    moving (h = 15 W/(m^2 K)) air, with no hold and with the 6 s hold: 1344 runs, the points
    of the energy / cycle-rate front."""
    return WireCyclesGrid(
        k_matrix=THESIS_K, rc=THESIS_RC, h=[5.0, 15.0], hold_s=[0.0, 6.0], thickness_mm=[2.0, 4.0, 15.0], period=[0.0]
    )


BUILTIN_GRIDS = {"thesis": thesis_grid, "cycles": cycles_grid}


class GridFile(BaseModel):
    """The TOML file: ``scene`` and a ``[grid]`` table of axes."""

    model_config = ConfigDict(extra="forbid")
    scene: Literal["wire-cycle", "wire-cycles", "wire-pulse"] = "wire-cycle"
    grid: dict[str, Any] = Field(default_factory=dict)


class GridError(ValueError):
    """A grid file that does not parse or validate; the message names the field and its range."""


def load_grid(path: str | Path) -> _GridBase:
    """Parse and validate a TOML grid file (GridError with 'field: message' on failure)."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise GridError(f"grid: file not found: {p}") from None
    except tomllib.TOMLDecodeError as e:
        raise GridError(f"grid: {p} is not valid TOML ({e})") from None
    try:
        gf = GridFile.model_validate(raw)
    except ValidationError as e:
        raise GridError(_messages(e, None)) from None
    try:
        return SCENE_GRIDS[gf.scene].model_validate(gf.grid)
    except ValidationError as e:
        raise GridError(_messages(e, gf.scene)) from None


def _messages(err: ValidationError, scene: str | None) -> str:
    out = []
    for e in err.errors():
        loc = [str(x) for x in e.get("loc", ())]
        if loc and loc[-1].isdigit():  # an item of an axis: report the axis
            loc = loc[:-1]
        msg = e.get("msg", "").removeprefix("Value error, ")
        if scene is not None:
            loc = ["grid", *loc]
            ax = SCENE_GRIDS[scene].axes.get(loc[1]) if len(loc) > 1 else None
            if e.get("type") == "extra_forbidden":
                msg = (
                    "unknown key for "
                    + scene
                    + " (allowed: "
                    + ", ".join(f"{n} in {r}" for n, r in allowed_keys(scene).items())
                    + ")"
                )
            elif ax is not None and "allowed range" not in msg:
                msg = f"{msg} (allowed range {ax.range_text()})"
        elif e.get("type") == "extra_forbidden":
            msg = "unknown key (allowed: scene, grid)"
        out.append(f"{'.'.join(loc) or '<root>'}: {msg}")
    return "; ".join(out)


def allowed_keys(scene: str) -> dict[str, str]:
    """Axis name -> allowed range text, for error messages and docs."""
    return {n: a.range_text() for n, a in SCENE_GRIDS[scene].axes.items()}


def run_id(scene: str, params: dict[str, float], settings: dict[str, Any]) -> str:
    """Stable id of one run: a hash of the scene, its parameters and the settings that change results."""
    key = json.dumps(
        {
            "scene": scene,
            "params": {k: float(v) for k, v in sorted(params.items())},
            "settings": {k: settings[k] for k in sorted(settings)},
        },
        sort_keys=True,
    )
    return hashlib.sha1(key.encode()).hexdigest()[:16]
