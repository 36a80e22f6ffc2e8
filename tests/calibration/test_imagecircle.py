"""The image circle of a circular fisheye and mrcal's valid-intrinsics region."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from camoptics.calibration.imagecircle import estimate_image_circle, image_circle_from_files, valid_region


def _disc_images(center, radius, size=(800, 600), n=4, seed=0):
    rng = np.random.default_rng(seed)
    w, h = size
    ys, xs = np.mgrid[0:h, 0:w]
    inside = np.hypot(xs - center[0], ys - center[1]) <= radius
    out = []
    for _ in range(n):
        scene = cv2.GaussianBlur(rng.uniform(40, 230, (h, w)).astype(np.float32), (0, 0), 6)
        img = np.where(inside, scene, 0) + rng.normal(0, 2, (h, w))
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


@pytest.mark.parametrize("center, radius", [((400.0, 300.0), 260.0), ((390.5, 310.0), 330.0)])
def test_circle_of_synthetic_discs(center, radius):
    """A textured disc on black (the second one cut by the top and bottom edges): centre within
    1 px, radius within 0.5 % (the fit runs on a copy reduced to 640 px)."""
    c = estimate_image_circle(_disc_images(center, radius))
    assert c is not None
    assert np.hypot(c.center_px[0] - center[0], c.center_px[1] - center[1]) < 1.0
    assert c.radius_px == pytest.approx(radius, rel=0.005)
    assert bool(c.contains(center)) and not bool(c.contains([0.0, 0.0]))


def test_no_circle_in_an_ordinary_image():
    rng = np.random.default_rng(1)
    frames = [cv2.GaussianBlur(rng.uniform(40, 230, (480, 640)).astype(np.float32), (0, 0), 5).astype(np.uint8)
              for _ in range(3)]  # fmt: skip
    assert estimate_image_circle(frames) is None


@pytest.mark.shared_data
def test_circle_of_the_real_fisheye(shared_data):
    """dyfcalid fisheye set (1280 x 1024, ~180 deg): the disc is centred near the principal point
    of its calibration (604.2, 530.9 px, research notes 4c) with a radius of ~494 px (measured)."""
    folder = shared_data("calib", "dyfcalid_fisheye_chessboard")
    c = image_circle_from_files(sorted(str(p) for p in folder.glob("*.jpg")))
    assert c is not None
    assert np.hypot(c.center_px[0] - 604.2, c.center_px[1] - 530.9) < 15
    assert 470 < c.radius_px < 520
    left = shared_data("calib", "opencv_samples_left_right")
    assert image_circle_from_files(sorted(str(p) for p in left.glob("left*.jpg"))) is None


def test_valid_region_is_where_the_uncertainty_is_small():
    from camoptics.calibration import uncertainty
    from tests.calibration.uncertainty_synth import TRUE_MODEL, make_views, observe, opencv_calibrate

    rv, tv, obj = make_views(TRUE_MODEL, 8, spread="centre", seed=4)
    imgs = observe(TRUE_MODEL, rv, tv, obj, 0.2, seed=9)
    est, rve, tve = opencv_calibrate(TRUE_MODEL, obj, imgs)
    cov = uncertainty.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs)
    reg = valid_region(cov, threshold_px=1.0)
    _, _, sig = uncertainty.uncertainty_grid(cov, (40, 30))
    assert reg["fraction_of_image"] == pytest.approx(float(np.mean(sig < 1.0)))
    assert 0.0 < reg["fraction_of_image"] < 1.0  # boards in the centre only: the corners are out
    c = np.array(reg["contour_px"])
    assert c.shape[1] == 2 and np.all(c.min(0) > 0)  # the region does not reach the top-left
    json.dumps(reg)
