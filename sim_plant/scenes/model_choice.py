"""Pick the thermal model a scene needs, and say why.

The lumped two-node model is valid while the sheath is thin and its Biot number
h t_M / k_m is small (physics.md §4); the source uses it for t_M = 1 mm only.
Everything else takes the radial finite-volume model.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..actuator import Actuator

LUMPED_MAX_THICKNESS_MM = 1.0
LUMPED_MAX_BIOT = 0.1


@dataclass(frozen=True)
class ModelChoice:
    model: str  # "lumped" | "radial"
    reason: str
    biot: float


def choose_model(actuator: Actuator, requested: str = "auto", needs_radial: bool = False) -> ModelChoice:
    """``requested`` is "auto", "lumped" or "radial"; forced choices are honoured
    but the reason says when they are outside the lumped model's validity."""
    if requested not in ("auto", "lumped", "radial"):
        raise ValueError(f"model: must be one of auto, lumped, radial (got {requested!r})")
    bi = actuator.biot()
    t = actuator.thickness_mm
    valid = t <= LUMPED_MAX_THICKNESS_MM + 1e-9 and bi <= LUMPED_MAX_BIOT
    why_valid = f"t_M = {t:g} mm <= {LUMPED_MAX_THICKNESS_MM:g} mm and Biot h t_M/k_m = {bi:.3f} <= {LUMPED_MAX_BIOT:g}"
    why_invalid = (
        f"t_M = {t:g} mm, Biot = {bi:.3f}: lumped needs t_M <= {LUMPED_MAX_THICKNESS_MM:g} mm "
        f"and Biot <= {LUMPED_MAX_BIOT:g}"
    )
    if requested == "lumped":
        return ModelChoice(
            "lumped", "forced by --model lumped" + ("" if valid else f" (outside validity: {why_invalid})"), bi
        )
    if requested == "radial":
        return ModelChoice("radial", "forced by --model radial", bi)
    if needs_radial:
        return ModelChoice("radial", "the scene needs the radial temperature field", bi)
    if valid:
        return ModelChoice("lumped", f"auto: lumped is valid ({why_valid})", bi)
    return ModelChoice("radial", f"auto: radial ({why_invalid})", bi)
