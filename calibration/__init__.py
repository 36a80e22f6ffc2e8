"""Geometric camera calibration: camera models, targets, detection, solving, uncertainty, rigs,
undistortion, file formats and reports.

May import :mod:`camoptics.optics` and :mod:`camoptics.core`; never imports
:mod:`camoptics.radiometry` or the command line.

The public names below are importable from the package itself (``from camoptics.calibration
import CameraModel, calibrate_camera``); each is imported from its module the first time it is
used (:mod:`camoptics.core.lazy`), so ``import camoptics.calibration`` does not load OpenCV.

==========================  =======================================================================
camera models               :class:`CameraModel` (``project``, ``unproject``, the valid region),
                            :func:`check_valid_region`, :data:`~.LENS_MODELS`,
                            :func:`coefficient_names`
targets                     :func:`parse_board` (``"chessboard:9x6:25mm"``), :class:`Chessboard`,
                            :class:`Charuco`, :class:`CircleGrid`, :func:`save_board_figure`
calibrating a camera        :func:`calibrate_camera` (files in: detection, solve, trust figures),
                            :func:`save_calibration`; the steps :func:`detect_sources` and
                            :func:`calibrate`
how far to trust it         :func:`projection_uncertainty`, :func:`uncertainty_grid`,
                            :func:`cross_validate_calibration`, :func:`check_model`,
                            :func:`calibration_trust`, :func:`write_report`
camera files                :func:`load_camera`, :func:`save_camera`, :func:`export_camera`,
                            :func:`import_camera` (OpenCV YAML, ROS, Kalibr, COLMAP, mrcal, JSON)
undistortion                :class:`Undistorter`, :func:`undistort_image`,
                            :func:`undistort_points`, :func:`distort_points`,
                            :class:`StereoRectifier`
rigs                        :func:`calibrate_rig`, :class:`RigCalibration`, :func:`save_rig`,
                            :func:`load_rig`
planning a capture          :func:`plan_views`, :func:`simulate_capture`, :func:`guide_video`
==========================  =======================================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from camoptics.core.lazy import lazy_exports

if TYPE_CHECKING:
    from camoptics.calibration.crossval import CrossValidation, cross_validate_calibration
    from camoptics.calibration.detect import (
        Detection,
        DetectionReport,
        DetectionSettings,
        detect_sources,
    )
    from camoptics.calibration.distortion import LENS_MODELS, coefficient_names
    from camoptics.calibration.formats import (
        export_camera,
        import_camera,
        load_camera,
        save_camera,
    )
    from camoptics.calibration.formats.rig import load_rig, save_rig
    from camoptics.calibration.guide import guide_video
    from camoptics.calibration.imagecircle import ImageCircle, estimate_image_circle
    from camoptics.calibration.intrinsics import Calibration, calibrate
    from camoptics.calibration.modelcheck import ModelCheck, check_model
    from camoptics.calibration.models import (
        CameraModel,
        InvalidDistortionError,
        ValidRegionReport,
        check_valid_region,
    )
    from camoptics.calibration.pipeline import (
        CameraCalibration,
        calibrate_camera,
        save_calibration,
    )
    from camoptics.calibration.plan import CapturePlan, plan_views, simulate_capture
    from camoptics.calibration.report import calibration_trust, write_report
    from camoptics.calibration.rig import (
        CameraObservations,
        RigCalibration,
        RigCamera,
        calibrate_rig,
        observations_from_images,
    )
    from camoptics.calibration.stereo import StereoRectifier
    from camoptics.calibration.targets import (
        Board,
        Charuco,
        Chessboard,
        CircleGrid,
        parse_board,
        save_board_figure,
    )
    from camoptics.calibration.uncertainty import (
        ParameterCovariance,
        calibration_covariance,
        projection_uncertainty,
        uncertainty_grid,
    )
    from camoptics.calibration.undistort import (
        Undistorter,
        distort_points,
        undistort_image,
        undistort_points,
    )

__all__ = [
    "LENS_MODELS",
    "Board",
    "Calibration",
    "CameraCalibration",
    "CameraModel",
    "CameraObservations",
    "CapturePlan",
    "Charuco",
    "Chessboard",
    "CircleGrid",
    "CrossValidation",
    "Detection",
    "DetectionReport",
    "DetectionSettings",
    "ImageCircle",
    "InvalidDistortionError",
    "ModelCheck",
    "ParameterCovariance",
    "RigCalibration",
    "RigCamera",
    "StereoRectifier",
    "Undistorter",
    "ValidRegionReport",
    "calibrate",
    "calibrate_camera",
    "calibrate_rig",
    "calibration_covariance",
    "calibration_trust",
    "check_model",
    "check_valid_region",
    "coefficient_names",
    "cross_validate_calibration",
    "detect_sources",
    "distort_points",
    "estimate_image_circle",
    "export_camera",
    "guide_video",
    "import_camera",
    "load_camera",
    "load_rig",
    "observations_from_images",
    "parse_board",
    "plan_views",
    "projection_uncertainty",
    "save_board_figure",
    "save_calibration",
    "save_camera",
    "save_rig",
    "simulate_capture",
    "uncertainty_grid",
    "undistort_image",
    "undistort_points",
    "write_report",
]

__getattr__, __dir__ = lazy_exports(__name__, __file__)
