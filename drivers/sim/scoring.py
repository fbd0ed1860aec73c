"""Ground truth of the simulated cell, for scoring only: no behaviour or policy may read it."""
from __future__ import annotations

import numpy as np

from drivers import frames
from drivers.sim.world import SimWorld
from drivers.sim.wrench_sensor import ContactWrenchSensor

#: The plug counts as seated when its tip is within this of the full insertion depth ...
SEATED_DEPTH_TOLERANCE_M = 0.0005
#: ... and its axis is tilted less than this from the receptacle's ...
SEATED_TILT_TOLERANCE_RAD = np.radians(3.0)
#: ... and its axis meets the receptacle's face within the clearance plus this, on each of x and y of the
#: receptacle (the contact model lets a pressed shell sink a few 0.01 mm into a wall).
SEATED_LATERAL_TOLERANCE_M = 1e-4


class SimScoring:
    def __init__(self, world: SimWorld, sensor: ContactWrenchSensor):
        self.world = world
        self.sensor = sensor
        self.T_R_rec = world.scenario.T_R_rec()
        self._T_G_p_at_grasp = self.T_G_p()

    def T_rec_p(self) -> np.ndarray:
        return frames.inv(self.T_R_rec) @ self.world.T_R_p()

    def insertion_depth_m(self) -> float:
        return float(self.T_rec_p()[2, 3])

    def lateral_offset_m(self) -> np.ndarray:
        """(x, y) in F_rec where the part's axis meets the receptacle's face plane (its tip when level)."""
        T = self.T_rec_p()
        tip, axis = T[:3, 3], T[:3, 2]
        if abs(axis[2]) < 1e-6:
            return tip[:2].copy()
        return (tip - axis * (tip[2] / axis[2]))[:2]

    def lateral_error_m(self) -> float:
        """|lateral_offset_m|: up to the diagonal of the clearances for a part pressed into a corner."""
        return float(np.linalg.norm(self.lateral_offset_m()))

    def tilt_rad(self) -> float:
        axis = self.T_rec_p()[:3, 2]
        return float(np.arccos(np.clip(axis[2], -1.0, 1.0)))

    def is_seated(self) -> bool:
        """Full depth, not tilted, and the axis within the clearance on each of x and y of the receptacle
        (a rectangular opening: a shell pressed into a corner is seated, off by the clearances' diagonal)."""
        full = self.world.part.shell_size_m[2]
        clearance = np.asarray(self.world.scenario.clearance_per_side_m, dtype=float)
        within = np.abs(self.lateral_offset_m()) <= clearance + SEATED_LATERAL_TOLERANCE_M
        return bool(self.insertion_depth_m() >= full - SEATED_DEPTH_TOLERANCE_M and within.all()
                    and self.tilt_rad() <= SEATED_TILT_TOLERANCE_RAD)

    def T_G_p(self) -> np.ndarray:
        return frames.inv(self.world.T_R_G()) @ self.world.T_R_p()

    def T_R_G_seated(self) -> np.ndarray:
        """The TCP pose that would seat the part with the grasp as it is now (F_R)."""
        return self.T_R_rec @ self.world.scenario.T_rec_p_seated() @ frames.inv(self.T_G_p())

    def true_grasp(self) -> tuple:
        """The current grasp as the paper's (x_m, z_m, beta_rad): the gripper's offset in F_G from the
        reference grasp (what pi_tac estimates)."""
        T_G_p_ref = self.world.scenario.T_G_p_reference(self.world.config.gripper.pad_height_m)
        return frames.grasp_params(T_G_p_ref @ frames.inv(self.T_G_p()))

    def mark_grasp(self) -> None:
        """Called when a grasp closes on the part: slip is measured from here."""
        self._T_G_p_at_grasp = self.T_G_p()

    def slip_since_grasp_m(self) -> float:
        return frames.distance(self._T_G_p_at_grasp, self.T_G_p())[0]

    def rotation_slip_since_grasp_rad(self) -> float:
        return frames.distance(self._T_G_p_at_grasp, self.T_G_p())[1]

    def peak_contact_force_n(self) -> float:
        return self.sensor.peak_contact_force_n

    def peak_measured_force_n(self) -> float:
        """Largest |f| the wrist reading showed at any physics step since the last reset_peak (N)."""
        return self.sensor.peak_measured_force_n

    def reset_peak(self) -> None:
        self.sensor.peak_contact_force_n = 0.0
        self.sensor.peak_measured_force_n = 0.0
