"""The splined stereographic lens model: mrcal's projection, exact inverse and derivatives, the
calibration on renders and real sets, and the .cameramodel export read back by mrcal itself."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pytest

from camoptics.calibration.formats import export_camera, load_camera
from camoptics.calibration.intrinsics import calibrate
from camoptics.calibration.models import CameraModel
from camoptics.calibration.splined import SplineConfig, rays_to_u, splined_project, splined_unproject
from camoptics.calibration.uncertainty import project_with_jacobians

CFG = SplineConfig(8, 6, 80)


def _mrcal_python() -> str | None:
    """/usr/bin/python3 when it can import mrcal (Debian's python3-mrcal), else None."""
    py = shutil.which("python3", path="/usr/bin")
    if py is None:
        return None
    r = subprocess.run([py, "-c", "import mrcal"], capture_output=True)
    return py if r.returncode == 0 else None


def _mrcal_projection(tmp_path, model: CameraModel, v: np.ndarray, name: str) -> np.ndarray:
    """mrcal's projection of rays ``v`` through ``model`` exported as ``name`` (skips without mrcal)."""
    py = _mrcal_python()
    if py is None:
        pytest.skip("mrcal is not importable by /usr/bin/python3 (apt-get install python3-mrcal)")
    path = export_camera(tmp_path / name, model, "mrcal")
    np.save(tmp_path / "v.npy", v)
    code = (
        "import mrcal, numpy as np, json\n"
        f"m = mrcal.cameramodel('{path}')\n"
        f"print(json.dumps(mrcal.project(np.load('{tmp_path / 'v.npy'}'), *m.intrinsics()).tolist()))\n"
    )
    r = subprocess.run([py, "-c", code], capture_output=True, text=True, check=True)
    return np.array(json.loads(r.stdout))


def _model(seed: int = 0, scale: float = 0.02) -> CameraModel:
    c = np.random.default_rng(seed).normal(0, scale, CFG.n_coefficients)
    return CameraModel((640, 480), [[500.0, 0, 320.0], [0, 505.0, 240.0], [0, 0, 1]], c, CFG.name)


def _rays(n: int = 300, seed: int = 1) -> np.ndarray:
    """Unit rays up to 35 degrees off axis (inside CFG's knot grid, 40 degrees at its x edge)."""
    rng = np.random.default_rng(seed)
    th = np.radians(35.0) * np.sqrt(rng.uniform(0, 1, n))
    ph = rng.uniform(-np.pi, np.pi, n)
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)


def test_config_names_and_knots():
    assert SplineConfig.parse("splined_order=3_Nx=8_Ny=6_fov_x_deg=80") == CFG
    assert SplineConfig.parse(CFG.mrcal_name) == CFG
    kx, _ = CFG.knots()
    # mrcal: segments_per_u = (Nx - 1 - 2) / (2 * 2 tan(fov_x / 4)); knots centred on u = 0
    assert kx[-1] == pytest.approx((CFG.nx - 1) / 2 / (5 / (4 * np.tan(np.radians(80) / 4))))
    with pytest.raises(ValueError, match="splined lens model"):
        SplineConfig.parse("splined_Nx=8")


def test_zero_correction_is_the_stereographic_projection():
    # Snyder 1987: rho = 2 tan(theta / 2)
    v = _rays()
    (g,) = splined_project(v, np.zeros(CFG.n_coefficients), CFG)
    theta = np.arccos(v[:, 2])
    np.testing.assert_allclose(np.hypot(g[:, 0], g[:, 1]), 2 * np.tan(theta / 2), rtol=1e-12)


def test_unproject_inverts_project_and_jacobians_match_differences():
    cam = _model()
    v = _rays()
    q = cam.project(v)
    np.testing.assert_allclose(cam.unproject(q), v, atol=1e-11)
    P = v * 2.0
    q0, d_int, d_r, d_t = project_with_jacobians(cam, [0.1, -0.2, 0.05], [0.01, 0.0, 0.1], P[:50])
    h = 1e-6
    for j in (0, 3, 4 + 2 * 27, 5 + 2 * 27):  # fx, cy and one control point's du_x, du_y
        p = cam.params.copy()
        p[j] += h
        qa = project_with_jacobians(cam.with_params(p), [0.1, -0.2, 0.05], [0.01, 0.0, 0.1], P[:50])[0]
        np.testing.assert_allclose((qa - q0) / h, d_int[:, :, j], atol=1e-4 * max(1.0, np.abs(d_int[:, :, j]).max()))
    e = np.array([0.0, h, 0.0])
    qa = project_with_jacobians(cam, [0.1, -0.2 + h, 0.05], [0.01, 0.0, 0.1], P[:50])[0]
    np.testing.assert_allclose((qa - q0) / h, d_r[:, :, 1], atol=1e-3)
    qa = project_with_jacobians(cam, [0.1, -0.2, 0.05], np.array([0.01, 0.0, 0.1]) + e, P[:50])[0]
    np.testing.assert_allclose((qa - q0) / h, d_t[:, :, 1], atol=1e-3)


