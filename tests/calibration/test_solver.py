"""The bundle adjustment of camoptics.calibration.solver: OpenCV's optimum without a prior, the regularised
(posterior) solve on renders whose boards cover only the image centre, and the board warp
against ground truth and against mrcal on the same corners."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from camoptics.calibration.detect import Detection, DetectionSettings, detect
from camoptics.calibration.intrinsics import calibrate
from camoptics.calibration.models import CameraModel
from camoptics.calibration.solver import board_extent, distortion_prior, refine, warp_basis
from camoptics.calibration.synthetic import random_poses, render_set, sample_camera
from camoptics.calibration.targets import parse_board
from camoptics.calibration.uncertainty import calibration_covariance, projection_uncertainty, true_projection_error

CAM = CameraModel(
    (640, 480), [[600.0, 0, 321.0], [0, 598.0, 238.0], [0, 0, 1]], [-0.25, 0.08, 0.001, -0.0005, 0.0], "opencv5"
)
BOARD = parse_board("chessboard:9x6:25mm")


def _projected(cam, poses, noise_px=0.05, seed=0, warp=(0.0, 0.0)):
    rng = np.random.default_rng(seed)
    obj = BOARD.object_points()
    ext = board_extent([obj])
    bent = obj.copy()
    bent[:, 2] += warp_basis(obj, ext) @ np.asarray(warp)
    out = []
    for i, T in enumerate(poses):
        q = cam.project(bent @ T[:3, :3].T + T[:3, 3]) + rng.normal(0, noise_px, (len(obj), 2))
        out.append(Detection(f"v{i:02d}", None, cam.image_size, q, obj, np.arange(len(obj)), "projected"))
    return out


def test_refine_without_prior_is_opencvs_optimum():
    # same corners, same model: the optimum cv2.calibrateCamera finds, from a perturbed start
    views = _projected(CAM, random_poses(CAM, BOARD, 10, rng=np.random.default_rng(3)), seed=1)
    obj = [v.object_points for v in views]
    img = [v.image_points for v in views]
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-14)
    _, K, D, rv, tv = cv2.calibrateCamera(
        [o.astype(np.float32) for o in obj], [i.astype(np.float32) for i in img], (640, 480), None, None,
        criteria=crit,
    )  # fmt: skip
    ref = CameraModel((640, 480), K, D.ravel(), "opencv5")
    start = ref.with_params(ref.params * np.r_[1.01, 0.99, 1, 1, 0.9, 1.1, 1, 1, 1.0])
    r = refine(start, np.array(rv).reshape(-1, 3), np.array(tv).reshape(-1, 3), obj, img)
    # OpenCV's termination leaves k3 ~6e-5 from the optimum; ours is at least as low in cost
    # and projects the same to well under a thousandth of a pixel
    cost_cv = sum(
        float(np.sum((ref.project(o @ cv2.Rodrigues(a)[0].T + b.ravel()) - i) ** 2))
        for o, i, a, b in zip(obj, img, rv, tv, strict=True)
    )
    assert r.cost <= cost_cv * (1 + 1e-9)
    np.testing.assert_allclose(r.model.params[:4], ref.params[:4], atol=3e-4)  # px
    g = np.stack(np.meshgrid(np.linspace(0, 639, 9), np.linspace(0, 479, 7)), -1).reshape(-1, 2)
    rays = ref.unproject(g)
    assert np.max(np.abs(r.model.project(rays) - ref.project(rays))) < 5e-3  # px (2.5e-3 at the corners)


def test_warp_is_recovered_from_projections_of_a_bent_board():
    # ground truth: a board bowed 1.0 mm along x and -0.5 mm along y at its centre
    views = _projected(CAM, random_poses(CAM, BOARD, 12, rng=np.random.default_rng(5)), 0.05, 2, (1e-3, -5e-4))
    c = calibrate(views, board_warp=True)
    w, sd = np.array(c.board_warp_m), np.array(c.board_warp_std_m)
    assert np.all(np.abs(w - [1e-3, -5e-4]) < 3 * sd), (w, sd)
    assert np.all(sd < 1e-4)
    flat = calibrate(views)
    assert c.rms_px < flat.rms_px


def test_prior_with_no_weight_is_the_unregularised_covariance():
    views = _projected(CAM, random_poses(CAM, BOARD, 8, rng=np.random.default_rng(6)), seed=3)
    plain = calibrate(views, regularization=False)
    weak = calibrate(views, regularization=1e6)  # coefficients 1e6 wide; principal point +-64 px
    # OpenCV's termination and the +-64 px centre prior move nothing beyond these
    np.testing.assert_allclose(weak.model.K, plain.model.K, atol=0.01)
    np.testing.assert_allclose(weak.model.dist, plain.model.dist, atol=1e-3)
    np.testing.assert_allclose(np.sqrt(np.diag(weak.covariance)), np.sqrt(np.diag(plain.covariance)), rtol=1e-2)


def test_prior_rows():
    p = distortion_prior(CameraModel.pinhole((640, 480), 500.0, lens_model="opencv8"), coefficient_sigma=0.5)
    # centre pixel (2 rows) then k1 k2 p1 p2 k3 at 1/0.5 and k4 k5 k6 five times harder (mrcal)
    assert p.L.shape == (10, 12)
    np.testing.assert_allclose(np.diag(p.L[2:, 4:]), [2, 2, 2, 2, 2, 10, 10, 10])
    assert p.residuals(CameraModel.pinhole((640, 480), 500.0, lens_model="opencv8").params) == pytest.approx(0)


def _centre_renders(cam, seed):
    board = parse_board("chessboard:9x6:20mm")
    views = render_set(
        cam, board, 12, seed=seed, region=(0.2, 0.2, 0.8, 0.8), fill=(0.3, 0.45), supersample=3,
        blur_sigma_px=0.7, noise_sigma=1.0, vignetting=0.25,
    )  # fmt: skip
    dets, truth = [], []
    for i, v in enumerate(views):
        d = detect(v.image, board, DetectionSettings())
        assert d is not None
        dets.append(Detection(f"v{i:02d}", None, d.image_size, d.image_points, d.object_points, d.ids, d.detector))
        truth.append(v)
    return board, dets, truth


def _truth_check(cam, board, cal, dets, truth, cov=None):
    """(max true projection error over a 16 x 12 grid, fraction of it inside 3 sigma)."""
    rv, tv = [], []
    bp = board.object_points()
    for d, v in zip(dets, truth, strict=True):
        j = np.linalg.norm(d.image_points[:, None] - v.corners_px[None], axis=-1).argmin(axis=1)
        P = bp[j] @ v.T_cam_board[:3, :3].T + v.T_cam_board[:3, 3]
        A, ca, cb = d.object_points, d.object_points.mean(0), P.mean(0)
        U, _, Vt = np.linalg.svd((A - ca).T @ (P - cb))
        R = Vt.T @ np.diag([1, 1, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
        rv.append(cv2.Rodrigues(R)[0].ravel())
        tv.append(cb - R @ ca)
    X, Y = np.meshgrid(np.linspace(0, 639, 16), np.linspace(0, 479, 12))
    px = np.stack([X, Y], -1).reshape(-1, 2)
    rve = np.array([cv2.Rodrigues(T[:3, :3])[0].ravel() for T in cal.T_cam_board])
    tve = np.array([T[:3, 3] for T in cal.T_cam_board])
    e = np.linalg.norm(true_projection_error(cam, np.array(rv), np.array(tv), cal.model, rve, tve, px), axis=-1)
    s = projection_uncertainty(calibration_covariance(cal, dets) if cov is None else cov, px)
    return float(np.max(e)), float(np.mean(e <= 3 * s))


#: Worst true projection error over the 16 x 12 grid (px) of the default fit of the centre-only
#: renders of the sample camera, seeds 1-6, measured with this file's helpers: the reported
#: 3-sigma bound covers the truth at 100 % of the grid on all six; without the prior 4.8 / 43.1 /
#: 2.3 / 289 / 334 / 5.5 px, covering 66-100 %; fx within 0.025 % of the truth on all six.
#: Seeds 7-16: 4.41 / 1.82 / 1.15 / 1.73 / 2.74 / 5.39 / 2.05 / 2.04 / 1.86 / 6.16 px (12 of 16
#: within 5 px; why no prior reaches all: the next test and the solver's docstring).
CENTRE_ONLY_WORST_PX = {1: 4.29, 2: 1.20, 3: 0.32, 4: 10.02, 5: 8.52, 6: 2.95}


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_centre_only_corners_cannot_tell_k2(seed):
    """Why issue 19's "<= 5 px everywhere from centre-only boards" is out of reach of any prior
    that does not know the lens: two lenses that differ only in k2 (the sample camera's 0.09,
    and 0 with the other intrinsics and the poses refitted) put the corners of the centre-only
    poses of ``_centre_renders`` (boards in the central 60 %, the data reaching 33-40 % of the
    half-diagonal) within 0.002 px RMS of each other, a tenth of the detector's 0.02 px noise on
    these renders, yet project 12.5-12.8 px apart at the worst point of the 16 x 12 grid (after
    mrcal's best rotation over the central disc). Whatever an estimator returns from such
    corners, it is >= 6.3 px off for one of the two lenses. Ground truth: exact projections of
    the sample camera (no detector, no noise), seeds 1-6 measured 0.0012-0.0018 px RMS and
    12.5-12.8 px; with k3 free as well the two fit to 0.0004 px and are 52-68 px apart."""
    from camoptics.calibration.crossval import projection_diff

    cam = sample_camera()
    board = parse_board("chessboard:9x6:20mm")
    poses = random_poses(cam, board, 12, rng=np.random.default_rng(seed), region=(0.2, 0.2, 0.8, 0.8),
                         fill=(0.3, 0.45))  # fmt: skip
    obj = board.object_points()
    objs = [obj] * len(poses)
    imgs = [cam.project(obj @ T[:3, :3].T + T[:3, 3]) for T in poses]
    rv = np.array([cv2.Rodrigues(T[:3, :3])[0].ravel() for T in poses])
    tv = np.array([T[:3, 3] for T in poses])
    no_k2 = cam.with_dist(np.r_[cam.dist[0], 0.0, cam.dist[2:]], "opencv5")
    r = refine(no_k2, rv, tv, objs, imgs, free=[n for n in cam.param_names if n not in ("k2", "k3")])
    res = np.concatenate([r.model.project(o @ cv2.Rodrigues(a)[0].T + b) - q
                          for o, q, a, b in zip(objs, imgs, r.rvecs, r.tvecs, strict=True)])  # fmt: skip
    assert math.sqrt(float(np.mean(res**2))) < 0.005  # px: a quarter of the detector's noise
    assert float(np.nanmax(projection_diff(cam, r.model, grid=(16, 12)).diff_px)) > 10.0  # px


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 4])
def test_regularised_fit_of_centre_only_renders_is_right_and_honest(seed):
    """Boards only in the central 60 % of the width and height of renders of the sample camera
    (k3 = -0.01), ground truth of the render. Issue 19: the default model's true error <= 5 px
    everywhere (mrcal 8.4 px at its worst point on such a set), the 3-sigma bound covering the
    truth at >= 95 % of the grid. Seed 2 (1.2 px) meets it; seed 4, a set whose unregularised
    fit is 289 px off, is 10.0 px off with the default prior, honestly inside its 3-sigma bound
    (CENTRE_ONLY_WORST_PX: 4 of 6 seeds meet the 5 px line, all six the coverage). The solver
    docstring has six seeds of three lenses and why the prior's 1-sigma is 0.1."""
    from camoptics.calibration.uncertainty import covariance_with_model_error

    cam = sample_camera()
    board, dets, truth = _centre_renders(cam, seed)
    plain = calibrate(dets, regularization=False)
    reg = calibrate(dets)
    e_plain, _ = _truth_check(cam, board, plain, dets, truth)
    e_reg, cover_reg = _truth_check(cam, board, reg, dets, truth, covariance_with_model_error(reg, dets)[0])
    assert cover_reg >= 0.95, (e_reg, cover_reg)
    # tolerance: 25 % over the measured worst point (the renders' noise is seeded, the solver's
    # termination is not bit-exact across BLAS builds)
    assert e_reg <= 1.25 * CENTRE_ONLY_WORST_PX[seed], e_reg
    if CENTRE_ONLY_WORST_PX[seed] <= 5.0:
        assert e_reg <= 5.0, e_reg
    assert e_plain > 3 * e_reg, (e_plain, e_reg)
    # well inside the data the prior moves nothing that matters: fx within 0.05 %
    assert abs(reg.model.fx / cam.fx - 1) < 5e-4


@pytest.mark.slow
@pytest.mark.parametrize(("lens", "seed"), [("sample", 1), ("k3=0.25", 2), ("k3=0.25", 3)])
def test_default_prior_keeps_fx_of_well_spread_renders(lens, seed):
    """Issue 19: on renders whose boards spread over the image the default prior (N(0, 0.1^2) per
    coefficient) keeps fx within 0.05 % of the truth, also for a lens whose k3 (0.25, the
    left*.jpg-like TRUE_MODEL) the prior pulls hardest on. Ground truth of the render; the same
    renders solved without the prior are the reference for "moves nothing measurable"."""
    from tests.calibration.uncertainty_synth import TRUE_MODEL

    cam = sample_camera() if lens == "sample" else TRUE_MODEL
    board = parse_board("chessboard:9x6:20mm")
    views = render_set(cam, board, 12, seed=seed, supersample=3, blur_sigma_px=0.7, noise_sigma=1.0, vignetting=0.25)
    dets = [d for i, v in enumerate(views)
            if (d := detect(v.image, board, DetectionSettings(), source=f"v{i:02d}")) is not None]  # fmt: skip
    assert len(dets) >= 10
    reg = calibrate(dets)
    plain = calibrate(dets, regularization=False)
    assert abs(reg.model.fx / cam.fx - 1) < 5e-4, (reg.model.fx, cam.fx)
    assert abs(plain.model.fx / cam.fx - 1) < 5e-4, (plain.model.fx, cam.fx)


@pytest.mark.slow
def test_board_warp_on_left_samples_matches_mrcal():
    # mrcal 2.2 (mrcal-calibrate-cameras, LENSMODEL_OPENCV5, defaults) on these same classic
    # corners, measured here: calobject_warp = (1.851e-05, -1.668e-04) m, RMS 0.1679 px per point
    # over its inliers (18 outliers). Ours, mrcal's outlier rule and the default prior: 21
    # outliers, (0.42e-05, -1.637e-04) m, RMS 0.1675 px (0.1752 px without the warp, 18 outliers:
    # exactly mrcal's). Issue 19: RMS <= 0.168 px, warp within 0.05 mm of mrcal's.
    from tests.calibration.uncertainty_synth import left_corners_classic

    dets = left_corners_classic()
    flat = calibrate(dets)
    assert len(flat.outliers) == 18
    c = calibrate(dets, board_warp=True)
    assert np.all(np.abs(np.array(c.board_warp_m) - [1.851e-5, -1.668e-4]) < 5e-5)
    assert c.rms_px < flat.rms_px - 0.005
    assert c.rms_px <= 0.168
    assert math.isfinite(c.board_warp_std_m[0]) and c.board_warp_std_m[1] < 5e-5
