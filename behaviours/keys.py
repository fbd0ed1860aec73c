"""The blackboard key table: every key the behaviours read or write, with content, frame, unit, owners.

The blackboard carries data only (poses, images, predictions, counters), never driver handles. All keys
live under the ``/vt`` namespace. Behaviours take the key they use as a constructor argument whose
default is the constant below, so a tree can remap a key without touching a behaviour.

===========================  ==========================================  =====  ========  ==========================  ===========================
key                          holds                                        frame  unit      written by                  read by
===========================  ==========================================  =====  ========  ==========================  ===========================
/vt/target/T_R_h             target pose T_R_h (4x4), taught or refined   F_R    m, rad    Teach, (refine tree)        QueryPiVis, MoveTo (trees)
/vt/target/T_R_G_goal        a goal TCP pose T_R_G (4x4) for MoveTo       F_R    m, rad    trees                       MoveTo
/vt/sense/tactile_image      median of N tactile frames, uint8 (H,W,3)    -      px        ReadTactile                 QueryPiTac, StoreSample
/vt/sense/camera_image       wrist camera frame, uint8 (H,W,3)            -      px        ReadCamera                  QueryPiVis, StoreSample
/vt/sense/wrench             drivers.protocol.Wrench (opt. smoothed)      F_G    N, N·m    ReadWrench, WaitWrenchSet.  WrenchBelow, StoreSample
/vt/sense/T_R_G              TCP pose T_R_G (4x4) at the last read        F_R    m, rad    ReadWrench (with pose)      StoreSample
/vt/policy/grasp             pi_tac output (x_m, z_m, beta_rad)           F_G    m, rad    QueryPiTac                  trees (alignment move)
/vt/policy/action            pi_vis output (dx_m, dy_m, dbeta_rad)        F_R    m, rad    QueryPiVis                  ActionNormAbove, MoveBy
/vt/exec/attempts            Algorithm 1 attempt counter (int)            -      count     ResetAttempts, Increment.   AttemptsBelow
/vt/record/label             the alignment sample in flight (SampleLabel) named  SI        DrawOffset                  MoveTo, RejectSample, StoreSample
===========================  ==========================================  =====  ========  ==========================  ===========================
"""
from __future__ import annotations

NAMESPACE = "/vt"

TARGET_T_R_H = "/vt/target/T_R_h"
GOAL_T_R_G = "/vt/target/T_R_G_goal"
TACTILE_IMAGE = "/vt/sense/tactile_image"
CAMERA_IMAGE = "/vt/sense/camera_image"
WRENCH = "/vt/sense/wrench"
POSE_T_R_G = "/vt/sense/T_R_G"
PI_TAC_GRASP = "/vt/policy/grasp"
PI_VIS_ACTION = "/vt/policy/action"
ATTEMPTS = "/vt/exec/attempts"
RECORD_LABEL = "/vt/record/label"

#: Every key above, for tests and tools that want to list or clear them.
ALL_KEYS = (TARGET_T_R_H, GOAL_T_R_G, TACTILE_IMAGE, CAMERA_IMAGE, WRENCH, POSE_T_R_G, PI_TAC_GRASP,
            PI_VIS_ACTION, ATTEMPTS, RECORD_LABEL)
