"""Calibration uncertainty: Jacobians, the marginal covariance, the calibration of the projection
uncertainty on synthetic data (Monte Carlo), and mrcal's numbers on OpenCV's left*.jpg."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from camoptics.calibration import uncertainty as unc
from camoptics.calibration.models import CameraModel
from tests.calibration.uncertainty_synth import (
    TRUE_MODEL,
    TRUE_MODEL4,
    left_corners_classic,
    make_views,
    observe,
    opencv_calibrate,
)

FISHEYE = CameraModel((1280, 1024), [[350.0, 0, 640.0], [0, 348.0, 512.0], [0, 0, 1]],
                      [-0.036, 0.0064, -0.0045, 0.00035], "fisheye")
OPENCV8 = CameraModel((640, 480), TRUE_MODEL.K, [-0.26, -0.04, 0.002, -0.0003, 0.25, 0.01, 0.004, -0.01],
                      "opencv8")


@pytest.mark.parametrize("model", [TRUE_MODEL, OPENCV8, FISHEYE], ids=lambda m: m.lens_model)
def test_jacobians_match_finite_differences_of_camera_model_project(model):
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-0.1, 0.1, (6, 2)), np.zeros(6)]
    r, t = np.array([0.2, -0.1, 0.05]), np.array([0.01, -0.02, 0.5])
    q, d_int, d_r, d_t = unc.project_with_jacobians(model, r, t, P)

    def proj(params, rv, tv):
        return model.with_params(params).project(P @ cv2.Rodrigues(rv)[0].T + tv)

    assert np.allclose(q, proj(model.params, r, t), atol=1e-9)
    h = 1e-6
    for k in range(len(model.params)):
        e = np.zeros(len(model.params))
        e[k] = h * max(1.0, abs(model.params[k]))
        num = (proj(model.params + e, r, t) - proj(model.params - e, r, t)) / (2 * e[k])
        assert np.allclose(d_int[:, :, k], num, rtol=1e-4, atol=1e-3), model.param_names[k]
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        assert np.allclose(d_r[:, :, k], (proj(model.params, r + e, t) - proj(model.params, r - e, t)) / (2 * h),
                           rtol=1e-4, atol=1e-3)
        assert np.allclose(d_t[:, :, k], (proj(model.params, r, t + e) - proj(model.params, r, t - e)) / (2 * h),
                           rtol=1e-4, atol=1e-2)


@pytest.fixture(scope="module")
def wide_solution():
    rv, tv, obj = make_views(TRUE_MODEL, 12, spread="wide", seed=1)
    imgs = observe(TRUE_MODEL, rv, tv, obj, 0.3, seed=5)
    est, rve, tve = opencv_calibrate(TRUE_MODEL, obj, imgs)
    return est, rve, tve, obj, imgs


def test_intrinsics_std_matches_opencv_calibrate_camera_extended(wide_solution):
    # OpenCV's stdDeviationsIntrinsics is the same marginal sigma^2 (J^T J)^-1 with the
    # degrees-of-freedom corrected noise estimate: the reference numbers here.
    est, rve, tve, obj, imgs = wide_solution
    objs = [obj.astype(np.float32)] * len(imgs)
    out = cv2.calibrateCameraExtended(objs, [q.astype(np.float32) for q in imgs], (640, 480), est.K.copy(),
                                      est.dist.copy(), flags=cv2.CALIB_USE_INTRINSIC_GUESS)
    std_cv = out[5].ravel()[:9]  # fx fy cx cy k1 k2 p1 p2 k3
    cov = unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs, dof_correction=True)
    ours = np.array(list(cov.intrinsics_std.values()))
    assert np.allclose(ours, std_cv, rtol=1e-3), (ours, std_cv)


def test_marginal_is_larger_than_conditional(wide_solution):
    # the intrinsics block of the inverse (poses marginalised) vs the inverse of the intrinsics
    # block (poses assumed known): the latter is far too optimistic.
    est, rve, tve, obj, imgs = wide_solution
    cov = unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs)
    _, J = unc.reprojection_jacobian(est, rve, tve, [obj] * len(imgs), imgs)
    p = cov.n_intrinsics
    conditional = cov.sigma_px**2 * np.linalg.inv(J[:, :p].T @ J[:, :p])
    assert np.all(np.diag(cov.intrinsics_covariance) > 1.5 * np.diag(conditional)[: p])


def test_summary_has_exactly_the_json_keys(wide_solution):
    est, rve, tve, obj, imgs = wide_solution
    s = unc.uncertainty_summary(unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs))
    assert list(s) == ["center", "top_left", "top_right", "bottom_left", "bottom_right", "grid"]
    assert len(s["grid"]) == 16 * 12 and all(len(r) == 3 for r in s["grid"])
    assert s["grid"][0][:2] == [0.0, 0.0] and s["grid"][-1][:2] == [639.0, 479.0]
    assert all(s[k] > s["center"] for k in ("top_left", "top_right", "bottom_left", "bottom_right"))


def test_bad_input_says_expected_and_got(wide_solution):
    est, rve, tve, obj, imgs = wide_solution
    with pytest.raises(ValueError, match="expected one rvec"):
        unc.parameter_covariance(est, rve[:-1], tve, [obj] * len(imgs), imgs)
    with pytest.raises(ValueError, match="fixed parameters must be among"):
        unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs, fixed=("k9",))
    cov = unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs, fixed=("k3",))
    assert cov.intrinsics_std["k3"] == 0.0 and cov.intrinsics_std["k2"] > 0
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 2\)"):
        unc.projection_uncertainty(cov, [1.0, 2.0, 3.0])


def _monte_carlo(model, spread, n_views, trials, seed):
    """Per trial: re-observe with new noise, calibrate, propagate, compare with the true error."""
    rv, tv, obj = make_views(model, n_views, spread=spread, seed=seed)
    xs, ys = np.linspace(0, 639, 16), np.linspace(0, 479, 12)
    G = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    inside, maha, corners = [], [], []
    for k in range(trials):
        imgs = observe(model, rv, tv, obj, 0.3, seed=1000 * seed + k)
        est, rve, tve = opencv_calibrate(model, obj, imgs)
        cov = unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs)
        V = unc.projection_covariance(cov, G)
        sig = unc.projection_uncertainty(cov, G)
        err = unc.true_projection_error(model, rv, tv, est, rve, tve, G)
        inside.append(np.linalg.norm(err, axis=1) <= 3 * sig)  # NaN sigma counts as outside
        ok = np.isfinite(sig)
        maha.append(np.einsum("ni,nij,nj->n", err[ok], np.linalg.inv(V[ok]), err[ok]))
        corners.append(unc.uncertainty_summary(cov))
    return np.mean(inside), float(np.mean(np.concatenate(maha))), corners


@pytest.mark.slow
def test_three_sigma_bound_is_calibrated_for_wide_and_centre_only_data():
    """Acceptance: the true projection error (true ray -> true poses -> board frames -> estimated
    poses and intrinsics) lies within 3 sigma at >= 95 % of a 16x12 grid, for a well-spread and
    a centre-only data set; and their corner uncertainties differ by >= 3x.
    Measured (12 views, 0.3 px noise, 10 trials each, opencv4 model): wide 100 % inside, mean
    squared Mahalanobis distance 1.85 (2 expected for a calibrated 2-D Gaussian: the sigma is
    right, not merely conservative); centre-only 99.1 % inside, 2.05; median corner sigma
    1.8-2.5 px (wide) vs 15-31 px (centre-only)."""
    frac_w, maha_w, corners_w = _monte_carlo(TRUE_MODEL4, "wide", 12, 10, seed=1)
    frac_c, maha_c, corners_c = _monte_carlo(TRUE_MODEL4, "centre", 12, 10, seed=1)
    assert frac_w >= 0.95 and frac_c >= 0.95, (frac_w, frac_c)
    # not merely conservative: E[e^T V^-1 e] = 2 for a calibrated 2-D Gaussian
    assert 1.0 < maha_w < 4.0 and 1.0 < maha_c < 4.0, (maha_w, maha_c)
    names = ("top_left", "top_right", "bottom_left", "bottom_right")
    w = np.nanmedian([[c[k] if c[k] is not None else np.nan for k in names] for c in corners_w], axis=0)
    c = np.nanmedian([[c[k] if c[k] is not None else np.inf for k in names] for c in corners_c], axis=0)
    assert np.all(c >= 3 * w), (w, c)


@pytest.mark.slow
def test_three_sigma_bound_opencv5_wide():
    frac, maha, _ = _monte_carlo(TRUE_MODEL, "wide", 12, 8, seed=2)
    assert frac >= 0.95 and 1.0 < maha < 4.0, (frac, maha)


@pytest.mark.shared_data
def test_left_jpg_matches_mrcal_opencv_like():
    """Research notes 4b, mrcal 2.2 on the same classic corners, OPENCV5, no outlier rejection,
    no board warp, no regularisation: 0.285 px at the centre, 21.1 px top-left, 10.7 px
    bottom-right (1-sigma, worst direction, at infinity). Acceptance: within a factor of two.
    Measured here with mrcal's noise estimate (no dof correction): 0.285 / 21.107 / 10.734."""
    left_observations = left_corners_classic()
    from camoptics.calibration import intrinsics

    cal = intrinsics.calibrate(left_observations, model="opencv5", outlier_rejection=False, regularization=False)
    assert cal.rms_px == pytest.approx(0.4087, abs=1e-3)  # research notes 4a
    s = unc.uncertainty_summary(unc.calibration_covariance(cal, left_observations, dof_correction=False))
    for key, mrcal in (("center", 0.285), ("top_left", 21.1), ("bottom_right", 10.7)):
        assert mrcal / 2 < s[key] < 2 * mrcal, (key, s[key])
    assert s["center"] == pytest.approx(0.285, rel=0.05)
    assert s["top_left"] == pytest.approx(21.1, rel=0.05)
    # mid-left edge, mrcal 3.47 px
    cov = unc.calibration_covariance(cal, left_observations, dof_correction=False)
    assert float(unc.projection_uncertainty(cov, [0.0, 239.5])) == pytest.approx(3.47, rel=0.1)


