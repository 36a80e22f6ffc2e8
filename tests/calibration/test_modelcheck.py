"""Model-error detection (camoptics.calibration.modelcheck): held terms freed at the solution, the
cross-validated gain of a richer model, residual structure, and the verdict on renders made here
(camoptics.calibration.synthetic) and on the real OpenCV samples."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from camoptics.calibration import modelcheck, uncertainty
from camoptics.calibration.detect import Detection, DetectionSettings, detect
from camoptics.calibration.intrinsics import calibrate
from camoptics.calibration.models import CameraModel
from camoptics.calibration.synthetic import render_set
from camoptics.calibration.targets import parse_board
from tests.calibration.uncertainty_synth import TRUE_MODEL, make_views, observe

BOARD = parse_board("chessboard:9x6:25mm")


def _detections(model, n_views, noise_px, seed, spread="wide"):
    rv, tv, obj = make_views(model, n_views, spread=spread, seed=seed)
    imgs = observe(model, rv, tv, obj, noise_px, seed=seed + 100)
    return [Detection(f"v{i:02d}", None, model.image_size, q, obj, np.arange(len(obj)), "exact")
            for i, q in enumerate(imgs)]  # fmt: skip


@pytest.fixture(scope="module")
def k3_corners():
    """Exact corners of the k3 = 0.25 lens (TRUE_MODEL, left*.jpg-like), 0.1 px noise."""
    return _detections(TRUE_MODEL, 12, 0.1, seed=3)


def test_held_k3_matches_the_opencv5_solve(k3_corners):
    """Freeing k3 of an opencv4 solve (one Gauss-Newton step) lands where cv2.calibrateCamera's
    opencv5 solve is, with the 1-sigma of that solve's covariance. Tolerance: 10 % of the
    1-sigma for the value, 15 % for the sigma (the step is linearised about the opencv4
    solution; the sigma is the larger of the i.i.d. and the cluster-robust estimate)."""
    cal4 = calibrate(k3_corners, model="opencv4", outlier_rejection=False, regularization=False)
    cal5 = calibrate(k3_corners, model="opencv5", outlier_rejection=False, regularization=False)
    rep = modelcheck.held_terms(cal4, k3_corners)
    (k3,) = rep.terms
    sd5 = uncertainty.calibration_covariance(cal5, k3_corners).intrinsics_std["k3"]
    assert k3.name == "k3" and k3.held_at == 0.0
    assert abs(k3.estimate - cal5.model.dist[4]) < 0.1 * sd5, (k3.estimate, cal5.model.dist[4], sd5)
    assert k3.sigma == pytest.approx(sd5, rel=0.15)
    assert k3.z > 5  # the data says k3 != 0
    # the shift at the corners is what the true error is: the opencv4 fit's corner error
    assert rep.shift_px["top_left"] > 5 * rep.uncertainty_free_px["top_left"]
    assert modelcheck.held_terms(cal5, k3_corners) is None


def test_verdict_on_exact_corners(k3_corners):
    assert modelcheck.check_model(calibrate(k3_corners, model="opencv4", outlier_rejection=False),
                                  k3_corners).verdict == "too_simple"  # fmt: skip
    mc = modelcheck.check_model(calibrate(k3_corners, model="opencv5", outlier_rejection=False), k3_corners)
    assert mc.verdict == "adequate", mc.reasons
    d = mc.to_dict()
    assert d["richer"]["model"] == "opencv8" and d["simpler"]["model"] == "opencv4"
    assert set(d) >= {"verdict", "reasons", "risks", "held_terms", "cross_validation", "residual_structure"}


def test_fit_view_pose_recovers_the_pose():
    fish = CameraModel((1280, 960), [[380, 0, 641.0], [0, 381, 476.0], [0, 0, 1]], [0.02, -0.01, 0.003, -0.001],
                       "fisheye")  # fmt: skip
    obj = BOARD.object_points()
    for model in (TRUE_MODEL, fish):
        rv, tv = np.array([0.2, -0.3, 0.1]), np.array([-0.1, -0.05, 0.5])
        q = model.project(obj @ cv2.Rodrigues(rv)[0].T + tv)
        r, t, res = modelcheck.fit_view_pose(model, obj, q)
        assert np.allclose(r, rv, atol=1e-8) and np.allclose(t, tv, atol=1e-9)
        assert np.abs(res).max() < 1e-6


def test_residual_structure_sees_a_radial_pattern_and_not_noise():
    rng = np.random.default_rng(5)
    pts = [rng.uniform([0, 0], [640, 480], (54, 2)) for _ in range(12)]
    noise = [rng.normal(0, 0.2, p.shape) for p in pts]
    flat = modelcheck.residual_structure(TRUE_MODEL, pts, noise)
    assert flat["p_value"] > 1e-3 and flat["dof"] == 10
    # a radial error growing as r^3 (a missing distortion term): 0.3 px at 300 px
    c = np.array([TRUE_MODEL.cx, TRUE_MODEL.cy])
    bent = [e + 0.3 * (p - c) * (np.linalg.norm(p - c, axis=1, keepdims=True) / 300.0) ** 2 / 300.0
            for p, e in zip(pts, noise, strict=True)]  # fmt: skip
    rs = modelcheck.residual_structure(TRUE_MODEL, pts, bent)
    assert rs["p_value"] < 1e-6
    outer = rs["by_radius"][-1]
    assert outer[3] > 0.1 and abs(outer[5]) < 3 * outer[6]  # outwards, no tangential part


def _render_detections(model, seed):
    views = render_set(model, BOARD, 10, seed=seed, supersample=2, blur_sigma_px=0.7, noise_sigma=0.5,
                       vignetting=0.25)  # fmt: skip
    st = DetectionSettings(timeout_s=None)
    return [d for i, v in enumerate(views) if (d := detect(v.image, BOARD, st, source=f"view{i:02d}")) is not None]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_verdict_on_renders_with_k3(seed):
    """Renders (camoptics.calibration.synthetic, 10 views, supersampled 2x2, blur 0.7 px, noise 0.5 grey
    levels) of a lens with k3 = 0.25 (TRUE_MODEL): opencv4 is too simple, opencv5 adequate.
    Measured on seeds 1-5: k3 freed 5.5-18 sigma from 0; with 14 views supersampled 3x3 (seeds
    1-3) 9-25 sigma, the projection at the corners moving by 60-130 px against an opencv4 sigma
    of 0.4-1.1 px, and the opencv4 fit's true error at the top-left 27-34 px."""
    dets = _render_detections(TRUE_MODEL, seed)
    assert len(dets) >= 9
    mc4 = modelcheck.check_model(calibrate(dets, BOARD, model="opencv4"), dets)
    assert mc4.verdict == "too_simple", mc4.to_dict()
    assert any("k3" in r for r in mc4.reasons)
    k3 = mc4.evidence["held_terms"]["terms"][0]
    assert abs(k3["estimate"] - 0.25) < 3 * k3["sigma"], k3  # the true k3 within its 3-sigma
    mc5 = modelcheck.check_model(calibrate(dets, BOARD, model="opencv5"), dets)
    assert mc5.verdict == "adequate", mc5.reasons


