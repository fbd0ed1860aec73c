"""Check a real cell: validate its cell file, connect to each device, report what it reads, save frames.

    python -m trees.check_cell --cell drivers/cells/mycell.toml [--out DIR] [--jog-up-mm MM]

Where the cell file sets a camera window (``camera.window_*``), the camera frame is saved whole and as that window,
cut from the same frame: what the policy reads, to check that the receptacle's end and the board beside it are in it.

Nothing moves unless ``--jog-up-mm`` is given: then the TCP goes up that far in F_R and back, slowly,
under a low force limit, inside the workspace box; Ctrl-C or SIGTERM stops the arm where it is. Exit status:
0 every device answered, 1 a device or its library failed (the message names it), 2 bad usage or a malformed
cell file (the message names the field), 130 / 143 interrupted. The report also goes to
``DIR/check_cell.log``.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

import cv2

from drivers import frames
from drivers.camera_window import crop_window, window_intrinsics
from drivers.cell_file import CellFileError, CellSettings, load_cell_file
from drivers.hardware import open_arm_and_gripper, open_camera, open_tactile
from drivers.hw_clock import RealTimeClock
from drivers.protocol import Frame, MotionStatus, WrenchLimit
from trees import cli, params_cli

#: Default folder for the saved frames.
DEFAULT_OUT = Path("recordings") / "check_cell"
#: The jog's force limit, N, speed scale, and how long each leg may take, s.
JOG_LIMIT = WrenchLimit(force_n=10.0, torque_nm=2.0)
JOG_SPEED_SCALE = 0.1
JOG_TIMEOUT_S = 15.0
#: Period at which the jog's motion state is polled, s.
POLL_PERIOD_S = 0.01

_log = logging.getLogger("vtinsert.check_cell")


def _save_rgb(path: Path, rgb) -> None:
    cv2.imwrite(str(path), rgb[..., ::-1])
    _log.info(f"  saved {path} ({rgb.shape[1]}x{rgb.shape[0]})")


def _leg(arm, clock: RealTimeClock, start) -> object:
    """Start a jog leg (``start()``) and wait for it; the arm is stopped whenever the leg does not end by itself
    (its timeout, an interruption, an error while it moves, or while its state is read). Its final state."""
    state = None
    try:
        start()
        t0_s = clock.now()
        while not arm.motion_state().terminal and clock.now() - t0_s < JOG_TIMEOUT_S:
            clock.advance(POLL_PERIOD_S)
        state = arm.motion_state()
    finally:
        if state is None or not state.terminal:
            arm.stop()
    return state


def _jog(arm, clock: RealTimeClock, up_m: float) -> None:
    """Up ``up_m`` along z of F_R, then back to the pose it started from, but only after a leg up that ended
    DONE: a leg stopped partway (its timeout, the reflex) does not return by the full distance."""
    T_start = arm.pose()
    up = _leg(arm, clock, lambda: arm.move_by(frames.translation(0.0, 0.0, up_m), Frame.ROBOT, JOG_LIMIT,
                                              speed_scale=JOG_SPEED_SCALE))
    _log.info(f"  jog {up_m * 1000:+.1f} mm along z of F_R: {up.status.value} {up.reason}")
    if up.status != MotionStatus.DONE:
        _log.info("  the leg up did not end DONE: no return; the arm holds where it stopped")
        return
    back = _leg(arm, clock, lambda: arm.move_to(T_start, JOG_LIMIT, speed_scale=JOG_SPEED_SCALE))
    _log.info(f"  jog back to the start pose: {back.status.value} {back.reason}")


def _check_arm(settings: CellSettings, clock: RealTimeClock, jog_up_m: float):
    arm, gripper = open_arm_and_gripper(settings, clock)
    p, q = frames.to_pos_quat(arm.pose())
    _log.info(f"  TCP pose T_R_G: p = {p.round(4)} m, q(xyzw) = {q.round(4)}")
    _log.info(f"  wrench in F_G (untared): {arm.wrench()}")
    _log.info(f"  gripper width: {gripper.width() * 1000:.1f} mm, holding: {gripper.is_holding()}")
    if jog_up_m > 0:
        arm.tare()
        _jog(arm, clock, jog_up_m)
    return arm


def _check_tactile(settings: CellSettings, out: Path):
    tactile = open_tactile(settings)
    _save_rgb(out / f"tactile_{settings.digit.serial}.png", tactile.read())
    _log.info("  check the orientation: a press near the fingertip must show in the bottom rows")
    return tactile


def _check_camera(settings: CellSettings, out: Path):
    c = settings.camera
    camera = open_camera(dataclasses.replace(settings, camera=dataclasses.replace(
        c, window_origin_px=None, window_size_px=None)))  # the whole frame; its window is cut from it below
    _log.info(f"  intrinsics: {camera.intrinsics}")
    rgb = camera.read()
    _save_rgb(out / f"camera_{c.serial}.png", rgb)
    if c.window_size_px is not None:
        window = (c.window_origin_px, c.window_size_px)
        k = window_intrinsics(camera.intrinsics, *window)
        _log.info(f"  window at {c.window_origin_px} px, what the policy reads: {k}")
        _save_rgb(out / f"camera_{c.serial}_window.png", crop_window(rgb, *window))
    return camera


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cell", required=True, help="the cell file (TOML), e.g. drivers/cells/example.toml")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"where frames go (default {DEFAULT_OUT})")
    parser.add_argument("--jog-up-mm", type=cli.non_negative_float, default=0.0,
                        help="move the TCP up this far and back, mm, >= 0 (default 0: nothing moves)")
    args = parser.parse_args(argv)
    try:
        settings = load_cell_file(args.cell)
    except CellFileError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    log = params_cli.setup_logging("check_cell", args.out)
    log.info(f"cell file {settings.path}: valid ({settings.name})")
    clock = RealTimeClock()
    checks = (("robot", f"Franka at {settings.robot.host}", lambda: _check_arm(settings, clock, args.jog_up_mm / 1000)),
              ("digit", f"DIGIT {settings.digit.serial}", lambda: _check_tactile(settings, args.out)),
              ("camera", f"RealSense {settings.camera.serial}", lambda: _check_camera(settings, args.out)))
    failed = []
    for key, label, check in checks:
        log.info(f"{label}:")
        try:
            device = check()
        except Exception as e:  # report every device, whatever its library raises
            log.info(f"  FAILED: {e}")
            failed.append(key)
            continue
        _close(device)
    log.info("all devices answered" if not failed else f"failed: {', '.join(failed)}")
    return 1 if failed else 0


def _close(device) -> None:
    closer = getattr(device, "close", None)
    if callable(closer):
        closer()


if __name__ == "__main__":
    sys.exit(cli.main_entry(main, "check_cell"))
