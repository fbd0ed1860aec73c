"""Sensing leaves: ReadTactile (median of N frames), ReadCamera, ReadWrench (opt. Kalman), WaitWrenchSettled,
SettleOrTimeout, WaitWrenchWithin. The image readers refuse a frame without a new image (behaviours/frame_checks.py)."""
from __future__ import annotations

import math
from collections import deque
from typing import Optional

import numpy as np
from py_trees.common import Status

from drivers.protocol import Wrench, WrenchLimit

from . import keys, params
from .params import TIME_EPS_S
from .base import Leaf, check_image, check_pose, check_wrench
from .frame_checks import RepeatWatch, blank


class ReadTactile(Leaf):
    """Read one tactile frame per tick; after ``n_frames`` write their per-pixel median (Sec. IV-B2).

    A blank frame (black or one grey level, ``frame_checks.blank``) is FAILURE naming it; nothing is written.
    """

    def __init__(self, name: str, tactile, *, n_frames: int = params.TACTILE_MEDIAN_FRAMES,
                 key: str = keys.TACTILE_IMAGE):
        super().__init__(name)
        if int(n_frames) < 1:
            raise ValueError(f"{name}: n_frames must be >= 1, got {n_frames!r}")
        self.tactile, self.n_frames, self.key = tactile, int(n_frames), key
        self.writes(key)
        self._frames: list = []

    def initialise(self) -> None:
        self._frames = []
        self.feedback_message = ""

    def step(self) -> Status:
        shape = tuple(getattr(self.tactile, "frame_shape", ()) or ()) or None
        what = f"tactile frame {len(self._frames) + 1}/{self.n_frames}"
        frame = check_image(self.tactile.read(), what, shape)
        why = blank(frame)
        if why is not None:
            self.feedback_message = f"{what} is {why}"
            return Status.FAILURE
        self._frames.append(frame)
        if len(self._frames) < self.n_frames:
            self.feedback_message = f"{len(self._frames)}/{self.n_frames} frames"
            return Status.RUNNING
        med = np.median(np.stack(self._frames), axis=0).astype(np.uint8)
        self.write(self.key, med)
        self.feedback_message = f"median of {self.n_frames} frames written to {self.key}"
        return Status.SUCCESS


class ReadCamera(Leaf):
    """Read one wrist-camera frame (checked against the intrinsics) into the blackboard.

    A blank frame is FAILURE naming it; given the ``arm``, so is a frame identical to the one read before through
    the same ``watch`` (default: this leaf's own) although the TCP moved since (``frame_checks.RepeatWatch``).
    Nothing is written then.
    """

    def __init__(self, name: str, camera, *, key: str = keys.CAMERA_IMAGE, arm=None,
                 watch: Optional[RepeatWatch] = None):
        super().__init__(name)
        self.camera, self.key, self.arm = camera, key, arm
        self.writes(key)
        self._repeats = RepeatWatch() if watch is None else watch

    def step(self) -> Status:
        k = getattr(self.camera, "intrinsics", None)
        shape = (k.height, k.width, 3) if k is not None else None
        frame = check_image(self.camera.read(), "camera frame", shape)
        why = blank(frame)
        if why is None and self.arm is not None:
            why = self._repeats.check(frame, check_pose(self.arm.pose(), "arm pose"))
        if why is not None:
            self.feedback_message = f"camera frame is {why}"
            return Status.FAILURE
        self.write(self.key, frame)
        self.feedback_message = f"frame written to {self.key}"
        return Status.SUCCESS


class ReadWrench(Leaf):
    """Read the arm's wrench (F_G, N and N·m) into the blackboard, optionally Kalman-smoothed.

    The smoother is a constant-value Kalman filter (filterpy) over the 6 components; its state
    persists across activations of the leaf, since it smooths one stream. ``pose_key`` additionally
    stores the TCP pose read in the same tick.
    """

    def __init__(self, name: str, arm, *, key: str = keys.WRENCH, smooth: bool = False,
                 process_var: float = params.WRENCH_KF_PROCESS_VAR,
                 measurement_var: float = params.WRENCH_KF_MEASUREMENT_VAR, pose_key: Optional[str] = None):
        super().__init__(name)
        self.arm, self.key, self.pose_key = arm, key, pose_key
        self.writes(key, *([pose_key] if pose_key else []))
        self.kf = None
        if smooth:
            from filterpy.kalman import KalmanFilter

            kf = KalmanFilter(dim_x=6, dim_z=6)
            kf.F, kf.H = np.eye(6), np.eye(6)
            kf.Q, kf.R, kf.P = np.eye(6) * process_var, np.eye(6) * measurement_var, np.eye(6) * 1e3
            self.kf, self._kf_primed = kf, False

    def step(self) -> Status:
        w = check_wrench(self.arm.wrench(), "arm wrench")
        if self.kf is not None:
            z = w.as_array()
            if not self._kf_primed:
                self.kf.x = z.reshape(6, 1).copy()
                self._kf_primed = True
            else:
                self.kf.predict()
                self.kf.update(z)
            x = np.asarray(self.kf.x).reshape(-1)
            w = Wrench(x[:3], x[3:])
        self.write(self.key, w)
        if self.pose_key:
            self.write(self.pose_key, check_pose(self.arm.pose(), "arm pose"))
        self.feedback_message = f"|f|={w.force_norm_n:.2f} N"  # cheap: this runs every tick
        return Status.SUCCESS


