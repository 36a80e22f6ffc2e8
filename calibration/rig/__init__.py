"""Camera rigs: joint calibration of two or more cameras that see a common board.

Pipeline (:func:`calibrate_rig`):

1. each camera's intrinsics and per-view board poses ``T_cam_board`` are initialised on its own
   (calib-solve's single-camera ``calibrate`` when it is available, else OpenCV's
   ``calibrateCamera`` / ``fisheye.calibrate``);
2. the cameras are chained through shared board views: a maximum spanning tree over the camera
   graph (edge weight = number of frames two cameras see together) rooted at the reference
   camera gives every ``T_cam_ref`` as a product of pairwise ``T_cam_board @ inv(T_other_board)``
   averages (rotations averaged as quaternions [4]_); a camera that never shares a frame with
   another is named in the error;
3. ONE joint bundle adjustment [1]_ over every camera's intrinsics (mixed lens models allowed: a
   fisheye next to pinholes), every ``T_cam_ref`` (the reference fixed at identity, which fixes the
   gauge) and one board pose ``T_ref_board`` per frame, with :func:`scipy.optimize.least_squares`
   and a sparse Jacobian pattern (``jac_sparsity``), alternated with outlier rejection;
4. the 1-sigma uncertainty of every parameter from ``sigma^2 (J^T J)^-1`` with ``sigma`` the
   per-coordinate noise estimated from the residuals (Hartley & Zisserman [2]_ sec. 5.2.3 / 18.1),
   and propagated to rotations (degrees, as a small rotation applied to ``R_cam_ref``), translations
   (metres) and baselines.

Conventions (``docs/conventions.md``): ``T_a_b`` maps frame-b coordinates to frame a; camera 0
is the reference unless chosen; metres; reprojection RMS per point (2-D norm).

The package's modules: ``observations`` (:class:`CameraObservations`, frame pairing with
:func:`frame_key` / :func:`match_frames`, :func:`observations_from_images`), ``transforms`` (4x4
rigid transforms, their robust mean, :func:`relative_transform`), ``model`` (the results,
:class:`RigCamera` and :class:`RigCalibration`), ``init`` (single-camera initialisation and the
camera spanning tree, steps 1-2), ``solve`` (:func:`calibrate_rig`: the joint bundle adjustment
and its uncertainties, steps 3-4) and ``compare`` (:func:`compare_calibrate_multiview`, the
OpenCV 5 baseline, ``cv::calibrateMultiview`` [3]_). Everything public is importable from
:mod:`camoptics.calibration.rig` itself.

References
----------
.. [1] B. Triggs, P. McLauchlan, R. Hartley, A. Fitzgibbon, "Bundle Adjustment - A Modern
   Synthesis", Vision Algorithms: Theory and Practice, LNCS 1883, 2000 (sparse structure, gauge
   freedom sec. 9, covariance sec. 10).
.. [2] R. Hartley and A. Zisserman, *Multiple View Geometry*, 2nd ed., 2004, sec. 5.2.3
   (covariance of the estimate, eq. 5.10) and A6 (sparse Levenberg-Marquardt).
.. [3] OpenCV 5 ``cv::calibrateMultiview`` (GSoC 2022, opencv/opencv#22363), the baseline
   compared against in :func:`compare_calibrate_multiview`.
.. [4] F. L. Markley et al., "Averaging Quaternions", J. Guidance, Control and Dynamics 30(4),
   2007 (chordal rotation mean, used for the pairwise initialisation).
"""

from __future__ import annotations

from camoptics.calibration.rig.compare import compare_calibrate_multiview
from camoptics.calibration.rig.model import RigCalibration, RigCamera
from camoptics.calibration.rig.observations import (
    CameraObservations,
    frame_key,
    match_frames,
)
from camoptics.calibration.rig.observations import expand_camera_inputs as expand_camera_inputs
from camoptics.calibration.rig.observations import observations_from_images as observations_from_images
from camoptics.calibration.rig.solve import calibrate_rig
from camoptics.calibration.rig.transforms import relative_transform

__all__ = [
    "CameraObservations",
    "RigCalibration",
    "RigCamera",
    "calibrate_rig",
    "compare_calibrate_multiview",
    "frame_key",
    "match_frames",
    "relative_transform",
]
