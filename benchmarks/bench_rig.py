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