def test_valid_region_and_formats():
    cam = _model(2, 0.005)
    assert cam.covers_image()
    rays, ok = splined_unproject(cam.pixels_to_distorted_normalised(np.array([[10.0, 10.0]])), cam.dist, CFG)
    assert ok.all() and np.isfinite(rays).all()
    assert np.abs(rays_to_u(rays)[0]).max() < CFG.u_edge
    for fmt in ("ros", "kalibr", "colmap"):
        with pytest.raises(ValueError, match="no non-parametric lens model"):
            export_camera(f"/nonexistent/x.{fmt}", cam, fmt)


def test_native_and_mrcal_files_round_trip(tmp_path):
    cam = _model(3)
    for name, fmt in (("camera.yaml", "opencv"), ("camera.json", "json"), ("camera.cameramodel", "mrcal")):
        p = export_camera(tmp_path / name, cam, fmt)
        back = load_camera(p)
        assert back.lens_model == cam.lens_model
        np.testing.assert_allclose(back.params, cam.params, rtol=1e-15)


def test_mrcal_reads_our_export_and_projects_the_same(tmp_path):
    # Measured once with Debian's mrcal 2.2 (python3-mrcal): 5.7e-14 px max over a 20 x 15 grid
    # of a splined model calibrated on left*.jpg; here on a random model, 1e-6 px is ample
    py = _mrcal_python()
    if py is None:
        pytest.skip("mrcal is not importable by /usr/bin/python3 (apt-get install python3-mrcal)")
    cam = _model(4)
    path = export_camera(tmp_path / "splined.cameramodel", cam, "mrcal")
    v = _rays(200, 5)
    np.save(tmp_path / "v.npy", v)
    code = (
        "import mrcal, numpy as np, json, sys\n"
        f"m = mrcal.cameramodel('{path}')\n"
        f"v = np.load('{tmp_path / 'v.npy'}')\n"
        "print(json.dumps({'lens': m.intrinsics()[0], 'q': mrcal.project(v, *m.intrinsics()).tolist()}))\n"
    )
    r = subprocess.run([py, "-c", code], capture_output=True, text=True, check=True)
    out = json.loads(r.stdout)
    assert out["lens"] == CFG.mrcal_name
    assert np.max(np.abs(np.array(out["q"]) - cam.project(v))) < 1e-6


def _projected_views(cam, n, noise, seed):
    from camoptics.calibration.detect import Detection
    from camoptics.calibration.synthetic import random_poses
    from camoptics.calibration.targets import parse_board

    board = parse_board("chessboard:9x6:25mm")
    rng = np.random.default_rng(seed)
    obj = board.object_points()
    out, poses = [], random_poses(cam, board, n, rng=rng)
    for i, T in enumerate(poses):
        q = cam.project(obj @ T[:3, :3].T + T[:3, 3]) + rng.normal(0, noise, (len(obj), 2))
        out.append(Detection(f"v{i:02d}", None, cam.image_size, q, obj, np.arange(len(obj)), "projected"))
    return out, poses


@pytest.mark.slow
def test_splined_fit_of_an_opencv5_lens_is_right_and_honest():
    # ground truth: the sample camera (opencv5) in 14 views with 0.1 px noise. Measured: true
    # projection error (mean-frames) over the 16 x 12 grid, median 0.51 px (8 x 6 knots cannot
    # follow the polynomial exactly), inside the 3-sigma bound at 100 % of the grid
    import cv2

    from camoptics.calibration.synthetic import sample_camera
    from camoptics.calibration.uncertainty import calibration_covariance, projection_uncertainty, true_projection_error

    cam = sample_camera()
    views, poses = _projected_views(cam, 14, 0.1, 7)
    c = calibrate(views, model="splined", spline_knots=(8, 6))
    assert c.model.is_splined and c.rms_px == pytest.approx(0.1 * np.sqrt(2), rel=0.15)
    X, Y = np.meshgrid(np.linspace(0, 639, 16), np.linspace(0, 479, 12))
    px = np.stack([X, Y], -1).reshape(-1, 2)
    rvt = np.array([cv2.Rodrigues(T[:3, :3])[0].ravel() for T in poses])
    tvt = np.array([T[:3, 3] for T in poses])
    rve = np.array([cv2.Rodrigues(T[:3, :3])[0].ravel() for T in c.T_cam_board])
    tve = np.array([T[:3, 3] for T in c.T_cam_board])
    e = np.linalg.norm(true_projection_error(cam, rvt, tvt, c.model, rve, tve, px), axis=-1)
    s = projection_uncertainty(calibration_covariance(c, views), px)
    assert np.median(e) < 1.0 and np.mean(e <= 3 * s) >= 0.95, (np.median(e), np.mean(e <= 3 * s))