@pytest.mark.slow
@pytest.mark.shared_data
def test_left_jpg_with_outlier_rejection_near_mrcal_defaults():
    """mrcal's defaults (its own outlier rejection, 18 of 702 points; board warp): 0.118 px centre,
    8.44 px top-left, 4.38 px bottom-right. calib-solve's rejection (4 robust sigma) drops 25
    points and gives 0.126 / 11.1 / 5.4 px: within the factor of two, with a different rejector."""
    left_observations = left_corners_classic()
    from camoptics.calibration import intrinsics

    cal = intrinsics.calibrate(left_observations, model="opencv5", outlier_rejection=True)
    s = unc.uncertainty_summary(unc.calibration_covariance(cal, left_observations, dof_correction=False))
    for key, mrcal in (("center", 0.118), ("top_left", 8.44), ("bottom_right", 4.38)):
        assert mrcal / 2 < s[key] < 2 * mrcal, (key, s[key])


def test_finite_distance_is_smaller_at_the_centre(wide_solution):
    # research notes 4b: at 0.5 m mrcal's centre uncertainty drops (0.285 -> 0.04 px on left*.jpg)
    # because a near point is pinned by the boards' translations too; corners barely change.
    est, rve, tve, obj, imgs = wide_solution
    cov = unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs)
    c = np.array([[319.5, 239.5]])
    near = float(unc.projection_uncertainty(cov, c, distance=0.45)[0])
    far = float(unc.projection_uncertainty(cov, c)[0])
    assert near < far
    assert math.isfinite(near)


