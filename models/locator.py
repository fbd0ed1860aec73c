"""The receptacle locator: a pi_vis that reads where the gripper is over the receptacle from the wrist image.

It finds a patch of the board around the receptacle (a template cut from one image of the insertion set) in the
camera image by normalised cross-correlation, to a fraction of a pixel, and maps that image position, with the
gripper's rotation beta and height z in F_h, to the gripper's lateral position (x, y) in F_h: a ridge-regressed
polynomial fitted on the insertion set's kinematic labels (self-supervised: the robot's poses relative to the
refined target, nothing from the sim's ground truth). Its answer does not depend on where the target says the
receptacle is, only on where the camera sees it; the query leaf (behaviours.policies.QueryPiVis) turns it into the
move to the grasp-corrected goal. The template sits right of the receptacle's opening, clear of the fingers and
the plug, whose image position changes with the grasp and would bias the match.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass, field
from itertools import combinations_with_replacement
from pathlib import Path

import cv2
import numpy as np

#: What the locator predicts (behaviours.policies: ``predicts``) and the pose inputs it reads, in this order.
PREDICTS = "gripper_in_h"
POSE_INPUTS = ("beta_h", "z_h")
#: Marks a locator checkpoint (an .npz archive) apart from a network checkpoint.
FORMAT = "vtinsert.receptacle_locator"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class LocatorConfig:
    """The locator's parameters (project, not in the paper)."""

    #: The template's box (top, left, height, width) in px of the reference image: the board right of the
    #: receptacle's opening (the mounting hole, the rim's right edge, the print) on the realsense-roi camera's
    #: 256 x 160 window, clear of the fingers and the plug at every trained grasp.
    template_box_px: tuple = (50, 145, 50, 40)
    #: Degrees of the polynomial in the standardised (u, v, beta_h, z_h) and ridge strengths tried; the pair with
    #: the least held-out error (the worse of held-out grasps and held-out beta levels, models/fit_locator.py) is
    #: kept.
    degrees: tuple = (2, 3)
    ridge_lambdas: tuple = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2)
    folds: int = 5
    #: A match whose normalised cross-correlation is below this is not the receptacle's patch (a fault).
    min_score: float = 0.5
    #: Fit on the samples without extra gripper rotation only (the paper's Vision Only (No Rot) set, Sec. V-E):
    #: the Insert phase runs after the tactile alignment, with no rotation left to servo.
    unrotated_only: bool = True

    def __post_init__(self):
        if len(self.template_box_px) != 4 or min(self.template_box_px[2:]) < 8 or min(self.template_box_px[:2]) < 0:
            raise ValueError(f"locator template_box_px: expected (top, left, height, width) with a box of at least "
                             f"8 x 8 px, got {self.template_box_px}")
        if not self.degrees or not all(1 <= d <= 5 for d in self.degrees):
            raise ValueError(f"locator degrees: expected values in 1..5, got {self.degrees}")
        if not self.ridge_lambdas or min(self.ridge_lambdas) <= 0:
            raise ValueError(f"locator ridge_lambdas: expected positive values, got {self.ridge_lambdas}")
        if self.folds < 2:
            raise ValueError(f"locator folds: expected at least 2, got {self.folds}")
        if not 0 < self.min_score < 1:
            raise ValueError(f"locator min_score: expected a value in (0, 1), got {self.min_score}")


def grey(image_rgb: np.ndarray) -> np.ndarray:
    """uint8 (H, W, 3) RGB -> float32 (H, W) grey."""
    return cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)


def _parabola(a: float, b: float, c: float) -> float:
    den = a - 2.0 * b + c
    return 0.0 if den == 0 else 0.5 * (a - c) / den


def match(image_grey: np.ndarray, template: np.ndarray) -> tuple:
    """(u, v, score, inside): where ``template``'s top-left corner matches best in ``image_grey`` (px, refined to a
    fraction of a pixel by a parabola through the peak and its neighbours), its normalised cross-correlation, and
    whether the peak lies inside the search range (a peak on its edge may be cut off)."""
    r = cv2.matchTemplate(image_grey, template, cv2.TM_CCOEFF_NORMED)
    _, score, _, (x, y) = cv2.minMaxLoc(r)
    inside = 0 < x < r.shape[1] - 1 and 0 < y < r.shape[0] - 1
    du = _parabola(r[y, x - 1], r[y, x], r[y, x + 1]) if inside else 0.0
    dv = _parabola(r[y - 1, x], r[y, x], r[y + 1, x]) if inside else 0.0
    return x + du, y + dv, float(score), bool(inside)


def poly_features(z: np.ndarray, degree: int) -> np.ndarray:
    """(N, D) -> (N, terms): 1 and every monomial of the columns up to ``degree``."""
    cols = [np.ones(len(z))]
    for k in range(1, degree + 1):
        for c in combinations_with_replacement(range(z.shape[1]), k):
            cols.append(np.prod(z[:, list(c)], axis=1))
    return np.stack(cols, axis=1)


def predict_poly(f: np.ndarray, mean, std, lo, hi, coef: np.ndarray, degree: int) -> np.ndarray:
    """(N, 4) features -> (N, 2): held in [lo, hi] (the training range: a polynomial does not extrapolate),
    standardised, through the polynomial ``coef``."""
    return poly_features((np.clip(f, lo, hi) - mean) / std, degree) @ coef


