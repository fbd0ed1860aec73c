"""Every setting of the simulated cell, as named and documented defaults in one place.

Physics facts measured on this project's machines (pybullet 3.2.7): 240 Hz fails (the plug is crushed
into the fingers or slips); 1 kHz with the joints' ERP about 0.8, the contacts' 0.5 and 100-300 solver iterations
behaves.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class PhysicsConfig:
    time_step_s: float = 1e-3  # 1 kHz: physics and the control loop
    solver_iterations: int = 150
    #: Error reduction of the joints' constraints (the fingers' hold on the plug).
    erp: float = 0.8
    #: Error reduction of the contacts: the share of a penetration corrected in one step. Near 1, a part jammed in
    #: the tight receptacle is pushed out of its walls in one step: a force spike, and the part turned in the grasp
    #: (models/EXPERIMENTS.md, "The simulated cell").
    contact_erp: float = 0.5
    #: Friction and contact solving: no contact slop (a part held seated by the arm then rests instead of
    #: chattering in its contacts), a low friction ERP (a high one destabilises the final seating push) and
    #: cone friction (the pyramid approximation wedges a slightly tilted part). Measured figures:
    #: models/EXPERIMENTS.md, "The simulated cell".
    friction_erp: float = 0.2
    contact_slop_m: float = 0.0
    cone_friction: bool = True
    gravity_m_s2: float = 9.81


@dataclass(frozen=True)
class ControllerConfig:
    """Torque-mode Cartesian impedance (J^T) control with acceleration feed-forward and a null-space posture term."""

    translational_stiffness_n_per_m: float = 6000.0
    rotational_stiffness_nm_per_rad: float = 300.0
    #: Damping ratio applied as D = 2 * zeta * sqrt(K * m_eff) with the nominal effective masses below.
    damping_ratio: float = 1.0
    effective_mass_kg: float = 2.0
    effective_inertia_kgm2: float = 0.05
    nullspace_stiffness_nm_per_rad: float = 10.0
    #: Feed forward the setpoint's acceleration through the arm's inverse dynamics (computed torque), as
    #: the Franka's internal controller tracks its motion generator: without it the TCP lags a trajectory
    #: and a motion waits ~0.1 s after its trajectory to come within done_position_tolerance_m.
    acceleration_feedforward: bool = True
    #: A motion is done when the trajectory has ended and the TCP is within these of its target ...
    done_position_tolerance_m: float = 5e-5
    done_rotation_tolerance_rad: float = 1e-3
    #: ... or when this long has passed since the trajectory ended (a blocked motion still ends).
    settle_timeout_s: float = 0.3
    #: Joint torque limits of the Panda (N·m), applied to the commanded torques.
    torque_limits_nm: tuple = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)


@dataclass(frozen=True)
class CartesianLimits:
    """Franka-like Cartesian limits (the robot's documented maxima), scaled by ``relative_dynamics``."""

    velocity_m_s: float = 1.7
    acceleration_m_s2: float = 13.0
    jerk_m_s3: float = 6500.0
    angular_velocity_rad_s: float = 2.5
    angular_acceleration_rad_s2: float = 25.0
    angular_jerk_rad_s3: float = 12500.0
    #: Default fraction of those limits used by motions (speed_scale multiplies it further).
    relative_dynamics: float = 0.05


@dataclass(frozen=True)
class GripperConfig:
    max_width_m: float = 0.08
    #: Force and speed of position moves (open) of each finger.
    move_force_n: float = 100.0
    move_speed_m_s: float = 0.1
    #: Closing speed before contact during a grasp.
    grasp_speed_m_s: float = 0.05
    #: A grasp has ended when the fingers moved less than this over ``grasp_settle_s``.
    grasp_settle_speed_m_s: float = 1e-3
    grasp_settle_s: float = 0.05
    grasp_timeout_s: float = 2.0
    #: A grasp that ends narrower than this holds nothing (the fingers met each other).
    empty_width_m: float = 0.002
    # Pads: the tactile finger carries a soft gel, the other a flat high-friction (sandpaper) pad.
    gel_thickness_m: float = 0.0015
    gel_contact_stiffness_n_per_m: float = 1.2e5  # about 0.6 mm of indentation at 70 N
    gel_contact_damping: float = 300.0
    gel_lateral_friction: float = 1.0
    flat_pad_thickness_m: float = 0.0015
    flat_pad_lateral_friction: float = 1.5
    #: The flat pad's contact is compliant too (the sandpaper on its finger), about 0.05 mm of indentation at 70 N:
    #: a rigid pad's contact is driven to zero penetration, so a held part rests about on it, and a press that moves
    #: the part a few micrometres can lift the points off and drop the contact for a step, when the gel's 70 N throws
    #: the part through the grasp (models/EXPERIMENTS.md, "The grasp's one-step pops").
    flat_pad_contact_stiffness_n_per_m: float = 3e5
    flat_pad_contact_damping: float = 500.0
    #: Depth of both pads' collision boxes from the contact face into the finger, m: deeper than the pads' 1.5 mm
    #: (their visuals and the tactile model keep that), so that a part pressed 0.2-0.4 mm into the gel stays far from
    #: the box's far half; with 1.5 mm boxes the same pops came sooner (same section).
    pad_collision_depth_m: float = 0.008
    #: Torsional friction about the pad normal per newton of grip, m (about mu * contact radius):
    #: 70 N on two pads resists about 0.4 N·m of twist before the part rotates in the grasp.
    pad_torsional_friction_m: float = 0.003
    #: Pad sensing area, centred on the TCP: width along x of F_G, height along z of F_G.
    pad_width_m: float = 0.016 * 320 / 240
    pad_height_m: float = 0.016


@dataclass(frozen=True)
class WrenchSensorConfig:
    """The wrist force-torque reading in F_G: true contact wrench + bias drift + white noise."""

    force_noise_std_n: float = 0.05
    torque_noise_std_nm: float = 0.002
    #: Slow bias drift as an Ornstein-Uhlenbeck process: stationary std and correlation time.
    force_drift_std_n: float = 0.2
    torque_drift_std_nm: float = 0.01
    drift_time_constant_s: float = 60.0
    #: Bandwidth of the reading (first-order low-pass, Hz); None: unfiltered. A Franka's external-wrench
    #: estimate and a wrist F/T sensor's output are band-limited; pybullet's rigid contacts resolve a
    #: penetration in one 1 ms step with an impulse of up to ~100 N that no real sensor passes on.
    bandwidth_hz: float | None = 20.0


@dataclass(frozen=True)
class CameraConfig:
    """Wrist RGB camera, mounted on the hand offset from the gripper, looking at the fingertips' front.

    Two kinds of model (``CAMERA_MODELS`` names them): without ``focal_px``, a centred pinhole of
    ``vertical_fov_deg`` over the whole ``width_px`` x ``height_px`` image (the legacy camera); with it, a real
    camera's intrinsics over its ``sensor_px`` colour frame, of which the window at ``roi_origin_px`` of size
    ``width_px`` x ``height_px`` is rendered (an off-axis projection) and delivered: the same pixels as that crop
    of the full frame, at a fraction of the render time."""

    #: The model's name, recorded with every dataset and checkpoint made with it (``CAMERA_MODELS``).
    model: str = "legacy-128"
    width_px: int = 128
    height_px: int = 128
    #: Vertical field of view of the legacy pinhole (deg); with ``focal_px`` it follows from the intrinsics and is
    #: only recorded.
    vertical_fov_deg: float = 58.0
    near_m: float = 0.01
    far_m: float = 0.5
    #: Camera position in F_G (m) and the point in F_G it looks at.
    position_in_G_m: tuple = (0.055, 0.0, -0.075)
    look_at_in_G_m: tuple = (0.0, 0.0, 0.045)
    noise_std: float = 2.0  # image noise, uint8 levels
    #: A real camera's colour intrinsics: the full frame (W, H), focal lengths (fx, fy) and principal point (cx, cy)
    #: in px, pixel centres at integer coordinates (librealsense's and OpenCV's convention); None: the legacy pinhole.
    sensor_px: tuple | None = None
    focal_px: tuple | None = None
    principal_px: tuple | None = None
    #: Top-left pixel (u0, v0) in the full frame of the delivered window (``width_px`` x ``height_px``); None: the
    #: whole frame. A constant of the model, placed from the kinematics (docs at ``REALSENSE_ROI_ORIGIN_PX``).
    roi_origin_px: tuple | None = None
    #: Anti-aliasing: each pixel is the area average of n x n rendered samples (1: one sample, as rendered).
    supersampling: int = 1
    #: Where the model's numbers come from.
    source: str = "project: a centred pinhole, 58 deg vertical field of view, ~1 mm per px at the receptacle"


#: Intel RealSense D435 colour stream at 640 x 480 (OV2740 sensor; the 4:3 mode is the 1920 x 1080 frame scaled by
#: 1/2.25 and cropped to 1440 x 1080, so its horizontal field of view is ~55 deg, not the datasheet's 69.4 x 42.5 deg
#: of the full 16:9 frame). The numbers are one unit's factory calibration as `rs-enumerate-devices -c` prints it
#: (librealsense issues #4050 and #7300: fx 612.405, fy 610.649, ppx 314.251, ppy 237.778, distortion coefficients
#: 0); other units report fx 607-617 px. Vertical field of view 2 atan(240 / 610.6) = 42.9 deg.
REALSENSE_D435_COLOUR_640X480 = dict(sensor_px=(640, 480), focal_px=(612.405, 610.649),
                                     principal_px=(314.251, 237.778))
#: The delivered window of the ``realsense-roi`` model, (u0, v0) and (W, H) in the 640 x 480 frame, placed from the
#: kinematics (the mount T_G_C, the intrinsics, the receptacle's size and the poses the policy is queried and trained
#: at), not from any one pose: the receptacle's +x end (the plug hides its -x half), its opening and ~25 mm of board
#: beyond it stay inside the window at Algorithm 1's servo heights (12-24 mm above the seated grasp, +-2 mm of lateral
#: error) and at the insertion set's poses (+-5 mm, 0 to 11 mm above T_unplug, i.e. up to the servo's 24 mm, the extra
#: rotations), for the training
#: grasps (x +-3 mm, z -8 to -2 mm, beta +-pi/15); tests/test_sim_camera.py checks the projection. The window is
#: fixed on the sensor, as a crop of the real camera's frame is: it moves with the gripper and never with the target,
#: so that only the image says where the receptacle is (a window centred on the target would carry the gripper's
#: offset from the target, the pose shortcut, into the image).
REALSENSE_ROI_ORIGIN_PX = (200, 160)
REALSENSE_ROI_SIZE_PX = (256, 160)


@dataclass(frozen=True)
class BoardConfig:
    """What the task board shows around the receptacle: ``plain`` (one colour: what the legacy camera was trained
    on) or ``nist`` (a mounting plate with its edges and screws, a hole grid, printed labels and outlines, a
    neighbouring part: drivers/sim/board.py). Visual only: the collision geometry is the same for both."""

    style: str = "plain"
    #: Texture resolution of the ``nist`` board's print (m per texel) and the side of the square it covers (m).
    texel_m: float = 1e-4
    extent_m: float = 0.1


@dataclass(frozen=True)
class DomainRandomization:
    """Seeded appearance randomisation of the wrist camera; all off by default except noise."""

    enabled: bool = False
    light_direction_jitter: float = 0.5  # added to each component of the unit light direction
    light_intensity_range: tuple = (0.7, 1.3)
    board_colour_jitter: float = 0.15
    receptacle_colour_jitter: float = 0.1
    board_texture: bool = True
    camera_mount_jitter_m: float = 5e-4  # sub-millimetre mount jitter, each axis
    camera_mount_jitter_rad: float = math.radians(0.3)


@dataclass(frozen=True)
class TeachConfig:
    """The simulated operator: the inserted grasp pose plus a uniform error."""

    translation_error_m: float = 1e-3  # uniform in [-e, e] on x and y of F_G
    tilt_error_rad: float = math.radians(1.0)  # uniform axis tilt about x and y of F_G
    yaw_error_rad: float = math.radians(1.0)  # uniform about z of F_G


@dataclass(frozen=True)
class SimConfig:
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    limits: CartesianLimits = field(default_factory=CartesianLimits)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    wrench: WrenchSensorConfig = field(default_factory=WrenchSensorConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    board: BoardConfig = field(default_factory=BoardConfig)
    randomization: DomainRandomization = field(default_factory=DomainRandomization)
    teach: TeachConfig = field(default_factory=TeachConfig)
    #: Tactile image size; the renderer's other settings are its own defaults (drivers/sim/tactile.py).
    tactile_height_px: int = 240
    tactile_width_px: int = 320
    tactile_noise: bool = True
    tactile_rate_hz: float = 60.0
    #: The gel's static background is a property of the sensor, not of a run: one seed per sensor.
    tactile_background_seed: int = 0


#: The named wrist-camera models and the board each is used with (``with_camera_model``; trees: --sim-camera).
#: ``legacy-128``: the camera the shipped pi_vis was trained on, unchanged. ``realsense-roi``: a D435's colour
#: camera on the same mount, its 256 x 160 px window over the receptacle (about 5 px per mm there), 2 x 2
#: supersampled, in front of the ``nist`` board.
CAMERA_MODELS = {
    "legacy-128": (CameraConfig(), BoardConfig()),
    "realsense-roi": (CameraConfig(model="realsense-roi", width_px=REALSENSE_ROI_SIZE_PX[0],
                                   height_px=REALSENSE_ROI_SIZE_PX[1], vertical_fov_deg=42.9,
                                   roi_origin_px=REALSENSE_ROI_ORIGIN_PX, supersampling=2,
                                   source="Intel RealSense D435 colour 640x480, one unit's factory intrinsics "
                                          "(librealsense issues #4050, #7300); the legacy mount; a fixed "
                                          "window of the frame over the receptacle",
                                   **REALSENSE_D435_COLOUR_640X480),
                      BoardConfig(style="nist")),
}
DEFAULT_CAMERA_MODEL = "legacy-128"


def with_camera_model(config: SimConfig, name: str) -> SimConfig:
    """``config`` with the wrist camera and the board of the camera model ``name`` (its noise kept);
    ValueError naming the known models for another name."""
    if name not in CAMERA_MODELS:
        raise ValueError(f"camera model {name!r}: expected one of {sorted(CAMERA_MODELS)}")
    camera, board = CAMERA_MODELS[name]
    return replace(config, camera=replace(camera, noise_std=config.camera.noise_std), board=board)
