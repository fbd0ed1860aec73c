"""The pybullet world of the cell: the Panda, the task-board plate with the receptacle, the plug, and the
1 kHz loop that steps them (controllers run inside it, once per physics step)."""
from __future__ import annotations

import math
from typing import Callable, List

import numpy as np
import pybullet as pb

from drivers import frames
from drivers.sim import panda_urdf
from drivers.sim.board import add_board_visuals
from drivers.sim.config import SimConfig
from drivers.sim.parts import PartType
from drivers.sim.scenario import Scenario

#: Size of the task-board plate around the receptacle and of the bottom under the hole, m.
BOARD_SIZE_M = 0.16
BOARD_BOTTOM_M = 0.005
#: Width of the metal receptacle rim around the opening (visual), m.
RIM_WIDTH_M = 0.004
BOARD_RGBA = (0.18, 0.32, 0.55, 1.0)
RIM_RGBA = (0.75, 0.75, 0.78, 1.0)
BOARD_LATERAL_FRICTION = 0.3
BOARD_CONTACT_STIFFNESS_N_PER_M = 3e5
BOARD_CONTACT_DAMPING = 500.0
HOLE_RGBA = (0.04, 0.04, 0.05, 1.0)
SHELL_RGBA = (0.8, 0.8, 0.82, 1.0)
HOUSING_RGBA = (0.1, 0.1, 0.12, 1.0)
#: Joint posture the null-space term pulls toward (also the IK rest pose): elbow up, wrist down.
REST_POSTURE_RAD = (0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785)


