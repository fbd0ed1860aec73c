"""Policies for the execution trees: the adapter from models.inference to behaviours' policy protocols,
the shipped-checkpoint lookup, and the stand-ins (dry runs and tests only).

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

from pathlib import Path
from typing import Tuple

import numpy as np

from behaviours.policies import ConstantTactilePolicy, ProportionalVisualPolicy

#: The shipped checkpoints' folder (relative to the project root).
DEFAULT_CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "models" / "checkpoints"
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
