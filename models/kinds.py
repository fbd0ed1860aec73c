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
    #: Low-dimensional inputs concatenated to the image latent, in this order.
    pose_keys: tuple = ()
    #: Arrays whose Euclidean norm is the gripper-to-target distance (for binned errors).
    distance_keys: tuple = ()


KINDS = {
    "tac": PolicyKind("tac", "align", "tactile_rgb", ("x_m", "z_m", "beta_rad")),
    "vis": PolicyKind("vis", "insert", "camera_rgb", ("dx_m", "dy_m", "dbeta_rad"),
                      pose_keys=("beta_h_rad", "x_h_m", "y_h_m"), distance_keys=("x_h_m", "y_h_m", "z_h_m")),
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