class SimWorld:
    """Owns the pybullet client and the bodies; ``step()`` runs one control cycle and one physics step."""

    def __init__(self, config: SimConfig, scenario: Scenario, gui: bool = False):
        self.config = config
        self.scenario = scenario
        self.part: PartType = scenario.part_type()
        self.client = pb.connect(pb.GUI if gui else pb.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet: could not connect (a GUI needs a display; drop --gui)")
        self.time_s = 0.0
        self.steps = 0
        self._controllers: List[Callable[[], None]] = []
        self._monitors: List[Callable[[], None]] = []
        pc = config.physics
        pb.resetSimulation(physicsClientId=self.client)
        pb.setTimeStep(pc.time_step_s, physicsClientId=self.client)
        pb.setGravity(0, 0, -pc.gravity_m_s2, physicsClientId=self.client)
        pb.setPhysicsEngineParameter(numSolverIterations=pc.solver_iterations, erp=pc.erp, contactERP=pc.contact_erp,
                                     frictionERP=pc.friction_erp, contactSlop=pc.contact_slop_m,
                                     enableConeFriction=int(pc.cone_friction), deterministicOverlappingPairs=1,
                                     physicsClientId=self.client)
        self._build_board()
        self._build_part()
        self.T_G_C = self._camera_mount()
        self._build_robot(keep_arm_visuals=gui)
        #: The ``nist`` board's visual-only bodies (drivers/sim/board.py), or None on a ``plain`` board.
        self.board_visuals = None
        if config.board.style == "nist":
            self.board_visuals = add_board_visuals(self.client, self.T_R_face_up, config.board, self.rim_half_m)
        elif config.board.style != "plain":
            raise ValueError(f"board.style: expected 'plain' or 'nist', got {config.board.style!r}")

    # --- construction ------------------------------------------------------------------------
    def _build_board(self) -> None:
        sc, pt = self.scenario, self.part
        ox = pt.shell_size_m[0] + 2 * sc.clearance_per_side_m[0]
        oy = pt.shell_size_m[1] + 2 * sc.clearance_per_side_m[1]
        self.opening_m = (ox, oy)
        d = pt.receptacle_depth_m
        L = BOARD_SIZE_M
        r = RIM_WIDTH_M
        c = sc.lead_in_m
        # Boxes in a frame at the face centre with z up: walls from z=-d to 0, a bottom below the hole.
        parts = []  # (half extents, centre, quaternion, rgba)

        def add(xmin, xmax, ymin, ymax, zmin, zmax, rgba, q=(0, 0, 0, 1)):
            half = ((xmax - xmin) / 2, (ymax - ymin) / 2, (zmax - zmin) / 2)
            parts.append((half, ((xmax + xmin) / 2, (ymax + ymin) / 2, (zmax + zmin) / 2), q, rgba))

        # Metal rim (the receptacle body) right around the opening: below the lead-in the walls meet
        # the opening, above it they are set back by c and a 45-degree chamfer box bridges the step.
        add(ox / 2, ox / 2 + r, -oy / 2 - r, oy / 2 + r, -d, -c, RIM_RGBA)
        add(-ox / 2 - r, -ox / 2, -oy / 2 - r, oy / 2 + r, -d, -c, RIM_RGBA)
        add(-ox / 2, ox / 2, oy / 2, oy / 2 + r, -d, -c, RIM_RGBA)
        add(-ox / 2, ox / 2, -oy / 2 - r, -oy / 2, -d, -c, RIM_RGBA)
        if c > 0:
            add(ox / 2 + c, ox / 2 + r, -oy / 2 - r, oy / 2 + r, -c, 0, RIM_RGBA)
            add(-ox / 2 - r, -ox / 2 - c, -oy / 2 - r, oy / 2 + r, -c, 0, RIM_RGBA)
            add(-ox / 2 - c, ox / 2 + c, oy / 2 + c, oy / 2 + r, -c, 0, RIM_RGBA)
            add(-ox / 2 - c, ox / 2 + c, -oy / 2 - r, -oy / 2 - c, -c, 0, RIM_RGBA)
            h = c / math.sqrt(2)  # a square prism whose one face is the chamfer of each opening edge
            for sx in (1, -1):
                q = frames.to_pos_quat(frames.rot_y(sx * math.pi / 4))[1]
                add(sx * (ox / 2 + c) - h, sx * (ox / 2 + c) + h, -oy / 2 - c, oy / 2 + c, -c - h, -c + h, RIM_RGBA, q)
            for sy in (1, -1):
                q = frames.to_pos_quat(frames.rot_x(-sy * math.pi / 4))[1]
                add(-ox / 2 - c, ox / 2 + c, sy * (oy / 2 + c) - h, sy * (oy / 2 + c) + h, -c - h, -c + h, RIM_RGBA, q)
        self.rim_visual_count = len(parts)
        a, b = ox / 2 + r, oy / 2 + r
        self.rim_half_m = (a, b)  # the receptacle's outer extent on the face, half x and y
        add(a, L / 2, -L / 2, L / 2, -d, 0, BOARD_RGBA)
        add(-L / 2, -a, -L / 2, L / 2, -d, 0, BOARD_RGBA)
        add(-a, a, b, L / 2, -d, 0, BOARD_RGBA)
        add(-a, a, -L / 2, -b, -d, 0, BOARD_RGBA)
        add(-L / 2, L / 2, -L / 2, L / 2, -d - BOARD_BOTTOM_M, -d, HOLE_RGBA)
        T_R_face_up = frames.translation(*sc.receptacle_position_m) @ frames.rot_z(sc.receptacle_yaw_rad)
        self.T_R_face_up = T_R_face_up
        # pybullet takes at most 16 shapes per compound: the receptacle and the plate are two bodies.
        n_rim = self.rim_visual_count
        self.receptacle = self._static_compound(parts[:n_rim], T_R_face_up)
        self.plate = self._static_compound(parts[n_rim:], T_R_face_up)
        #: The static environment the part and the gripper can touch (what the F/T sensor feels).
        self.environment = (self.receptacle, self.plate)

    def _static_compound(self, parts, T_R_body: np.ndarray) -> int:
        halves = [p[0] for p in parts]
        poss = [p[1] for p in parts]
        quats = [tuple(float(v) for v in p[2]) for p in parts]
        col = pb.createCollisionShapeArray([pb.GEOM_BOX] * len(parts), halfExtents=halves,
                                           collisionFramePositions=poss, collisionFrameOrientations=quats,
                                           physicsClientId=self.client)
        vis = pb.createVisualShapeArray([pb.GEOM_BOX] * len(parts), halfExtents=halves,
                                        visualFramePositions=poss, visualFrameOrientations=quats,
                                        rgbaColors=[p[3] for p in parts], physicsClientId=self.client)
        p, q = frames.to_pos_quat(T_R_body)
        body = pb.createMultiBody(0.0, col, vis, basePosition=p, baseOrientation=q, physicsClientId=self.client)
        pb.changeDynamics(body, -1, lateralFriction=BOARD_LATERAL_FRICTION, physicsClientId=self.client)
        # The plate, the receptacle's spring contacts and the grasp are not rigid: a contact stiffness
        # keeps an impact at insertion speed from being a one-cycle force step.
        pb.changeDynamics(body, -1, contactStiffness=BOARD_CONTACT_STIFFNESS_N_PER_M,
                          contactDamping=BOARD_CONTACT_DAMPING, physicsClientId=self.client)
        return body

    def _build_part(self) -> None:
        pt = self.part
        sx, sy, sz = pt.shell_size_m
        hx, hy, hz = pt.housing_size_m
        halves = [(sx / 2, sy / 2, sz / 2), (hx / 2, hy / 2, hz / 2)]
        poss_p = [np.array([0, 0, -sz / 2]), np.array([0, 0, -sz - hz / 2])]
        self.part_boxes = [(h, tuple(c)) for h, c in zip(halves, poss_p)]  # (half extents, centre in F_p)
        v_s, v_h = sx * sy * sz, hx * hy * hz
        com_z = (v_s * -sz / 2 + v_h * (-sz - hz / 2)) / (v_s + v_h)
        # pybullet poses a base by its centre of mass: build the body in a COM frame, keep F_p beside it.
        self.T_p_com = frames.translation(0.0, 0.0, com_z)
        poss = [tuple(c - np.array([0, 0, com_z])) for c in poss_p]
        col = pb.createCollisionShapeArray([pb.GEOM_BOX] * 2, halfExtents=halves, collisionFramePositions=poss,
                                           physicsClientId=self.client)
        vis = pb.createVisualShapeArray([pb.GEOM_BOX] * 2, halfExtents=halves, visualFramePositions=poss,
                                        rgbaColors=[SHELL_RGBA, HOUSING_RGBA], physicsClientId=self.client)
        self.plug = pb.createMultiBody(pt.mass_kg, col, vis, basePosition=(0, 0, 1.0), physicsClientId=self.client)
        # Bullet multiplies the two bodies' spinning frictions: the pads carry the torsional scale (m).
        pb.changeDynamics(self.plug, -1, lateralFriction=pt.lateral_friction, spinningFriction=1.0,
                          physicsClientId=self.client)

    def _camera_mount(self) -> np.ndarray:
        cc = self.config.camera
        eye = np.asarray(cc.position_in_G_m, dtype=float)
        z = np.asarray(cc.look_at_in_G_m, dtype=float) - eye
        z /= np.linalg.norm(z)
        x = np.cross(np.array([0.0, 1.0, 0.0]), z)  # image x along the fingers' side, y down the image
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return frames.pose(np.column_stack([x, y, z]), eye)

    def _build_robot(self, keep_arm_visuals: bool) -> None:
        path = panda_urdf.write_panda_urdf(self.config.gripper, self.T_G_C, keep_arm_visuals)
        self.robot = pb.loadURDF(path, basePosition=(0, 0, 0), useFixedBase=True,
                                 flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.client)
        self.joint_index = {}
        self.link_index = {}
        for j in range(pb.getNumJoints(self.robot, physicsClientId=self.client)):
            info = pb.getJointInfo(self.robot, j, physicsClientId=self.client)
            self.joint_index[info[1].decode()] = j
            self.link_index[info[12].decode()] = j
        self.arm_joints = [self.joint_index[n] for n in panda_urdf.ARM_JOINTS]
        self.finger_joints = [self.joint_index[panda_urdf.LEFT_FINGER_JOINT],
                              self.joint_index[panda_urdf.RIGHT_FINGER_JOINT]]
        self.movable_joints = [j for j in range(pb.getNumJoints(self.robot, physicsClientId=self.client))
                               if pb.getJointInfo(self.robot, j, physicsClientId=self.client)[2] != pb.JOINT_FIXED]
        self.tcp_link = self.link_index[panda_urdf.TCP_LINK]
        self.gel_link = self.link_index[panda_urdf.GEL_LINK]
        self.flat_link = self.link_index[panda_urdf.FLAT_PAD_LINK]
        self.camera_link = self.link_index[panda_urdf.CAMERA_LINK]
        for j in self.movable_joints:  # torque control: switch pybullet's default velocity motors off
            pb.setJointMotorControl2(self.robot, j, pb.VELOCITY_CONTROL, force=0.0, physicsClientId=self.client)
            pb.changeDynamics(self.robot, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                              physicsClientId=self.client)
        gc = self.config.gripper
        pb.changeDynamics(self.robot, self.gel_link, lateralFriction=gc.gel_lateral_friction,
                          spinningFriction=gc.pad_torsional_friction_m, physicsClientId=self.client)
        # contactStiffness is ignored when passed in the same call as collisionMargin: keep it alone.
        pb.changeDynamics(self.robot, self.gel_link, contactStiffness=gc.gel_contact_stiffness_n_per_m,
                          contactDamping=gc.gel_contact_damping, physicsClientId=self.client)
        pb.changeDynamics(self.robot, self.flat_link, lateralFriction=gc.flat_pad_lateral_friction,
                          spinningFriction=gc.pad_torsional_friction_m, physicsClientId=self.client)
        pb.changeDynamics(self.robot, self.flat_link, contactStiffness=gc.flat_pad_contact_stiffness_n_per_m,
                          contactDamping=gc.flat_pad_contact_damping, physicsClientId=self.client)
        # Friction anchors keep static friction from creeping under a sustained load (a held part
        # otherwise slides slowly through the grasp).
        for link in (self.gel_link, self.flat_link):
            pb.changeDynamics(self.robot, link, frictionAnchor=1, physicsClientId=self.client)
        # The fingers are one mechanism on the real gripper: couple them (pybullet ignores the mimic tag).
        c = pb.createConstraint(self.robot, self.finger_joints[0], self.robot, self.finger_joints[1],
                                jointType=pb.JOINT_GEAR, jointAxis=[1, 0, 0], parentFramePosition=[0, 0, 0],
                                childFramePosition=[0, 0, 0], physicsClientId=self.client)
        pb.changeConstraint(c, gearRatio=-1, erp=0.2, maxForce=200, physicsClientId=self.client)

    # --- state -------------------------------------------------------------------------------
    def link_pose(self, link: int) -> np.ndarray:
        s = pb.getLinkState(self.robot, link, computeForwardKinematics=1, physicsClientId=self.client)
        T = np.eye(4)  # pybullet's own quaternion-to-matrix: this runs every control cycle
        T[:3, :3] = np.reshape(pb.getMatrixFromQuaternion(s[5]), (3, 3))
        T[:3, 3] = s[4]
        return T

    def T_R_G(self) -> np.ndarray:
        return self.link_pose(self.tcp_link)

    def T_R_p(self) -> np.ndarray:
        p, q = pb.getBasePositionAndOrientation(self.plug, physicsClientId=self.client)
        return frames.from_pos_quat(p, q) @ frames.inv(self.T_p_com)

    def set_part_pose(self, T_R_p: np.ndarray) -> None:
        p, q = frames.to_pos_quat(T_R_p @ self.T_p_com)
        pb.resetBasePositionAndOrientation(self.plug, p, q, physicsClientId=self.client)
        pb.resetBaseVelocity(self.plug, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def joint_positions(self, joints) -> np.ndarray:
        return np.array([s[0] for s in pb.getJointStates(self.robot, joints, physicsClientId=self.client)])

    def set_arm_to(self, T_R_G: np.ndarray, finger_q_m: float) -> None:
        """Teleport the arm (IK, iterated) so that the TCP is at ``T_R_G``: scenario setup only."""
        p, q = frames.to_pos_quat(T_R_G)
        lower = [-2.8, -1.7, -2.8, -3.0, -2.8, -0.0, -2.8]
        upper = [2.8, 1.7, 2.8, -0.1, 2.8, 3.7, 2.8]
        for j, v in zip(self.arm_joints, REST_POSTURE_RAD):
            pb.resetJointState(self.robot, j, v, 0.0, physicsClientId=self.client)
        for _ in range(20):
            sol = pb.calculateInverseKinematics(
                self.robot, self.tcp_link, p, q, lowerLimits=lower, upperLimits=upper,
                jointRanges=[u - l for u, l in zip(upper, lower)], restPoses=list(REST_POSTURE_RAD),
                maxNumIterations=200, residualThreshold=1e-7, physicsClientId=self.client)
            for j, v in zip(self.arm_joints, sol[:7]):
                pb.resetJointState(self.robot, j, v, 0.0, physicsClientId=self.client)
            err = frames.distance(self.T_R_G(), T_R_G)
            if err[0] < 1e-6 and err[1] < 1e-5:
                break
        for j in self.finger_joints:
            pb.resetJointState(self.robot, j, finger_q_m, 0.0, physicsClientId=self.client)

    # --- the loop ----------------------------------------------------------------------------
    def add_controller(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` before every physics step (it reads state and sets motor commands)."""
        self._controllers.append(fn)

    def add_monitor(self, fn: Callable[[], None]) -> None:
        """Run ``fn`` after every physics step (it reads contacts: sensors, reflexes, scoring)."""
        self._monitors.append(fn)

    def step(self) -> None:
        for fn in self._controllers:
            fn()
        pb.stepSimulation(physicsClientId=self.client)
        self.steps += 1
        self.time_s = self.steps * self.config.physics.time_step_s
        for fn in self._monitors:
            fn()

    def advance(self, period_s: float) -> None:
        n = int(round(period_s / self.config.physics.time_step_s))
        if period_s < 0 or not math.isfinite(period_s) or abs(n * self.config.physics.time_step_s - period_s) > 1e-9:
            raise ValueError(f"advance: period_s must be a non-negative multiple of the "
                             f"{self.config.physics.time_step_s} s physics step, got {period_s}")
        for _ in range(n):
            self.step()

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None
