"""Projection uncertainty: analytic propagation (ours, mrcal's method) vs Monte Carlo re-calibration.

Without an analytic propagation, a user estimates how far the calibrated model can be trusted at
the image corners by re-calibrating many times with the observed corners perturbed by the
estimated noise (a parametric bootstrap with ``cv2.calibrateCamera``) and measuring the spread of
the projection. Both give the 1-sigma worst-direction projection error at the top-left corner;
the reference is mrcal 2.2's figure on the same corners (OpenCV's left*.jpg, classic corners,
OPENCV5 without outlier rejection: 21.1 px; research notes section 4b) or, on the bundled
renders, the same comparison without a mrcal reference.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from benchmarks.common import print_rows, row, timed

ROOT = Path(__file__).resolve().parents[1]
LEFT = (Path(os.environ.get("CAMOPTICS_SHARED_DATA", ROOT.parent / "shared" / "data"))
        / "calib" / "opencv_samples_left_right")  # fmt: skip


def _board(cols: int = 9, rows: int = 6, square: float = 0.025) -> np.ndarray:
    g = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float64) * square
    return np.c_[g, np.zeros(len(g))]


def _left_corners() -> list[np.ndarray] | None:
    files = sorted(LEFT.glob("left*.jpg"))
    if not files:
        return None
    out = []
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    for f in files:
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        ok, c = cv2.findChessboardCorners(g, (9, 6), cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not ok:
            return None
        out.append(cv2.cornerSubPix(g, c, (11, 11), (-1, -1), crit).reshape(-1, 2).astype(np.float64))
    return out


def _rendered_corners() -> list[np.ndarray]:
    from camoptics import data as camoptics_data

    truth = json.loads(camoptics_data.path("calib_sample", "truth.json").read_text())
    rng = np.random.default_rng(0)
    return [np.asarray(c) + rng.normal(0, 0.2, np.shape(c)) for c in truth["corners_px"]]


def _calibrate(obj: np.ndarray, imgs: list[np.ndarray], size: tuple[int, int]) -> tuple[Any, ...]:
    from camoptics.calibration.models import CameraModel

    _, K, d, rv, tv = cv2.calibrateCamera([obj.astype(np.float32)] * len(imgs),
                                          [q.astype(np.float32) for q in imgs], size, None, None)
    return CameraModel.from_opencv(size, K, d), np.array(rv).reshape(-1, 3), np.array(tv).reshape(-1, 3)


def _case(name: str, imgs: list[np.ndarray], reference: str, trials: int) -> dict[str, Any]:
    from camoptics.calibration import uncertainty as unc

    obj = _board()
    size = (640, 480)
    model, rv, tv = _calibrate(obj, imgs, size)
    tl = np.array([[0.0, 0.0]])

    def ours() -> float:
        cov = unc.parameter_covariance(model, rv, tv, [obj] * len(imgs), imgs, dof_correction=False)
        return float(unc.projection_uncertainty(cov, tl)[0])

    t_ours, s_ours = timed(ours, repeat=3)
    sigma = unc.parameter_covariance(model, rv, tv, [obj] * len(imgs), imgs, dof_correction=False).sigma_px
    projected = [model.project(obj @ cv2.Rodrigues(r)[0].T + t) for r, t in zip(rv, tv, strict=True)]

    def monte_carlo() -> float:
        rng = np.random.default_rng(1)
        errs = []
        for _ in range(trials):
            noisy = [q + rng.normal(0, sigma, q.shape) for q in projected]
            m, r2, t2 = _calibrate(obj, noisy, size)
            errs.append(unc.true_projection_error(model, rv, tv, m, r2, t2, tl)[0])
        e = np.array(errs)
        return float(math.sqrt(np.linalg.eigvalsh(np.cov(e.T)).max()))

    t_mc, s_mc = timed(monte_carlo)
    return row("projection uncertainty", f"{name}, top-left 1-sigma", t_ours,
               f"Monte Carlo re-calibration x{trials}", t_mc,
               f"{s_ours:.3g} px (ref {reference})", f"{s_mc:.3g} px")


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Rows for left*.jpg (when ../shared/data is present) and the bundled renders."""
    trials = 20 if quick else 200
    rows = []
    left = _left_corners()
    if left is not None:
        rows.append(_case("left*.jpg classic, opencv5", left, "mrcal 21.1 px", trials))
    rows.append(_case("bundled renders + 0.2 px noise, opencv5", _rendered_corners(), "-", trials))
    return rows


if __name__ == "__main__":
    print_rows(run())
