"""The parts the simulated cell knows, as a table of box-primitive geometry (more NIST parts: add rows).

Part frame F_p: origin at the centre of the plug's tip face, +z the insertion direction (out of the
tip), x along the shell's wide side, y along its thin side. Boxes, not meshes, because pybullet's
mesh collision margins (about 1 mm) jam sub-millimetre clearances.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PartType:
    name: str
    #: Metal shell (x, y, z) extents, m; it spans z in [-shell_z, 0] in F_p.
    shell_size_m: tuple
    #: Grip housing behind the shell (x, y, z), m; it spans z in [-shell_z - housing_z, -shell_z].
    housing_size_m: tuple
    #: Receptacle opening (x, y) for zero clearance is the shell's; the real opening adds clearance.
    receptacle_opening_m: tuple
    receptacle_depth_m: float
    mass_kg: float
    lateral_friction: float

    @property
    def length_m(self) -> float:
        return self.shell_size_m[2] + self.housing_size_m[2]


#: USB-A plug and receptacle: shell 12.0 x 4.5 x 11.5 mm, receptacle opening 12.5 x 5.12 mm, 12.5 mm deep.
USB_A = PartType(
    name="usb_a",
    shell_size_m=(0.0120, 0.0045, 0.0115),
    housing_size_m=(0.0140, 0.0070, 0.0130),
    receptacle_opening_m=(0.0125, 0.00512),
    receptacle_depth_m=0.0125,
    mass_kg=0.006,
    lateral_friction=0.8,
)

PARTS = {USB_A.name: USB_A}


def part_type(name: str) -> PartType:
    """Look a part up by name, with an error that lists the known ones."""
    try:
        return PARTS[name]
    except KeyError:
        raise ValueError(f"part: unknown part type {name!r}; known: {sorted(PARTS)}") from None