class WaitWrenchSettled(Leaf):
    """RUNNING until the wrench spread over a window of cell time is within tolerance; then SUCCESS.

    Spread = peak-to-peak of each component over the last ``window_s`` of cell time (max over force
    axes against ``force_tol_n``, over torque axes against ``torque_tol_nm``). FAILURE after
    ``timeout_s`` of cell time. Writes the window's mean wrench to ``key``.
    """

    def __init__(self, name: str, arm, clock, *, settle: params.SettleParams = params.SettleParams(),
                 key: str = keys.WRENCH):
        super().__init__(name)
        self.arm, self.clock, self.p, self.key = arm, clock, settle, key
        self.writes(key)
        self._samples: deque = deque()
        self._t0 = 0.0

    def initialise(self) -> None:
        self._samples = deque()
        self._t0 = self.clock.now()
        self.feedback_message = ""

    def step(self) -> Status:
        t = self.clock.now()
        w = check_wrench(self.arm.wrench(), "arm wrench")
        self._samples.append((t, w.as_array()))
        while self._samples and self._samples[0][0] < t - self.p.window_s - TIME_EPS_S:
            self._samples.popleft()
        span = t - self._samples[0][0]
        a = np.stack([s for _, s in self._samples])
        ptp = a.max(axis=0) - a.min(axis=0)
        f_spread, t_spread = float(ptp[:3].max()), float(ptp[3:].max())
        if span >= self.p.window_s - TIME_EPS_S and f_spread <= self.p.force_tol_n and t_spread <= self.p.torque_tol_nm:
            mean = a.mean(axis=0)
            self.write(self.key, Wrench(mean[:3], mean[3:]))
            self.feedback_message = f"settled after {t - self._t0:.3f} s (spread {f_spread:.3f} N, {t_spread:.4f} N·m)"
            return Status.SUCCESS
        if t - self._t0 >= self.p.timeout_s - TIME_EPS_S:
            self.feedback_message = (f"not settled within {self.p.timeout_s:g} s of cell time: spread "
                                     f"{f_spread:.3f} N (tol {self.p.force_tol_n:g}), {t_spread:.4f} N·m "
                                     f"(tol {self.p.torque_tol_nm:g}); last {w}")
            return Status.FAILURE
        self.feedback_message = f"settling: spread {f_spread:.3f} N over {span:.3f} s"
        return Status.RUNNING


class SettleOrTimeout(WaitWrenchSettled):
    """WaitWrenchSettled that, at its timeout, still writes the mean of the last window (SUCCESS) and
    sets ``flag_key`` False; True when the wrench did settle. For measurements in contact (the refinement's
    grid, the z_min probes), where one unsettled pose must not end the procedure."""

    def __init__(self, name: str, arm, clock, *, settle: params.SettleParams, key: str, flag_key: str):
        super().__init__(name, arm, clock, settle=settle, key=key)
        self.flag_key = flag_key
        self.writes(flag_key)

    def step(self) -> Status:
        status = super().step()
        if status == Status.SUCCESS:
            self.write(self.flag_key, True)
        elif status == Status.FAILURE and self._samples:
            t = self.clock.now()
            a = np.stack([s for ts, s in self._samples if ts >= t - self.p.window_s - TIME_EPS_S])
            mean = a.mean(axis=0)
            self.write(self.key, Wrench(mean[:3], mean[3:]))
            self.write(self.flag_key, False)
            self.feedback_message = "not settled at the timeout; " + self.feedback_message + "; window mean taken"
            return Status.SUCCESS
        return status


class WaitWrenchWithin(Leaf):
    """RUNNING while the arm's wrench exceeds ``limit``; SUCCESS once within it; FAILURE after ``timeout_s`` of
    cell time. For a motion that must start under a guard of ``limit`` right after a stop on a force (the
    guard would trip on the stop wrench itself)."""

    def __init__(self, name: str, arm, clock, *, limit: WrenchLimit, timeout_s: float):
        super().__init__(name)
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"{name}: timeout_s must be a positive number of s, got {timeout_s!r}")
        self.arm, self.clock, self.limit, self.timeout_s = arm, clock, limit, float(timeout_s)
        self._t0 = 0.0

    def initialise(self) -> None:
        self._t0 = self.clock.now()
        self.feedback_message = ""

    def step(self) -> Status:
        w = check_wrench(self.arm.wrench(), "arm wrench")
        waited = self.clock.now() - self._t0
        if not self.limit.exceeded_by(w):
            self.feedback_message = f"within {self.limit} after {waited:.3f} s: {w}"
            return Status.SUCCESS
        if waited >= self.timeout_s - TIME_EPS_S:
            self.feedback_message = f"still beyond {self.limit} after {self.timeout_s:g} s: {w}"
            return Status.FAILURE
        self.feedback_message = f"waiting: {w} beyond {self.limit}"
        return Status.RUNNING


class TareWrench(Leaf):
    """Take the current wrench reading as zero (before a contact motion); SUCCESS."""

    def __init__(self, name: str, arm):
        super().__init__(name)
        self.arm = arm

    def step(self) -> Status:
        self.arm.tare()
        self.feedback_message = "wrench tared"
        return Status.SUCCESS
