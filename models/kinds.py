"""What each policy reads from its dataset: image, pose inputs, targets (names from recordings.specs)."""
from __future__ import annotations

import dataclasses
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
    #: Per target column, the pose column whose negation is its baseline (None: no baseline, the network
    #: predicts that target itself): the network predicts the residual (models.normalisation.Normalisation). pi_vis (project, not in the paper): the action is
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


#: pi_vis's pose inputs by name (``ModelConfig.vis_pose_inputs``), each the dataset array it reads (times
#: ``pose_sign``: the gripper relative to its goal, behaviours.policies.gripper_from_goal). The default, the
#: paper's Sec. IV-C2 input, is all three; the paper's Vision Only (No Rot) model of Sec. V-E reads beta only.
VIS_POSE_INPUTS = {"beta": "dbeta_rad", "x": "dx_m", "y": "dy_m"}
DEFAULT_VIS_POSE_INPUTS = ("beta", "x", "y")


def configured_kind(kind: PolicyKind, config=None) -> PolicyKind:
    """``kind`` with the pose inputs a configuration names (a ModelConfig or its dict, e.g. a checkpoint's
    ``meta["config"]``; a config without ``vis_pose_inputs``, made before the option, takes all three): for pi_vis,
    the pose keys of ``vis_pose_inputs`` in that order, and the baseline of each target from its own pose column
    where the inputs have it (none for dx, dy without x, y: the network predicts them from the image)."""
    if kind.name != "vis":
        return kind
    c = config if isinstance(config, dict) else dataclasses.asdict(config) if config is not None else {}
    names = tuple(c.get("vis_pose_inputs", DEFAULT_VIS_POSE_INPUTS))
    unknown = [n for n in names if n not in VIS_POSE_INPUTS]
    if unknown or len(set(names)) != len(names):
        raise ValueError(f"vis_pose_inputs {names!r}: expected distinct names among {tuple(VIS_POSE_INPUTS)}")
    pose_keys = tuple(VIS_POSE_INPUTS[n] for n in names)
    base = tuple(pose_keys.index(t) if t in pose_keys else None for t in kind.target_keys)
    return dataclasses.replace(kind, pose_keys=pose_keys,
                               baseline_from_pose=base if any(b is not None for b in base) else ())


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
