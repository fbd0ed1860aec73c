"""Policies for the execution trees: the adapter from models.inference to behaviours' policy protocols,
the shipped-checkpoint lookup, the stand-ins (dry runs and tests only), and the policy options that
trees/execute_insert.py and trees/evaluate.py share.

``models.inference`` offers ``TacPolicy.predict(tactile_rgb_uint8) -> (x_m, z_m, beta_rad)`` and
``VisPolicy.predict(camera_rgb_uint8, beta_rad, x_m, y_m) -> (dx_m, dy_m, dbeta_rad)``; the behaviours
(``QueryPiTac``, ``QueryPiVis``) call a ``TactilePolicy`` ``f(tactile_image)`` and a ``VisualPolicy``
``f(camera_image, (beta_rad, x_m, y_m))`` (the gripper relative to its goal, ``behaviours.policies.gripper_from_goal``). :class:`TacAdapter` and :class:`VisAdapter` bridge the two.

Checkpoints are looked up in a folder (default ``models/checkpoints/``): ``pi_tac.pt`` and ``pi_vis.pt``
(the names models/README.md uses). A missing folder or file is :class:`NoCheckpoints`, whose message
says what is missing and how to make it; the command-line tools turn it into exit status 2.

The stand-ins (``behaviours.policies.ConstantTactilePolicy`` predicting the zero grasp and
``ProportionalVisualPolicy`` servoing the gripper's (x, y) in F_h to zero) ignore the images: they
exercise the tree, never the method. Numbers obtained with them are not policy results.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable, Optional, Tuple

import numpy as np

from behaviours.calibration import SHIPPED_CHECKPOINT_DIR, calibration_refine_params, ensure_sim_state
from behaviours.policies import ConstantTactilePolicy, ProportionalVisualPolicy

#: The shipped checkpoints' folder (models/checkpoints).
DEFAULT_CHECKPOINT_DIR = SHIPPED_CHECKPOINT_DIR
#: File names inside that folder.
TAC_FILENAME = "pi_tac.pt"
VIS_FILENAME = "pi_vis.pt"
#: How a record names the policy that produced it.
STANDIN_LABEL = "standin (dry run: ConstantTactilePolicy(0, 0, 0) + ProportionalVisualPolicy; ignores images)"


class NoCheckpoints(FileNotFoundError):
    """The checkpoint folder or one of its two checkpoints is missing."""


class TacAdapter:
    """A ``models.inference.TacPolicy`` as a ``behaviours.policies.TactilePolicy``."""

    def __init__(self, policy):
        self.policy = policy
        self.calls = 0

    def __call__(self, tactile_image: np.ndarray) -> Tuple[float, float, float]:
        self.calls += 1
        x, z, beta = self.policy.predict(tactile_image)
        return float(x), float(z), float(beta)


class VisAdapter:
    """A ``models.inference.VisPolicy`` as a ``behaviours.policies.VisualPolicy``."""

    def __init__(self, policy):
        self.policy = policy
        self.calls = 0

    def __call__(self, camera_image: np.ndarray, gripper_pose) -> Tuple[float, float, float]:
        self.calls += 1
        beta, x, y = gripper_pose
        dx, dy, db = self.policy.predict(camera_image, float(beta), float(x), float(y))
        return float(dx), float(dy), float(db)


def checkpoint_paths(directory=None) -> Tuple[Path, Path]:
    """(pi_tac, pi_vis) checkpoint paths in ``directory``, or NoCheckpoints saying what is missing."""
    d = Path(directory) if directory is not None else DEFAULT_CHECKPOINT_DIR
    how = ("train them with models/train.py (see models/README.md), or pass --checkpoints DIR; "
           "for a dry run of the tree without a policy use --policy standin")
    if not d.is_dir():
        raise NoCheckpoints(f"no checkpoint folder {d}: {how}")
    tac, vis = d / TAC_FILENAME, d / VIS_FILENAME
    missing = [p.name for p in (tac, vis) if not p.is_file()]
    if missing:
        raise NoCheckpoints(f"{d}: missing {', '.join(missing)} (found: "
                            f"{sorted(p.name for p in d.glob('*.pt')) or 'no .pt files'}): {how}")
    return tac, vis


def has_checkpoints(directory=None) -> bool:
    try:
        checkpoint_paths(directory)
        return True
    except NoCheckpoints:
        return False


def load_policies(directory=None, threads=None):
    """(pi_tac, pi_vis, description) from the checkpoints in ``directory`` (NoCheckpoints if absent), run with
    ``threads`` intra-op threads (None: models.inference.DEFAULT_THREADS)."""
    tac_path, vis_path = checkpoint_paths(directory)
    from models.inference import DEFAULT_THREADS, TacPolicy, VisPolicy  # torch only when real policies are asked for

    n = DEFAULT_THREADS if threads is None else threads
    return (TacAdapter(TacPolicy(tac_path, threads=n)), VisAdapter(VisPolicy(vis_path, threads=n)),
            f"checkpoints {tac_path} + {vis_path}")


def standin_policies(gain: float = 0.5):
    """(pi_tac, pi_vis, description): the image-blind stand-ins (dry runs and tests only)."""
    return ConstantTactilePolicy(0.0, 0.0, 0.0), ProportionalVisualPolicy(gain), STANDIN_LABEL


# --- the procedures' policy options (trees/execute_insert.py, trees/evaluate.py) ------------------------------
class CameraMismatch(ValueError):
    """pi_vis was trained on camera images of another size than the sim camera renders."""


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


def add_policy_args(parser: argparse.ArgumentParser) -> None:
    """The options of the policies, the cell state they run against and the target noise given to them."""
    parser.add_argument("--checkpoints", metavar="DIR", default=None,
                        help="folder with pi_tac.pt and pi_vis.pt (default models/checkpoints)")
    parser.add_argument("--policy-threads", type=positive_int, default=None, metavar="N",
                        help="torch intra-op threads of the policies (default: the cores, at most 4); give 1 to each "
                             "of several processes sharing the cores, which otherwise slow each other down")
    parser.add_argument("--policy", choices=("checkpoints", "standin"), default="checkpoints",
                        help="'standin': DRY RUN with image-blind stand-in policies (tests the tree, never the "
                             "method; its numbers are not policy results)")
    parser.add_argument("--state", metavar="DIR", default=None,
                        help="folder of the cell state file (default recordings/<cell>/)")
    parser.add_argument("--teach-grasp", metavar="X_MM,Z_MM,BETA_RAD", default=None,
                        help="sim only, when the cell state must be computed: the grasp (from the sim's reference "
                             "grasp) at which the target is taught (default: recordings.cell_state.SIM_TEACH_GRASP)")
    parser.add_argument("--target-noise-mm", type=float, default=0.0, metavar="R",
                        help="uniform +-R mm noise on x and y of the target given to the policies (Sec. VI-B)")


def check_target_noise(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """--target-noise-mm must be a number >= 0 (else bad usage, exit 2)."""
    if args.target_noise_mm < 0 or not math.isfinite(args.target_noise_mm):
        parser.error(f"--target-noise-mm: expected a number >= 0, got {args.target_noise_mm}")


def sim_camera_mismatch(args: argparse.Namespace, pi_vis) -> Optional[str]:
    """Why pi_vis cannot read the sim camera's images (its training images had another size), or None.
    Without --sim-camera-px, the sim camera is set to render the size pi_vis was trained on."""
    from trees import cli

    trained = getattr(getattr(pi_vis, "policy", None), "image_shape", None)
    if args.driver != "sim" or trained is None:
        return None
    if getattr(args, "sim_camera_px", None) is None:
        args.sim_camera_px = (int(trained[1]), int(trained[0]))
    rendered = cli.sim_camera_shape(args)
    if tuple(trained) == rendered:
        return None
    return (f"pi_vis was trained on {trained[1]}x{trained[0]} px camera images; the sim camera renders "
            f"{rendered[1]}x{rendered[0]}: pass --sim-camera-px {trained[1]},{trained[0]}")


def get_policies(args: argparse.Namespace):
    """(pi_tac, pi_vis, description) as --policy, --checkpoints and --policy-threads ask; NoCheckpoints when they
    are missing, CameraMismatch when pi_vis cannot read the sim camera's images (see sim_camera_mismatch)."""
    if args.policy == "standin":
        pi_tac, pi_vis, desc = standin_policies()
    else:
        pi_tac, pi_vis, desc = load_policies(args.checkpoints, args.policy_threads)
    mismatch = sim_camera_mismatch(args, pi_vis)
    if mismatch:
        raise CameraMismatch(mismatch)
    return pi_tac, pi_vis, desc


def warn_if_state_differs(args: argparse.Namespace, state, warn: Callable[[str], None]) -> None:
    """``warn`` when the checkpoints are shipped with another refined target than the cell state's."""
    if args.policy != "checkpoints":
        return
    from models.ship import state_mismatch

    why = state_mismatch(Path(args.checkpoints) if args.checkpoints else DEFAULT_CHECKPOINT_DIR, state)
    if why:
        warn(f"WARNING: {why}")


def sim_cell_state(args: argparse.Namespace, teach_grasp: Optional[tuple], say: Callable[[str], None]):
    """(state, path): the sim's cell state in ``--state`` for these policies: loaded when complete, else calibrated
    once (taught at ``teach_grasp``, default SIM_TEACH_GRASP) and refined as the checkpoints' own state was, so that
    T~_R_h is the target their labels are relative to. CellStateError or CalibrationFailed when it cannot be."""
    return ensure_sim_state(args.state, print_fn=say, teach_grasp=teach_grasp, refine_params=(
        calibration_refine_params(args.checkpoints) if args.policy == "checkpoints" else None))