@pytest.mark.slow
def test_three_sigma_bound_on_the_rendered_sample_set():
    """The bundled renders (camoptics.calibration.synthetic, 12 views, blur 0.7 px, noise 0.5 grey levels):
    detect with calib-solve's detector, calibrate (opencv5, no rejection), and check the true
    projection error against the propagated 3 sigma on the 16x12 grid. Measured: 100 % inside,
    mean squared Mahalanobis distance 1.66, corner sigma 2.4-3.0 px vs true errors 0.5-0.6 px
    (per-coordinate noise 0.018 px)."""
    import json

    from camoptics import data as camoptics_data
    from camoptics.calibration import detect, intrinsics, targets
    from tests.calibration.uncertainty_synth import true_poses_in_detection_frames

    folder = camoptics_data.path("calib_sample")
    truth = json.loads((folder / "truth.json").read_text())
    board = targets.parse_board(truth["board"])
    rep = detect.detect_sources([folder / n for n in truth["images"]], board, progress=False, cache=False,
                                workers=1)
    obs = rep.detections
    cal = intrinsics.calibrate(obs, model="opencv5", outlier_rejection=False)
    true = CameraModel.from_dict(truth["camera"])
    cov = unc.calibration_covariance(cal, obs)
    rv_true, tv_true = true_poses_in_detection_frames(obs, cal.view_names, board, truth)
    _, rv_est, tv_est, *_ = unc.calibration_primitives(cal, obs)
    G = np.stack(np.meshgrid(np.linspace(0, 639, 16), np.linspace(0, 479, 12)), -1).reshape(-1, 2)
    err = unc.true_projection_error(true, rv_true, tv_true, cal.model, rv_est, tv_est, G)
    sig = unc.projection_uncertainty(cov, G)
    assert np.mean(np.linalg.norm(err, axis=1) <= 3 * sig) >= 0.95


