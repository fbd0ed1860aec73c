"""What a simulated run is set up with: the part, the receptacle on the board, the initial grasp.

The grasp (x, z, beta) is the paper's: the gripper's offset in F_G from the reference grasp, the grasp
at which the gripper frame equals F_h when the part is seated. z < 0 moves the gripper away from the
plug's tip (up the housing).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from drivers import frames
from drivers.sim.parts import PartType, part_type


@dataclass(frozen=True)
class Scenario:
    part: str = "usb_a"
    #: Centre of the receptacle's top face in F_R, m, and its rotation about the vertical.
    receptacle_position_m: tuple = (0.5, 0.0, 0.03)
    receptacle_yaw_rad: float = 0.0
    #: Clearance per side between shell and opening along x and y of the receptacle, m.
    clearance_per_side_m: tuple = (0.00025, 0.00031)
    #: 45-degree lead-in chamfer on each edge of the opening, m (a real USB-A receptacle's flared mouth);
    #: a lateral error up to clearance + lead-in slides in, a larger one lands on the flat face.
    lead_in_m: float = 0.0002
    #: Initial grasp (x_m, z_m, beta_rad) in F_G relative to the reference grasp.
    initial_grasp: tuple = (0.0, -0.005, 0.0)
    #: Height of the gripper above its seated pose at the start of a run, m (along -z of F_R).
    start_height_m: float = 0.03
    #: At the reference grasp the fingertips stop this far above the housing's bottom edge, m.
    reference_fingertip_gap_m: float = 0.0005

    def part_type(self) -> PartType:
        return part_type(self.part)

    def with_overrides(self, **overrides) -> "Scenario":
        """A copy with some fields replaced; unknown names are an error naming them."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ValueError(f"scenario: unknown field(s) {unknown}; known: {sorted(known)}")
        return replace(self, **overrides)

    def validate(self) -> None:
        x, z, beta = self.initial_grasp
        if not all(math.isfinite(v) for v in (x, z, beta)):
            raise ValueError(f"scenario.initial_grasp: expected finite (x_m, z_m, beta_rad), got {self.initial_grasp}")
        if abs(x) > 0.006 or not (-0.012 <= z <= 0.002) or abs(beta) > math.radians(20):
            raise ValueError(
                f"scenario.initial_grasp: {self.initial_grasp} lies outside what the fingers can hold "
                "(|x| <= 6 mm, z in [-12, 2] mm, |beta| <= 20 deg)")
        if not (0.0 <= self.lead_in_m <= 0.002):
            raise ValueError(f"scenario.lead_in_m: expected 0 to 2 mm, got {self.lead_in_m}")
        if min(self.clearance_per_side_m) < 0:
            raise ValueError(f"scenario.clearance_per_side_m: must be >= 0, got {self.clearance_per_side_m}")

    # --- geometry that follows from the scenario ---------------------------------------------
    def T_R_rec(self) -> np.ndarray:
        """Receptacle frame: origin at the top-face centre, z into the hole (down), x along the wide side."""
        return (frames.translation(*self.receptacle_position_m) @ frames.rot_z(self.receptacle_yaw_rad)
                @ frames.rot_x(math.pi))

    def T_G_p_reference(self, pad_height_m: float) -> np.ndarray:
        """The part in the gripper at the reference grasp: centred, housing bottom just below the tips."""
        pt = self.part_type()
        tip_z = pad_height_m / 2 + self.reference_fingertip_gap_m + pt.shell_size_m[2]
        return frames.translation(0.0, 0.0, tip_z)

    def T_rec_p_seated(self) -> np.ndarray:
        """The seated part: tip at the shell's length below the face (the housing rests on the face)."""
        return frames.translation(0.0, 0.0, self.part_type().shell_size_m[2])

    def T_R_G_seated_reference(self, pad_height_m: float) -> np.ndarray:
        """True F_h: the gripper pose with the part seated at the reference grasp."""
        return self.T_R_rec() @ self.T_rec_p_seated() @ frames.inv(self.T_G_p_reference(pad_height_m))

    def T_G_p_initial(self, pad_height_m: float) -> np.ndarray:
        """Where the part lies in the gripper for ``initial_grasp``."""
        return frames.inv(frames.grasp_offset(*self.initial_grasp)) @ self.T_G_p_reference(pad_height_m)
