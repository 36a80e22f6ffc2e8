"""Capture planning: the fast prediction against the covariance machinery and against Monte Carlo
calibrations by OpenCV, reachability checked independently, recipes, focus limits, and bad input.
The acceptance runs on rendered captures are in test_plan_acceptance.py."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest

from camoptics.calibration import plan as planning
from camoptics.calibration import uncertainty as unc
from camoptics.calibration.models import CameraModel
from camoptics.calibration.targets import parse_board
from tests.calibration.plan_synth import FISHEYE
from tests.calibration.uncertainty_synth import TRUE_MODEL

BOARD = parse_board("chessboard:9x6:25mm")


@pytest.mark.parametrize("model", [TRUE_MODEL, FISHEYE], ids=lambda m: m.lens_model)
def test_fast_prediction_equals_parameter_covariance(model):
    # the Schur-complement form must be the same number as parameter_covariance +
    # projection_uncertainty (uncertainty.py, mrcal's mean-frames) on a 16x12 grid
    reach = planning.Reach(planning.default_distance_range(model, BOARD))
    Ts = planning.random_reachable_poses(model, BOARD, 7, reach, rng=np.random.default_rng(3))
    views = [planning.CapturedView.planned(BOARD, T) for T in Ts]
    px = planning.search_pixels(model, (16, 12))
    for fixed in ((), (model.param_names[-1],)):
        pred = planning.CapturePredictor(model, 0.2, px, fixed=fixed, prior=False)
        for v in views:
            pred.add(v)
        exact = unc.projection_uncertainty(planning.predicted_covariance(model, views, 0.2, fixed=fixed), px)
        assert np.allclose(pred.sigma(), exact, rtol=1e-6, equal_nan=True), fixed
    # the plan's summaries are these numbers, in uncertainty_summary's form
    fast, why = planning.predicted_summary(model, views, 0.2)
    ref = unc.uncertainty_summary(planning.predicted_covariance(model, views, 0.2))
    assert why is None and list(fast) == list(ref)
    for k in unc.NAMED_POINTS:
        assert (fast[k] is None and ref[k] is None) or fast[k] == pytest.approx(ref[k], rel=1e-6)
    assert [g[:2] for g in fast["grid"]] == [g[:2] for g in ref["grid"]]
    assert np.allclose([g[2] if g[2] is not None else np.nan for g in fast["grid"]],
                       [g[2] if g[2] is not None else np.nan for g in ref["grid"]], rtol=1e-6, equal_nan=True)
    one, _ = planning.predicted_summary(model, views[:1], 0.2)  # one oblique view: huge, finite, the same
    assert one["top_left"] == pytest.approx(
        unc.uncertainty_summary(planning.predicted_covariance(model, views[:1], 0.2))["top_left"], rel=1e-4)
    # scoring a candidate = adding it; removing it restores the state
    extra = planning.CapturedView.planned(BOARD, Ts[0] @ np.diag([1, 1, 1, 1.0]))
    before = pred.sigma()
    score = pred.trial([extra])[0]
    pred.add(extra)
    assert score == pytest.approx(float(np.nanmax(pred.sigma(prior=True))), rel=1e-9)
    pred.remove(pred.n_views - 1)
    assert np.allclose(pred.sigma(), before, rtol=1e-9, equal_nan=True)


def test_prediction_matches_monte_carlo_calibrations_by_opencv():
    """The prediction from poses alone against 40 calibrations by cv2.calibrateCamera of noisy
    corners at those poses (0.2 px per coordinate): the true projection error at the image
    corners and centre has the predicted covariance (mean squared Mahalanobis distance 2 for a
    calibrated 2-D Gaussian; measured 2.07) and the predicted worst-direction sigma agrees with
    the observed spread (measured 0.89-1.06 of it; 40 trials estimate a sigma to ~11 %)."""
    from tests.calibration.uncertainty_synth import opencv_calibrate

    model = TRUE_MODEL
    reach = planning.Reach(planning.default_distance_range(model, BOARD))
    Ts = planning.random_reachable_poses(model, BOARD, 10, reach, rng=np.random.default_rng(11))
    views = [planning.CapturedView.planned(BOARD, T) for T in Ts]
    cov = planning.predicted_covariance(model, views, 0.2)
    px = np.stack(list(unc.named_pixels(model.image_size).values()))
    V = unc.projection_covariance(cov, px)
    obj = BOARD.object_points()
    rv = np.array([cv2.Rodrigues(T[:3, :3])[0].ravel() for T in Ts])
    tv = np.array([T[:3, 3] for T in Ts])
    rng = np.random.default_rng(5)
    errs = []
    for _ in range(40):
        imgs = [model.project(obj @ T[:3, :3].T + T[:3, 3]) + rng.normal(0, 0.2, (len(obj), 2)) for T in Ts]
        est, rve, tve = opencv_calibrate(model, obj, imgs)
        errs.append(unc.true_projection_error(model, rv, tv, est, rve, tve, px))
    E = np.array(errs)  # (trials, points, 2)
    maha = np.einsum("tpi,pij,tpj->tp", E, np.linalg.inv(V), E)
    assert 1.4 < float(np.mean(maha)) < 2.8, float(np.mean(maha))
    sig = unc.projection_uncertainty(cov, px)
    observed = np.sqrt(np.max(np.linalg.eigvalsh(np.einsum("tpi,tpj->pij", E, E) / len(E)), axis=1))
    assert np.allclose(observed, sig, rtol=0.3), (observed, sig)


@pytest.mark.parametrize("model", [TRUE_MODEL, FISHEYE], ids=lambda m: m.lens_model)
def test_reachable_poses_are_in_view_in_range_and_within_the_tilt(model):
    reach = planning.Reach((0.3, 0.6), 40.0, 4.0)
    poses = planning.random_reachable_poses(model, BOARD, 30, reach, rng=np.random.default_rng(0))
    cands = planning.candidate_poses(model, BOARD, reach)
    assert len(cands) > 50
    w, h = model.image_size
    # checked here from first principles, not with check_reachable
    outline = planning.board_outline(BOARD, reach.border_units)
    for T in [*poses, *cands[:: max(1, len(cands) // 40)]]:
        pc = outline @ T[:3, :3].T + T[:3, 3]
        q = model.project(pc)
        assert np.all(q >= 3.5) and np.all(q[:, 0] <= w - 4.5) and np.all(q[:, 1] <= h - 4.5)
        pts = np.concatenate([pc, BOARD.object_points() @ T[:3, :3].T + T[:3, 3]])
        d = np.linalg.norm(pts, axis=1) if model.is_fisheye else pts[:, 2]
        assert d.min() >= 0.3 - 1e-9 and d.max() <= 0.6 + 1e-9
        info = planning.pose_info(model, BOARD, T)
        centre = T[:3, :3] @ np.array([0.1, 0.0625, 0.0]) + T[:3, 3]  # the 9x6x25mm pattern's centre
        tilt = math.degrees(math.acos(abs(T[:3, 2] @ centre) / np.linalg.norm(centre)))
        assert info.tilt_deg == pytest.approx(tilt, abs=1e-6) and tilt <= 40.0 + 1e-6
        assert info.distance_m == pytest.approx(float(np.linalg.norm(centre)))
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12) and np.linalg.det(T[:3, :3]) > 0
    # a pose half out of the image is refused, with the reason
    T = poses[0].copy()
    T[0, 3] += 1.0
    assert "not wholly in view" in planning.check_reachable(model, BOARD, T, reach)
    assert not planning.reachable_mask(model, BOARD, T[None], reach)[0]


def test_focus_limits_are_optics_depth_of_field():
    # ecosystem R13 (optics.focus docstring): 50 mm f/8 at 3 m, c = 0.03 mm -> 2.3379 .. 4.1853 m
    near, far = planning.focus_limits(0.05, 8, 3.0, 0.03e-3)
    assert near == pytest.approx(2.3379, abs=1e-4) and far == pytest.approx(4.1853, abs=1e-4)
    assert math.isinf(planning.focus_limits(0.05, 8, 20.0, 0.03e-3)[1])


def test_recipe_places_k_views_at_the_distance_and_tilt():
    assert planning.parse_recipe("4@0.5m:30deg, 1@80cm") == [(4, 0.5, 30.0), (1, 0.8, 0.0)]
    poses, warn = planning.recipe_poses(TRUE_MODEL, BOARD, "4@0.45m:30deg,1@0.6m")
    assert len(poses) == 5 and not warn
    infos = [planning.pose_info(TRUE_MODEL, BOARD, T) for T in poses]
    assert [round(i.distance_m, 9) for i in infos] == [0.45] * 4 + [0.6]
    assert np.allclose([i.tilt_deg for i in infos], [30.0] * 4 + [0.0], atol=1e-5)
    assert {i.image_region["zone"] for i in infos[:4]} == {"top-left corner", "top-right corner",
                                                           "bottom-left corner", "bottom-right corner"}
    far = planning.Reach((1e-6, 1e9), 89.0, 4.0)
    assert all(planning.check_reachable(TRUE_MODEL, BOARD, T, far) is None for T in poses)
    # too close to fit: named, left out
    poses, warn = planning.recipe_poses(TRUE_MODEL, BOARD, "1@0.1m")
    assert poses == [] and "does not fit" in warn[0]


@pytest.mark.parametrize("text", ["4x0.5m", "0@0.5m", "2@-1m", "2@0.5m:95deg", ""])
def test_bad_recipes_say_what_was_expected(text):
    with pytest.raises(ValueError, match="expected"):
        planning.parse_recipe(text)


def test_bad_reach_and_noise_say_what_was_expected():
    with pytest.raises(ValueError, match="0 < near < far"):
        planning.Reach((0.5, 0.4))
    with pytest.raises(ValueError, match=r"\[0, 90\)"):
        planning.Reach((0.3, 0.5), 95.0)
    with pytest.raises(ValueError, match="corner noise must be > 0"):
        planning.CapturePredictor(TRUE_MODEL, 0.0, planning.search_pixels(TRUE_MODEL))
    with pytest.raises(ValueError, match="no reachable board pose"):
        planning.plan_views(TRUE_MODEL, BOARD, 3, reach=planning.Reach((0.05, 0.1), 10.0))  # larger than the image


def test_plan_from_nothing_spreads_views_and_beats_random_poses():
    """A nominal camera, no views: the plan's predicted worst-corner sigma after each view never
    rises, the poses are distinct, and 6 planned views beat the median of 20 random reachable
    6-view captures by more than 4x (measured 11.6x: 2.08 against 24.1 px at 0.2 px noise)."""
    cam = CameraModel.pinhole((640, 480), 536.0)
    plan = planning.plan_views(cam, BOARD, 6, noise_px=0.2)
    w = [p.predicted_worst_px for p in plan.poses[2:]]
    assert all(b <= a * (1 + 1e-9) for a, b in itertools.pairwise(w))
    assert len({np.round(p.T_cam_board, 9).tobytes() for p in plan.poses}) == 6
    assert plan.before is None and plan.views_captured == 0
    ours = planning.worst_corner(plan.after)
    assert ours == pytest.approx(w[-1], rel=0.05)
    rand = [planning.worst_corner(planning.simulate_capture(cam, BOARD, planning.random_reachable_poses(
        cam, BOARD, 6, plan.reach, rng=np.random.default_rng(k)), noise_px=0.2).after) for k in range(20)]
    assert np.median(rand) > 4 * ours, (np.median(rand), ours)
    d = plan.to_dict()
    assert set(d["projection_uncertainty_px"]) == {*unc.NAMED_POINTS, "grid"}
    assert d["projection_uncertainty_px_now"] is None and len(d["poses"]) == 6
    assert set(d["poses"][0]) == {"T_cam_board", "distance_m", "tilt_deg", "image_region", "predicted_worst_px"}


def test_planning_model_of_a_folding_estimate_covers_the_image():
    from camoptics.calibration.models import check_valid_region

    # an estimate from centre-only boards of TRUE_MODEL (k3 held at 0): it folds 401 px out
    est = CameraModel(TRUE_MODEL.image_size, TRUE_MODEL.K, [-0.2688, 0.0068, 0.0016, -0.0004, 0.0], "opencv5")
    assert not check_valid_region(est).covers_image
    w, h = est.image_size
    X, Y = np.meshgrid(np.linspace(0.2 * w, 0.8 * w, 15), np.linspace(0.2 * h, 0.8 * h, 11))
    data = np.stack([X.ravel(), Y.ravel()], -1)
    m, note = planning.planning_model(est, data)
    assert check_valid_region(m).covers_image and "folds" in note
    # where the boards were it is the estimate; at the corners it is nearer the true lens
    assert np.max(np.linalg.norm(m.project(est.unproject(data)) - data, axis=1)) < 2.0  # measured 1.39 px
    corners = np.array([[0.0, 0.0], [w - 1.0, h - 1.0]])
    off_true = np.linalg.norm(m.project(TRUE_MODEL.unproject(corners)) - corners, axis=1)
    assert np.all(off_true < 20.0), off_true  # measured 14.6 and 4.5 px (the estimate: 41, 23 px)
    assert planning.planning_model(TRUE_MODEL) == (TRUE_MODEL, None)


def test_poses_do_not_depend_on_the_noise_and_figures_scale_with_it():
    cam = CameraModel.pinhole((640, 480), 536.0)
    a = planning.plan_views(cam, BOARD, 3, noise_px=0.1)
    b = planning.plan_views(cam, BOARD, 3, noise_px=0.3)
    assert all(np.allclose(p.T_cam_board, q.T_cam_board) for p, q in zip(a.poses, b.poses, strict=True))
    assert planning.worst_corner(b.after) == pytest.approx(3 * planning.worst_corner(a.after), rel=1e-9)


def test_a_circular_fisheye_keeps_its_estimate():
    # the dyfcalid ~180-degree lens as our solver fits it (1280x1024): its polynomial folds at 113
    # deg, in the black corners outside the image circle, where no board can be
    est = CameraModel((1280, 1024), [[349.5, 0, 604.2], [0, 347.7, 530.9], [0, 0, 1]],
                      [-0.0352, 0.0057, -0.0043, 0.0004], "fisheye")
    assert est.valid_angle > math.pi / 2
    assert planning.planning_model(est)[0] is est
    plan = planning.plan_views(est, parse_board("chessboard:6x7:10mm"), 2, noise_px=0.19)
    assert plan.after["top_left"] is None and plan.after["center"] > 0  # black corners stay invalid
    assert all(p.predicted_worst_px is None or math.isfinite(p.predicted_worst_px) for p in plan.poses)


def test_fronto_parallel_boards_leave_the_focal_length_unconstrained():
    # Zhang 2000, sec. 3.3: boards parallel to the image plane cannot separate f from distance
    cam = CameraModel.pinhole((640, 480), 536.0)
    centre = cam.unproject(np.array([319.5, 239.5]))
    Ts = planning.poses_on_rays(BOARD, np.tile(centre, (3, 1)), [0.4, 0.5, 0.6], 0.0, 0.0, [0.0, 0.5, 1.0])
    views = [planning.CapturedView.planned(BOARD, T) for T in Ts]
    summary, why = planning.predicted_summary(cam, views, 0.2)
    assert summary is None and "rank-deficient" in why
    with pytest.raises(ValueError, match="full rank"):
        planning.predicted_covariance(cam, views, 0.2)