@pytest.mark.slow
def test_three_sigma_bound_at_a_finite_distance():
    """Points at 0.45 m (the boards' distance): the translations of the poses enter too.
    Measured: 100 % inside, mean squared Mahalanobis distance 1.73 (2 expected)."""
    rv, tv, obj = make_views(TRUE_MODEL, 12, spread="wide", seed=1)
    G = np.stack(np.meshgrid(np.linspace(0, 639, 16), np.linspace(0, 479, 12)), -1).reshape(-1, 2)
    inside, maha = [], []
    for k in range(6):
        imgs = observe(TRUE_MODEL, rv, tv, obj, 0.3, seed=50 + k)
        est, rve, tve = opencv_calibrate(TRUE_MODEL, obj, imgs)
        cov = unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs)
        V = unc.projection_covariance(cov, G, distance=0.45)
        err = unc.true_projection_error(TRUE_MODEL, rv, tv, est, rve, tve, G, distance=0.45)
        inside.append(np.linalg.norm(err, axis=1) <= 3 * unc.projection_uncertainty(cov, G, distance=0.45))
        maha.append(np.einsum("ni,nij,nj->n", err, np.linalg.inv(V), err))
    assert np.mean(inside) >= 0.95
    assert 1.0 < np.mean(maha) < 4.0


def test_parameter_covariance_round_trips_through_json(wide_solution):
    import json

    est, rve, tve, obj, imgs = wide_solution
    cov = unc.parameter_covariance(est, rve, tve, [obj] * len(imgs), imgs)
    back = unc.ParameterCovariance.from_dict(json.loads(json.dumps(cov.to_dict(full=True))))
    assert back.model == cov.model and np.array_equal(back.covariance, cov.covariance)
    assert unc.uncertainty_summary(back) == unc.uncertainty_summary(cov)
    with pytest.raises(ValueError, match="full ParameterCovariance"):
        unc.ParameterCovariance.from_dict(cov.to_dict())


def test_fix_aspect_ratio_matches_opencv(wide_solution):
    # OpenCV with CALIB_FIX_ASPECT_RATIO reports the shared focal length's sigma under fy (and 0
    # for fx); ours ties fy = (fy/fx) fx and gives both the same sigma.
    _, _, _, obj, imgs = wide_solution
    out = cv2.calibrateCameraExtended([obj.astype(np.float32)] * len(imgs), [q.astype(np.float32) for q in imgs],
                                      (640, 480), TRUE_MODEL.K.copy(), TRUE_MODEL.dist.copy(),
                                      flags=cv2.CALIB_USE_INTRINSIC_GUESS | cv2.CALIB_FIX_ASPECT_RATIO)
    _, K, d, rv, tv, std_cv = out[:6]
    model = CameraModel.from_opencv((640, 480), K, d)
    cov = unc.parameter_covariance(model, np.array(rv).reshape(-1, 3), np.array(tv).reshape(-1, 3),
                                   [obj] * len(imgs), imgs, fix_aspect_ratio=True)
    sd = cov.intrinsics_std
    assert sd["fx"] == pytest.approx(std_cv.ravel()[1], rel=1e-4) and sd["fy"] == pytest.approx(sd["fx"])
    assert np.allclose(list(sd.values())[2:], std_cv.ravel()[2:9], rtol=1e-4)


