"""Material data of physics.md §6 as tables (data, not code)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MatrixMaterial:
    """A silicone matrix: k W/(m K), c J/(kg K), density kg/m^3."""

    name: str
    k: float
    c: float
    density: float
    note: str = ""


# Ecoflex 00-30 with graphene nanoplatelets (AO-2), measured.
GNP_TABLE = {
    0: MatrixMaterial("gnp0", 0.256, 1231.0, 1028.0, "measured, plain"),
    2: MatrixMaterial("gnp2", 0.315, 1181.0, 1034.0, "measured, 2 wt% GNP"),
    3: MatrixMaterial("gnp3", 0.369, 1171.0, 1043.0, "measured, 3 wt% GNP"),
    5: MatrixMaterial("gnp5", 0.399, 1158.0, 1046.0, "measured, 5 wt% GNP"),
    10: MatrixMaterial("gnp10", 0.653, 1093.0, 1063.0, "measured, 10 wt% GNP"),
}

# Young's modulus (MPa) and stress at 100 % strain (MPa) where measured.
GNP_MECHANICS = {0: (0.115, 0.063), 2: (0.157, 0.094), 3: (0.160, 0.101), 5: (0.168, 0.125)}


@dataclass(frozen=True)
class MatrixMechanics:
    """A silicone matrix's measured tensile figures: Young's modulus E and the nominal
    stress at 100 % strain, both MPa."""

    name: str
    E: float
    sigma_100: float


MECHANICS = {f"gnp{wt}": MatrixMechanics(f"gnp{wt}", E, s100) for wt, (E, s100) in GNP_MECHANICS.items()}

MATRICES = {
    # the source's models use a rounded measurement for plain silicone ...
    "plain": MatrixMaterial("plain", 0.28, 1220.0, 1028.0, "source model value, plain Ecoflex 00-30"),
    # ... and k = 0.65 for the "modified matrix" (heat capacity of plain silicone)
    "modified": MatrixMaterial("modified", 0.65, 1220.0, 1028.0, "source model value, modified matrix"),
    **{m.name: m for m in GNP_TABLE.values()},
}
