"""CameraModel: projection against OpenCV, exact unprojection, valid region, serialisation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from camoptics.calibration.distortion import coefficient_names, lens_model_for_count
from camoptics.calibration.models import (
    CameraModel,
    InvalidDistortionError,
    check_valid_region,
    require_valid_region,
)

# OpenCV 5-coefficient calibration of left*.jpg (research note calibration.md section 4a).
K_LEFT = np.array([[536.07, 0, 342.37], [0, 536.02, 235.54], [0, 0, 1]])
D14 = np.array(
    [-0.2651, -0.0467, 0.0018, -0.0003, 0.2523, 0.01, -0.02, 0.03,
     0.001, -0.002, 0.0015, 0.0005, 0.02, -0.01]
)  # fmt: skip
P3 = np.array([[0.1, -0.2, 1.0], [-0.3, 0.25, 0.9], [0.5, 0.4, 1.2]])

# Expected pixels from OpenCV 5.1.0:
#   cv2.projectPoints(P3, np.zeros(3), np.zeros(3), K_LEFT, D14[:n])[0].reshape(-1, 2)
EXPECTED_PINHOLE = {
    5: [[395.212016718513, 129.89798506085], [172.348782295942, 377.367554874854],
        [549.494668375495, 401.535617937308]],
    8: [[395.188027916861, 129.945958189214], [172.581734718781, 377.173445962321],
        [549.098413771416, 401.218643821422]],
    12: [[395.212151066861, 129.986829714214], [172.644658192146, 377.334321916158],
         [549.164129914356, 401.469295727769]],
    14: [[395.059203802281, 130.287093132068], [172.274804660517, 377.630609169829],
         [551.274056543399, 403.229206356312]],
}  # fmt: skip

# Fisheye: the research note's cv2.fisheye.calibrate result on the dyfcalid set (section 4c).
K_FE = np.array([[349.48, 0, 604.19], [0, 347.69, 530.96], [0, 0, 1]])
D_FE = np.array([-0.0358, 0.0064, -0.0045, 0.00035])
P_FE = np.array([[0.1, -0.2, 1.0], [-1.3, 0.25, 0.4], [0.5, 2.4, 0.2]])
# cv2.fisheye.projectPoints(P_FE.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K_FE, D_FE)
EXPECTED_FE = [[638.513335897506, 462.664929276618], [191.429425334885, 609.930472727235],
               [700.948521314663, 993.022084595103]]  # fmt: skip

RATIONAL_K = np.array([[535.81, 0, 342.86], [0, 535.64, 235.73], [0, 0, 1]])
RATIONAL_D = np.array([-24.20, 147.14, 0.0018, -0.0004, -9.136, -23.92, 140.52, 30.82])


def _model(n: int) -> CameraModel:
    if n == 4:
        # D14[:4] alone folds inside the image (k2 < 0 with no k3): r_d peaks at 0.68 < 0.80,
        # the corner's distorted radius; use the right camera's k2 = 0.10 instead.
        return CameraModel((640, 480), K_LEFT, [-0.2651, 0.1043, 0.0018, -0.0003])
    return CameraModel((640, 480), K_LEFT, D14[:n])


def _pixel_grid(cam: CameraModel, step: int = 8) -> np.ndarray:
    xs, ys = np.meshgrid(
        np.arange(0, cam.width, step, float), np.arange(0, cam.height, step, float)
    )
    return np.stack([xs, ys], -1).reshape(-1, 2)


@pytest.mark.parametrize("n", [5, 8, 12, 14])
def test_project_matches_recorded_opencv(n: int) -> None:
    # tolerance: 1e-9 px, well below the 12 printed digits of OpenCV's result
    np.testing.assert_allclose(_model(n).project(P3), EXPECTED_PINHOLE[n], atol=1e-9)


def test_fisheye_project_matches_recorded_opencv() -> None:
    cam = CameraModel((1280, 1024), K_FE, D_FE, "fisheye")
    np.testing.assert_allclose(cam.project(P_FE), EXPECTED_FE, atol=1e-9)


@pytest.mark.parametrize("n", [4, 5, 8, 12, 14])
def test_project_matches_live_opencv_random_points(n: int) -> None:
    rng = np.random.default_rng(n)
    pts = np.column_stack([rng.uniform(-0.6, 0.6, (500, 2)), rng.uniform(0.8, 3.0, 500)])
    cam = _model(n)
    ref = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.K, cam.dist)[0].reshape(-1, 2)
    np.testing.assert_allclose(cam.project(pts), ref, atol=1e-9)  # same formula, float64


def test_fisheye_project_with_skew_matches_opencv_alpha() -> None:
    K = K_FE.copy()
    K[0, 1] = 0.01 * K[0, 0]
    cam = CameraModel((1280, 1024), K, D_FE, "fisheye")
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.normal(size=(300, 2)), rng.uniform(0.05, 2, 300)])
    ref = cv2.fisheye.projectPoints(
        pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K_FE, D_FE, alpha=0.01
    )[0].reshape(-1, 2)
    np.testing.assert_allclose(cam.project(pts), ref, atol=1e-9)


def test_project_is_n_dimensional_and_nan_behind_pinhole() -> None:
    cam = _model(5)
    pts = np.broadcast_to(P3, (4, 2, 3, 3))
    assert cam.project(pts).shape == (4, 2, 3, 2)
    assert cam.project([0.1, 0.1, 1.0]).shape == (2,)
    assert np.all(np.isnan(cam.project([0.1, 0.1, -1.0])))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        cam.project(np.zeros((5, 2)))


@pytest.mark.parametrize("n", [4, 5, 8, 12, 14])
def test_unproject_inverts_project_over_image(n: int) -> None:
    cam = _model(n)
    px = _pixel_grid(cam)
    rays = cam.unproject(px)
    assert np.all(np.isfinite(rays))
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, atol=1e-12)
    assert np.all(rays[:, 2] > 0)
    np.testing.assert_allclose(cam.project(rays), px, atol=1e-9)  # the brief's round-trip bound


def test_unproject_is_more_exact_than_cv2_undistort_points() -> None:
    # cv2.undistortPoints uses a fixed iteration count (criteria default 5 iterations); ours
    # iterates to convergence. Measured: OpenCV's round trip is ~8.6e-3 px at the corners.
    cam = _model(5)
    px = _pixel_grid(cam)
    ours = cam.project(cam.unproject(px))
    xy = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist).reshape(-1, 2)
    theirs = cam.project(np.column_stack([xy, np.ones(len(xy))]))
    err_ours = np.abs(ours - px).max()
    err_cv = np.abs(theirs - px).max()
    assert err_ours < 1e-9
    assert err_cv > 1e-4 > err_ours


def test_fisheye_unproject_round_trip_inside_image_circle() -> None:
    cam = CameraModel((1280, 1024), K_FE, D_FE, "fisheye")
    px = _pixel_grid(cam, 16)
    rays = cam.unproject(px)
    ok = np.isfinite(rays[:, 0])
    # circular fisheye: the corners beyond the fold (530 px radius) are NaN;
    # pi 530^2 / (1280 * 1024) = 0.67
    assert 0.6 < ok.mean() < 0.75
    np.testing.assert_allclose(cam.project(rays[ok]), px[ok], atol=1e-9)
    assert np.all(ok == cam.valid_mask(px))
    # beyond 90 degrees the ray points backwards (z < 0): a ~220 degree field
    assert np.nanmin(rays[:, 2]) < 0


def test_ray_angles_centre_and_corner() -> None:
    cam = CameraModel.pinhole((64, 48), 50.0)
    ang = cam.ray_angles()
    assert ang.shape == (48, 64)
    # distortion-free: angle = atan(|p - c| / f), closed form
    corner = np.arctan(np.hypot(31.5, 23.5) / 50.0)
    np.testing.assert_allclose(ang[0, 0], corner, rtol=1e-12)
    np.testing.assert_allclose(ang.min(), np.arctan(np.hypot(0.5, 0.5) / 50), rtol=1e-12)


@pytest.mark.slow
def test_ray_angles_fast_path_matches_exact() -> None:
    cam = _model(5).scaled(2.5)  # 1600 x 1200: above 1 Mpx, takes the spline path
    fast = cam.ray_angles()
    rng = np.random.default_rng(0)
    px = np.column_stack([rng.integers(0, 1600, 3000), rng.integers(0, 1200, 3000)])
    px = np.vstack([px, [[0, 0], [1599, 1199], [0, 1199], [1599, 0]]])
    exact = np.arccos(cam.unproject(px.astype(float))[:, 2])
    np.testing.assert_allclose(fast[px[:, 1], px[:, 0]], exact, atol=1e-7)  # the documented bound


# -------- valid region


def test_rational_fold_on_left_images_is_detected() -> None:
    # Research note section 4a: CALIB_RATIONAL_MODEL on left*.jpg. An independent 1-D scan of
    # r -> r * (1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 + k5 r^4 + k6 r^6) (step 1e-5)
    # puts the first non-increasing sample at r = 0.2704 (15.13 deg, 137.8 px for f = 535.8).
    cam = CameraModel((640, 480), RATIONAL_K, RATIONAL_D, "opencv8")
    rep = check_valid_region(cam)
    assert not rep.covers_image and not rep.ok
    np.testing.assert_allclose(np.degrees(rep.valid_angle_rad), 15.13, atol=0.05)
    np.testing.assert_allclose(rep.valid_radius_px, 137.8, atol=1.0)  # tangential terms move it
    assert "folds inside the image" in rep.message
    with pytest.raises(InvalidDistortionError, match="degenerate"):
        require_valid_region(cam)
    mask = cam.valid_mask()
    assert mask.shape == (480, 640) and 0.1 < mask.mean() < 0.3
    assert mask[236, 342] and not mask[0, 0]
    assert np.isnan(cam.unproject([0.0, 0.0])).all()


def test_monotone_but_ill_conditioned_rational_fit_is_flagged() -> None:
    # Research note 4a, "left SB, RATIONAL": k1 = -20.37, k2 = 109.57 ... monotone over the
    # image (no fold before 89 deg) yet numerator and denominator nearly cancel.
    K = [[532.24, 0, 341.81], [0, 532.26, 232.02], [0, 0, 1]]
    d = [-20.37, 109.57, 0.0006, 0.0005, 23.71, -20.07, 103.42, 57.92]
    rep = check_valid_region(CameraModel((640, 480), K, d))
    assert rep.covers_image and rep.ill_conditioned
    assert rep.large_coefficients == ("k1", "k2", "k3", "k4", "k5", "k6")
    assert "ill-conditioned" in rep.message
    assert not check_valid_region(_model(5)).ill_conditioned


def test_ordinary_model_covers_image() -> None:
    cam = _model(5)
    rep = check_valid_region(cam)
    assert rep.covers_image and rep.ok and cam.covers_image()
    assert cam.valid_mask().all()
    assert require_valid_region(cam) is cam
    # corner field angle of OpenCV's left camera, checked against the ray through pixel (-0.5,-0.5)
    assert 0.6 < rep.image_max_angle_rad < 0.8


def test_fisheye_fold_outside_data_is_accepted_with_points() -> None:
    cam = CameraModel((1280, 1024), K_FE, D_FE, "fisheye")
    rep = check_valid_region(cam)
    assert not rep.covers_image  # the black corners are beyond theta_d's maximum
    # theta_d' = 1 + 3 k1 t^2 + 5 k2 t^4 + 7 k3 t^6 + 9 k4 t^8 has its root at 111.2 deg
    np.testing.assert_allclose(np.degrees(rep.valid_angle_rad), 111.2, atol=0.1)
    corners_seen = np.array([[300.0, 300.0], [900.0, 800.0], [604.0, 100.0]])
    rep2 = check_valid_region(cam, corners_seen)
    assert rep2.ok and not rep2.covers_image and "fisheye" in rep2.message
    with pytest.raises(InvalidDistortionError):
        require_valid_region(cam, [[0.0, 0.0]])


def test_truncated_model_folds_inside_image() -> None:
    # k1 = -0.2651, k2 = -0.0467 and nothing else: d(r_d)/dr = 1 - 3 * 0.2651 r^2 - 5 * 0.0467 r^4
    # vanishes at r = 0.9857 (closed form of the quadratic in r^2), i.e. 44.6 degrees.
    cam = CameraModel((640, 480), K_LEFT, D14[:4])
    a, b = 5 * 0.0467, 3 * 0.2651
    r_fold = np.sqrt((-b + np.sqrt(b * b + 4 * a)) / (2 * a))
    rep = check_valid_region(cam)
    assert not rep.covers_image
    # tangential terms tilt the fold a little per direction; the minimum is within 0.5 degree
    np.testing.assert_allclose(
        np.degrees(rep.valid_angle_rad), np.degrees(np.arctan(r_fold)), atol=0.5
    )


def test_positive_k1_never_folds() -> None:
    cam = CameraModel((640, 480), K_LEFT, [0.3, 0.1, 0, 0, 0.01])
    assert cam.valid_radius() == np.inf
    assert cam.covers_image()


# -------- hypothesis round trips

coef = st.floats(-0.3, 0.3, allow_nan=False)
small = st.floats(-0.005, 0.005, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(
    k=st.tuples(coef, coef, coef),
    p=st.tuples(small, small),
    extra=st.tuples(*[st.floats(-0.05, 0.05)] * 3),
    prism=st.tuples(*[small] * 4),
    tilt=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)),
    n=st.sampled_from([4, 5, 8, 12, 14]),
    uv=st.lists(st.tuples(st.floats(-0.5, 639.5), st.floats(-0.5, 479.5)), min_size=1, max_size=30),
)
def test_round_trip_property_pinhole(k, p, extra, prism, tilt, n, uv) -> None:
    d = np.array([k[0], k[1], p[0], p[1], k[2], *extra, *prism, *tilt])[:n]
    cam = CameraModel((640, 480), K_LEFT, d)
    px = np.array(uv)
    rays = cam.unproject(px)
    ok = cam.valid_mask(px)
    assert np.all(np.isfinite(rays[ok]))
    np.testing.assert_allclose(cam.project(rays[ok]), px[ok], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    k=st.tuples(*[st.floats(-0.05, 0.05)] * 4),
    uv=st.lists(st.tuples(st.floats(0, 1279), st.floats(0, 1023)), min_size=1, max_size=30),
)
def test_round_trip_property_fisheye(k, uv) -> None:
    cam = CameraModel((1280, 1024), K_FE, np.array(k), "fisheye")
    px = np.array(uv)
    rays = cam.unproject(px)
    ok = cam.valid_mask(px)
    np.testing.assert_allclose(cam.project(rays[ok]), px[ok], atol=1e-9)


_MODEL8 = _model(8)


@settings(max_examples=40, deadline=None)
@given(
    xyz=st.lists(
        st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.5, 5)), min_size=1, max_size=20
    )
)
def test_project_then_unproject_gives_the_direction(xyz) -> None:
    cam = _MODEL8
    pts = np.array(xyz)
    rays = cam.unproject(cam.project(pts))
    ok = cam.valid_mask(cam.project(pts))
    want = pts / np.linalg.norm(pts, axis=-1, keepdims=True)
    np.testing.assert_allclose(rays[ok], want[ok], atol=1e-11)


# -------- construction, helpers, serialisation


def test_to_dict_from_dict_round_trip() -> None:
    for cam in (_model(14), CameraModel((1280, 1024), K_FE, D_FE, "fisheye")):
        again = CameraModel.from_dict(cam.to_dict())
        assert again == cam and hash(again) == hash(cam)
        assert again.lens_model == cam.lens_model


def test_validation_messages() -> None:
    with pytest.raises(ValueError, match="expects 5 distortion coefficients, got 4"):
        CameraModel((640, 480), K_LEFT, np.zeros(4), "opencv5")
    with pytest.raises(
        ValueError, match="expected 4, 5, 8, 12 or 14 distortion coefficients, got 6"
    ):
        CameraModel((640, 480), K_LEFT, np.zeros(6))
    with pytest.raises(ValueError, match="3x3"):
        CameraModel((640, 480), np.eye(2), np.zeros(5))
    with pytest.raises(ValueError, match="invalid, it must be one of"):
        CameraModel((640, 480), K_LEFT, np.zeros(4), "kb4")
    with pytest.raises(ValueError, match="width, height"):
        CameraModel((640,), K_LEFT, np.zeros(5))


def test_from_opencv_shapes_and_names() -> None:
    cam = CameraModel.from_opencv((640, 480), K_LEFT, D14[:8].reshape(1, 8))
    assert cam.lens_model == "opencv8"
    assert cam.param_names == (
        "fx",
        "fy",
        "cx",
        "cy",
        "k1",
        "k2",
        "p1",
        "p2",
        "k3",
        "k4",
        "k5",
        "k6",
    )
    assert CameraModel.from_opencv((640, 480), K_LEFT, []).lens_model == "opencv5"
    assert coefficient_names("fisheye") == ("k1", "k2", "k3", "k4")
    assert lens_model_for_count(14) == "opencv14"
    assert cam.with_params(cam.params) == cam


def test_scaled_matches_resized_projection() -> None:
    # cv2.resize by 2: pixel centre x maps to 2 (x + 0.5) - 0.5
    cam = _model(5)
    big = cam.scaled(2.0)
    assert big.image_size == (1280, 960)
    np.testing.assert_allclose(big.project(P3), 2 * (cam.project(P3) + 0.5) - 0.5, atol=1e-9)


def test_pickle_keeps_checks_and_cache() -> None:
    import pickle

    cam = _model(8)
    cam.valid_mask([[0.0, 0.0]])  # computes the cached fold analysis
    again = pickle.loads(pickle.dumps(cam))
    assert again == cam and not again.K.flags.writeable
    assert "valid_field_angles" in again.__dict__


def test_model_is_immutable() -> None:
    cam = _model(5)
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        cam.lens_model = "opencv8"  # type: ignore[misc]
