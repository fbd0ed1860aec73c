"""What each policy reads from its dataset: image, pose inputs, targets (names from recordings.specs)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PolicyKind:
    """The dataset kind a policy trains on and the array names it uses."""

    name: str
    dataset_kind: str
    image_key: str
    target_keys: tuple
    #: Low-dimensional inputs concatenated to the image latent, in this order, times ``pose_sign``.
    pose_keys: tuple = ()
    pose_sign: float = 1.0
    #: Per target column, the pose column whose negation is its baseline: the network predicts the
    #: residual (models.normalisation.Normalisation). pi_vis (project, not in the paper): the action is
    #: "back to the goal" (-pose) plus what the image says the goal is off by; trained on 12 grasps, a
    #: plain regression of the action let grasp-specific image features swamp the pose input on held-out
    #: grasps (validation loss 1.7-2.8 against 0.05 in training).
    baseline_from_pose: tuple = ()
    #: Arrays whose Euclidean norm is the gripper-to-target distance (for binned errors; pi_vis: the lateral
    #: distance to its goal, what the servo closes).
    distance_keys: tuple = ()


KINDS = {
    "tac": PolicyKind("tac", "align", "tactile_rgb", ("x_m", "z_m", "beta_rad")),
    "vis": PolicyKind("vis", "insert", "camera_rgb", ("dx_m", "dy_m", "dbeta_rad"),
                      # the gripper relative to its goal = minus the label (behaviours.policies.gripper_from_goal)
                      pose_keys=("dbeta_rad", "dx_m", "dy_m"), pose_sign=-1.0, baseline_from_pose=(1, 2, 0),
                      distance_keys=("dx_m", "dy_m")),
}


def get_kind(name: str) -> PolicyKind:
    """The policy kind ``tac`` or ``vis``; ValueError naming the bad one."""
    if name not in KINDS:
        raise ValueError(f"policy kind {name!r}: expected one of {sorted(KINDS)}")
    return KINDS[name]


def kind_for_dataset(dataset_kind: str) -> PolicyKind:
    """The policy kind that trains on datasets of ``dataset_kind``; ValueError if none does."""
    for kind in KINDS.values():
        if kind.dataset_kind == dataset_kind:
            return kind
    raise ValueError(f"dataset kind {dataset_kind!r}: no policy trains on it "
                     f"(expected one of {sorted(k.dataset_kind for k in KINDS.values())})")
