"""Calibration: the acceptance numbers on real data, plain-OpenCV equivalence, covariance,
ground truth of synthetic projections, and the errors for degenerate input."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from camoptics.calibration.detect import Detection, DetectionSettings, detect_sources
from camoptics.calibration.intrinsics import calibrate
from camoptics.calibration.models import CameraModel, check_valid_region
from camoptics.calibration.synthetic import random_poses
from camoptics.calibration.targets import parse_board
from tests.conftest import shared_path

CAM = CameraModel(
    (640, 480),
    [[600.0, 0, 321.0], [0, 598.0, 238.0], [0, 0, 1]],
    [-0.25, 0.08, 0.001, -0.0005, 0.0],
    "opencv5",
)
BOARD = parse_board("chessboard:9x6:25mm")


def _projected_views(cam, board, poses, noise_px=0.0, seed=0, size=None):
    rng = np.random.default_rng(seed)
    out = []
    for i, T in enumerate(poses):
        obj = board.object_points()
        p = cam.project(obj @ T[:3, :3].T + T[:3, 3]) + rng.normal(0, noise_px, (len(obj), 2))
        out.append(
            Detection(
                f"v{i:02d}", None, size or cam.image_size, p, obj, np.arange(len(obj)), "projected"
            )
        )
    return out


@pytest.fixture(scope="module")
def left_detections():
    folder = shared_path("calib", "opencv_samples_left_right")
    r = detect_sources(
        sorted(folder.glob("left*.jpg")), BOARD, workers=2, progress=False, cache=False
    )
    return r.detections


def test_opencv_left_samples_acceptance(left_detections):
    # Done-when of issue 3: RMS per point <= 0.30 px and fx, fy in [532, 536] px
    # (plain OpenCV with the tutorial refinement: 536.07 px / 0.409 px; research note 4a)
    assert len(left_detections) == 13
    c = calibrate(left_detections, BOARD)
    assert c.rms_px <= 0.30
    assert 532 <= c.model.fx <= 536 and 532 <= c.model.fy <= 536
    assert c.views_used == 13
    # the tutorial corners give left02 a per-view RMS of 1.22 px (research note 4a); ours do not
    assert max(c.per_view_rms_px) < 0.4


def test_no_outlier_rejection_is_plain_opencv(left_detections):
    c = calibrate(left_detections, BOARD, outlier_rejection=False, regularization=False)
    obj = [d.object_points.astype(np.float32) for d in left_detections]
    img = [d.image_points.astype(np.float32) for d in left_detections]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, K, D, *_, std_in, _, _ = cv2.calibrateCameraExtended(
        obj, img, (640, 480), None, None, criteria=crit
    )
    assert abs(c.rms_px - rms) < 1e-6  # both RMS per point
    np.testing.assert_allclose(c.model.K, K, atol=1e-6)
    np.testing.assert_allclose(c.model.dist, D.ravel(), atol=1e-8)
    assert not c.outliers
    # our Gauss-Newton covariance vs calibrateCameraExtended's stdDeviationsIntrinsics
    sd = c.stddev
    for i, name in enumerate(("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")):
        assert sd[name] == pytest.approx(std_in.ravel()[i], rel=0.05), name


def test_synthetic_projections_recover_the_camera():
    poses = random_poses(CAM, BOARD, 20, rng=np.random.default_rng(2))
    views = _projected_views(CAM, BOARD, poses, noise_px=0.03)
    c = calibrate(views, BOARD)
    # 3-sigma of the noise-limited estimate stays inside the tolerances
    assert abs(c.model.fx / CAM.fx - 1) < 5e-4 and abs(c.model.fy / CAM.fy - 1) < 5e-4
    assert math.hypot(c.model.cx - CAM.cx, c.model.cy - CAM.cy) < 0.5
    assert c.rms_px == pytest.approx(0.03 * math.sqrt(2), rel=0.2)  # per point = sqrt(2) sigma
    assert c.stddev["fx"] < 0.3


def test_outliers_are_rejected_and_reported_point_by_point():
    poses = random_poses(CAM, BOARD, 10, rng=np.random.default_rng(4))
    views = _projected_views(CAM, BOARD, poses, noise_px=0.05, seed=1)
    bad = views[3]
    pts = bad.image_points.copy()
    pts[7] += [4.0, -3.0]  # a 5 px blunder
    views[3] = Detection(bad.source, None, bad.image_size, pts, bad.object_points, bad.ids, "x")
    c = calibrate(views, BOARD)
    assert [(o.view, o.point_id) for o in c.outliers] == [("v03", 7)]
    assert c.outliers[0].residual_px > 3 and "RMS" in c.outliers[0].reason and "per coordinate" in c.outliers[0].reason
    assert c.rms_px < 0.1
    plain = calibrate(views, BOARD, outlier_rejection=False)
    assert plain.rms_px > 0.15 and not plain.outliers


def test_mixed_image_sizes_skip_the_odd_view_by_name():
    poses = random_poses(CAM, BOARD, 6, rng=np.random.default_rng(6))
    views = _projected_views(CAM, BOARD, poses)
    views.append(_projected_views(CAM, BOARD, poses[:1], size=(800, 600))[0])
    views[-1] = Detection(
        "odd.jpg",
        None,
        (800, 600),
        views[-1].image_points,
        views[-1].object_points,
        views[-1].ids,
        "x",
    )
    c = calibrate(views, BOARD)
    assert c.views_used == 6 and c.views_total == 7
    assert c.skipped[0][0] == "odd.jpg" and "800x600" in c.skipped[0][1]


def test_too_few_views_and_fronto_parallel_views_are_refused():
    poses = random_poses(CAM, BOARD, 2, rng=np.random.default_rng(7))
    with pytest.raises(ValueError, match="at least 3 views"):
        calibrate(_projected_views(CAM, BOARD, poses), BOARD)
    flat = []
    for k, (x, y) in enumerate([(-0.1, -0.06), (-0.05, -0.03), (-0.12, -0.02), (0.0, -0.05)]):
        T = np.eye(4)
        T[:3, 3] = [x, y, 0.5 + 0.05 * k]
        flat.append(T)
    with pytest.raises(ValueError, match="nearly parallel"):
        calibrate(_projected_views(CAM, BOARD, flat, noise_px=0.05), BOARD)


def test_board_only_in_the_centre_is_flagged():
    poses = random_poses(CAM, BOARD, 8, rng=np.random.default_rng(8), fill=(0.12, 0.15))
    centred = []
    for T in poses:  # push every view to the image centre
        T = T.copy()
        ray = CAM.unproject([CAM.cx, CAM.cy])
        centre = T[:3, :3] @ np.array([0.1, 0.0625, 0]) + T[:3, 3]
        T[:3, 3] += ray * np.linalg.norm(centre) - centre
        centred.append(T)
    views = _projected_views(CAM, BOARD, centred, noise_px=0.05)
    c = calibrate(views, BOARD)
    # regularised (the default): k3 stays free, held near 0 by its prior, and said so
    assert any("covers only" in w and "regularised" in w for w in c.warnings)
    assert c.stddev["k3"] < 0.1  # the prior's 1-sigma bounds it
    plain = calibrate(views, BOARD, regularization=False)
    assert any("covers only" in w and "fixed at 0" in w for w in plain.warnings)
    assert "k3" not in plain.stddev  # fixed at 0: not extrapolated


def test_calibration_round_trips_through_dict():
    poses = random_poses(CAM, BOARD, 5, rng=np.random.default_rng(9))
    c = calibrate(_projected_views(CAM, BOARD, poses, noise_px=0.05), BOARD)
    c2 = type(c).from_dict(c.to_dict())
    assert c2.model == c.model and c2.stddev == c.stddev and c2.view_names == c.view_names


@pytest.mark.slow
def test_real_fisheye_calibrates_out_of_the_box():
    # Done-when: fisheye model, RMS <= 0.35 px, where cv2.fisheye.calibrate's default init fails
    folder = shared_path("calib", "dyfcalid_fisheye_chessboard")
    r = detect_sources(
        sorted(folder.glob("*.jpg")), "chessboard:6x7:10mm", workers=2, progress=False, cache=False
    )
    assert len(r.detections) == 10
    c = calibrate(r.detections, model="fisheye")
    assert c.model.lens_model == "fisheye" and c.rms_px <= 0.35
    # research note 4c (OpenCV, equidistant seed): fx 349.48, fy 347.69, cx 604.19, cy 530.96
    assert c.model.fx == pytest.approx(349.5, abs=3) and c.model.cx == pytest.approx(604.2, abs=3)


@pytest.mark.slow
def test_all_four_charuco_videos_calibrate():
    folder = shared_path("calib", "caliscope_charuco_intrinsic")
    b = parse_board(folder / "charuco.toml")
    r = detect_sources(
        sorted(folder.glob("cam_*.mp4")),
        b,
        DetectionSettings(video_max_frames=16),
        workers=2,
        progress=False,
        cache=False,
    )
    for s in r.sources:
        c = calibrate(list(s.detections), b)
        assert c.views_used >= 5 and c.rms_px < 0.5, s.source
        # research note 4d (all 48 frames): fx 875.6 / 717.2 / 664.5 / 643.6 px, 1-sigma 5-14 px
        ref = {"cam_0": 875.6, "cam_1": 717.2, "cam_2": 664.5, "cam_3": 643.6}
        key = s.source.rsplit("/", 1)[-1][:5]
        assert abs(c.model.fx - ref[key]) < 60, (key, c.model.fx)


def test_rational_blow_up_is_regularised_not_returned():
    # research note 0.5: CALIB_RATIONAL_MODEL on the tutorial corners of left*.jpg gives
    # k1 = -24.2, k2 = 147.1, k5 = 140.5; we re-solve with k4..k6 fixed and say so
    folder = shared_path("calib", "opencv_samples_left_right")
    dets = []
    for f in sorted(folder.glob("left*.jpg")):
        g = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        _ok, c = cv2.findChessboardCorners(g, (9, 6), flags=3)
        c = cv2.cornerSubPix(g, c, (11, 11), (-1, -1), (3, 30, 1e-3)).reshape(-1, 2)
        dets.append(
            Detection(
                f.name,
                None,
                (640, 480),
                c.astype(float),
                BOARD.object_points(),
                np.arange(54),
                "tutorial",
            )
        )
    c = calibrate(dets, BOARD, model="opencv8", outlier_rejection=False)
    assert np.abs(c.model.dist).max() < 1.0
    assert any("degenerate" in w for w in c.warnings)
    assert "k4" not in c.stddev
    # and the plain 5-term solve reproduces the research's OpenCV number (RMS 0.4087, fx 536.07)
    c5 = calibrate(dets, BOARD, model="opencv5", outlier_rejection=False, regularization=False)
    assert c5.rms_px == pytest.approx(0.4087, abs=2e-3) and c5.model.fx == pytest.approx(
        536.07, abs=0.1
    )
    # outlier rejection repairs most of the tutorial's corner blunders
    cr = calibrate(dets, BOARD, model="opencv5")
    assert cr.outliers and cr.rms_px < 0.25 and 532 <= cr.model.fx <= 536


@pytest.mark.slow
def test_fold_of_the_final_model_is_reported_on_cam_3():
    """cam_3.mp4 (ChArUco webcam, 23 frames, 4 outliers rejected): the final opencv5 model folds
    560 px from the principal point, inside the 1280x720 image (measured with check_valid_region
    on the final model; 634 px without the prior). The fold check used to run only before outlier
    rejection and said nothing (cam_1.mp4 folded 741 px out with the old outlier rule; with
    mrcal's rule its final model no longer folds, 860 px)."""
    import re

    folder = shared_path("calib", "caliscope_charuco_intrinsic")
    b = parse_board(folder / "charuco.toml")
    r = detect_sources([folder / "cam_3.mp4"], b, DetectionSettings(), workers=1, progress=False, cache=False)
    c = calibrate(r.detections, b)
    assert c.outliers
    folds = [w for w in c.warnings if "folds" in w and "principal point" in w]
    assert folds, c.warnings
    radius = float(re.search(r"folds (\d+) px", folds[0]).group(1))
    assert radius == pytest.approx(check_valid_region(c.model).valid_radius_px, abs=1)
    assert 500 < radius < 734  # inside the half-diagonal of 1280 x 720
