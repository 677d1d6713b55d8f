"""What the touched surface does to a BioTac: texture for Pac, heat uptake for Tac/Tdc.

Keys are the object and fixture names of ``fingers_marl.spec.objects`` (ball: tennis ball
felt, box: cardboard, can: steel tuna can, cup: polypropylene, table / wall / support_plate:
wood). Thermal effusivity e = sqrt(k rho c) (W s^0.5 m^-2 K^-1) sets how much of the skin's heat
a contact draws (the contact temperature of two semi-infinite bodies is the effusivity-weighted
mean): typical handbook properties (Incropera & DeWitt, Fundamentals of Heat and Mass Transfer,
appendix A tables), rounded. Texture and stick-slip gains are assumptions relative to a mid-rough
surface (gain 1): vibration amplitude scales with roughness; smooth stiff surfaces (metal,
plastic) stick-slip more against silicone skin. Tune them against recordings when available.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from fingers_marl.errors import FingersMarlError, check_choice


@dataclass(frozen=True)
class Material:
    """Surface properties a BioTac feels."""

    name: str
    texture_gain: float  # multiplies the sliding Pac vibration amplitude (1 = mid-rough)
    stick_slip_gain: float  # multiplies the stick-slip burst rate at low sliding speed
    thermal_effusivity: float  # W s^0.5 m^-2 K^-1
    source: str


#: The BioTac skin is silicone elastomer: k ~0.2 W/m K, rho ~1100 kg/m3, c ~1300 J/kg K
#: (typical silicone rubber) -> e ~ 540.
SKIN_THERMAL_EFFUSIVITY = 540.0

_HANDBOOK = "effusivity from typical k, rho, c (Incropera & DeWitt, appendix A), rounded"

MATERIALS: dict[str, Material] = {
    "ball": Material("ball", texture_gain=1.6, stick_slip_gain=0.3, thermal_effusivity=120.0,
                     source="tennis-ball felt (wool/nylon fibre mat, mostly air: k~0.04, rho~300, "
                     "c~1300); rough, fibrous, little stick-slip: assumptions; " + _HANDBOOK),
    "box": Material("box", texture_gain=1.2, stick_slip_gain=0.5, thermal_effusivity=250.0,
                    source="cardboard (k~0.065, rho~700, c~1400); " + _HANDBOOK),
    "can": Material("can", texture_gain=0.7, stick_slip_gain=1.5, thermal_effusivity=13000.0,
                    source="tin-plated steel (k~50, rho~7800, c~460); smooth, stiff: assumptions; "
                    + _HANDBOOK),
    "cup": Material("cup", texture_gain=0.5, stick_slip_gain=1.2, thermal_effusivity=600.0,
                    source="polypropylene (k~0.2, rho~900, c~1900); smooth: assumptions; " + _HANDBOOK),
    "wood": Material("wood", texture_gain=1.0, stick_slip_gain=0.8, thermal_effusivity=350.0,
                     source="planed softwood (k~0.12, rho~500, c~1600), the reference texture; "
                     + _HANDBOOK),
}
# fixtures are wood (fingers_marl.spec.objects.FIXTURES)
_wood = MATERIALS["wood"]
for _fixture in ("table", "wall", "support_plate"):
    MATERIALS[_fixture] = Material(_fixture, _wood.texture_gain, _wood.stick_slip_gain,
                                   _wood.thermal_effusivity, "wood fixture; " + _wood.source)


def get_material(name: str) -> Material:
    """The material called ``name`` (one of MATERIALS)."""
    check_choice("material", name, MATERIALS)
    return MATERIALS[name]


def resolve_materials(material: str | Material | Sequence[str | Material], n_sensors: int) -> list[Material]:
    """One Material per sensor from a name, a Material, or a sequence of either (one per sensor)."""
    if isinstance(material, str | Material):
        material = [material] * n_sensors
    material = list(material)
    if len(material) != n_sensors:
        raise FingersMarlError(
            f"material has {len(material)} entries; give one name or exactly n_sensors={n_sensors}")
    return [m if isinstance(m, Material) else get_material(m) for m in material]