@pytest.mark.slow
def test_cli_splined_with_board_warp(tmp_path):
    # the bundled sample (rendered, flat board): --model splined --spline-knots 8x6 writes a
    # camera.yaml that reads back as the same splined model, and --board-warp reports mm
    from click.testing import CliRunner

    from camoptics.calibrate import _sample_folder
    from camoptics.cli import _register, cli

    _register()
    out = tmp_path / "camera.yaml"
    r = CliRunner().invoke(cli, [
        "calibrate", str(_sample_folder()), "--board", "chessboard:9x6:25mm", "--model", "splined",
        "--spline-knots", "8x6", "--board-warp", "--out", str(out), "--json", "--workers", "1", "--no-cache",
    ])  # fmt: skip
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["lens_model"].startswith("splined_order=3_Nx=8_Ny=6") and set(s["stddev"]) == {"fx", "fy", "cx", "cy"}
    assert abs(s["board_warp_mm"]["x"]) < 3 * s["board_warp_mm"]["x_std"] + 0.05  # a flat render
    assert load_camera(out).lens_model == s["lens_model"]
    bad = CliRunner().invoke(cli, ["calibrate", str(_sample_folder()), "--board", "chessboard:9x6:25mm",
                                   "--model", "splined", "--spline-knots", "3"])
    assert bad.exit_code == 2 and "NXxNY" in bad.output


@pytest.mark.slow
@pytest.mark.shared_data
def test_splined_on_the_real_fisheye_is_honest_and_mrcal_projects_it(shared_data, tmp_path):
    """The dyfcalid ~180 deg fisheye (10 views), --model splined (12 x 9 knots), calibrated on the
    even and the odd views: the halves' difference inside the image circle (95 % of its radius)
    where the boards were, against the reported 1-sigma of the halves
    (covariance_with_model_error: the smoothness prior loosened 3x plus the squared shift).
    Measured: within 3 sigma at 98 % of those grid points, median ratio 0.82 (the spline's own
    posterior: 80 %, 1.6; the fisheye model's own covariance: median ratio 1.4). The halves differ
    by 1.7 px (median; fisheye model 0.78 px): ten views do not pin down 216 control values as
    well as four terms of a model that fits the lens. Then mrcal (Debian's 2.2) reads the export
    of a half and projects within 0.01 px of ours (issue 19)."""
    from camoptics.calibration.crossval import cross_validate
    from camoptics.calibration.detect import DetectionSettings, detect_sources
    from camoptics.calibration.imagecircle import image_circle_from_files
    from camoptics.calibration.uncertainty import covariance_with_model_error, projection_uncertainty

    folder = shared_data("calib", "dyfcalid_fisheye_chessboard")
    imgs = sorted(folder.glob("*.jpg"))
    dets = detect_sources(imgs, "chessboard:6x7:10mm", DetectionSettings(timeout_s=None), workers=1, progress=False,
                          cache=False).detections  # fmt: skip
    assert len(dets) == 10
    covs = []

    def solve(sub):
        cal = calibrate(sub, model="splined")
        cov, info = covariance_with_model_error(cal, sub)
        assert "loosened" in info["method"]
        covs.append(cov)
        return cal.model, cov

    cv = cross_validate(dets, solve, observed_points=[d.image_points for d in dets])
    circle = image_circle_from_files([str(p) for p in imgs])
    X, Y = np.meshgrid(cv.diff.xs, cv.diff.ys)
    g = np.stack([X, Y], -1)
    pred = np.hypot(*(projection_uncertainty(c, g) for c in covs))
    ok = cv.in_data & circle.contains(g, 0.05 * circle.radius_px) & np.isfinite(cv.diff.diff_px) & np.isfinite(pred)
    ratio = cv.diff.diff_px[ok] / pred[ok]
    assert ok.sum() > 100
    assert np.mean(ratio <= 3) >= 0.95 and 0.4 < np.median(ratio) < 1.5, (np.mean(ratio <= 3), np.median(ratio))

    v = cv.model_a.unproject(g[ok])
    q = _mrcal_projection(tmp_path, cv.model_a, v, "fisheye.cameramodel")
    assert np.max(np.abs(q - cv.model_a.project(v))) < 0.01


