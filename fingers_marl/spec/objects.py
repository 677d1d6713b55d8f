"""The four objects of the paper and the fixtures around them, as tables.

Ball and box are the training objects; the tuna can (the heaviest) and the plastic cup (the most
deformable) are only for testing (paper, Tactile Training Data). The paper gives no sizes or masses,
so each row states where its numbers come from; friction values are the object's own PyBullet
lateral friction, which PyBullet multiplies with the fingertip's (docs/sources.md section 5).

The cup's deformability is a compliant contact: a rigid thin-walled cylinder whose contacts have
``contactStiffness`` 300 N/m, damping 5 N s/m, which indents by F/k exactly (docs/sources.md section 5);
the indentation is ``normal force / contact_stiffness_n_per_m``.
"""

from __future__ import annotations

from dataclasses import dataclass

from fingers_marl.errors import FingersMarlError, check_choice


@dataclass(frozen=True)
class ObjectSpec:
    """A graspable object: a primitive shape with mass, friction and (optionally) compliant contact."""

    name: str
    shape: str  # "sphere", "box" or "cylinder" (cylinder axis along z)
    radius_m: float = 0.0  # sphere and cylinder
    height_m: float = 0.0  # cylinder
    half_extents_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # box
    mass_kg: float = 0.0
    lateral_friction: float = 0.0
    contact_stiffness_n_per_m: float | None = None  # None: rigid
    contact_damping_n_s_per_m: float | None = None
    thin_walled: bool = False  # inertia of a thin-walled shell instead of a solid
    training: bool = False  # used for training the slip predictors (paper: ball and box)
    source: str = ""

    def __post_init__(self) -> None:
        check_choice(f"object {self.name!r} shape", self.shape, ("sphere", "box", "cylinder"))
        for field_name in ("mass_kg", "lateral_friction"):
            value = getattr(self, field_name)
            if not value > 0:
                raise FingersMarlError(
                    f"object {self.name!r}: {field_name}={value!r} is not allowed; it must be > 0"
                )
        sizes = {"sphere": (self.radius_m,), "cylinder": (self.radius_m, self.height_m),
                 "box": self.half_extents_m}[self.shape]
        if not all(s > 0 for s in sizes):
            raise FingersMarlError(f"object {self.name!r}: sizes {sizes!r} must all be > 0")

    @property
    def turning_radius_m(self) -> float:
        """The farthest its surface gets from its centre along an axis (a turn of theta moves a
        contact there by about theta times this)."""
        return {"sphere": self.radius_m, "cylinder": max(self.radius_m, self.height_m / 2),
                "box": max(self.half_extents_m)}[self.shape]

    @property
    def half_height_m(self) -> float:
        """Half the extent along world z when standing upright."""
        return {"sphere": self.radius_m, "cylinder": self.height_m / 2,
                "box": self.half_extents_m[2]}[self.shape]


OBJECTS: dict[str, ObjectSpec] = {
    "ball": ObjectSpec(
        name="ball", shape="sphere", radius_m=0.0335, mass_kg=0.058, lateral_friction=0.8, training=True,
        source="size and mass of a tennis ball (ITF Rules of Tennis, Appendix I: 6.54-6.86 cm, 56-59.4 g); "
        "felt-on-silicone friction 0.8 is an assumption",
    ),
    "box": ObjectSpec(
        name="box", shape="box", half_extents_m=(0.03, 0.04, 0.05), mass_kg=0.08, lateral_friction=0.6,
        training=True,
        source="assumption: a small cardboard box 60x80x100 mm holding 80 g; cardboard-on-silicone "
        "friction 0.6 is an assumption",
    ),
    "can": ObjectSpec(
        name="can", shape="cylinder", radius_m=0.0429, height_m=0.046, mass_kg=0.185,
        lateral_friction=0.45,
        source="standard 307x109 tuna can (85.7 mm diameter, 46 mm high; Can Manufacturers Institute "
        "size table), 142 g net fish plus about 43 g steel; steel-on-silicone friction 0.45 is assumed; "
        "the heaviest object, as the paper says",
    ),
    "cup": ObjectSpec(
        name="cup", shape="cylinder", radius_m=0.037, height_m=0.095, mass_kg=0.012, lateral_friction=0.5,
        contact_stiffness_n_per_m=300.0, contact_damping_n_s_per_m=5.0, thin_walled=True,
        source="assumption: a 7.4 cm wide, 9.5 cm high disposable polypropylene cup of 12 g; contact "
        "stiffness 300 N/m and damping 5 N s/m measured to indent F/k in PyBullet (docs/sources.md 5)",
    ),
}


def get_object_spec(name: str) -> ObjectSpec:
    """The object called ``name`` (one of OBJECTS)."""
    check_choice("object", name, OBJECTS)
    return OBJECTS[name]


@dataclass(frozen=True)
class FixtureSpec:
    """A static box: the table, a wall, or one support plate."""

    name: str
    half_extents_m: tuple[float, float, float]
    lateral_friction: float
    material: str
    source: str = ""


FIXTURES: dict[str, FixtureSpec] = {
    "table": FixtureSpec(
        "table", (0.5, 0.5, 0.02), lateral_friction=0.5, material="wood",
        source="assumption: a 1 x 1 m wooden table top, 4 cm thick",
    ),
    "wall": FixtureSpec(
        "wall", (0.01, 0.15, 0.15), lateral_friction=0.5, material="wood",
        source="assumption: a 30 x 30 cm wooden board, 2 cm thick; the single-finger pin task of the paper",
    ),
    "support_plate": FixtureSpec(
        "support_plate", (0.005, 0.02, 0.02), lateral_friction=0.5, material="wood",
        source="paper, Fig. data collection: 'an object is fixed by two wooden plates'; 4 x 4 cm, "
        "1 cm thick is an assumption, small enough to stay clear of the surveying fingers",
    ),
}
