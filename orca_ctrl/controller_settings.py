"""The controller's one schema: the ``[controller]`` section of the configuration and the
settings the compiled controllers are built from (``orca_ctrl.controllers.ControllerSettings``
is this class).

Every default is stated here once.  Two fields are the service's to set, not the file's
(:data:`WIRED`): the output limit in the output's unit and the volts per unit of the output
(the nominal resistance in current drive, which needs the actuator).  Left unset (a
controller built without a configuration) the limit follows ``drive`` and the output is
in volts.

Pydantic only (no kernels), so the configuration stays light to import.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import ConfigDict, Field, field_validator, model_validator

from orca_ctrl.validation import Section

# field -> where the service takes it from; the file may not set these
WIRED = {
    "u_sat": "controller.V_sat or controller.I_max, by controller.drive",
    "volts_per_unit": "controller.drive and the actuator's nominal resistance",
}


class ControllerSettings(Section):
    """Controller settings (units in the descriptions; every range enforced)."""

    model_config = ConfigDict(frozen=True)

    kind: Literal["spi", "vpi", "pi", "force"] = Field(
        "spi",
        description="spi: standard PI, vpi: variable PI, pi: plain PI (passthrough); force: the gripper "
        "scene's proportional force controller (not a configuration choice)",
    )
    drive: Literal["voltage", "current"] = Field("voltage", description="unit of the command")
    K_P: float = Field(
        -2000.0, ge=-1e6, le=0.0, description="proportional gain, V per unit strain (negative: heat to shorten)"
    )
    K_I: float = Field(-40.0, ge=-1e6, le=0.0, description="integral gain, V/s per unit strain")
    V_sat: float = Field(2.0, gt=0.0, le=60.0, description="output saturation (voltage drive), V")
    I_max: float = Field(
        7.0,
        gt=0.0,
        le=20.0,
        description="output saturation (current drive), A (7 A: about "
        "what V_sat = 2 V drives through the wire and leads)",
    )
    u_min: float = Field(
        0.0,
        ge=0.0,
        le=60.0,
        description="lowest output while armed (0: heating only; above 0 keeps "
        "a probe current for self-sensing), V (or A in current drive)",
    )
    I_clamp: float = Field(
        0.6,
        ge=0.0,
        le=60.0,
        description="integral term clamp [0, I_clamp], V (in current drive "
        "converted to A by the nominal resistance, as the gains are)",
    )
    feedback: Literal["estimate", "measurement"] = Field(
        "estimate", description="strain fed back: the filter's estimate, or the measured reading when finite"
    )
    K_TC: float = Field(0.5, gt=0.0, le=100.0, description="A_H law constant, V·°C")
    T_AH: float = Field(2.0, ge=0.0, le=50.0, description="A_H margin above M_s*, °C")
    K_H: float = Field(0.0, ge=-0.1, le=0.1, description="A_H set threshold on e, plain fraction (strain)")
    xi_A100: float = Field(1e-6, gt=0.0, le=0.5, description="A_100 set threshold on xi, plain fraction")
    sigma_floor: float = Field(1.0, gt=0.0, le=100.0, description="floor of sigma in A_100's gain, MPa")
    MH_T_ref: float = Field(90.0, ge=0.0, le=300.0, description="M_H gain -200 (T_ref - T2): T_ref, °C")
    K_p_force: float = Field(60.0, ge=0.0, le=1e4, description="force controller gain, output units per N")
    u0_force: float = Field(0.0, ge=0.0, le=60.0, description="force controller bias, output units")
    force_every: int = Field(
        20, ge=1, le=100000, description="force controller update period, ticks (20 = 10 Hz at 200 Hz)"
    )
    integral_in_KI0_zones: Literal["cleared", "frozen"] = Field(
        "cleared",
        description="variable PI zones with K_I = 0 (A_H, A_100): integral term 0 (control.md's "
        "I = K_I * integral of e, read literally) or kept at its value",
    )
    gains: dict[str, tuple[float, float]] | None = Field(
        None,
        description="variable PI (K_P, K_I) per zone name; A_100's K_P is the numerator of "
        "K_P/sigma and M_H's the factor of (T_ref - T2); unset: control.md §3 (controllers.VPI_GAINS)",
    )
    u_sat: float | None = Field(
        None,
        gt=0.0,
        le=60.0,
        description="output saturation in the output's unit, V or A; set by the service; unset: "
        "V_sat in voltage drive, I_max in current drive",
    )
    volts_per_unit: float | None = Field(
        None,
        gt=0.0,
        le=1e3,
        description="V per unit of the output: in current drive the nominal resistance at the "
        "supply, Ohm, which the V-denominated gains (K_P, K_I, the variable PI table, K_TC) and "
        "the integral clamp are divided by (control.md writes the laws in volts); set by the "
        "service; unset: 1 (the output in volts)",
    )

    @field_validator("gains", mode="before")
    @classmethod
    def _pairs(cls, v):
        # a TOML or JSON array arrives as a list; the items stay strictly numbers
        if isinstance(v, dict):
            return {k: tuple(g) if isinstance(g, list) else g for k, g in v.items()}
        return v

    @property
    def limit(self) -> float:
        """The output saturation in the output's unit (u_sat, else V_sat or I_max by drive)."""
        if self.u_sat is not None:
            return self.u_sat
        return self.V_sat if self.drive == "voltage" else self.I_max

    @property
    def per_volt(self) -> float:
        """Output units per volt, for the V-denominated settings."""
        return 1.0 if self.volts_per_unit is None else 1.0 / self.volts_per_unit

    @model_validator(mode="after")
    def _check(self):
        if self.u_min >= self.limit:
            which = "u_sat" if self.u_sat is not None else ("V_sat" if self.drive == "voltage" else "I_max")
            raise ValueError(
                f"u_min ({self.u_min}) must be below the output limit {which} ({self.limit}); "
                f"allowed range [0, {self.limit})"
            )
        if self.gains is not None:
            from orca_ctrl.interfaces import CONTROLLER_ZONE_NAMES  # only with gains (it imports numpy)

            for name in self.gains:
                if name not in CONTROLLER_ZONE_NAMES:
                    raise ValueError(f"gains: unknown zone {name!r}; allowed one of {CONTROLLER_ZONE_NAMES}")
        return self


def volts_per_unit(cfg: Any) -> float:
    """V per unit of the output for an ``OrcaConfig``: 1 in voltage drive, the nominal
    resistance at the supply in current drive (the plant model's, imported only then)."""
    if cfg.controller.drive == "voltage":
        return 1.0
    from sim_plant.rig import nominal_resistance

    return nominal_resistance(cfg)