def ridge(X: np.ndarray, Y: np.ndarray, lam: float) -> np.ndarray:
    """Least squares with an L2 penalty ``lam`` per sample on every coefficient but the intercept."""
    P = lam * len(X) * np.eye(X.shape[1])
    P[0, 0] = 0.0
    return np.linalg.solve(X.T @ X + P, X.T @ Y)


@dataclass
class ReceptacleLocator:
    """A fitted locator: the template, the feature scaling and range, and the polynomial's coefficients."""

    template: np.ndarray  # float32 (h, w) grey
    feature_mean: np.ndarray  # (4,) of (u, v, beta_h, z_h)
    feature_std: np.ndarray
    feature_lo: np.ndarray  # the training range; a query outside is held at its edge
    feature_hi: np.ndarray
    coef: np.ndarray  # (terms, 2) -> (x_h, y_h) in m
    degree: int  # the polynomial's, one of config.degrees
    config: LocatorConfig
    image_shape: tuple
    meta: dict = field(default_factory=dict)

    predicts = PREDICTS
    pose_inputs = POSE_INPUTS

    def features(self, image_rgb: np.ndarray, beta_h: float, z_h: float) -> tuple:
        """((u, v, beta_h, z_h), score, inside) of one image."""
        u, v, score, inside = match(grey(image_rgb), self.template)
        return np.array([u, v, beta_h, z_h]), score, inside

    def predict_features(self, f: np.ndarray) -> np.ndarray:
        """(N, 4) features -> (N, 2) gripper (x_h, y_h) in m."""
        return predict_poly(f, self.feature_mean, self.feature_std, self.feature_lo, self.feature_hi, self.coef,
                            self.degree)

    def __call__(self, camera_image: np.ndarray, pose) -> tuple:
        """(x_h_m, y_h_m, 0.0): the gripper's lateral position in F_h that the image says, from ``pose`` =
        (beta_h, z_h). ValueError for an image of another shape or when the receptacle's patch is not in view."""
        if (not isinstance(camera_image, np.ndarray) or camera_image.dtype != np.uint8
                or camera_image.shape != tuple(self.image_shape)):
            got = f"{camera_image.dtype} {camera_image.shape}" if isinstance(camera_image, np.ndarray) else type(camera_image)
            raise ValueError(f"receptacle locator: expected a uint8 image of shape {tuple(self.image_shape)} (the "
                             f"training images'), got {got}")
        beta_h, z_h = (float(p) for p in pose)
        f, score, inside = self.features(camera_image, beta_h, z_h)
        if score < self.config.min_score or not inside:
            raise ValueError(f"receptacle locator: the receptacle's patch is not in view (best match {score:.2f} at "
                             f"u={f[0]:.1f}, v={f[1]:.1f} px{'' if inside else ', on the edge of the image'}; expected "
                             f"a correlation >= {self.config.min_score:g} inside the image)")
        x, y = self.predict_features(f[None])[0]
        return float(x), float(y), 0.0

    def save(self, path) -> Path:
        """Write an .npz archive (no pickles) that :func:`load_locator` reads."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        header = {"format": FORMAT, "format_version": FORMAT_VERSION, "config": asdict(self.config), "degree": self.degree,
                  "image_shape": list(self.image_shape), "meta": self.meta}
        with open(path, "wb") as fh:
            np.savez(fh, header=np.array(json.dumps(header)), template=self.template.astype(np.float32),
                     feature_mean=self.feature_mean, feature_std=self.feature_std, feature_lo=self.feature_lo,
                     feature_hi=self.feature_hi, coef=self.coef)
        return path


def is_locator_file(path) -> bool:
    """Whether ``path`` is a locator checkpoint (an .npz archive with the locator's header)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return "header" in z.files and json.loads(str(z["header"])).get("format") == FORMAT
    except Exception:  # noqa: BLE001  (not an archive at all: not a locator)
        return False


def load_locator(path) -> ReceptacleLocator:
    """The locator saved at ``path``; ValueError naming the file when it is not one or is damaged."""
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["header"]))
            if header.get("format") != FORMAT or header.get("format_version") != FORMAT_VERSION:
                raise ValueError(f"not a version-{FORMAT_VERSION} {FORMAT} archive")
            c = header["config"]
            config = LocatorConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in c.items()})
            arrays = {k: np.asarray(z[k], dtype=float) for k in ("feature_mean", "feature_std", "feature_lo",
                                                                  "feature_hi", "coef")}
            template = np.asarray(z["template"], dtype=np.float32)
            degree = int(header["degree"])
    except (OSError, EOFError, KeyError, ValueError, TypeError, zipfile.BadZipFile) as e:
        raise ValueError(f"{path}: not a usable receptacle locator ({e})") from None
    terms = poly_features(np.zeros((1, 4)), degree).shape[1]
    if arrays["coef"].shape != (terms, 2) or template.ndim != 2:
        raise ValueError(f"{path}: not a usable receptacle locator (coefficients {arrays['coef'].shape}, expected "
                         f"({terms}, 2))")
    return ReceptacleLocator(template, degree=degree, config=config, image_shape=tuple(header["image_shape"]),
                             meta=header.get("meta", {}), **arrays)