@pytest.mark.slow
@pytest.mark.shared_data
def test_verdict_on_left_jpg(shared_data):
    """OpenCV's left*.jpg with the default detection (SB + adaptive refinement) and outlier
    rejection: opencv5 is adequate (measured: opencv8 predicts held-out views 5 % worse, opencv4
    0.3 % better at 0.6 sigma; the halves differ 0.2x their predicted sigma)."""
    from camoptics.calibration.detect import detect_sources

    folder = shared_data("calib", "opencv_samples_left_right")
    rep = detect_sources(sorted(folder.glob("left*.jpg")), BOARD, DetectionSettings(), workers=1, progress=False,
                         cache=False)  # fmt: skip
    mc = modelcheck.check_model(calibrate(rep.detections, BOARD, model="opencv5"), rep.detections)
    assert mc.verdict == "adequate", mc.reasons


def test_automatic_k3_fix_for_a_small_board_is_a_reported_risk():
    """Boards in the central 45 % of the image (16 % of the 10x10 cells): without the prior,
    calibrate fixes k3 at 0 for the k3 = 0.25 lens. The data cannot pin k3 down (measured -9 +- 7)
    and the calibration's own covariance assumes k3 = 0 exactly: the check says so, with the
    uncertainty k3 would add, and the reported uncertainty (covariance_with_model_error) frees it."""
    rv, tv, obj = make_views(TRUE_MODEL, 12, spread="centre", seed=1, centre_box=0.45, distance_m=(0.6, 0.9))
    imgs = observe(TRUE_MODEL, rv, tv, obj, 0.1, seed=101)
    dets = [Detection(f"v{i}", None, (640, 480), q, obj, np.arange(54), "exact") for i, q in enumerate(imgs)]
    cal = calibrate(dets, model="opencv5", outlier_rejection=False, regularization=False)
    assert "k3" not in cal.param_names
    mc = modelcheck.check_model(cal, dets)
    (k3,) = mc.evidence["held_terms"]["terms"]
    assert k3["z"] < 3 and k3["sigma"] > 1.0
    assert any(r.startswith("k3 is held at 0, but the data cannot pin it down") for r in mc.risks), mc.risks
