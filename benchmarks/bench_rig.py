"""Rig calibration: our joint bundle adjustment vs OpenCV 5's ``cv2.calibrateMultiview``.

Cases: exact synthetic correspondences of a three-camera rig (two pinholes and a fisheye, full
board views so that calibrateMultiview can take them; error against the known extrinsics), and
the bundled rendered rig sample (detected corners). Accuracy: worst rotation error (deg) and
worst relative translation error over the non-reference cameras.

Timing survives load: each case runs the pair interleaved (:func:`benchmarks.common.paired`),
the row gives the median of the per-pair ratios with their spread.

Where the time went (cProfile, 3-camera case, 30 frames, before issue 21's rig work): 2.9 of the
3.7 s of the bundle adjustment in ``least_squares``' LSMR inner iterations and 0.8 s in its
finite differences; 1.5 s of the 2.2 s initialisation in ``cv2.fisheye.calibrate`` on all 30 views
of the fisheye. Now: Levenberg-Marquardt on the analytic sparse Jacobian (4-11 iterations, a
Cholesky factorisation of the ~230-square normal matrix each) and the single-camera
initialisation on at most 8 views per camera chosen to cover the same image cells
(``camoptics.calibration.rig.init._init_views``); the joint solve then uses every view. The remaining time
is the three single-camera initialisations (about two thirds) and the Jacobians (per view, one
``cv2.projectPoints`` with derivatives and one ``cv2.composeRT``).

The rendered rig_sample (cProfile, 2026-12-17, 0.76 s in all, before issue 21's second pass):
the three single-camera initialisations 0.42 s (``cv2.fisheye.calibrate`` 0.15 s; the valid-region
(fold) checks of the two pinhole models 0.13 s, the distortion map evaluated on a dense grid of
field angles), the joint Levenberg-Marquardt 0.18 s (its four Jacobians 0.13 s), the parameter
uncertainties 0.08 s. ``cv2.calibrateMultiview`` stops there after its own initialisations (an
assertion, the row says so), so it is timed doing less. Paired ratio then 0.58x (0.38-0.73).

Second pass (issue 21b): the single-camera initialisation is OpenCV's plain ``calibrateCamera``
on the chosen views (LU, a 1e-6 stop) for the pinholes and an equidistant focal-length search
(IPPE poses) refined by the rig's own Levenberg-Marquardt for the fisheye, with a fold check
searched only over the observed field; the full regularised single-camera solve
(``camoptics.calibration.rig.init.full_init``) is the fallback when that start fails or folds, and
both starts give the same joint solution (``T_cam_ref`` to 1e-9-6e-8, the solver's tolerance). The Jacobian is one
projection with derivatives per camera chained to the poses in numpy (dense below 2e6 entries),
rotations in scalar maths, one cached threadpoolctl controller, the baseline sigma's gradient
analytic. Where the time goes now (per-function timers, rendered sample, ~0.2 s on the loaded
machine): the initialisations ~45 % (the two ``calibrateCamera`` ~10 %, the fisheye start ~15 %,
the fold checks ~10 %, the PnP of the views not in the start ~7 %), the joint solve's four
Jacobians and normal matrices ~35 %, uncertainty and result ~10 %; the fold check then lost its
40 bisection steps when nothing folds (``valid_field_angles``, 17 -> 4 ms a pinhole camera).
Paired ratio 1.34-1.47x in three runs at load 5-9 (spreads 1.31-1.62, 0.90-1.80, 0.80-1.72);
the 3-camera row 6.3-6.8x. 2x on the sample would need the normal matrix from the block
structure (per camera and per frame) instead of a dense ``J^T J`` (~4 ms an iteration) and the
fisheye start without its own Levenberg-Marquardt: not done.

Third pass (issue 21c; before it 1.81-1.82x, spreads 1.74-1.98 and 1.72-1.92, 0.125 s ours at
load 3.2-3.6). The Jacobian is a ``BlockJacobian`` (``camoptics.calibration.rig.bundle``): per
camera its rows sorted by frame, the camera's intrinsics, extrinsics and the warp as the columns
every row shares, the frame's board pose by group; the normal matrix is formed from the blocks
(one product of the shared columns, one batched product over the frames) without a dense
Jacobian (0.9 against 3.4 ms for the dense ``J^T J`` of the sample's 3996 x 121 problem, and no
dense assembly). The pose-rotation columns through SO(3)'s left Jacobian (one cross product a
row, one 3x3 product per pose); the damped step by LAPACK's Cholesky solve; the projection
derivatives without building a ``CameraModel`` per camera and call; one rotation vector's
``dR/dv`` in scalar maths (the baseline gradients); the views outside the single-camera start
posed by IPPE (their refinement is the joint solve's); no Jacobian at the solution where it is
unused (the fisheye start, the jackknife) and, for the covariance, the joint solve's last one,
one converged step before the solution; the figures' gradients made once for both
covariances; the solve's residuals reused by the outlier round and the result.
Same LM iteration counts. Results: the joint solution within 1.4e-6 of its 1-sigma (parameters)
and 1.2e-6 (``T_cam_ref`` translations), RMS to 1e-14, the same outliers; the 1-sigma figures
within 1e-7 relative on the sample, 2.6e-5 on three synthetic rigs (the covariance's Jacobian
one step early); measured on the sample, the sample with the warp, with fixed intrinsics and with
the jackknife, and three synthetic rigs of the tests' generator (30 frames 0.2 px; 20 partial
1 px; 16 warped 0.5 px).

Where the time goes now (per-function timers, rendered sample, the lower-quartile run of 100,
54 ms at load 3): the three single-camera starts 55 % (the two ``cv2.calibrateCamera`` 20 %,
most of it OpenCV's own initialisation: with its intrinsic and extrinsic guesses it was no
faster; the fisheye start 20 %: its Levenberg-Marquardt 10 %, the focal-length search's IPPE
poses 5 %; the PnP of the other views 4 %, the fold checks 4 %, the view choice 2 %), the joint
solve 27 % (its three Jacobians ~13 %, four residual evaluations ~7 %, the normal matrices ~4 %,
the block layouts ~2 %), the two covariances, their 1-sigma figures and the result 10 % (the
baseline reports none of them; timed because ``calibrate_rig`` returns them). Paired ratio after
it (merged with main 1b8e541), interleaved with main's in one session at load 1.9-2.8: 2.46x
(2.41-2.70) and 2.75x (2.44-3.07) against main's 1.79x (1.67-1.87), 1.76x (1.54-1.98) and 1.73x
(1.59-2.13); three more runs 2.79x (2.14-3.20), 2.71x (2.28-2.75), 2.41x (1.87-2.49); before the
merge, at load 2.1-4.0, 2.07-2.76x (spreads as low as 1.46 when the other sessions' jobs came and
went within a run). The 3-camera row 11.3-14.7x against main's 6.2-7.4x; the accuracy columns
unchanged (rot 0.0151 deg, t 0.049 %; 0.1079 deg, 0.250 %). Not done: the pinhole starts without
``calibrateCamera``; the focal-length search on fewer poses; the residuals and the Jacobian from
one projection (OpenCV's ``projectPoints`` differs from ``rays_to_distorted`` in the last digits
and gives no NaN behind a pinhole camera).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmarks.common import paired, paired_row, print_rows


def _errors(Ts: list[np.ndarray], truth: list[np.ndarray]) -> str:
    from scipy.spatial.transform import Rotation

    rot = max(np.linalg.norm(Rotation.from_matrix(T[:3, :3] @ Tt[:3, :3].T).as_rotvec(degrees=True))
              for T, Tt in zip(Ts[1:], truth[1:], strict=True))  # fmt: skip
    rel = max(np.linalg.norm(T[:3, 3] - Tt[:3, 3]) / np.linalg.norm(Tt[:3, 3])
              for T, Tt in zip(Ts[1:], truth[1:], strict=True))  # fmt: skip
    return f"rot {rot:.4f} deg, t {100 * rel:.3f} %"


def _case(name: str, cams: Any, P: np.ndarray, truth: list[np.ndarray], pairs: int) -> dict[str, Any]:
    from camoptics.calibration.rig import calibrate_rig, compare_calibrate_multiview

    p = paired(lambda: calibrate_rig(cams, P), lambda: compare_calibrate_multiview(cams, P), pairs=pairs)
    rig, cmp = p.ours_result, p.baseline_result
    theirs = ("failed: " + cmp["error"]) if "error" in cmp else _errors(
        [np.asarray(T) for T in cmp["opencv_T_cam_ref"]], truth)  # fmt: skip
    return paired_row("rig", name, p, "cv2.calibrateMultiview", _errors([c.T_cam_ref for c in rig.cameras], truth),
                      theirs)  # fmt: skip


def run(quick: bool = False) -> list[dict[str, Any]]:
    """Rows for the synthetic rig and (unless ``quick``) the rendered sample."""
    import json

    from tests.calibration.rig_synth import simulate, three_camera_rig

    pairs = 3 if quick else 7
    models, T, names = three_camera_rig()
    cams, P, _ = simulate(models, T, names, n_frames=16 if quick else 30, noise_px=0.2, seed=7)
    rows = [_case("3 cameras (fisheye + 2 pinhole), exact corners + 0.2 px noise", cams, P, T, pairs)]
    if not quick:
        from camoptics import data as camoptics_data
        from camoptics.calibration.rig import observations_from_images

        root = camoptics_data.path("rig_sample")
        truth = json.loads((root / "truth.json").read_text())
        nm = [c["name"] for c in truth["cameras"]]
        lm = [c["model"]["lens_model"] for c in truth["cameras"]]
        obs, b = observations_from_images([str(root / n) for n in nm], truth["board"], names=nm,
                                          lens_models=lm, workers=1)  # fmt: skip
        rows.append(_case("rendered rig_sample (detected corners)", obs, b.object_points(),
                          [np.asarray(c["T_cam_ref"]) for c in truth["cameras"]], pairs))  # fmt: skip
    return rows


if __name__ == "__main__":
    print_rows(run())
