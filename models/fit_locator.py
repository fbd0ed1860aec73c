"""Fit the receptacle locator (models/locator.py) on an insertion set and report its error on held-out grasps.

python models/fit_locator.py --data recordings/insert --out models/checkpoints/pi_vis_locator.npz

The reference image is chosen from the set by kinematics alone: the grasp nearest the reference grasp (x = 0,
beta = 0), at the layer nearest the middle of the set's heights, at the translation nearest the goal. Every sample
is matched against the template cut from it; the polynomial's degree and ridge strength are chosen by
cross-validation with whole grasps held out and with each inner level of the grasps' beta held out (the worse of
the two decides: paper45's grasps lie between the collection's beta levels), and the held-out figures
(``meta["heldout"]``: "grasps", "beta_levels") are those of that choice. A sample whose
match fails (the patch out of view at the far translations) is left out of the fit and counted.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: python models/fit_locator.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from models.config import field_type
from models.locator import LocatorConfig, ReceptacleLocator, grey, match, poly_features, predict_poly, ridge
from recordings import open_dataset

#: Samples read from the store at a time.
READ_CHUNK = 512
#: Bins of the commanded lateral distance from the goal (mm) for the held-out report.
DISTANCE_BINS_MM = (0.0, 1.0, 3.0, 5.1, 8.0)


def reference_index(offset_cmd: np.ndarray, grasp_xzb: np.ndarray, index: np.ndarray) -> int:
    """The reference sample among ``index``: grasp nearest x = 0, beta = 0; then height nearest the middle of the
    heights; then translation nearest the goal (all from the commanded offsets)."""
    g = np.hypot(grasp_xzb[index, 0] / 3e-3, grasp_xzb[index, 2] / 0.2)
    index = index[g <= g.min() + 1e-9]
    dh = np.abs(offset_cmd[index, 2] - np.median(np.unique(offset_cmd[:, 2])))
    index = index[dh <= dh.min() + 1e-9]
    return int(index[np.argmin(np.hypot(offset_cmd[index, 0], offset_cmd[index, 1]))])


def read_set(ds, config: LocatorConfig) -> dict:
    """The arrays the fit needs (the unrotated samples when ``config.unrotated_only``)."""
    needed = ("camera_rgb", "offset_cmd", "grasp_xzb", "grasp_id", "x_h_m", "y_h_m", "z_h_m", "beta_h_rad")
    missing = [k for k in needed if k not in ds.specs]
    if ds.kind != "insert" or missing:
        raise ValueError(f"{ds.path}: expected an insertion set with {needed}; kind {ds.kind!r}, missing {missing}")
    n = len(ds)
    cols = {k: np.asarray(ds.read(k), dtype=float) for k in needed[1:]}
    keep = np.flatnonzero(cols["offset_cmd"][:, 3] == 0.0) if config.unrotated_only else np.arange(n)
    if len(keep) == 0:
        raise ValueError(f"{ds.path}: no samples to fit on")
    out = {k: v[keep] for k, v in cols.items()}
    out["index"] = keep
    return out


def features_of(ds, s: dict, template: np.ndarray, min_score: float) -> tuple:
    """(features (N, 4), ok (N,)) of the samples in ``s``: the match position, beta_h, z_h; ok where it matched
    inside the image with a correlation of at least ``min_score``."""
    n = len(s["index"])
    f, ok = np.zeros((n, 4)), np.zeros(n, dtype=bool)
    f[:, 2], f[:, 3] = s["beta_h_rad"], s["z_h_m"]
    for a in range(0, n, READ_CHUNK):
        idx = s["index"][a:a + READ_CHUNK]
        lo, hi = int(idx.min()), int(idx.max()) + 1
        block = ds.read("camera_rgb", lo, hi)
        for j, i in enumerate(idx):
            u, v, score, inside = match(grey(block[i - lo]), template)
            f[a + j, :2], ok[a + j] = (u, v), inside and score >= min_score
    return f, ok


def _fit_on(f: np.ndarray, y: np.ndarray, degree: int, lam: float) -> tuple:
    mean, std = f.mean(axis=0), f.std(axis=0)
    std = np.where(std > 0, std, 1.0)
    return mean, std, ridge(poly_features((f - mean) / std, degree), y, lam)


def grasp_folds(grasp_id: np.ndarray, folds: int, seed: int) -> list:
    """Boolean masks of the held-out samples: whole grasps, ``folds`` groups of a seeded shuffle."""
    grasps = np.random.default_rng(seed).permutation(np.unique(grasp_id))
    return [np.isin(grasp_id, grasps[k::folds]) for k in range(folds)]


def beta_level_folds(grasp_beta: np.ndarray) -> list:
    """Boolean masks holding out one inner level of the grasps' beta at a time (the outer two are kept: a fit does
    not extrapolate): what an unseen grasp between the trained levels (paper45's +-pi/20, +-pi/40) asks."""
    levels = np.unique(np.round(grasp_beta, 6))
    return [np.isclose(grasp_beta, b, atol=1e-6) for b in levels[1:-1]]


def heldout(f, y, folds: list, dist_mm, degree: int, lam: float) -> dict:
    """Cross-validated errors (mm) over ``folds`` (masks of held-out samples): mean norm, mean |x|, mean |y|, p95
    norm, and per bin of the distance from the goal."""
    res = np.full_like(y, np.nan)
    for val in folds:
        mean, std, coef = _fit_on(f[~val], y[~val], degree, lam)
        res[val] = predict_poly(f[val], mean, std, f[~val].min(axis=0), f[~val].max(axis=0), coef,
                                degree) - y[val]
    tested = ~np.isnan(res[:, 0])
    res, dist_mm = res[tested], dist_mm[tested]
    e = np.hypot(res[:, 0], res[:, 1]) * 1e3
    out = {"mean_mm": float(e.mean()), "x_mm": float(np.abs(res[:, 0]).mean() * 1e3),
           "y_mm": float(np.abs(res[:, 1]).mean() * 1e3), "p95_mm": float(np.percentile(e, 95)),
           "max_mm": float(e.max()), "samples": int(len(e)), "by_distance_mm": []}
    edges = DISTANCE_BINS_MM
    for lo_, hi_ in zip(edges[:-1], edges[1:]):
        m = (dist_mm >= lo_) & (dist_mm < hi_)
        if m.any():
            out["by_distance_mm"].append({"from": lo_, "to": hi_, "samples": int(m.sum()), "mean_mm": float(e[m].mean()),
                                          "x_mm": float(np.abs(res[m, 0]).mean() * 1e3),
                                          "y_mm": float(np.abs(res[m, 1]).mean() * 1e3)})
    return out


def fit(ds, config: LocatorConfig, seed: int = 0, say=print) -> ReceptacleLocator:
    """The locator fitted on ``ds`` with its held-out report in ``meta``."""
    s = read_set(ds, config)
    ref = reference_index(s["offset_cmd"], s["grasp_xzb"], np.arange(len(s["index"])))
    image = ds.read("camera_rgb", int(s["index"][ref]), int(s["index"][ref]) + 1)[0]
    t, l, h, w = config.template_box_px
    if t + h > image.shape[0] or l + w > image.shape[1]:
        raise ValueError(f"locator template_box_px {config.template_box_px}: does not fit the {image.shape[1]}x"
                         f"{image.shape[0]} px images of {ds.path}")
    template = grey(image)[t:t + h, l:l + w].copy()
    t0 = time.perf_counter()
    f, ok = features_of(ds, s, template, config.min_score)
    say(f"[locator] {len(ok)} samples, {ok.sum()} matched ({(~ok).sum()} with the patch out of view), "
        f"{len(np.unique(s['grasp_id']))} grasps; matching {1e3 * (time.perf_counter() - t0) / len(ok):.2f} ms/image")
    y = np.stack([s["x_h_m"], s["y_h_m"]], axis=1)
    dist = np.hypot(s["offset_cmd"][:, 0], s["offset_cmd"][:, 1]) * 1e3
    f, y, gid, dist = f[ok], y[ok], s["grasp_id"][ok].astype(int), dist[ok]
    by_grasp, by_beta = grasp_folds(gid, config.folds, seed), beta_level_folds(s["grasp_xzb"][ok, 2])
    reports = {(deg, lam): {"grasps": heldout(f, y, by_grasp, dist, deg, lam),
                            "beta_levels": heldout(f, y, by_beta, dist, deg, lam) if by_beta else None}
               for deg in config.degrees for lam in config.ridge_lambdas}
    for (deg, lam), r in reports.items():
        for what, q in r.items():
            if q is not None:
                say(f"[locator] degree {deg}, ridge {lam:g}, held-out {what.replace('_', ' ')}: {q['mean_mm']:.3f} mm "
                    f"(x {q['x_mm']:.3f}, y {q['y_mm']:.3f}, p95 {q['p95_mm']:.3f})")
    deg, lam = min(reports, key=lambda k: max(q["mean_mm"] for q in reports[k].values() if q is not None))
    mean, std, coef = _fit_on(f, y, deg, lam)
    meta = {"dataset": {"path": str(ds.path), "dataset_id": ds.dataset_id, "samples": int(len(ds)),
                        "fitted_samples": int(len(f)), "unmatched_samples": int((~ok).sum()),
                        "grasps": int(len(np.unique(gid)))},
            "reference_sample": int(s["index"][ref]), "degree": deg, "ridge_lambda": lam, "seed": seed,
            "heldout": reports[(deg, lam)], "camera": ds.metadata.get("camera"),
            "calibration": ds.metadata.get("calibration")}
    return ReceptacleLocator(template, mean, std, f.min(axis=0), f.max(axis=0), coef, deg, config,
                             tuple(image.shape), meta)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, type=Path, help="insertion set (recordings/NAME)")
    p.add_argument("--out", required=True, type=Path, help="locator file (.npz)")
    p.add_argument("--seed", type=int, default=0, help="seed of the grasps' assignment to folds")
    for fld in dataclasses.fields(LocatorConfig):
        p.add_argument("--" + fld.name.replace("_", "-"), type=field_type(fld.default), default=fld.default,
                       help=f"default: {fld.default}")
    args = p.parse_args(argv)
    if not args.data.exists():
        p.error(f"--data {args.data}: no such dataset store")
    try:
        config = LocatorConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(LocatorConfig)})
        locator = fit(open_dataset(args.data), config, args.seed)
    except ValueError as e:
        p.error(str(e))
    locator.meta["command"] = " ".join(["python", "models/fit_locator.py", *(argv or sys.argv[1:])])
    locator.save(args.out)
    args.out.with_suffix(".eval.json").write_text(json.dumps(locator.meta["heldout"], indent=1) + "\n")
    print(f"[locator] degree {locator.degree}, ridge {locator.meta['ridge_lambda']:g}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
