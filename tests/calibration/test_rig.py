"""Rig calibration: exact synthetic correspondences (known cameras and extrinsics), the rendered
sample rig, OpenCV's stereo samples, and bad input."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from camoptics.calibration.rig import (
    CameraObservations,
    RigCalibration,
    calibrate_rig,
    compare_calibrate_multiview,
    frame_key,
    match_frames,
)
from tests.calibration.rig_synth import simulate, three_camera_rig
from tests.conftest import shared_path


def _errors(rig, T_true):
    out = []
    for c, Tt in zip(rig.cameras, T_true, strict=True):
        dR = Rotation.from_matrix(c.T_cam_ref[:3, :3] @ Tt[:3, :3].T).as_rotvec(degrees=True)
        dt = c.T_cam_ref[:3, 3] - Tt[:3, 3]
        out.append((dR, dt))
    return out


@pytest.fixture(scope="module")
def synthetic():
    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models, T, names, n_frames=24, noise_px=0.1, seed=3)
    rig = calibrate_rig(cams, P, board="synthetic")
    return SimpleNamespace(models=models, T=T, names=names, cams=cams, P=P, rig=rig)


def test_partial_overlaps_recover_truth(synthetic):
    s = synthetic
    models, T, cams, rig = s.models, s.T, s.cams, s.rig
    # partial overlaps: not every camera sees every frame
    assert len({len(c.views) for c in cams}) > 1
    for (dR, dt), Tt in zip(_errors(rig, T)[1:], T[1:], strict=True):
        # acceptance (issue 5): rotations within 0.05 deg, translations within 0.2 % of truth
        assert np.linalg.norm(dR) < 0.05
        assert np.linalg.norm(dt) < 0.002 * np.linalg.norm(Tt[:3, 3])
    for c, m in zip(rig.cameras, models, strict=True):
        assert c.model.lens_model == m.lens_model
        assert abs(c.model.fx - m.fx) < 4 * c.intrinsics_std[0] + 1e-6


def test_uncertainty_is_honest(synthetic):
    """The truth lies within 3 reported sigma for every rotation and translation component."""
    s = synthetic
    T, rig = s.T, s.rig
    for c, (dR, dt) in zip(rig.cameras[1:], _errors(rig, T)[1:], strict=True):
        assert np.all(c.rotation_std_deg > 0) and np.all(c.translation_std_m > 0)
        assert np.all(np.abs(dR) < 3 * c.rotation_std_deg), (dR, c.rotation_std_deg)
        assert np.all(np.abs(dt) < 3 * c.translation_std_m), (dt, c.translation_std_m)
    # noise estimated from the residuals: 0.1 px per coordinate was added
    assert rig.sigma_px == pytest.approx(0.1, rel=0.1)
    assert rig.rms_px == pytest.approx(0.1 * np.sqrt(2), rel=0.1)  # per point = sqrt(2) x coord


def test_baselines_and_pairs(synthetic):
    s = synthetic
    T, rig = s.T, s.rig
    truth = np.linalg.norm(-T[1][:3, :3].T @ T[1][:3, 3])
    b = rig.baselines_m()
    assert set(b) == {"cam0-cam1", "cam0-cam2", "cam1-cam2"}
    assert b["cam0-cam1"] == pytest.approx(truth, abs=3 * rig.baseline_std_m["cam0-cam1"])
    assert all(0.1 < v < 0.2 for v in rig.pair_rms_px.values())
    assert rig.spanning_tree[0][0] == 0


def test_to_dict_round_trip(synthetic):
    rig = synthetic.rig
    back = RigCalibration.from_dict(json.loads(json.dumps(rig.to_dict())))
    assert back.names == rig.names
    assert np.allclose(back.camera("cam2").T_cam_ref, rig.camera("cam2").T_cam_ref)
    assert back.camera(1).model.isclose(rig.camera(1).model)
    assert back.baselines_m() == pytest.approx(rig.baselines_m())


def test_reference_can_be_chosen(synthetic):
    s = synthetic
    cams, P, rig = s.cams, s.P, s.rig
    rig1 = calibrate_rig(cams, P, reference="cam1")
    assert np.allclose(rig1.camera("cam1").T_cam_ref, np.eye(4))
    # same relative geometry whichever camera is the reference
    assert np.allclose(rig1.T_cam_cam("cam0", "cam2"), rig.T_cam_cam("cam0", "cam2"), atol=1e-6)


def test_outliers_are_rejected():
    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models, T, names, n_frames=16, noise_px=0.1, seed=5)
    ids, px = cams[1].views[next(iter(cams[1].views))]
    px = px.copy()
    px[:3] += 6.0  # three gross blunders in one view
    views = dict(cams[1].views)
    views[next(iter(cams[1].views))] = (ids, px)
    cams[1] = CameraObservations(cams[1].name, cams[1].image_size, views, cams[1].lens_model)
    rig = calibrate_rig(cams, P)
    assert rig.camera("cam1").n_outliers >= 3
    bad = {(k, i) for k, i, _ in rig.camera("cam1").outliers}
    first = next(iter(cams[1].views))
    assert {(first, int(i)) for i in ids[:3]} <= bad
    blunders = [r for k, i, r in rig.camera("cam1").outliers if k == first and i in ids[:3]]
    assert min(blunders) > 5.0  # 6 px added to x and y: |r| ~ 8.5 px
    assert rig.camera("cam1").rms_px < 0.2
    kept = calibrate_rig(cams, P, outlier_rejection=False)
    assert kept.camera("cam1").n_outliers == 0 and kept.camera("cam1").rms_px > 0.2


def test_camera_never_seen_with_another_is_named():
    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models, T, names, n_frames=16, noise_px=0.1, seed=5)
    # cam2's frames renamed so they never coincide with cam0's or cam1's
    lonely = CameraObservations(
        "cam2", cams[2].image_size, {f"x{k}": v for k, v in cams[2].views.items()}, "fisheye"
    )
    with pytest.raises(ValueError, match=r"camera cam2 never sees the board in the same frame"):
        calibrate_rig([cams[0], cams[1], lonely], P)


def test_too_few_cameras_and_bad_ids():
    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models, T, names, n_frames=6, seed=2)
    with pytest.raises(ValueError, match="at least 2 cameras"):
        calibrate_rig(cams[:1], P)
    with pytest.raises(ValueError, match="corner ids must be <"):
        calibrate_rig(cams, P[:10])


def test_frames_matched_by_name_with_mismatched_counts():
    left = [f"/d/left{i:02d}.jpg" for i in (1, 2, 3, 5, 6)]
    right = [f"/d/right{i:02d}.jpg" for i in (1, 2, 3, 4, 6, 7)]
    kl, kr = match_frames([left, right])
    assert sorted(set(kl) & set(kr), key=int) == ["1", "2", "3", "6"]
    assert kl["6"].endswith("left06.jpg") and kr["6"].endswith("right06.jpg")
    assert frame_key("cam1/000123.png") == "123" and frame_key("img.png") == "img"
    with pytest.raises(ValueError, match="same number of images per camera"):
        match_frames([left, right], "index")
    with pytest.raises(ValueError, match="same frame number 1"):
        match_frames([["a/x1.png", "b/y01.png"]])


@pytest.mark.slow
def test_rendered_sample_rig():
    """The bundled rig rendered by camoptics.calibration.synthetic, detected by camoptics.calibration.detect:
    acceptance of issue 5 (0.05 deg, 0.2 %, errors within 3 sigma)."""
    from camoptics import data as camoptics_data
    from camoptics.calibration.detect import DetectionSettings
    from camoptics.calibration.rig import observations_from_images

    root = camoptics_data.path("rig_sample")
    truth = json.loads((root / "truth.json").read_text())
    names = [c["name"] for c in truth["cameras"]]
    lm = [c["model"]["lens_model"] for c in truth["cameras"]]
    # cache=False: the corner cache would be written beside the bundled images, into data/
    cams, b = observations_from_images([str(root / n) for n in names], truth["board"],
                                       names=names, lens_models=lm, workers=1, cache=False,
                                       settings=DetectionSettings(timeout_s=None))  # fmt: skip
    assert [c.lens_model for c in cams] == ["opencv5", "opencv5", "fisheye"]
    rig = calibrate_rig(cams, b.object_points(), board=b.spec)
    T = [np.asarray(c["T_cam_ref"]) for c in truth["cameras"]]
    for c, (dR, dt), Tt in zip(rig.cameras[1:], _errors(rig, T)[1:], T[1:], strict=True):
        assert np.linalg.norm(dR) < 0.05
        assert np.linalg.norm(dt) < 0.002 * np.linalg.norm(Tt[:3, 3])
        assert np.all(np.abs(dR) < 3 * c.rotation_std_deg)
        assert np.all(np.abs(dt) < 3 * c.translation_std_m)


@pytest.fixture(scope="module")
def opencv_stereo():
    from camoptics.calibration.detect import DetectionSettings
    from camoptics.calibration.rig import observations_from_images

    d = shared_path("calib", "opencv_samples_left_right")
    cams, b = observations_from_images([str(d / "left*.jpg"), str(d / "right*.jpg")],
                                       "chessboard:9x6:25mm", names=["left", "right"], workers=1,
                                       settings=DetectionSettings(timeout_s=None))  # fmt: skip
    return cams, b, calibrate_rig(cams, b.object_points(), board=b.spec)


@pytest.mark.slow
def test_opencv_samples_baseline(opencv_stereo):
    cams, b, rig = opencv_stereo
    # research note 4a: OpenCV's stereoCalibrate / calibrateMultiview give 83.58-83.61 mm on
    # classic corners; the tolerance is +/- 0.5 mm
    assert rig.baseline("left", "right") == pytest.approx(0.0836, abs=0.0005)
    assert rig.pair_rms_px["left-right"] <= 0.5
    assert max(c.rms_px for c in rig.cameras) <= 0.5
    # OpenCV 5 calibrateMultiview on the same corners agrees to 0.1 mm
    cmp = compare_calibrate_multiview(cams, b.object_points(), rig)
    assert "error" not in cmp, cmp.get("error")
    assert abs(cmp["baseline_difference_m"]["left-right"]) < 1e-4


@pytest.mark.slow
def test_mismatched_frame_counts_paired_by_name():
    """One right image missing: frames are paired by the number in the names, the unpaired left
    view still helps the left intrinsics."""
    from camoptics.calibration.detect import DetectionSettings
    from camoptics.calibration.rig import observations_from_images

    d = shared_path("calib", "opencv_samples_left_right")
    left = sorted(str(p) for p in d.glob("left*.jpg"))
    right = sorted(str(p) for p in d.glob("right*.jpg") if p.name != "right03.jpg")
    cams, b = observations_from_images([left, right], "chessboard:9x6:25mm", workers=1,
                                       settings=DetectionSettings(timeout_s=None))  # fmt: skip
    assert (len(cams[0].views), len(cams[1].views)) == (13, 12)
    assert "3" in cams[0].views and "3" not in cams[1].views
    rig = calibrate_rig(cams, b.object_points())
    assert rig.camera("cam0").n_views == 13 and rig.camera("cam1").n_views == 12
    assert rig.baseline(0, 1) == pytest.approx(0.0836, abs=0.0005)


def test_known_intrinsics_fixed():
    """Given the true intrinsics and fix_intrinsics, only extrinsics and board poses move."""
    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models, T, names, n_frames=12, noise_px=0.1, seed=11)
    cams = [CameraObservations(c.name, c.image_size, c.views, c.lens_model, initial=m)
            for c, m in zip(cams, models, strict=True)]  # fmt: skip
    rig = calibrate_rig(cams, P, fix_intrinsics=True)
    for c, m in zip(rig.cameras, models, strict=True):
        assert np.array_equal(c.model.params, m.params)
        assert np.all(c.intrinsics_std == 0)
    for c, (dR, dt) in zip(rig.cameras[1:], _errors(rig, T)[1:], strict=True):
        assert np.all(np.abs(dR) < 3 * c.rotation_std_deg)
        assert np.all(np.abs(dt) < 3 * c.translation_std_m)


def test_cluster_robust_sigma_stays_near_iid_for_independent_noise(synthetic):
    """Independent 0.1 px noise: the cluster-robust sandwich over frames estimates the same
    variance as sigma^2 (J^T J)^-1 (measured ratio of the baseline sigmas 1.00-1.18 over seeds
    3-6); the method is named."""
    rig = synthetic.rig
    for k, v in rig.baseline_std_m.items():
        assert rig.baseline_std_iid_m[k] <= v <= 1.3 * rig.baseline_std_iid_m[k], k
    assert "cluster-robust" in rig.uncertainty_method
    assert RigCalibration.from_dict(json.loads(json.dumps(rig.to_dict()))).baseline_std_robust_m == pytest.approx(
        rig.baseline_std_robust_m)


@pytest.mark.slow
def test_jackknife_is_the_leave_one_frame_out_re_solve():
    """uncertainty="jackknife" (warm-started re-solves with the frame's board pose held) equals
    the jackknife of complete re-calibrations without each frame (2 pinholes, 8 frames, 0.2 px;
    every intrinsic free from the true values, so that no subset fixes k3 for its coverage;
    tolerance 1 %)."""
    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models[:2], T[:2], names[:2], n_frames=8, noise_px=0.2, seed=11)
    cams = [CameraObservations(c.name, c.image_size, c.views, c.lens_model, initial=m)
            for c, m in zip(cams, models, strict=False)]  # fmt: skip
    rig = calibrate_rig(cams, P, uncertainty="jackknife", outlier_rejection=False)
    keys = sorted(set(cams[0].views) | set(cams[1].views), key=int)
    b = np.array([
        calibrate_rig([CameraObservations(c.name, c.image_size, {k: v for k, v in c.views.items() if k != drop},
                                          c.lens_model, initial=c.initial) for c in cams], P, uncertainty="iid",
                      outlier_rejection=False).baseline(0, 1)
        for drop in keys
    ])  # fmt: skip
    n = b.size
    jack = float(np.sqrt((n - 1) / n * np.sum((b - b.mean()) ** 2)))
    assert rig.baseline_std_robust_m["cam0-cam1"] == pytest.approx(jack, rel=0.01)
    assert "jackknife" in rig.uncertainty_method


@pytest.mark.slow
def test_opencv_samples_baseline_sigma_allows_for_correlated_errors(opencv_stereo):
    """left*/right*.jpg (13 pairs): corner errors correlated within a frame make the i.i.d.
    baseline sigma 0.039 mm while the leave-one-pair-out jackknife gives 0.114 mm (measured, the
    same to 1e-6 with complete re-calibrations). The reported sigma (cluster-robust sandwich,
    0.097 mm) must be within a factor 1.5 of the jackknife (issue 19)."""
    cams, b, rig = opencv_stereo
    jk = calibrate_rig(cams, b.object_points(), uncertainty="jackknife").baseline_std_robust_m["left-right"]
    sd = rig.baseline_std_m["left-right"]
    assert jk / 1.5 <= sd <= 1.5 * jk, (sd, jk)
    assert sd > 2 * rig.baseline_std_iid_m["left-right"]


def test_board_warp_is_estimated_jointly(tmp_path):
    """A board bowed 1.0 mm along x and -0.5 mm along y (mrcal's two-parameter flex), seen by
    the three-camera rig: the joint solve recovers it within 3 sigma (sigma under 0.05 mm), the
    RMS drops to the 0.1 px noise (0.141 px per point), and the rig file keeps it."""
    from camoptics.calibration.formats.rig import load_rig, save_rig

    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models, T, names, n_frames=24, noise_px=0.1, seed=3, warp=(1e-3, -5e-4))
    rig = calibrate_rig(cams, P, board_warp=True)
    w, sd = np.array(rig.board_warp_m), np.array(rig.board_warp_std_m)
    assert np.all(np.abs(w - [1e-3, -5e-4]) < 3 * sd), (w, sd)
    assert np.all(sd < 5e-5)
    assert rig.rms_px < 0.15
    flat = calibrate_rig(cams, P)
    assert flat.board_warp_m is None and flat.rms_px > rig.rms_px + 0.03
    for (dR, dt), Tt in zip(_errors(rig, T)[1:], T[1:], strict=True):
        assert np.linalg.norm(dR) < 0.05 and np.linalg.norm(dt) < 0.002 * np.linalg.norm(Tt[:3, 3])
    back = RigCalibration.from_dict(json.loads(json.dumps(rig.to_dict())))
    assert back.board_warp_m == rig.board_warp_m and back.board_warp_std_m == rig.board_warp_std_m
    f = save_rig(tmp_path / "rig.yaml", rig)
    np.testing.assert_allclose(load_rig(f).board_warp_m, rig.board_warp_m, rtol=1e-9)


def test_quick_start_gives_the_full_single_camera_solves_solution(monkeypatch):
    """The quick single-camera start (plain calibrateCamera / the equidistant fisheye seed refined
    by the rig's LM; issue 21) reaches the joint solution the full regularised single-camera solve
    (``full_init``, the start before it) reaches: the reference is that solve, tolerance 1e-7 on
    T_cam_ref (measured 1e-9) and 1e-9 px on the RMS."""
    import camoptics.calibration.rig.init as rig_init
    import camoptics.calibration.rig.solve as rig_solve

    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models, T, names, n_frames=16, noise_px=0.2, seed=5)
    assert all(rig_init._quick_init(c, P) is not None for c in cams)  # the quick path is the one taken
    quick = calibrate_rig(cams, P)
    monkeypatch.setattr(rig_solve, "init_camera", rig_init.full_init)
    full = calibrate_rig(cams, P)
    for a, b in zip(quick.cameras, full.cameras, strict=True):
        np.testing.assert_allclose(a.T_cam_ref, b.T_cam_ref, atol=1e-7)
    assert quick.rms_px == pytest.approx(full.rms_px, abs=1e-9)


def test_fold_check_of_the_quick_start_matches_check_valid_region():
    """``_folds_among`` (the valid region searched only over the observed field) against
    ``check_valid_region(model, pixels).covers_points`` (the full search), on a strongly
    barrel-distorted opencv5 model that folds inside its image and on a benign one."""
    from camoptics.calibration.models import CameraModel, check_valid_region
    from camoptics.calibration.rig.init import _folds_among

    K = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]
    seen = set()
    for d in ([-0.9, 0.1, 0.001, -0.002, 0.0], [-0.2, 0.05, 0.0005, 0.0003, 0.0]):
        m = CameraModel((640, 480), K, d, "opencv5")
        for half in (60, 150, 319):  # a square of pixels around the centre, out to the image edge
            g = np.linspace(-half, half, 15)
            px = np.stack(np.meshgrid(g + 320, g * 0.75 + 240), -1).reshape(-1, 2)
            rays = m.unproject(px[np.isfinite(m.unproject(px)).all(axis=1)])
            theta = float(np.max(np.arccos(np.clip(rays[:, 2] / np.linalg.norm(rays, axis=1), -1, 1))))
            folds = _folds_among(m, px, theta)
            assert folds == (not check_valid_region(m, px).covers_points), (d, half)
            seen.add(folds)
    assert seen == {True, False}  # the strong model folds out to the image edge, nothing else does


def test_rotation_helpers_against_scipy_and_opencv():
    """Rodrigues vectors <-> matrices against scipy's Rotation, dR/dv against cv2.Rodrigues's
    Jacobian, including angles near 0 and near pi."""
    import cv2

    from camoptics.calibration.rig.transforms import rotation_derivatives, rotation_matrices, rotation_vectors

    rng = np.random.default_rng(0)
    v = np.r_[rng.normal(size=(40, 3)), 1e-7 * rng.normal(size=(3, 3)), [[np.pi - 1e-6, 0, 0], [0, 0, 0]]]
    v = v[np.linalg.norm(v, axis=1) < np.pi]
    R = Rotation.from_rotvec(v).as_matrix()
    np.testing.assert_allclose(rotation_matrices(v), R, atol=1e-14)
    for x, Rx in zip(v, R, strict=True):
        np.testing.assert_allclose(rotation_matrices(x)[0], Rx, atol=1e-14)
        np.testing.assert_allclose(rotation_vectors(Rx)[0], x, atol=1e-12)
        J = cv2.Rodrigues(x)[1].reshape(3, 3, 3)  # (k, row, col)
        np.testing.assert_allclose(np.moveaxis(rotation_derivatives(x)[0], -1, 0), J, atol=1e-8)