def _centre_views(cam, seed, noise_px=0.02):
    """Exact corners of 12 views whose 9x6 20 mm boards stay inside the central 60 % of the image
    (the poses of camoptics.calibration.synthetic.render_set for this seed), with Gaussian noise."""
    from camoptics.calibration.detect import Detection
    from camoptics.calibration.synthetic import random_poses
    from camoptics.calibration.targets import parse_board

    board = parse_board("chessboard:9x6:20mm")
    obj = board.object_points()
    poses = random_poses(cam, board, 12, rng=np.random.default_rng(seed), region=(0.2, 0.2, 0.8, 0.8), fill=(0.3, 0.45))
    rng = np.random.default_rng(seed + 100)
    views = [Detection(f"v{i:02d}", None, cam.image_size,
                       cam.project(obj @ T[:3, :3].T + T[:3, 3]) + rng.normal(0, noise_px, (len(obj), 2)),
                       obj, np.arange(len(obj)), "exact") for i, T in enumerate(poses)]  # fmt: skip
    rv = np.array([cv2.Rodrigues(T[:3, :3])[0].ravel() for T in poses])
    return views, rv, np.array([T[:3, 3] for T in poses])


def _grid_coverage(cam, rv, tv, cal, views, cov):
    """Share of a 16 x 12 grid whose true error is inside 3 sigma (no ray counts as not covered)."""
    X, Y = np.meshgrid(np.linspace(0, 639, 16), np.linspace(0, 479, 12))
    g = np.stack([X, Y], -1).reshape(-1, 2)
    _, rve, tve, *_ = unc.calibration_primitives(cal, views)
    e = np.linalg.norm(unc.true_projection_error(cam, rv, tv, cal.model, rve, tve, g), axis=-1)
    return float(np.mean(e <= 3 * unc.projection_uncertainty(cov, g)))


@pytest.mark.slow
def test_reported_uncertainty_includes_the_priors_shrinkage():
    """The default prior (each coefficient N(0, 0.1^2)) shrinks k3 of a k3 = 0.25 lens (the
    left*.jpg-like TRUE_MODEL) seen only in the image centre, and its own posterior covariance
    then misses the truth (seed 5: 89 % of the grid inside 3 sigma, measured); the reported
    covariance (the posterior under N(0, 0.5^2) plus the squared shift to it) covers the truth
    at >= 95 % of the grid on every seed (measured 98-100 %; ground truth of the projections)."""
    from camoptics.calibration.intrinsics import calibrate

    own_cover, cover = [], []
    for seed in (4, 5, 6):
        views, rv, tv = _centre_views(TRUE_MODEL, seed)
        cal = calibrate(views)
        cov, info = unc.covariance_with_model_error(cal, views)
        assert info["prior_sigma"] == 0.5 and info["estimate_prior_sigma"] == 0.1 and info["shift_px"] is not None
        own_cover.append(_grid_coverage(TRUE_MODEL, rv, tv, cal, views, unc.calibration_covariance(cal, views)))
        cover.append(_grid_coverage(TRUE_MODEL, rv, tv, cal, views, cov))
    assert min(cover) >= 0.95, cover
    assert min(own_cover) < 0.95, own_cover


def test_reported_uncertainty_frees_a_held_k3():
    """opencv4 (k3 held at 0) on exact corners of the k3 = 0.25 lens: the calibration's own
    covariance puts the top-left at a fraction of its true error (issue 19: 1.18 px against a
    sigma of 0.14 px), the reported one (k3 freed under the weak prior, plus the shift) covers
    it within 3 sigma."""
    from camoptics.calibration.detect import Detection
    from camoptics.calibration.intrinsics import calibrate

    rv, tv, obj = make_views(TRUE_MODEL, 12, spread="wide", seed=3)
    imgs = observe(TRUE_MODEL, rv, tv, obj, 0.1, seed=103)
    views = [Detection(f"v{i:02d}", None, (640, 480), q, obj, np.arange(len(obj)), "exact") for i, q in enumerate(imgs)]
    cal = calibrate(views, model="opencv4", outlier_rejection=False)
    cov, info = unc.covariance_with_model_error(cal, views)
    assert info["held_terms"] == ["k3"] and cov.model.lens_model == "opencv5" and cov.model.dist[4] == 0.0
    _, rve, tve, *_ = unc.calibration_primitives(cal, views)
    e = np.linalg.norm(unc.true_projection_error(TRUE_MODEL, rv, tv, cal.model, rve, tve, [0.0, 0.0]))
    own = float(unc.projection_uncertainty(unc.calibration_covariance(cal, views), [0.0, 0.0]))
    honest = float(unc.projection_uncertainty(cov, [0.0, 0.0]))
    assert e > 3 * own and e <= 3 * honest, (e, own, honest)
    assert info["shift_px"]["top_left"] == pytest.approx(e, rel=0.5)  # the shift is most of the error