def _corner_max(cv):
    return max(cv.diff.named_px[k] for k in ("top_left", "top_right", "bottom_left", "bottom_right"))


@pytest.mark.slow
def test_splined_corners_cross_validate_no_worse_than_opencv5_on_renders():
    """Issue 19: the splined model's even/odd halves differ at the image corners by no more than
    the default opencv5's. Ground truth: mrcal 2.2's OPENCV8 fit of left*.jpg (research notes 4b;
    k4..k6 small, so opencv5 nearly but not exactly follows it), 12 random views, 0.15 px noise.
    Measured (largest of the four corners, px): seed 0 splined 11.05 / opencv5 13.30, seed 2
    4.92 / 5.04; with the spline's prior centred on OpenCV's unregularised opencv5 fit (the old
    start) 6.55 / 13.30 and 7.91 / 5.04 (worse than opencv5); seed 1 20.6 / 89.0 (left out: 30 s)."""
    from camoptics.calibration.crossval import cross_validate

    cam = CameraModel((640, 480), [[540.0, 0, 330.0], [0, 538.0, 236.0], [0, 0, 1]],
                      [-0.2655, 0.0222, 0.0011, -0.0001, 0.1546, 0.0139, 0.0040, -0.0098], "opencv8")
    for seed in (0, 2):
        views, _ = _projected_views(cam, 12, 0.15, seed)
        cvs = {m: cross_validate(views, lambda sub, m=m: calibrate(sub, model=m).model) for m in ("opencv5", "splined")}
        assert _corner_max(cvs["splined"]) <= _corner_max(cvs["opencv5"]), (
            seed, _corner_max(cvs["splined"]), _corner_max(cvs["opencv5"]))


@pytest.mark.slow
@pytest.mark.shared_data
def test_splined_on_left_cross_validates_no_worse_than_opencv5_and_mrcal_projects_it(shared_data, tmp_path):
    """left*.jpg (13 views), even / odd halves, the reported uncertainty of each half
    (covariance_with_model_error). Measured: the splined halves differ by at most 3.55 px at the
    four corners (opencv5 with its default prior: 4.18 px; OpenCV's unregularised opencv5 7.9 px;
    mrcal 2.2's own splined model with the same 12 x 9 knots and fov on the same corners
    21.3 px, its OPENCV5 6.05 px), every in-data grid point within 3 predicted sigma (median
    ratio 0.80). mrcal reads the export of a half and projects within 0.01 px of ours."""
    from camoptics.calibration.crossval import cross_validate
    from camoptics.calibration.detect import DetectionSettings, detect_sources
    from camoptics.calibration.uncertainty import covariance_with_model_error

    imgs = sorted(shared_data("calib", "opencv_samples_left_right").glob("left*.jpg"))
    dets = detect_sources(imgs, "chessboard:9x6:25mm", DetectionSettings(timeout_s=None), workers=1, progress=False,
                          cache=False).detections  # fmt: skip
    assert len(dets) == 13

    def solve(model):
        def run(sub):
            cal = calibrate(sub, model=model)
            return cal.model, covariance_with_model_error(cal, sub)[0]
        return run

    pts = [d.image_points for d in dets]
    cv5 = cross_validate(dets, solve("opencv5"), observed_points=pts)
    cvs = cross_validate(dets, solve("splined"), observed_points=pts)
    assert _corner_max(cvs) <= _corner_max(cv5), (_corner_max(cvs), _corner_max(cv5))
    ratio = cvs.diff.diff_px / cvs.predicted_map_px
    ok = cvs.in_data & np.isfinite(ratio)
    assert ok.sum() > 300 and np.mean(ratio[ok] <= 3) >= 0.95 and 0.4 < np.median(ratio[ok]) < 1.5

    X, Y = np.meshgrid(np.linspace(0, 639, 20), np.linspace(0, 479, 15))
    v = cvs.model_a.unproject(np.stack([X, Y], -1).reshape(-1, 2))
    q = _mrcal_projection(tmp_path, cvs.model_a, v, "left.cameramodel")
    assert np.max(np.abs(q - cvs.model_a.project(v))) < 0.01
